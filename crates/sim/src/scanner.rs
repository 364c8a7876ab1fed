//! Valid-view scanning (docs/sensing.md): sample a pose around the object, aim the
//! sensor roughly at it (random roll, tilt up to 20°), and approach along the
//! aiming line until the largest channel response lies in the proximity band
//! [lo, hi] while the sensor's surface keeps its clearance; past the band, back
//! off (bisection) or resample. Deterministic per (seed, object, view index).

use glam::{DMat3, DVec3};
use proximity3d_geometry::MeshBvh;
use proximity3d_sensor::{Pose, SensingManifold};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::response::{GeometricPrior, Scene};

/// How valid views are found (docs/sensing.md).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ScanConfig {
    /// The proximity band [lo, hi] for the largest response of a view.
    pub band: [f64; 2],
    /// Smallest allowed distance between the sensor's surface and the object (m).
    pub clearance: f64,
    /// Largest angle between the sensor's axis and the line to the object centre.
    pub max_tilt_deg: f64,
    /// Poses tried per view before giving up.
    pub max_attempts: u32,
}

impl Default for ScanConfig {
    fn default() -> Self {
        ScanConfig {
            band: [0.05, 0.8],
            clearance: 0.002,
            max_tilt_deg: 20.0,
            max_attempts: 200,
        }
    }
}

/// One valid view.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewResult {
    /// The pose found.
    pub pose: Pose,
    /// Its field, in channel order.
    pub field: Vec<f32>,
    /// Poses sampled before this one was found (1 = the first).
    pub attempts: u32,
    /// Distance evaluations on the way in.
    pub steps: u32,
    /// Sensor-surface-to-object distance at the pose (m).
    pub clearance: f64,
}

impl ScanConfig {
    /// Checks that a valid view is possible with a prior of range `d_max`: every
    /// ray is at least as long as the clearance, so the largest response is at
    /// most 1 − clearance / d_max, which must reach the band's lower edge.
    pub fn check(&self, d_max: f64) -> Result<(), ScanError> {
        let [lo, hi] = self.band;
        let bad = |reason: String| Err(ScanError::Config(reason));
        if !(0.0 <= lo && lo < hi && hi <= 1.0) {
            return bad(format!("the band [{lo}, {hi}] needs 0 ≤ lo < hi ≤ 1"));
        }
        if !(self.clearance.is_finite() && self.clearance >= 0.0) {
            return bad(format!(
                "the clearance {} m must be a non-negative length",
                self.clearance
            ));
        }
        let reach = 1.0 - self.clearance / d_max;
        if reach < lo {
            return bad(format!(
                "a clearance of {} m leaves a largest response of at most {reach:.3} with d_max = {d_max} m, below the band's lower edge {lo}: no view can be valid (the clearance must be at most {:.4} m)",
                self.clearance,
                d_max * (1.0 - lo)
            ));
        }
        Ok(())
    }
}

/// Why views could not be found.
#[derive(Debug, thiserror::Error)]
pub enum ScanError {
    /// Settings under which no view can be valid.
    #[error("{0}")]
    Config(String),
    /// One view found no pose in the band.
    #[error("view {index}: no valid pose in {attempts} attempts (the band [{lo}, {hi}] may be unreachable for this object and sensor)")]
    NoValidView {
        /// The view's index.
        index: u64,
        /// Poses tried.
        attempts: u32,
        /// The band's lower edge.
        lo: f64,
        /// The band's upper edge.
        hi: f64,
    },
}

/// Scans objects with one sensor and response model.
pub struct Scanner<'a> {
    /// The response model.
    pub prior: &'a GeometricPrior,
    /// The sensor.
    pub sensor: &'a SensingManifold,
    /// The scanning settings.
    pub config: ScanConfig,
    /// The sensor's surface (sensor frame), for the clearance test.
    body: Option<MeshBvh>,
    /// Largest distance of any sensor point from the sensor origin.
    radius: f64,
}

/// A deterministic 64-bit mix of the view's identity (SplitMix64 finaliser).
pub fn view_seed(seed: u64, object: u64, index: u64, attempt: u32) -> u64 {
    let mut z = seed ^ object.rotate_left(21) ^ index.rotate_left(42) ^ ((attempt as u64) << 7);
    for _ in 0..2 {
        z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
    }
    z
}

/// A stable key for an object: FNV-1a over its vertices and faces.
pub fn object_key(mesh: &proximity3d_geometry::TriMesh) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |b: &[u8]| {
        for &x in b {
            h ^= x as u64;
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    };
    for v in &mesh.vertices {
        for c in v.to_array() {
            eat(&c.to_le_bytes());
        }
    }
    for f in &mesh.faces {
        for i in f {
            eat(&i.to_le_bytes());
        }
    }
    h
}

/// A rotation whose third column is `axis`, turned by `roll` about it.
fn frame_with_axis(axis: DVec3, roll: f64) -> DMat3 {
    let z = axis.normalize();
    let helper = if z.x.abs() < 0.9 { DVec3::X } else { DVec3::Y };
    let x0 = (helper - z * z.dot(helper)).normalize();
    let y0 = z.cross(x0);
    let (s, c) = roll.sin_cos();
    let x = x0 * c + y0 * s;
    DMat3::from_cols(x, z.cross(x), z)
}

fn random_unit(r: &mut ChaCha8Rng) -> DVec3 {
    let z: f64 = r.random_range(-1.0..1.0);
    let phi: f64 = r.random_range(0.0..std::f64::consts::TAU);
    let s = (1.0 - z * z).sqrt();
    DVec3::new(s * phi.cos(), s * phi.sin(), z)
}

impl<'a> Scanner<'a> {
    /// A scanner of `sensor` with `prior` (its body is prepared for the clearance test).
    pub fn new(prior: &'a GeometricPrior, sensor: &'a SensingManifold, config: ScanConfig) -> Self {
        let body = sensor.surface.clone().map(MeshBvh::new);
        let radius = sensor
            .sites
            .iter()
            .chain(sensor.surface.iter().flat_map(|s| s.vertices.iter()))
            .map(|p| p.length())
            .fold(0.0, f64::max);
        Scanner {
            prior,
            sensor,
            config,
            body,
            radius,
        }
    }

    /// The distance between the posed sensor surface and the object, capped at
    /// `cap`: object vertices against the sensor's triangles and sensor vertices
    /// against the object's triangles (without a surface, the sites alone).
    pub fn clearance(&self, scene: &Scene, pose: &Pose, cap: f64) -> f64 {
        let mut best = cap;
        let inv = pose.inverse();
        match &self.body {
            Some(body) => {
                let reach = self.radius + cap;
                for v in &scene.mesh().vertices {
                    let p = inv.apply(*v);
                    if p.length_squared() > reach * reach {
                        continue;
                    }
                    if let Some(c) = body.closest_point_within(p, best) {
                        best = best.min(c.distance);
                        if body.contains(p) {
                            return 0.0;
                        }
                    }
                }
                let centre = scene.mesh().bbox().center();
                let r_obj = self.object_radius(scene, centre);
                for v in &body.mesh().vertices {
                    let p = pose.apply(*v);
                    // Outside the object's bounding ball by more than `best`: skip.
                    if p.distance_squared(centre) > (r_obj + best) * (r_obj + best) {
                        continue;
                    }
                    if let Some(c) = scene.bvh.closest_point_within(p, best) {
                        best = best.min(c.distance);
                    }
                }
            }
            None => {
                for x in &self.sensor.sites {
                    if let Some(c) = scene.bvh.closest_point_within(pose.apply(*x), best) {
                        best = best.min(c.distance);
                    }
                }
            }
        }
        best
    }

    fn object_radius(&self, scene: &Scene, centre: DVec3) -> f64 {
        scene
            .mesh()
            .vertices
            .iter()
            .map(|v| v.distance(centre))
            .fold(0.0, f64::max)
    }

    /// The sensor pose for direction `u` from the object centre, aiming axis
    /// `axis`, roll and standoff `s` (sensor origin to object centre).
    fn pose_at(centre: DVec3, u: DVec3, rot: DMat3, s: f64) -> Pose {
        Pose::new(rot, centre + u * s)
    }

    /// View `index` of an object: the same (seed, object, index) gives the same view.
    pub fn view(
        &self,
        scene: &Scene,
        seed: u64,
        object: u64,
        index: u64,
    ) -> Result<ViewResult, ScanError> {
        let [lo, hi] = self.config.band;
        let dmax = self.prior.config.d_max;
        let cmin = self.config.clearance;
        let bb = scene.mesh().bbox();
        let centre = bb.center();
        let r_obj = scene
            .mesh()
            .vertices
            .iter()
            .map(|v| v.distance(centre))
            .fold(0.0, f64::max);
        // The distance at which a plane facing a site gives the middle of the band
        // (geometric mean of lo and hi): (1 − d/d_max)² = √(lo·hi).
        let target = dmax * (1.0 - (lo * hi).sqrt().sqrt());
        let mut steps = 0u32;
        for attempt in 1..=self.config.max_attempts {
            let mut rng = ChaCha8Rng::seed_from_u64(view_seed(seed, object, index, attempt));
            let u = random_unit(&mut rng);
            // Tilt uniformly over the cap of half-angle max_tilt around −u.
            let cos_max = self.config.max_tilt_deg.to_radians().cos();
            let ct: f64 = rng.random_range(cos_max..=1.0);
            let st = (1.0 - ct * ct).sqrt();
            let psi: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            let base = frame_with_axis(-u, 0.0);
            let axis = base * DVec3::new(st * psi.cos(), st * psi.sin(), ct);
            let roll: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            let rot = frame_with_axis(axis, roll);
            // Start where no site can sense anything.
            let mut s = r_obj + self.radius + dmax;
            let (mut weak, mut strong): (Option<f64>, Option<f64>) = (None, None);
            let mut cache: Vec<Option<f32>> = vec![None; self.sensor.len()];
            for _ in 0..64 {
                steps += 1;
                let pose = Self::pose_at(centre, u, rot, s);
                let sites = GeometricPrior::posed_sites(self.sensor, &pose);
                // Distances settle which sites can respond at all. Only those
                // within d_max and the smallest are needed, so each query is
                // bounded by the larger of d_max and the smallest so far.
                let mut dmin = f64::INFINITY;
                let dist: Vec<f64> = sites
                    .iter()
                    .map(
                        |(x, _)| match scene.bvh.closest_point_within(*x, dmin.max(dmax)) {
                            Some(h) => {
                                dmin = dmin.min(h.distance);
                                h.distance
                            }
                            None => f64::INFINITY,
                        },
                    )
                    .collect();
                let c = self.clearance(scene, &pose, dmin.max(cmin) + 1e-3);
                let mut next: Option<f64> = None;
                if c < cmin {
                    strong = Some(s);
                } else {
                    let d: Vec<Option<f64>> =
                        dist.iter().map(|&x| (x < dmax).then_some(x)).collect();
                    let ub = 1.0 - dmin / dmax;
                    if ub < lo {
                        weak = Some(s);
                        // Close the gap to the distance whose plane response is
                        // mid-band; moving by less than the clearance can't touch
                        // the object.
                        let want = dmin - target;
                        next = Some(s - want.max(2e-4).min(c - cmin - 1e-5));
                    } else {
                        cache.iter_mut().for_each(|g| *g = None);
                        let gmax = self.max_response(scene, &sites, &d, &mut cache);
                        if gmax < lo as f32 {
                            weak = Some(s);
                            // Closer than the plane estimate: the surface curves away.
                            let want = (dmin - target).max(0.3 * dmin).max(3e-4);
                            next = Some(s - want.min(c - cmin - 1e-5));
                        } else if gmax > hi as f32 {
                            strong = Some(s);
                        } else {
                            let field = self.full_field(scene, &sites, &d, &mut cache);
                            return Ok(ViewResult {
                                pose,
                                field,
                                attempts: attempt,
                                steps,
                                clearance: c,
                            });
                        }
                    }
                }
                if let Some(n) = next {
                    if s - n < 1e-5 {
                        break; // at the clearance limit and still too weak
                    }
                }
                s = match (next, weak, strong) {
                    (Some(n), _, None) => n,
                    (Some(n), _, Some(st)) => n.max(0.5 * (s + st)),
                    (None, Some(w), Some(st)) => 0.5 * (w + st),
                    // Too strong straight away: back off.
                    (None, None, Some(st)) => st + 5e-3,
                    (None, _, None) => break,
                };
                if let (Some(w), Some(st)) = (weak, strong) {
                    if (w - st).abs() < 2e-5 {
                        break;
                    }
                }
                if !(s - r_obj - self.radius).is_finite() || s < -self.radius {
                    break;
                }
            }
        }
        Err(ScanError::NoValidView {
            index,
            attempts: self.config.max_attempts,
            lo,
            hi,
        })
    }

    /// The largest response, casting rays only for sites that could beat the
    /// current maximum (g_j ≤ 1 − d_j/d_max, since every ray is at least d_j long).
    fn max_response(
        &self,
        scene: &Scene,
        sites: &[(DVec3, DMat3)],
        d: &[Option<f64>],
        cache: &mut [Option<f32>],
    ) -> f32 {
        let dmax = self.prior.config.d_max;
        let mut order: Vec<(f64, usize)> = d
            .iter()
            .enumerate()
            .filter_map(|(j, x)| x.map(|v| (v, j)))
            .collect();
        order.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let mut gmax = 0.0f32;
        for (dj, j) in order {
            if (1.0 - dj / dmax) as f32 <= gmax {
                break;
            }
            let g = self.prior.cast(scene, sites[j].0, &sites[j].1);
            cache[j] = Some(g);
            gmax = gmax.max(g);
        }
        gmax
    }

    fn full_field(
        &self,
        scene: &Scene,
        sites: &[(DVec3, DMat3)],
        d: &[Option<f64>],
        cache: &mut [Option<f32>],
    ) -> Vec<f32> {
        (0..sites.len())
            .map(|j| match (cache[j], d[j]) {
                (Some(g), _) => g,
                (None, Some(_)) => self.prior.cast(scene, sites[j].0, &sites[j].1),
                (None, None) => 0.0,
            })
            .collect()
    }

    /// Views `0..n` in parallel; the result is the same at any thread count.
    pub fn scan(
        &self,
        scene: &Scene,
        seed: u64,
        object: u64,
        n: usize,
    ) -> Result<Vec<ViewResult>, ScanError> {
        self.scan_with(scene, seed, object, n, &|| {})
    }

    /// [`scan`](Self::scan), calling `on_view` as each view is found (progress).
    pub fn scan_with(
        &self,
        scene: &Scene,
        seed: u64,
        object: u64,
        n: usize,
        on_view: &(dyn Fn() + Sync),
    ) -> Result<Vec<ViewResult>, ScanError> {
        self.config.check(self.prior.config.d_max)?;
        (0..n as u64)
            .into_par_iter()
            .map(|i| {
                let v = self.view(scene, seed, object, i);
                on_view();
                v
            })
            .collect()
    }
}
