//! Felt points: where the geometric prior says a channel's surface is. Inverting
//! a head-on plane's response g = (1 − h/d_max)², a channel reading C ≥ τ felt a
//! surface about ĥ = d_max (1 − √C) along its normal (docs/recon.md). They are
//! the sensed evidence the reconstructor pools and the grasp proxies are built on.

use glam::DVec3;
use proximity3d_sensor::{Pose, SensingManifold};

/// ĥ = d_max (1 − √C): the distance along a site's normal at which a reading `c`
/// (clamped to 1) puts the surface.
pub fn felt_height(c: f64, d_max: f64) -> f64 {
    d_max * (1.0 - c.clamp(0.0, 1.0).sqrt())
}

/// The felt points, object frame, of the views `poses` (sensor frame → object
/// frame) with `fields`: one per channel reading at least `threshold`.
pub fn felt_points(
    sensor: &SensingManifold,
    poses: &[Pose],
    fields: &[Vec<f32>],
    threshold: f64,
    d_max: f64,
) -> Vec<DVec3> {
    let mut out = Vec::new();
    for (p, field) in poses.iter().zip(fields) {
        for (j, &c) in field.iter().enumerate().take(sensor.len()) {
            let c = c as f64;
            if c >= threshold {
                let x = p.rotation * sensor.sites[j] + p.translation;
                let normal = p.rotation * sensor.frames[j].z_axis;
                out.push(x + normal * felt_height(c, d_max));
            }
        }
    }
    out
}
