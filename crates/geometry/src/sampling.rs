//! Area-weighted, seeded sampling of points on a mesh surface.

use glam::DVec3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::mesh::TriMesh;

/// A standard normal draw (Box–Muller), the same on every platform; shared by
/// every seeded draw of the project.
pub fn normal(rng: &mut ChaCha8Rng) -> f64 {
    let (u, v): (f64, f64) = (rng.random::<f64>().max(1e-300), rng.random());
    (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
}

/// Points on a surface with the face each came from and its unit normal.
#[derive(Debug, Clone, Default)]
pub struct SurfaceSamples {
    /// The sampled points.
    pub points: Vec<DVec3>,
    /// The face normal at each point (unit; zero on a degenerate face).
    pub normals: Vec<DVec3>,
    /// The face each point lies on.
    pub faces: Vec<u32>,
}

/// Draws `n` points uniformly by area. The same `(mesh, n, seed)` always gives the
/// same points. Faces of zero area are never chosen.
pub fn sample_surface(mesh: &TriMesh, n: usize, seed: u64) -> SurfaceSamples {
    let mut cdf = Vec::with_capacity(mesh.faces.len());
    let mut total = 0.0;
    for f in 0..mesh.faces.len() {
        total += mesh.face_area(f);
        cdf.push(total);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = SurfaceSamples {
        points: Vec::with_capacity(n),
        normals: Vec::with_capacity(n),
        faces: Vec::with_capacity(n),
    };
    if total <= 0.0 {
        return out;
    }
    for _ in 0..n {
        let x = rng.random::<f64>() * total;
        let f = cdf.partition_point(|&c| c <= x).min(cdf.len() - 1);
        let [a, b, c] = mesh.triangle(f);
        // Uniform barycentric point (Osada et al. 2002).
        let (r1, r2): (f64, f64) = (rng.random(), rng.random());
        let s = r1.sqrt();
        let p = a * (1.0 - s) + b * (s * (1.0 - r2)) + c * (s * r2);
        out.points.push(p);
        out.normals.push((b - a).cross(c - a).normalize_or_zero());
        out.faces.push(f as u32);
    }
    out
}
