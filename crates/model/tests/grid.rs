use proximity3d_geometry::isosurface::{extract_sparse, Grid, SparseOptions};
use proximity3d_geometry::metrics::{evaluate, MetricOptions};
use proximity3d_geometry::procedural::{generate, Family, ProceduralOptions};
use proximity3d_geometry::{sample_surface, DVec3};
use proximity3d_model::extract::oracle;
use proximity3d_model::samples::{prior_samples, SampleConfig};
use proximity3d_model::{CellState, LatentGrid};

#[test]
fn cells_index_and_locate() {
    let g = LatentGrid::default();
    assert_eq!(g.cells(), 512);
    for l in 0..512 {
        let [i, j, k] = g.coords(l);
        assert_eq!(g.index(i, j, k), l);
        assert_eq!(g.cell_of(g.centre(l)), Some(l));
        assert!(g.local(l, g.centre(l)).length() < 1e-12);
        let corner = g.centre(l) + DVec3::splat(0.5 * g.cell_size() * 0.999);
        assert!((g.local(l, corner) - DVec3::splat(0.999)).length() < 1e-9);
    }
    assert_eq!(g.cell_of(DVec3::new(0.071, 0.0, 0.0)), None);
}

#[test]
fn flood_fill_finds_the_inside() {
    let g = LatentGrid::default();
    // A sphere of radius 0.06: its surface cells enclose a core.
    let f = |p: DVec3| p.length() - 0.06;
    let (m, _) = extract_sparse(
        &f,
        &Grid::cube(DVec3::ZERO, 0.07, 64),
        &SparseOptions::default(),
    );
    let s = sample_surface(&m, 50_000, 1);
    let active = g.active_cells(&s.points);
    let state = g.classify(&active);
    let centre = g.cell_of(DVec3::splat(1e-4)).unwrap();
    assert_eq!(state[centre], CellState::Inside);
    assert_eq!(state[0], CellState::Outside);
    assert!(state.iter().filter(|s| **s == CellState::Active).count() > 50);
    for (l, st) in state.iter().enumerate() {
        if *st == CellState::Inside {
            assert!(g.centre(l).length() < 0.06);
        }
    }
    // The support is the active cells grown by one.
    let sup = g.support(&active);
    assert!(sup.iter().zip(&active).all(|(s, a)| *s || !*a));
}

#[test]
fn samples_carry_truncated_signed_distances() {
    let g = LatentGrid::default();
    let m = generate(
        Family::Torus,
        1,
        &ProceduralOptions {
            resolution: 48,
            ..Default::default()
        },
    );
    let cfg = SampleConfig {
        surface: 2000,
        near: 2000,
        uniform: 1000,
        ..Default::default()
    };
    let s = prior_samples(&m, &g, &cfg, 3).unwrap();
    assert_eq!(s.surface_points.len(), 2000);
    assert_eq!(s.query_points.len(), 3000);
    assert!(s.sdf.iter().all(|d| d.abs() <= cfg.truncation));
    assert!(s.sdf.iter().any(|d| *d < 0.0) && s.sdf.iter().any(|d| *d > 0.0));
    let again = prior_samples(&m, &g, &cfg, 3).unwrap();
    assert_eq!(again.sdf, s.sdf, "seeded");
    // Too big for the workspace.
    let mut big = m.clone();
    big.normalize(0.3).unwrap();
    assert!(prior_samples(&big, &g, &cfg, 3).is_err());
}

#[test]
fn the_oracle_is_closed_and_close_at_128() {
    let g = LatentGrid::default();
    let gt = generate(Family::ThinPart, 2, &ProceduralOptions::default());
    for (res, tol) in [(64, 0.01), (128, 0.004)] {
        let o = oracle(&gt, &g, res);
        let r = o.report();
        assert!(r.watertight, "{res}: {r:?}");
        let m = evaluate(
            &o,
            &gt,
            &MetricOptions {
                points: 2048,
                emd_points: 256,
                ..Default::default()
            },
        )
        .unwrap();
        assert!(m.cd_l2 < tol, "{res}: CD-L2² {}", m.cd_l2);
    }
}

#[test]
fn extraction_of_analytic_fields_is_watertight_with_the_right_volume() {
    use proximity3d_geometry::sdf::Sdf;
    use proximity3d_model::extract::extract_in_support;
    let g = LatentGrid::default();
    let cases = [
        (
            Sdf::Sphere { r: 0.045 },
            4.0 / 3.0 * std::f64::consts::PI * 0.045f64.powi(3),
        ),
        (
            Sdf::Torus {
                big: 0.04,
                small: 0.012,
            },
            2.0 * std::f64::consts::PI.powi(2) * 0.04 * 0.012f64.powi(2),
        ),
    ];
    for (sdf, vol) in cases {
        let f = |p: DVec3| sdf.eval(p);
        let (m, _) = extract_sparse(
            &f,
            &Grid::cube(DVec3::ZERO, 0.07, 96),
            &SparseOptions::default(),
        );
        let support = g.support(&g.active_cells(&sample_surface(&m, 20_000, 0).points));
        for (res, tol) in [(64, 0.03), (128, 0.01)] {
            let (mesh, evals) = extract_in_support(&f, &g, &support, res, 1.0);
            let r = mesh.report();
            assert!(r.watertight && r.components == 1, "{sdf:?} at {res}: {r:?}");
            let err = (r.signed_volume - vol).abs() / vol;
            assert!(
                err < tol,
                "{sdf:?} at {res}: volume off by {:.2} %",
                100.0 * err
            );
            // Only near the surface: a small share of the (res + 1)³ lattice.
            assert!(
                evals < (res + 1).pow(3) / 5,
                "{sdf:?} at {res}: {evals} evaluations"
            );
        }
    }
}
