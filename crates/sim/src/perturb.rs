//! A real sensor's departures from the simulator, applied to simulated scans
//! so that a method that inverts the simulator is not tested on its own
//! forward model (docs/metrics.md, "Perturbed fields"): a gain spread per
//! channel, additive noise per reading, dead channels, and poses told with a
//! tracker's error. The fields stay the true poses' fields.

use glam::{DMat3, DVec3};
use proximity3d_sensor::Pose;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::scan_set::ScanSet;

/// How far a perturbed scan departs from the simulator.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Perturbation {
    /// Each channel's gain is drawn from ×(1 ± gain), once per scan.
    pub gain: f64,
    /// Additive N(0, noise²) per reading (clamped to [0, 1]).
    pub noise: f64,
    /// Share of channels that read 0 in every view of a scan.
    pub dead: f64,
    /// Each view's pose turned by this angle (rad) about a random axis.
    pub rotation: f64,
    /// Each view's pose moved by this distance (m) in a random direction.
    pub translation: f64,
}

impl Default for Perturbation {
    /// ×(1 ± 0.1) gain, N(0, 0.01²) noise, 2 % dead channels, 1° and 1 mm.
    fn default() -> Self {
        Perturbation {
            gain: 0.1,
            noise: 0.01,
            dead: 0.02,
            rotation: 1f64.to_radians(),
            translation: 0.001,
        }
    }
}

pub use proximity3d_geometry::sampling::normal;

fn unit(rng: &mut ChaCha8Rng) -> DVec3 {
    DVec3::new(normal(rng), normal(rng), normal(rng)).normalize_or(DVec3::Z)
}

impl Perturbation {
    /// `scans` perturbed, from `seed` alone (the same seed gives the same scan).
    pub fn apply(&self, scans: &ScanSet, seed: u64) -> ScanSet {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x9E27_7B51);
        let n = scans.channels;
        let gain: Vec<f64> = (0..n)
            .map(|_| 1.0 + self.gain * (2.0 * rng.random::<f64>() - 1.0))
            .collect();
        let dead: Vec<bool> = (0..n).map(|_| rng.random::<f64>() < self.dead).collect();
        let mut out = scans.clone();
        // The departures apply to the normalised fields; raw capacitances would no
        // longer match them.
        out.raw = None;
        out.prior_fields = None;
        for (field, pose) in out.fields.iter_mut().zip(out.poses.iter_mut()) {
            for (j, g) in field.iter_mut().enumerate() {
                let x = *g as f64 * gain[j] + self.noise * normal(&mut rng);
                *g = if dead[j] {
                    0.0
                } else {
                    x.clamp(0.0, 1.0) as f32
                };
            }
            let turn = DMat3::from_axis_angle(unit(&mut rng), self.rotation);
            let shift = unit(&mut rng) * self.translation;
            *pose = Pose::new(turn * pose.rotation, pose.translation + shift);
        }
        out.metadata.insert(
            "perturbation".into(),
            serde_json::to_string(self).unwrap_or_default(),
        );
        out
    }
}
