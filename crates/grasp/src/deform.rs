//! Smoothly deformed copies of a proxy: the shape error a reconstruction may
//! have, for ranking grasps by how well they hold on shapes near the proxy
//! ([`crate::PlanOptions::shape_copies`]).
//!
//! Each copy moves every vertex along its normal by a smooth random field,
//! d(p) = σ √(2/K) Σ_k a_k cos(w_k · p + φ_k), with K = 8 plane waves, a_k ~
//! N(0, 1), random directions, wavelengths uniform in [ρ, 4ρ] (ρ the object's
//! radius) and phases uniform: a field of standard deviation σ that bends and
//! thickens the surface over its own size, not a noise that roughens it.

use glam::DVec3;
use proximity3d_geometry::sampling::normal;
use proximity3d_geometry::TriMesh;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::object::GraspObject;
use crate::GraspError;

/// Plane waves per field.
const WAVES: usize = 8;

/// `count` deformed copies of `object`'s mesh with displacement σ = `sigma` (m),
/// seeded. The topology is the mesh's; a copy that is not a valid grasp object
/// any more (a sheet thinner than 2σ may cross itself) is an error.
pub fn deformed_copies(
    object: &GraspObject,
    count: usize,
    sigma: f64,
    seed: u64,
) -> Result<Vec<GraspObject>, GraspError> {
    let mesh = object.mesh();
    let normals = vertex_normals(mesh);
    let rho = object.radius.max(1e-9);
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xdef0_4a11);
    (0..count)
        .map(|c| {
            let waves: Vec<(f64, DVec3, f64)> = (0..WAVES)
                .map(|_| {
                    let dir = loop {
                        let d = DVec3::new(normal(&mut rng), normal(&mut rng), normal(&mut rng));
                        if let Some(u) = d.try_normalize() {
                            break u;
                        }
                    };
                    let length = rho * rng.random_range(1.0..4.0);
                    let phase = rng.random_range(0.0..std::f64::consts::TAU);
                    (
                        normal(&mut rng),
                        dir * (std::f64::consts::TAU / length),
                        phase,
                    )
                })
                .collect();
            let amp = sigma * (2.0 / WAVES as f64).sqrt();
            let mut copy = mesh.clone();
            for (v, n) in copy.vertices.iter_mut().zip(&normals) {
                let d: f64 = waves
                    .iter()
                    .map(|(a, w, phi)| a * (w.dot(*v - object.center_of_mass) + phi).cos())
                    .sum();
                *v += amp * d * *n;
            }
            GraspObject::new(&format!("deformed copy {c}"), copy)
        })
        .collect()
}

/// Area-weighted unit vertex normals (zero where a vertex has no area).
fn vertex_normals(mesh: &TriMesh) -> Vec<DVec3> {
    let mut n = vec![DVec3::ZERO; mesh.vertices.len()];
    for (f, face) in mesh.faces.iter().enumerate() {
        let a = mesh.face_area_normal(f);
        for &v in face {
            n[v as usize] += a;
        }
    }
    n.iter().map(|x| x.normalize_or_zero()).collect()
}
