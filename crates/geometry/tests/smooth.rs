//! Taubin smoothing: it removes vertex noise without the shrinking of plain
//! Laplacian smoothing, and leaves the faces alone.

mod common;

use proximity3d_geometry::{DVec3, Taubin};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// (mean, standard deviation) of the vertices' distances from the origin.
fn radial(v: &[DVec3]) -> (f64, f64) {
    let n = v.len() as f64;
    let mean = v.iter().map(|p| p.length()).sum::<f64>() / n;
    let var = v.iter().map(|p| (p.length() - mean).powi(2)).sum::<f64>() / n;
    (mean, var.sqrt())
}

#[test]
fn taubin_removes_noise_and_keeps_the_size() {
    let r = 0.05;
    let clean = common::sphere(r, 32);
    let (_, ripple) = radial(&clean.vertices);
    let mut noisy = clean.clone();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    // Radial noise of 2 % of the radius on every vertex.
    for v in &mut noisy.vertices {
        *v *= 1.0 + 0.02 * rng.random_range(-1.0..1.0);
    }
    let (_, noise) = radial(&noisy.vertices);
    assert!(
        noise > 5.0 * ripple,
        "noise {noise} against ripple {ripple}"
    );

    let mut taubin = noisy.clone();
    taubin.taubin_smooth(&Taubin::passes(10));
    let (mean_t, sd_t) = radial(&taubin.vertices);
    assert_eq!(taubin.faces, noisy.faces);
    // (trimesh's filter_taubin at the same settings halves it on an icosphere too.)
    assert!(
        sd_t < noise / 2.0,
        "smoothed sd {sd_t} against noise {noise}"
    );
    assert!(
        (mean_t - r).abs() < 0.01 * r,
        "mean radius {mean_t} against {r}"
    );

    // The same number of shrinking steps without the inflating ones shrinks the
    // sphere by far more.
    let mut laplace = noisy.clone();
    laplace.taubin_smooth(&Taubin {
        iterations: 10,
        lambda: 0.5,
        mu: 0.0,
    });
    let (mean_l, _) = radial(&laplace.vertices);
    assert!(
        r - mean_l > 5.0 * (r - mean_t).abs(),
        "Laplacian {mean_l}, Taubin {mean_t}"
    );
}

#[test]
fn taubin_with_no_passes_is_the_identity_and_a_flat_grid_stays_flat() {
    let mut m = common::sphere(0.05, 16);
    let before = m.clone();
    m.taubin_smooth(&Taubin::passes(0));
    assert_eq!(m, before);

    // A flat grid stays in its plane, and its corners stay inside the square.
    let n = 6u32;
    let vertices = (0..n * n)
        .map(|k| DVec3::new((k % n) as f64, (k / n) as f64, 0.3))
        .collect();
    let mut faces = Vec::new();
    for y in 0..n - 1 {
        for x in 0..n - 1 {
            let k = y * n + x;
            faces.push([k, k + 1, k + n]);
            faces.push([k + 1, k + n + 1, k + n]);
        }
    }
    let mut grid = proximity3d_geometry::TriMesh { vertices, faces };
    grid.taubin_smooth(&Taubin::passes(5));
    for v in &grid.vertices {
        assert!((v.z - 0.3).abs() < 1e-12, "left the plane: {v}");
        assert!(v.x > -0.5 && v.x < 5.5 && v.y > -0.5 && v.y < 5.5, "{v}");
    }
}

#[test]
fn neighbours_are_the_edge_graph() {
    let cube = common::unit_cube();
    let ring = cube.vertex_neighbours();
    // Every vertex of the 12-triangle cube has 3 box edges plus its face
    // diagonals; the rings are symmetric.
    for (i, r) in ring.iter().enumerate() {
        assert!(r.len() >= 3 && r.len() <= 6, "vertex {i}: {r:?}");
        for &j in r {
            assert!(ring[j as usize].contains(&(i as u32)));
        }
    }
    let edges: usize = ring.iter().map(Vec::len).sum::<usize>() / 2;
    // A closed triangle mesh: E = 3F / 2.
    assert_eq!(edges, 3 * cube.faces.len() / 2);
}
