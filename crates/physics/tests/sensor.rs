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
