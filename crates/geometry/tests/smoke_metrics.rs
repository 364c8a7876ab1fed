use proximity3d_geometry::metrics::emd::*;
use proximity3d_geometry::metrics::*;
use proximity3d_geometry::*;
use rand::{Rng, SeedableRng};

fn brute(c: &CostMatrix) -> f64 {
    let n = c.n;
    let mut perm: Vec<usize> = (0..n).collect();
    let mut best = f64::INFINITY;
    fn rec(k: usize, perm: &mut Vec<usize>, c: &CostMatrix, best: &mut f64) {
        let n = c.n;
        if k == n { let s: f64 = (0..n).map(|i| c.data[i*n+perm[i]]).sum(); if s < *best { *best = s; } return; }
        for i in k..n { perm.swap(k, i); rec(k+1, perm, c, best); perm.swap(k, i); }
    }
    rec(0, &mut perm, c, &mut best);
    best
}

#[test]
fn lapjv_vs_brute() {
    let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    for trial in 0..300 {
        let n = 1 + trial % 8;
        let data: Vec<f64> = (0..n*n).map(|_| if trial % 3 == 0 { r.random_range(0..4) as f64 } else { r.random::<f64>() }).collect();
        let c = CostMatrix { n, data };
        let a = solve_assignment_dense(&c);
        let a2 = solve_assignment(&c);
        assert!((a2.cost - a.cost).abs() < 1e-9);
        let mut seen = vec![false; n];
        for &j in &a.row_to_col { assert!(!seen[j]); seen[j] = true; }
        let b = brute(&c);
        assert!((a.cost - b).abs() < 1e-9, "trial {trial} n {n}: {} vs {b}", a.cost);
    }
}

#[test]
fn sphere_floor() {
    use proximity3d_geometry::isosurface::*;
    let f = |p: DVec3| p.length() - 1.0;
    let g = Grid::cube(DVec3::ZERO, 1.2, 96);
    let (m, _) = extract_sparse(&f, &g, &SparseOptions::default());
    let t = std::time::Instant::now();
    let fl = sampling_floor(&m, &MetricOptions::default()).unwrap();
    println!("{fl:?} {:?}", t.elapsed());
    let o = MetricOptions { emd_points: 4096, ..Default::default() };
    let t = std::time::Instant::now();
    let fl = sampling_floor(&m, &o).unwrap();
    println!("{fl:?} {:?}", t.elapsed());
}
#[test]
fn dump_for_scipy() {
    let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let n = 2048;
    let mut pts = |_: u8| -> Vec<[f64;3]> { (0..n).map(|_| { let v = DVec3::new(r.random::<f64>()-0.5, r.random::<f64>()-0.5, r.random::<f64>()-0.5); v.to_array() }).collect() };
    let a = pts(0); let b = pts(1);
    let c = CostMatrix::euclidean(&a, &b);
    let s = solve_assignment(&c);
    println!("ours {}", s.cost);
    let mut out = String::new();
    for p in a.iter().chain(&b) { out += &format!("{} {} {}\n", p[0], p[1], p[2]); }
    std::fs::write("/tmp/pts.txt", out).unwrap();
}
