//! Antipodal grasp candidates (Dex-Net 2.0's sampler): a surface point, an axis
//! drawn inside its friction cone, the ray along it to the opposite surface, and
//! the friction cone checked there too.

use glam::DVec3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::gripper::{GraspFrame, Gripper};
use crate::object::GraspObject;

/// An antipodal pair: the two surface points and the frame between them, with an
/// arbitrary approach ⟂ the axis (the planner turns it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AntipodalPair {
    /// The sampled point (finger 1's side) and the one opposite.
    pub points: [DVec3; 2],
    /// Centre between them, the axis from the opposite point to the sampled one,
    /// and a first approach.
    pub frame: GraspFrame,
}

/// Up to `count` antipodal pairs from `attempts` surface points drawn by area,
/// seeded. The axis is drawn within half the friction cone of the inward normal
/// (uniform in angle): a flat pad on a face tilted near the cone's edge touches by
/// its edge, the contacts then lie off the axis, and the grasp rarely closes. A
/// pair is kept when the opposite point lies within the opening and both normals
/// are inside the friction cones about the axis.
pub fn antipodal_pairs(
    object: &GraspObject,
    g: &Gripper,
    count: usize,
    attempts: usize,
    seed: u64,
) -> Vec<AntipodalPair> {
    let samples = proximity3d_geometry::sample_surface(object.mesh(), attempts, seed);
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed_a971);
    let half_angle = g.friction.atan();
    let cone_cos = g.cone_cos();
    let nudge = 1e-6 * object.radius.max(1e-9);
    let mut out = Vec::new();
    for (p, n) in samples.points.iter().zip(&samples.normals) {
        if out.len() == count {
            break;
        }
        // Drawn before any test, so that a pair's draw does not depend on others.
        let (tilt, azimuth): (f64, f64) = (
            rng.random_range(0.0..0.5f64) * half_angle,
            rng.random_range(0.0..std::f64::consts::TAU),
        );
        let Some(inward) = (-*n).try_normalize() else {
            continue;
        };
        let (u, w) = inward.any_orthonormal_pair();
        let v = (tilt.cos() * inward + tilt.sin() * (azimuth.cos() * u + azimuth.sin() * w))
            .normalize();
        let Some((t, q, n_q)) = object.ray(*p + nudge * v, v, g.max_opening) else {
            continue;
        };
        // The finger at q pushes along −v; q's inward normal is −n_q.
        if t + nudge > g.max_opening || v.dot(n_q) < cone_cos {
            continue;
        }
        let axis = -v;
        let approach = axis.any_orthonormal_vector();
        out.push(AntipodalPair {
            points: [*p, q],
            frame: GraspFrame {
                center: (*p + q) / 2.0,
                axis,
                approach,
            },
        });
    }
    out
}
