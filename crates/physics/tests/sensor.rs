//! The woven hemisphere's electrodes and its site capacitances: signal sanity.

use glam::DVec3;
use proximity3d_physics::conductor::Conductor;
use proximity3d_physics::electrodes::{layout, ElectrodeSettings};
use proximity3d_physics::response::{site_capacitances, ObjectCase};
use proximity3d_physics::shapes::icosphere;
use proximity3d_sensor::Preset;

#[test]
fn every_preset_has_electrodes_that_cross_at_its_sites() {
    for p in [Preset::Hemisphere, Preset::Palm, Preset::Elbow] {
        let m = p.build();
        let s = ElectrodeSettings::default();
        let e = layout(&m, &s).unwrap();
        let [na, nb] = m.grid.unwrap();
        assert_eq!(e.conductors.len(), na + nb);
        assert_eq!(e.wefts, na);
        for (j, site) in m.sites.iter().enumerate() {
            // The weft passes through the site, the warp `separation` beneath it.
            let weft = &e.conductors[e.site_weft[j]].mesh;
            let warp = &e.conductors[e.site_warp[j]].mesh;
            let near = |mesh: &proximity3d_geometry::TriMesh, q: DVec3| {
                proximity3d_geometry::MeshBvh::new(mesh.clone()).distance(q)
            };
            assert!(
                near(weft, *site) < 1e-9,
                "{}: site {j} off its weft",
                m.name
            );
            let below = *site - m.frames[j].col(2) * s.separation;
            assert!(
                near(warp, below) < 1e-9,
                "{}: site {j}'s warp not beneath it",
                m.name
            );
            // And the layers are apart everywhere at the crossing.
            assert!(near(warp, *site) > 0.99 * s.separation);
        }
    }
}

#[test]
fn a_grounded_sphere_lowers_the_nearest_sites_most_and_less_with_distance() {
    let m = Preset::Hemisphere.build();
    let e = layout(&m, &ElectrodeSettings::default()).unwrap();
    let base = site_capacitances(&e, None, ObjectCase::Grounded, 1.0).unwrap();
    assert!(base.sites.iter().all(|&c| c > 0.0));
    let j = 44;
    let n = m.frames[j].col(2);
    let radius = 0.01;
    let mut previous = f64::INFINITY;
    for gap in [0.005, 0.01, 0.02] {
        let centre = m.sites[j] + n * (gap + radius);
        let ball = Conductor::closed("ball", icosphere(centre, radius, 2), 0).unwrap();
        let with = site_capacitances(&e, Some(&ball), ObjectCase::Grounded, 1.0).unwrap();
        let delta: Vec<f64> = with
            .sites
            .iter()
            .zip(&base.sites)
            .map(|(a, b)| b - a)
            .collect();
        // A grounded object takes field lines from the weft–warp pair: C falls.
        assert!(delta[j] > 0.0, "gap {gap}: ΔC {:.3e}", delta[j]);
        let far = delta
            .iter()
            .enumerate()
            .filter(|(k, _)| (m.sites[*k] - m.sites[j]).length() > 0.03);
        for (k, d) in far {
            assert!(
                d.abs() < delta[j],
                "gap {gap}: site {k} {d:.3e} against {:.3e}",
                delta[j]
            );
        }
        assert!(
            delta[j] < previous,
            "gap {gap}: ΔC {:.3e} not below {previous:.3e}",
            delta[j]
        );
        previous = delta[j];
        println!(
            "gap {gap}: C0 {:.4e} F, ΔC {:.4e} F ({:.3} %)",
            base.sites[j],
            delta[j],
            100.0 * delta[j] / base.sites[j]
        );
    }
}

#[test]
fn per_view_reuse_matches_the_dense_solve_grounded_and_floating() {
    use proximity3d_physics::view::{ObjectSystem, SensorSystem};
    let m = Preset::Hemisphere.build();
    let e = layout(&m, &ElectrodeSettings::default()).unwrap();
    let sensor = SensorSystem::new(e.clone(), 1.0).unwrap();
    let dense0 = site_capacitances(&e, None, ObjectCase::Grounded, 1.0).unwrap();
    for (a, b) in sensor.baseline.iter().zip(&dense0.sites) {
        assert!((a - b).abs() < 1e-9 * b, "baseline {a} against {b}");
    }
    // The ball in its own frame at the origin, placed 8 mm off site 37.
    let radius = 0.012;
    let ball = Conductor::closed("ball", icosphere(DVec3::ZERO, radius, 2), 0).unwrap();
    let object = ObjectSystem::new(&ball).unwrap();
    let j = 37;
    let centre = m.sites[j] + m.frames[j].col(2) * (0.008 + radius);
    let rotation = glam::DMat3::from_rotation_z(0.3) * glam::DMat3::from_rotation_x(1.1);
    for case in [ObjectCase::Grounded, ObjectCase::Floating] {
        let view = sensor.view(&object, rotation, centre, case).unwrap();
        let placed = Conductor::closed(
            "ball",
            {
                let mut b = ball.mesh.clone();
                for v in &mut b.vertices {
                    *v = rotation * *v + centre;
                }
                b
            },
            0,
        )
        .unwrap();
        let dense = site_capacitances(&e, Some(&placed), case, 1.0).unwrap();
        let worst = view
            .sites
            .iter()
            .zip(&dense.sites)
            .zip(&dense0.sites)
            .map(|((v, d), c0)| (v - d).abs() / (c0 - d).abs().max(1e-3 * c0))
            .fold(0.0, f64::max);
        println!(
            "{case:?}: {} iterations, worst ΔC error {:.2e} of ΔC",
            view.iterations, worst
        );
        assert!(worst < 5e-5, "{case:?}: ΔC differs by {worst:.2e}");
        assert!(view.iterations < 20);
    }
}

#[test]
fn a_file_electrode_section_gives_the_grid_s_strips_and_a_grid_is_not_needed() {
    use proximity3d_sensor::ElectrodeLayout;
    let grid = Preset::Palm.build();
    let [na, nb] = grid.grid.unwrap();
    let mut file = grid.clone();
    file.grid = None;
    file.electrodes = Some(ElectrodeLayout {
        weft: (0..grid.len()).map(|j| (j / nb) as u32).collect(),
        warp: (0..grid.len()).map(|j| (j % nb) as u32).collect(),
        width: None,
        separation: None,
        lead: None,
    });
    let s = ElectrodeSettings::default();
    let (a, b) = (layout(&grid, &s).unwrap(), layout(&file, &s).unwrap());
    assert_eq!(a.wefts, na);
    assert_eq!(
        (a.site_weft.clone(), a.site_warp.clone()),
        (b.site_weft.clone(), b.site_warp.clone())
    );
    for (x, y) in a.conductors.iter().zip(&b.conductors) {
        assert_eq!(x.mesh.vertices, y.mesh.vertices);
    }
    // The file's width replaces the setting's.
    if let Some(e) = file.electrodes.as_mut() {
        e.width = Some(0.003);
    }
    let wide = layout(&file, &s).unwrap();
    assert!(wide.conductors[0].area() > 1.9 * a.conductors[0].area());
    // With neither a grid nor a section, the electrodes are unknown.
    file.electrodes = None;
    let e = layout(&file, &s).unwrap_err().to_string();
    assert!(e.contains("no electrode section"), "{e}");
}

#[test]
fn fabrication_jitter_varies_each_strip_within_its_tolerance_and_is_seeded() {
    let m = Preset::Hemisphere.build();
    let nominal = layout(&m, &ElectrodeSettings::default()).unwrap();
    let s = ElectrodeSettings {
        width_jitter: 0.1,
        spacing_jitter: 0.05,
        jitter_seed: 3,
        ..ElectrodeSettings::default()
    };
    let built = layout(&m, &s).unwrap();
    let ratios: Vec<f64> = built
        .conductors
        .iter()
        .zip(&nominal.conductors)
        .map(|(b, n)| b.area() / n.area())
        .collect();
    // The area follows the width: within ±10 %, a little more for the shift on
    // the curved dome; and the lines differ.
    for (i, r) in ratios.iter().enumerate() {
        assert!((0.89..=1.11).contains(r), "strip {i}: area ratio {r}");
    }
    let spread = ratios.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
        - ratios.iter().cloned().fold(f64::INFINITY, f64::min);
    assert!(spread > 0.05, "the widths barely differ: {spread}");
    // Each strip's centre line moves sideways by its shift, at most 0.05
    // pitches: the mean displacement of its vertices (the width's change is
    // symmetric about the centre line and cancels), and most lines do move.
    let pitch = m
        .edges
        .iter()
        .map(|&[a, b]| (m.sites[a as usize] - m.sites[b as usize]).length())
        .fold(0.0, f64::max);
    let mut moved = 0;
    for (i, (b, n)) in built.conductors.iter().zip(&nominal.conductors).enumerate() {
        let k = b.mesh.vertices.len() as f64;
        let d: DVec3 = b
            .mesh
            .vertices
            .iter()
            .zip(&n.mesh.vertices)
            .map(|(p, q)| *p - *q)
            .sum::<DVec3>()
            / k;
        assert!(
            d.length() <= 0.05 * pitch + 1e-9,
            "strip {i} moved {}",
            d.length()
        );
        moved += (d.length() > 1e-3 * pitch) as usize;
    }
    let lines = built.conductors.len();
    assert!(moved > lines / 2, "{moved} of {lines} strips moved");
    // The same seed gives the same strips; another seed others.
    let again = layout(&m, &s).unwrap();
    assert_eq!(
        again.conductors[4].mesh.vertices,
        built.conductors[4].mesh.vertices
    );
    let other = layout(
        &m,
        &ElectrodeSettings {
            jitter_seed: 4,
            ..s
        },
    )
    .unwrap();
    assert_ne!(
        other.conductors[4].mesh.vertices,
        built.conductors[4].mesh.vertices
    );
    // Out of range: named.
    let e = layout(
        &m,
        &ElectrodeSettings {
            width_jitter: 0.7,
            ..s
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("width_jitter"), "{e}");
}
