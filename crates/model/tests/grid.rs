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
