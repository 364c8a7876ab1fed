//! Metric values on cases computed by hand, and the exact assignment solver
//! against brute force.

mod common;

use proptest::prelude::*;
use proximity3d_geometry::metrics::emd::{
    emd, solve_assignment, solve_assignment_dense, CostMatrix,
};
use proximity3d_geometry::metrics::{chamfer, evaluate, sampling_floor, MetricOptions};
use proximity3d_geometry::{DVec3, Similarity};
use rand::{Rng, SeedableRng};

fn brute(c: &CostMatrix) -> f64 {
    fn rec(k: usize, perm: &mut Vec<usize>, c: &CostMatrix, best: &mut f64) {
        let n = c.n;
        if k == n {
            *best = best.min((0..n).map(|i| c.data[i * n + perm[i]]).sum());
            return;
        }
        for i in k..n {
            perm.swap(k, i);
            rec(k + 1, perm, c, best);
            perm.swap(k, i);
        }
    }
    let mut best = f64::INFINITY;
    rec(0, &mut (0..c.n).collect(), c, &mut best);
    best
}

fn is_permutation(p: &[usize]) -> bool {
    let mut seen = vec![false; p.len()];
    p.iter()
        .all(|&j| j < p.len() && !std::mem::replace(&mut seen[j], true))
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]

    #[test]
    fn lapjv_is_optimal_on_small_matrices(n in 1usize..8, ints in any::<bool>(), seed in any::<u64>()) {
        let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        // Integer costs give many ties, which is where JV implementations go wrong.
        let data = (0..n * n).map(|_| if ints { r.random_range(0..4) as f64 } else { r.random::<f64>() }).collect();
        let c = CostMatrix { n, data };
        let a = solve_assignment_dense(&c);
        prop_assert!(is_permutation(&a.row_to_col));
        prop_assert!((a.cost - brute(&c)).abs() < 1e-9);
    }
}

#[test]
fn sparse_solver_matches_dense_on_point_clouds() {
    let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    for trial in 0..6 {
        let n = 300 + 50 * trial;
        let cloud = |r: &mut rand_chacha::ChaCha8Rng, shift: f64| -> Vec<[f64; 3]> {
            (0..n)
                .map(|_| {
                    [
                        r.random::<f64>() + shift,
                        r.random::<f64>(),
                        r.random::<f64>() * (trial as f64 * 0.2),
                    ]
                })
                .collect()
        };
        let a = cloud(&mut r, 0.0);
        // Shifted and lopsided clouds force long matches the sparse graph lacks.
        let b = cloud(&mut r, 0.3 * trial as f64);
        let c = CostMatrix::euclidean(&a, &b);
        let d = solve_assignment_dense(&c);
        let s = solve_assignment(&c);
        assert!(is_permutation(&s.row_to_col));
        assert!(
            (s.cost - d.cost).abs() <= 1e-9 * d.cost,
            "n {n}: sparse {} dense {}",
            s.cost,
            d.cost
        );
    }
    // All costs equal.
    let c = CostMatrix {
        n: 400,
        data: vec![1.0; 400 * 400],
    };
    let s = solve_assignment(&c);
    assert!(is_permutation(&s.row_to_col) && (s.cost - 400.0).abs() < 1e-9);
}

#[test]
fn emd_and_chamfer_by_hand() {
    // Two pairs one apart: the optimal matching pairs them straight across.
    let e = emd(
        &[[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]],
        &[[3.0, 0.0, 0.0], [1.0, 0.0, 0.0]],
    );
    assert!((e - 1.0).abs() < 1e-12, "{e}");
    let a = [DVec3::ZERO, DVec3::X];
    let b = [DVec3::ZERO];
    let (l2, l1) = chamfer(&a, &b);
    // a→b: (0 + 1)/2; b→a: 0.
    assert!((l2 - 0.5).abs() < 1e-12 && (l1 - 0.5).abs() < 1e-12);
    let (l2, l1) = chamfer(&[DVec3::ZERO], &[DVec3::new(0.0, 3.0, 4.0)]);
    assert!((l2 - 50.0).abs() < 1e-12 && (l1 - 10.0).abs() < 1e-12);
}

#[test]
fn concentric_spheres_by_hand() {
    // Radii 1 and 1.1: every point is 0.1 from the other surface.
    let gt = common::sphere(1.0, 96);
    let mut pred = common::sphere(1.0, 96);
    pred.transform(&Similarity {
        scale: 1.1,
        translation: [0.0; 3],
    });
    let m = evaluate(&pred, &gt, &MetricOptions::default()).unwrap();
    assert!((m.surface_error - 0.1).abs() < 2e-3, "{m:?}");
    assert!((m.hausdorff - 0.1).abs() < 3e-3, "{m:?}");
    assert!((m.area_error - 21.0).abs() < 0.2, "{m:?}");
    assert_eq!(m.fscore, 0.0);
    // Nearest points are at least 0.1 away, so CD-L2² ≥ 2 · 0.01 and CD-L1 ≥ 0.2.
    assert!(m.cd_l2 >= 0.02 - 1e-3 && m.cd_l1 >= 0.2 - 2e-3, "{m:?}");
    // The EMD can't beat the radial gap either.
    assert!(m.emd >= 0.1 - 2e-3, "{m:?}");
    // Everything is in the ground truth's normalisation: scaling both changes nothing.
    let s = Similarity {
        scale: 0.05,
        translation: [0.3, -0.2, 0.1],
    };
    let (mut p2, mut g2) = (pred.clone(), gt.clone());
    p2.transform(&s);
    g2.transform(&s);
    let m2 = evaluate(&p2, &g2, &MetricOptions::default()).unwrap();
    assert!((m2.surface_error - m.surface_error).abs() < 1e-9);
    assert!((m2.emd - m.emd).abs() < 1e-9);
}

#[test]
fn a_mesh_against_itself_and_the_sampling_floor() {
    let gt = common::sphere(1.0, 96);
    let m = evaluate(&gt, &gt, &MetricOptions::default()).unwrap();
    assert!(m.surface_error < 1e-9 && m.hausdorff < 1e-9 && m.area_error == 0.0 && m.fscore == 1.0);
    let f = sampling_floor(&gt, &MetricOptions::default()).unwrap();
    // docs/metrics.md: about 0.055 CD-L1 at 4,096 points and 0.078 EMD at 2,048
    // (two independent samplings of a unit sphere; the EMD varies by ±15 %).
    assert!((0.048..0.062).contains(&f.cd_l1), "{f:?}");
    assert!((0.065..0.1).contains(&f.emd), "{f:?}");
    assert_eq!((f.points, f.emd_points), (4096, 2048));
}
