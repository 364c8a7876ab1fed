//! The geometric prior (docs/sensing.md): for site j with normal n_j, K rays over the
//! local upper hemisphere, first-hit distances d_jk clipped to d_max, and
//!
//!   g_j = Σ_k ω_jk (1 − d_jk / d_max) / Σ_k ω_jk,   ω_jk = r_jkᵀ n_j.

use glam::{DMat3, DVec3, Vec3};
use proximity3d_geometry::{MeshBvh, TriMesh};
use proximity3d_sensor::{Pose, SensingManifold};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// The prior's parameters, recorded in scans files and datasets.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GeometricPriorConfig {
    /// K, rays per site.
    pub k: usize,
    /// d_max in metres.
    pub d_max: f64,
    /// Seed of the direction set.
    pub direction_seed: u64,
}

impl Default for GeometricPriorConfig {
    fn default() -> Self {
        GeometricPriorConfig {
            k: 512,
            d_max: 0.03,
            direction_seed: 0,
        }
    }
}

/// An object to sense: its mesh (object frame, metres) and BVH.
pub struct Scene {
    /// The mesh (object frame, metres) with its BVH.
    pub bvh: MeshBvh,
}

impl Scene {
    /// A scene of `mesh`.
    pub fn new(mesh: TriMesh) -> Self {
        Scene {
            bvh: MeshBvh::new(mesh),
        }
    }

    /// The mesh.
    pub fn mesh(&self) -> &TriMesh {
        self.bvh.mesh()
    }

    /// How many of `sensor`'s sites `pose` puts inside the object (by the
    /// winding number): a pose no real sensor can take, whose fields saturate.
    pub fn sites_inside(&self, sensor: &SensingManifold, pose: &Pose) -> usize {
        sensor
            .sites
            .iter()
            .filter(|&&x| self.bvh.contains(pose.apply(x)))
            .count()
    }
}

/// Maps posed sensor geometry to one response per channel.
pub trait ResponseModel: Sync {
    /// A short name recorded in files (`geometric_prior`).
    fn name(&self) -> &'static str;
    /// The proximity field of `sensor` at `pose` around `scene`, in channel order.
    fn respond(&self, scene: &Scene, sensor: &SensingManifold, pose: &Pose) -> Vec<f32>;
}

/// The geometric prior with its fixed direction set.
#[derive(Debug, Clone)]
pub struct GeometricPrior {
    /// K, d_max and the direction seed.
    pub config: GeometricPriorConfig,
    /// Unit directions in the site's local frame (z = the normal), all with z > 0.
    pub directions: Vec<DVec3>,
}

/// The radical inverse in base 2 (van der Corput).
fn radical_inverse(mut i: u32) -> f64 {
    i = i.reverse_bits();
    i as f64 / 4_294_967_296.0
}

/// K directions uniform over the upper hemisphere's solid angle, stratified: the
/// cosines z_k = (k + ½)/K take every stratum once (so z-only integrands, like a
/// plane, are integrated by the midpoint rule), and the azimuths follow the van der
/// Corput sequence, rotated by a seeded offset (Cranley–Patterson).
pub fn hemisphere_directions(k: usize, seed: u64) -> Vec<DVec3> {
    let offset = {
        // SplitMix64 of the seed, as a fraction.
        let mut z = seed.wrapping_add(0x9E37_79B9_7F4A_7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        (z ^ (z >> 31)) as f64 / 18_446_744_073_709_551_616.0
    };
    (0..k)
        .map(|i| {
            let z = (i as f64 + 0.5) / k as f64;
            let phi = std::f64::consts::TAU * (radical_inverse(i as u32) + offset).fract();
            let s = (1.0 - z * z).sqrt();
            DVec3::new(s * phi.cos(), s * phi.sin(), z)
        })
        .collect()
}

impl GeometricPrior {
    /// The prior with its K directions drawn from the seed.
    pub fn new(config: GeometricPriorConfig) -> Self {
        GeometricPrior {
            directions: hemisphere_directions(config.k, config.direction_seed),
            config,
        }
    }

    /// g for one site at `x` with frame `frame` (object frame). Exactly 0 when the
    /// object is farther than d_max, settled by a distance query first.
    pub fn site_response(&self, scene: &Scene, x: DVec3, frame: &DMat3) -> f32 {
        let dm = self.config.d_max;
        if !scene.bvh.is_within(x, dm) {
            return 0.0;
        }
        self.cast(scene, x, frame)
    }

    /// The ray part of [`site_response`](Self::site_response), without the distance test.
    pub fn cast(&self, scene: &Scene, x: DVec3, frame: &DMat3) -> f32 {
        let dm = self.config.d_max as f32;
        let o = x.as_vec3();
        let m = frame.as_mat3();
        let (mut num, mut den) = (0.0f64, 0.0f64);
        for d in &self.directions {
            let w = d.z; // ω = rᵀn, with n the local z axis
            let dir: Vec3 = m * d.as_vec3();
            let t = scene.bvh.ray_cast(o, dir, dm).map_or(dm, |h| h.t.min(dm));
            num += w * (1.0 - (t / dm) as f64);
            den += w;
        }
        (num / den) as f32
    }

    /// Site positions and frames in the object frame.
    pub fn posed_sites(sensor: &SensingManifold, pose: &Pose) -> Vec<(DVec3, DMat3)> {
        sensor
            .sites
            .iter()
            .zip(&sensor.frames)
            .map(|(x, r)| (pose.apply(*x), pose.rotation * *r))
            .collect()
    }

    /// The field, one site at a time (for callers that parallelise over views).
    pub fn respond_serial(&self, scene: &Scene, sensor: &SensingManifold, pose: &Pose) -> Vec<f32> {
        Self::posed_sites(sensor, pose)
            .iter()
            .map(|(x, r)| self.site_response(scene, *x, r))
            .collect()
    }
}

impl ResponseModel for GeometricPrior {
    fn name(&self) -> &'static str {
        "geometric_prior"
    }

    /// Parallel over sites; each site's sum runs in a fixed order, so the result is
    /// the same at any thread count.
    fn respond(&self, scene: &Scene, sensor: &SensingManifold, pose: &Pose) -> Vec<f32> {
        Self::posed_sites(sensor, pose)
            .par_iter()
            .map(|(x, r)| self.site_response(scene, *x, r))
            .collect()
    }
}
