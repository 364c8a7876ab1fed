//! Measurement-consistent refinement (docs/recon.md, "Refinement"): the
//! network's latent ẑ is an amortised guess; a few Adam steps on the latent make
//! the decoded shape explain the fields the sensor measured.
//!
//! Each step decodes the truncated SDF on a lattice over the latent's support
//! (the fused host decoder, no gradient), casts the geometric prior's rays on its
//! trilinear interpolant (K cosine-weighted rays per site, first hits clipped at
//! d_max, as the simulator), and takes the gradient of the misfit with respect
//! to the lattice values by the implicit-surface rule ∂t/∂f = −1 / (∇f · r) at
//! each hit. One autodiff pass of the decoder over the lattice vertices that
//! received a gradient carries it back to the latent. The march and the
//! gradient are written by hand: no crate casts rays through a learned field and
//! differentiates the hits.
//!
//! The objective is
//!   mean_ij ρ_δ((a_j ĝ_ij − g_ij) / σ) + λ mean ‖(z − ẑ) / σ_f‖² + μ hinge,
//! with ρ_δ the Huber loss (robust to dead channels, gain spread and noise), σ
//! the network's input scale (1 for proximity inputs), σ_f the latent's
//! per-channel scale, and the hinge the depth of decoded matter inside the
//! free space that zero readings certify. Two options for a real sensor:
//! a gain a_j per channel fitted in closed form each step (1 otherwise), and
//! each view's pose refined beside the shape (a tracker's error), pulled
//! towards the pose given.

use std::time::Instant;

use burn::prelude::*;
use glam::{DMat3, DVec3};
use proximity3d_sensor::{Pose, SensingManifold};
use proximity3d_sim::response::{hemisphere_directions, GeometricPrior};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::grid::{CellState, LatentGrid};
use crate::prior::batch::PriorBatch;
use crate::prior::infer::DecodedShape;
use crate::prior::model::{Latent, Prior};
use crate::prior::net::BatchTensors;
use crate::train::{learning_rate, TensorAdam};

/// How the refinement runs. The defaults are the ones chosen on the val split
/// (docs/recon.md).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct RefineConfig {
    /// Adam steps (0: the network's latent as it is).
    pub steps: usize,
    /// Peak Adam step in standardised latent units (cosine decay to 10 %).
    pub lr: f64,
    /// K, rays per site (fewer than the simulator's 512: the misfit averages
    /// over sites and views, and the rays differ from the simulator's).
    pub rays: usize,
    /// Seed of the ray directions.
    pub ray_seed: u64,
    /// Draw new ray directions at every step (seed `ray_seed + step`): the
    /// steps then average the rays' sampling error out instead of fitting
    /// the shape to one draw of K directions.
    pub ray_resample: bool,
    /// Lattice vertices per workspace side (a multiple of the latent grid's).
    pub lattice: usize,
    /// Each lattice cell the surface may pass through is split this many
    /// times per side and decoded at its new vertices; elsewhere the finer
    /// lattice interpolates the coarse one (1: off). A sheet thinner than the
    /// lattice's spacing is invisible to the rays on it (every vertex reads
    /// positive), so without this the refinement thickens thin sheets until
    /// the lattice sees them.
    pub band: usize,
    /// λ, the weight of ‖(z − ẑ) / σ_f‖² (mean over the latent's entries).
    pub anchor: f64,
    /// μ, the weight of the free-space hinge.
    pub hinge: f64,
    /// δ of the Huber loss, in the network's input units.
    pub huber: f64,
    /// The weight of the pull of missing rays at sites that read more than
    /// the decoded shape explains (0: off): the misfit has no gradient
    /// through a ray that hits nothing, so without it a hole stays a hole.
    pub pull: f64,
    /// d_max (m), the reach of a ray; the scans' own when they record one.
    pub d_max: f64,
    /// Fit a gain a_j per channel beside the shape (the misfit compares
    /// a_j · ĝ_ij with g_ij): a real sensor's channels differ in gain, a
    /// dead one has a gain of 0, and without a_j the shape bends to explain
    /// either.
    pub gains: bool,
    /// κ, the pull of each gain towards 1, in squared readings: a_j =
    /// (Σ_i ĝ_ij g_ij + κ) / (Σ_i ĝ_ij² + κ). (0.02 / 0.1)² when the
    /// model's misfit is about 0.02 and gains spread by about 10 %.
    pub gain_prior: f64,
    /// σ_r (rad), how far each view's pose may be off in rotation: each
    /// view's pose is refined beside the shape, a rotation about the
    /// sensor's origin and a shift, pulled towards the pose given (0: poses
    /// held as given). A tracker's error otherwise bends the shape.
    pub pose_rotation: f64,
    /// σ_t (m), the same for the shift.
    pub pose_translation: f64,
    /// κ_p, the weight of each view's pose prior ½(|ω/σ_r|² + |u/σ_t|²)
    /// against one felt reading's misfit.
    pub pose_prior: f64,
    /// The occupancy ŝ above which an empty cell at the boundary of the
    /// active ones (26-neighbourhood) joins them for the refinement, with
    /// the features the network predicted for it (0.5 or more: off). The
    /// network misses cells of thin sheets; grown, the fields decide
    /// whether their surface stays, and cells it left are dropped.
    pub grow: f64,
}

impl RefineConfig {
    /// Whether each view's pose is refined too (both σ set).
    pub fn refines_poses(&self) -> bool {
        self.pose_rotation > 0.0 && self.pose_translation > 0.0
    }

    /// Whether the active cells grow at their boundary.
    pub fn grows(&self) -> bool {
        self.grow < 0.5
    }
}

impl Default for RefineConfig {
    fn default() -> Self {
        RefineConfig {
            steps: 60,
            lr: 0.05,
            rays: 48,
            ray_seed: 17,
            ray_resample: true,
            lattice: 32,
            band: 2,
            anchor: 1e-4,
            hinge: 1.0,
            huber: 0.05,
            pull: 0.0,
            d_max: 0.03,
            gains: false,
            gain_prior: 0.04,
            pose_rotation: 0.0,
            pose_translation: 0.0,
            pose_prior: 0.1,
            grow: 0.5,
        }
    }
}

/// What one refinement did.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
#[serde(default)]
pub struct RefineReport {
    /// Steps taken.
    pub steps: usize,
    /// The field misfit (Huber per felt reading) before and after.
    pub misfit: [f64; 2],
    /// The hinge before and after.
    pub hinge: [f64; 2],
    /// Seconds in the forward model: decoding the lattice.
    pub decode_s: f64,
    /// Seconds in the forward model: casting the rays and their gradient.
    pub rays_s: f64,
    /// Seconds in the decoder's backward pass.
    pub backward_s: f64,
    /// Seconds in the optimiser.
    pub optimiser_s: f64,
    /// The views' pose corrections at the end: the mean rotation (degrees)
    /// and shift (mm); 0 when poses are held.
    pub pose_correction: [f64; 2],
    /// Active cells: the network's, after growing, and at the end (all
    /// three the same when the cells do not grow).
    pub cells: [usize; 3],
    /// Vertices decoded at the last step: the lattice's, and the band's new
    /// ones (0 without the band).
    pub vertices: [usize; 2],
}

/// The decoded truncated SDF on a regular lattice over the workspace: decoded
/// at the vertices of the support cells, ±τ elsewhere by the cell's state.
pub struct SdfLattice {
    /// Vertices per side (`res + 1`).
    pub n: usize,
    /// Spacing (m).
    pub h: f64,
    /// The lattice's first vertex (m).
    pub origin: DVec3,
    /// Values at the vertices, x fastest.
    pub values: Vec<f32>,
    /// The indices of the decoded vertices (the rest are constants).
    pub decoded: Vec<usize>,
    /// The box around the decoded vertices: past d_max from it nothing is felt.
    pub bounds: (DVec3, DVec3),
    /// How many times finer than the lattice it was split from (1: not split).
    pub factor: usize,
    /// Per cell of the lattice it was split from: whether it or a neighbour
    /// (26-neighbourhood) is in the band, where the march takes the finer
    /// steps (empty when not split).
    pub refined: Vec<bool>,
}

/// A trilinear sample: the value, its gradient, and the 8 corners with weights.
pub struct Sample {
    /// f(p).
    pub value: f64,
    /// ∇f(p).
    pub grad: DVec3,
    /// The corners' vertex indices.
    pub corners: [usize; 8],
    /// Their trilinear weights.
    pub weights: [f64; 8],
}

impl SdfLattice {
    /// The vertices to decode for latent `z` on a lattice of `res` cells per
    /// side, and the constant value of every other vertex.
    pub fn layout(grid: &LatentGrid, z: &Latent, res: usize, tau: f64) -> SdfLattice {
        let n = res + 1;
        let h = grid.workspace / res as f64;
        let origin = DVec3::splat(-0.5 * grid.workspace);
        let mut active = vec![false; grid.cells()];
        for &c in &z.cells {
            active[c] = true;
        }
        let support = grid.support(&active);
        let g = grid.res;
        let per = res as f64 / g as f64;
        // The latent cells a vertex index touches along one axis.
        let touch = |a: usize| -> (usize, usize) {
            let hi = ((a as f64 / per).floor() as usize).min(g - 1);
            let lo = if a > 0 {
                (((a - 1) as f64 / per).floor() as usize).min(g - 1)
            } else {
                0
            };
            (lo, hi)
        };
        let mut values = vec![tau as f32; n * n * n];
        let mut decoded = Vec::new();
        let (mut lo, mut hi) = (DVec3::splat(f64::MAX), DVec3::splat(f64::MIN));
        for c in 0..n {
            let (k0, k1) = touch(c);
            for b in 0..n {
                let (j0, j1) = touch(b);
                for a in 0..n {
                    let (i0, i1) = touch(a);
                    let idx = a + n * (b + n * c);
                    let mut any = false;
                    for k in k0..=k1 {
                        for j in j0..=j1 {
                            for i in i0..=i1 {
                                any |= support[grid.index(i, j, k)];
                            }
                        }
                    }
                    if any {
                        decoded.push(idx);
                        let p = origin + h * DVec3::new(a as f64, b as f64, c as f64);
                        lo = lo.min(p);
                        hi = hi.max(p);
                    } else if z.state.get(grid.index(i1, j1, k1)) == Some(&CellState::Inside) {
                        values[idx] = -tau as f32;
                    }
                }
            }
        }
        SdfLattice {
            n,
            h,
            origin,
            values,
            decoded,
            bounds: (lo, hi),
            factor: 1,
            refined: Vec::new(),
        }
    }

    /// A lattice of `n` vertices per side, spacing `h`, first vertex
    /// `origin`, every vertex decoded with `values` (x fastest).
    pub fn dense(n: usize, h: f64, origin: DVec3, values: Vec<f32>) -> SdfLattice {
        let far = origin + h * (n - 1) as f64 * DVec3::ONE;
        SdfLattice {
            n,
            h,
            origin,
            decoded: (0..values.len()).collect(),
            values,
            bounds: (origin, far),
            factor: 1,
            refined: Vec::new(),
        }
    }

    /// The position of vertex `idx`.
    pub fn vertex(&self, idx: usize) -> DVec3 {
        let n = self.n;
        let (a, b, c) = (idx % n, (idx / n) % n, idx / (n * n));
        self.origin + self.h * DVec3::new(a as f64, b as f64, c as f64)
    }

    /// The lattice `factor` times finer: the coarse one's trilinear
    /// interpolant everywhere, except in the cells the surface may pass
    /// through (a corner within L h √3 / 2 of a zero, all corners decoded),
    /// whose new vertices are returned to be decoded (`decoded` of the finer
    /// lattice lists them; the coarse vertices among them keep their values).
    /// Its values there are the coarse interpolant until they are set.
    pub fn banded(&self, factor: usize) -> SdfLattice {
        let n = self.n;
        let nf = (n - 1) * factor + 1;
        let hf = self.h / factor as f64;
        let mut exact = vec![false; n * n * n];
        for &i in &self.decoded {
            exact[i] = true;
        }
        let margin = self.hiding_margin();
        let cells = n - 1;
        let cell_index = |a: usize, b: usize, c: usize| a + cells * (b + cells * c);
        let mut in_band = vec![false; cells * cells * cells];
        let corner = |a: usize, b: usize, c: usize| a + n * (b + n * c);
        for c in 0..cells {
            for b in 0..cells {
                for a in 0..cells {
                    let corners =
                        (0..8).map(|k| corner(a + (k & 1), b + ((k >> 1) & 1), c + (k >> 2)));
                    let (mut all, mut near) = (true, false);
                    for i in corners {
                        all &= exact[i];
                        near |= (self.values[i] as f64).abs() < margin;
                    }
                    in_band[cell_index(a, b, c)] = all && near;
                }
            }
        }
        let mut band = vec![false; nf * nf * nf];
        let mut refined = vec![false; in_band.len()];
        for c in 0..cells {
            for b in 0..cells {
                for a in 0..cells {
                    if !in_band[cell_index(a, b, c)] {
                        continue;
                    }
                    for z in c * factor..=(c + 1) * factor {
                        for y in b * factor..=(b + 1) * factor {
                            for x in a * factor..=(a + 1) * factor {
                                band[x + nf * (y + nf * z)] = true;
                            }
                        }
                    }
                    let near = |i: usize| i.saturating_sub(1)..=(i + 1).min(cells - 1);
                    for z in near(c) {
                        for y in near(b) {
                            for x in near(a) {
                                refined[cell_index(x, y, z)] = true;
                            }
                        }
                    }
                }
            }
        }
        let mut values = Vec::with_capacity(nf * nf * nf);
        let mut decoded = Vec::new();
        for z in 0..nf {
            for y in 0..nf {
                for x in 0..nf {
                    let idx = x + nf * (y + nf * z);
                    let (cell, t) = parent([x, y, z], factor, n);
                    values.push(self.trilinear(cell, t) as f32);
                    // A coarse vertex keeps the value decoded there.
                    let on_coarse = x % factor == 0 && y % factor == 0 && z % factor == 0;
                    if band[idx] && !on_coarse {
                        decoded.push(idx);
                    }
                }
            }
        }
        SdfLattice {
            n: nf,
            h: hf,
            origin: self.origin,
            values,
            decoded,
            bounds: self.bounds,
            factor,
            refined,
        }
    }

    /// For vertex `idx` of a lattice split `factor` times from this one: this
    /// lattice's corners around it and their trilinear weights (a vertex on
    /// a coarse one has weight 1 there).
    pub fn parent_weights(&self, idx: usize, factor: usize) -> ([usize; 8], [f64; 8]) {
        let nf = (self.n - 1) * factor + 1;
        let v = [idx % nf, (idx / nf) % nf, idx / (nf * nf)];
        let (cell, t) = parent(v, factor, self.n);
        self.corner_weights(cell, t)
    }

    /// The corners of cell `[a, b, c]` and their trilinear weights at
    /// fractions `[u, v, w]` of it.
    fn corner_weights(&self, [a, b, c]: [usize; 3], [u, v, w]: [f64; 3]) -> ([usize; 8], [f64; 8]) {
        let n = self.n;
        let mut corners = [0usize; 8];
        let mut weights = [0f64; 8];
        for (k, (corner, weight)) in corners.iter_mut().zip(weights.iter_mut()).enumerate() {
            let (dx, dy, dz) = (k & 1, (k >> 1) & 1, k >> 2);
            *corner = (a + dx) + n * ((b + dy) + n * (c + dz));
            let wx = if dx == 1 { u } else { 1.0 - u };
            let wy = if dy == 1 { v } else { 1.0 - v };
            let wz = if dz == 1 { w } else { 1.0 - w };
            *weight = wx * wy * wz;
        }
        (corners, weights)
    }

    /// The march's step at `p`: half the spacing, or half the coarse
    /// spacing of the lattice this one was split from outside the band and
    /// its neighbours, where the two interpolants are the same function.
    fn march_step(&self, p: DVec3) -> f64 {
        if self.factor == 1 {
            return 0.5 * self.h;
        }
        let hc = self.h * self.factor as f64;
        let cells = (self.n - 1) / self.factor;
        let q = (p - self.origin) / hc;
        let i = |x: f64| (x.max(0.0) as usize).min(cells - 1);
        if self.refined[i(q.x) + cells * (i(q.y) + cells * i(q.z))] {
            0.5 * self.h
        } else {
            0.5 * hc
        }
    }

    /// How far from every vertex of a cell a zero of the decoded distance can
    /// hide: L h √3 / 2 (half the cell's diagonal, at the march's bound L on
    /// |∇f|). A cell whose vertices all read more holds no surface.
    fn hiding_margin(&self) -> f64 {
        LIPSCHITZ * self.h * 0.5 * 3f64.sqrt()
    }

    /// The lattice cell holding `p` (its first vertex) and `p`'s fractions in
    /// it; `None` outside the lattice.
    fn locate(&self, p: DVec3) -> Option<([usize; 3], [f64; 3])> {
        let q = (p - self.origin) / self.h;
        let m = (self.n - 1) as f64;
        if q.min_element() < 0.0 || q.max_element() > m {
            return None;
        }
        let base = q.floor().min(DVec3::splat(m - 1.0));
        Some((
            [base.x as usize, base.y as usize, base.z as usize],
            [q.x - base.x, q.y - base.y, q.z - base.z],
        ))
    }

    /// The trilinear sample at `p`; `None` outside the lattice.
    pub fn sample(&self, p: DVec3) -> Option<Sample> {
        let (cell, [u, v, w]) = self.locate(p)?;
        let (corners, weights) = self.corner_weights(cell, [u, v, w]);
        let vals = corners.map(|c| self.values[c] as f64);
        let value = weights.iter().zip(&vals).map(|(w, v)| w * v).sum();
        // ∂/∂u of the trilinear form, then the same for v and w.
        let lerp = |x0: f64, x1: f64, t: f64| x0 + (x1 - x0) * t;
        let gx = lerp(
            lerp(vals[1] - vals[0], vals[3] - vals[2], v),
            lerp(vals[5] - vals[4], vals[7] - vals[6], v),
            w,
        );
        let gy = lerp(
            lerp(vals[2] - vals[0], vals[3] - vals[1], u),
            lerp(vals[6] - vals[4], vals[7] - vals[5], u),
            w,
        );
        let gz = lerp(
            lerp(vals[4] - vals[0], vals[5] - vals[1], u),
            lerp(vals[6] - vals[2], vals[7] - vals[3], u),
            v,
        );
        Some(Sample {
            value,
            grad: DVec3::new(gx, gy, gz) / self.h,
            corners,
            weights,
        })
    }

    /// f(p), with points off the lattice outside the object: the value of
    /// [`Self::sample`] without its gradient, for the march.
    fn value(&self, p: DVec3, far: f64) -> f64 {
        self.locate(p)
            .map_or(far, |(cell, t)| self.trilinear(cell, t))
    }

    /// The trilinear interpolant in the lattice cell whose first vertex is
    /// `[a, b, c]`, at fractions `[u, v, w]` of it.
    fn trilinear(&self, [a, b, c]: [usize; 3], [u, v, w]: [f64; 3]) -> f64 {
        let (corners, weights) = self.corner_weights([a, b, c], [u, v, w]);
        weights
            .iter()
            .zip(corners)
            .map(|(w, c)| w * self.values[c] as f64)
            .sum()
    }
}

/// The coarse cell (clamped to the last) of fine vertex `v` of a lattice
/// split `factor` times from one of `n` vertices per side, and its fractions
/// there, from the indices.
fn parent(v: [usize; 3], factor: usize, n: usize) -> ([usize; 3], [f64; 3]) {
    let cell = v.map(|i| (i / factor).min(n - 2));
    let t = [0, 1, 2].map(|d| (v[d] - cell[d] * factor) as f64 / factor as f64);
    (cell, t)
}

/// One ray's first hit on the lattice: its distance, and ∂t/∂f at the corners
/// of the hit (empty for a miss or a site inside the shape).
pub struct RayHit {
    /// The clipped first-hit distance (m).
    pub t: f64,
    /// (vertex, ∂t/∂value).
    pub dt: Vec<(usize, f64)>,
    /// For a miss, the trilinear weights at the march sample nearest to the
    /// surface (the smallest f), where a pull would make it hit.
    pub nearest: Vec<(usize, f64)>,
    /// For a hit, its point p and ∂t/∂x = −∇f / (∇f · r), how the hit
    /// distance moves as the ray is shifted rigidly by x (zero for a miss).
    pub moved: (DVec3, DVec3),
}

/// The geometric prior on a decoded lattice, for the views of one scan.
pub struct LatticeForward {
    /// Per view, the posed sites and frames (object frame).
    pub sites: Vec<Vec<(DVec3, DMat3)>>,
    /// Unit directions in the site frame (z = the normal).
    pub directions: Vec<DVec3>,
    /// d_max (m).
    pub d_max: f64,
    /// The far value (τ) off the lattice.
    pub far: f64,
    /// Per view, the sensor's origin (the centre its pose turns about).
    pub centers: Vec<DVec3>,
}

/// One site's response and its derivatives.
#[derive(Default)]
struct SiteTerms {
    /// g.
    g: f64,
    /// ∂g/∂f per vertex through the hits.
    dg: Vec<(usize, f64)>,
    /// The pull of the rays that missed: ∂g/∂f as if each had hit at its
    /// sample nearest to the surface, with ∂t/∂f = 1.
    pull: Vec<(usize, f64)>,
    /// ∂g/∂(u, ω): how g moves with the view's pose shifted by u and turned
    /// by ω about the sensor's origin.
    dpose: [f64; 6],
}

/// The smallest |∇f · r| the implicit rule divides by: a grazing hit moves
/// without bound as f changes, so its gradient is capped.
const MIN_SLOPE: f64 = 0.1;

/// The bound on |∇f| the march relies on (the same as mesh extraction's).
const LIPSCHITZ: f64 = 1.5;

impl LatticeForward {
    /// The forward model for `poses` of `sensor`, with `rays` directions from `seed`.
    pub fn new(
        sensor: &SensingManifold,
        poses: &[Pose],
        rays: usize,
        seed: u64,
        d_max: f64,
        far: f64,
    ) -> Self {
        let mut fwd = LatticeForward {
            sites: Vec::new(),
            directions: hemisphere_directions(rays.max(1), seed),
            d_max,
            far,
            centers: Vec::new(),
        };
        fwd.repose(sensor, poses);
        fwd
    }

    /// The same rays from the sites of `sensor` at `poses` instead.
    pub fn repose(&mut self, sensor: &SensingManifold, poses: &[Pose]) {
        self.sites = poses
            .iter()
            .map(|p| GeometricPrior::posed_sites(sensor, p))
            .collect();
        self.centers = poses.iter().map(|p| p.translation).collect();
    }

    /// Whether a site at `x` can feel anything decoded at all.
    fn in_reach(&self, lat: &SdfLattice, x: DVec3) -> bool {
        let (lo, hi) = lat.bounds;
        let d = (lo - x).max(x - hi).max(DVec3::ZERO).length();
        lo.x <= hi.x && d <= self.d_max
    }

    /// The first hit of the ray from `o` along `dir`: marched at half the
    /// lattice spacing to the first sign change, refined by regula falsi.
    pub fn cast(&self, lat: &SdfLattice, o: DVec3, dir: DVec3) -> RayHit {
        let f = |t: f64| lat.value(o + dir * t, self.far);
        let f0 = f(0.0);
        if f0 <= 0.0 {
            return RayHit {
                t: 0.0,
                dt: Vec::new(),
                nearest: Vec::new(),
                moved: (o, DVec3::ZERO),
            };
        }
        let (mut ta, mut fa) = (0.0, f0);
        let mut closest = (f0, 0.0);
        loop {
            if ta >= self.d_max {
                // Only decoded values can be pulled (the rest are constants).
                let nearest = lat
                    .sample(o + dir * closest.1)
                    .filter(|_| closest.0 < 0.999 * self.far)
                    .map(|s| {
                        s.corners
                            .iter()
                            .zip(&s.weights)
                            .filter(|(_, &w)| w > 0.0)
                            .map(|(&c, &w)| (c, w))
                            .collect()
                    })
                    .unwrap_or_default();
                return RayHit {
                    t: self.d_max,
                    dt: Vec::new(),
                    nearest,
                    moved: (o, DVec3::ZERO),
                };
            }
            // No zero lies within f / L of a point where the value is f (the
            // decoded distance changes at most L = 1.5 times as fast as a
            // true one, as in mesh extraction), and none is skipped at half
            // the lattice spacing (trilinear zeros are that far apart).
            let step = lat.march_step(o + dir * ta);
            let tb = (ta + step.max(fa / LIPSCHITZ)).min(self.d_max);
            let fb = f(tb);
            if fb <= 0.0 {
                let (mut a, mut b, mut va, mut vb) = (ta, tb, fa, fb);
                let mut t = a + (b - a) * va / (va - vb);
                for _ in 0..4 {
                    let vt = f(t);
                    if vt > 0.0 {
                        (a, va) = (t, vt);
                    } else {
                        (b, vb) = (t, vt);
                    }
                    t = a + (b - a) * va / (va - vb).max(1e-12);
                }
                let Some(s) = lat.sample(o + dir * t) else {
                    return RayHit {
                        t,
                        dt: Vec::new(),
                        nearest: Vec::new(),
                        moved: (o + dir * t, DVec3::ZERO),
                    };
                };
                let slope = s.grad.dot(dir).min(-MIN_SLOPE);
                let dt = s
                    .corners
                    .iter()
                    .zip(&s.weights)
                    .filter(|(_, &w)| w > 0.0)
                    .map(|(&c, &w)| (c, -w / slope))
                    .collect();
                return RayHit {
                    t,
                    dt,
                    nearest: Vec::new(),
                    moved: (o + dir * t, -s.grad / slope),
                };
            }
            if fb < closest.0 {
                closest = (fb, tb);
            }
            (ta, fa) = (tb, fb);
        }
    }

    /// The predicted fields, [views][N].
    pub fn fields(&self, lat: &SdfLattice) -> Vec<Vec<f32>> {
        self.sites
            .par_iter()
            .zip(&self.centers)
            .map(|(view, c)| {
                view.iter()
                    .map(|(x, r)| self.site(lat, *x, r, *c, false).g as f32)
                    .collect()
            })
            .collect()
    }

    /// g at one site, and when `grad` its derivatives per vertex and in the
    /// pose of its view, whose sensor origin is `c`.
    fn site(&self, lat: &SdfLattice, x: DVec3, r: &DMat3, c: DVec3, grad: bool) -> SiteTerms {
        let mut out = SiteTerms::default();
        if !self.in_reach(lat, x) {
            return out;
        }
        let (mut num, mut den) = (0.0, 0.0);
        for d in &self.directions {
            let w = d.z;
            let hit = self.cast(lat, x, *r * *d);
            num += w * (1.0 - hit.t / self.d_max);
            den += w;
            if grad {
                // A rigid motion of the view moves the hit point p by
                // u + ω × (p − c), and t by ∂t/∂x · that.
                let (p, dx) = hit.moved;
                let k = -w / self.d_max;
                let turn = (p - c).cross(dx);
                for (a, v) in out
                    .dpose
                    .iter_mut()
                    .zip([dx.x, dx.y, dx.z, turn.x, turn.y, turn.z])
                {
                    *a += k * v;
                }
                out.dg
                    .extend(hit.dt.into_iter().map(|(c, v)| (c, -w * v / self.d_max)));
                out.pull.extend(
                    hit.nearest
                        .into_iter()
                        .map(|(c, v)| (c, -w * v / self.d_max)),
                );
            }
        }
        for g in out.dg.iter_mut().chain(out.pull.iter_mut()) {
            g.1 /= den;
        }
        for a in &mut out.dpose {
            *a /= den;
        }
        out.g = num / den;
        out
    }

    /// The hinge of one site whose zero reading certifies free space: the
    /// depth −f / d_max of decoded matter, averaged over the march samples of
    /// its rays, and its gradient.
    fn hinge(&self, lat: &SdfLattice, x: DVec3, r: &DMat3) -> (f64, Vec<(usize, f64)>) {
        if !self.in_reach(lat, x) {
            return (0.0, Vec::new());
        }
        // At the coarse lattice's spacing: the hinge measures matter in free
        // space, which the finer band does not need to resolve.
        let step = 0.5 * lat.h * lat.factor as f64;
        let samples = (self.d_max / step).ceil() as usize;
        let (mut sum, mut grad) = (0.0, Vec::new());
        for d in &self.directions {
            let dir = *r * *d;
            for s in 0..=samples {
                let p = x + dir * (s as f64 * step).min(self.d_max);
                // The value alone first: most samples are in free space.
                if lat.value(p, self.far) >= 0.0 {
                    continue;
                }
                if let Some(smp) = lat.sample(p).filter(|s| s.value < 0.0) {
                    sum -= smp.value / self.d_max;
                    grad.extend(
                        smp.corners
                            .iter()
                            .zip(&smp.weights)
                            .map(|(&c, &w)| (c, -w / self.d_max)),
                    );
                }
            }
        }
        let norm = (self.directions.len() * (samples + 1)) as f64;
        for g in &mut grad {
            g.1 /= norm;
        }
        (sum / norm, grad)
    }
}

/// Which readings certify free space: a zero reading (below `1e-4`) whose
/// graph neighbours mostly read zero too, so that a dead channel inside the
/// object's footprint certifies nothing ([`SensingManifold::certified_free`]).
pub fn certified_free(sensor: &SensingManifold, field: &[f32]) -> Vec<bool> {
    free_among(&sensor.neighbours(), field)
}

/// [`certified_free`] with the neighbour lists built once.
fn free_among(neighbours: &[Vec<u32>], field: &[f32]) -> Vec<bool> {
    proximity3d_sensor::manifold::certified_free_among(neighbours, field, |g| g < 1e-4, 0.5)
}

/// One view's misfit, hinge, sparse gradient and pose gradient.
type ViewTerms = (f64, f64, Vec<(usize, f64)>, [f64; 6]);

/// What [`misfit`] gives.
pub struct Misfit {
    /// The Huber misfit per felt reading (with the gains' prior).
    pub fit: f64,
    /// The hinge per felt reading.
    pub hinge: f64,
    /// ∂(fit + μ · hinge)/∂f per lattice vertex.
    pub lattice: Vec<f64>,
    /// ∂fit/∂(u, ω) per view: its pose shifted by u, turned by ω about the
    /// sensor's origin (the hinge's part is left out).
    pub poses: Vec<[f64; 6]>,
    /// Felt readings (the normaliser).
    pub readings: usize,
}

/// The misfit of a lattice against measured fields, per felt reading, with
/// its gradients in the lattice values and in each view's pose, summed in
/// view order so that the result is the same at any thread count.
pub fn misfit(
    fwd: &LatticeForward,
    lat: &SdfLattice,
    measured: &[Vec<f32>],
    free: &[Vec<bool>],
    scale: f64,
    cfg: &RefineConfig,
) -> Misfit {
    // Per felt reading: most readings of a scan are zero and stay zero, and
    // averaging over them would make the misfit's scale depend on how much of
    // the dome faces away from the object.
    let readings: usize = measured
        .iter()
        .flatten()
        .filter(|&&g| g >= 1e-4)
        .count()
        .max(1);
    let terms: Vec<Vec<SiteTerms>> = fwd
        .sites
        .par_iter()
        .zip(&fwd.centers)
        .map(|(view, c)| {
            view.iter()
                .map(|(x, r)| fwd.site(lat, *x, r, *c, true))
                .collect()
        })
        .collect();
    let gains = if cfg.gains {
        let predicted: Vec<Vec<f64>> = terms
            .iter()
            .map(|v| v.iter().map(|t| t.g).collect())
            .collect();
        channel_gains(&predicted, measured, cfg)
    } else {
        vec![1.0; terms.first().map_or(0, Vec::len)]
    };
    // The gains' pull towards 1, in the misfit's quadratic units, so that the
    // gains are the misfit's minimiser wherever the Huber loss is quadratic
    // and its gradient in the shape holds with the gains held.
    let prior: f64 = if cfg.gains {
        gains
            .iter()
            .map(|a| 0.5 * cfg.gain_prior * (a - 1.0).powi(2) / (scale * scale))
            .sum()
    } else {
        0.0
    };
    let per_view: Vec<ViewTerms> = fwd
        .sites
        .par_iter()
        .zip(terms.into_par_iter())
        .zip(measured.par_iter().zip(free))
        .map(|((view, terms), (meas, free))| {
            let (mut fit, mut hinge, mut grad) = (0.0, 0.0, Vec::new());
            let mut pose = [0f64; 6];
            for (j, ((x, r), t)) in view.iter().zip(terms).enumerate() {
                let SiteTerms { g, dg, pull, dpose } = t;
                let a = gains[j];
                let res = (a * g - meas[j] as f64) / scale;
                let d = cfg.huber;
                fit += if res.abs() <= d {
                    0.5 * res * res
                } else {
                    d * (res.abs() - 0.5 * d)
                };
                let w = a * res.clamp(-d, d) / scale / readings as f64;
                grad.extend(dg.into_iter().map(|(c, v)| (c, w * v)));
                for (p, d) in pose.iter_mut().zip(dpose) {
                    *p += w * d;
                }
                // A site that read more than the shape gives: its missing rays
                // pull the nearest decoded surface towards them.
                if res < 0.0 && cfg.pull > 0.0 {
                    grad.extend(pull.into_iter().map(|(c, v)| (c, cfg.pull * w * v)));
                }
                if free[j] && cfg.hinge > 0.0 {
                    let (hs, hg) = fwd.hinge(lat, *x, r);
                    hinge += hs;
                    let k = cfg.hinge / readings as f64;
                    grad.extend(hg.into_iter().map(|(c, v)| (c, k * v)));
                }
            }
            (fit, hinge, grad, pose)
        })
        .collect();
    let mut total = vec![0f64; lat.values.len()];
    let (mut fit, mut hinge) = (prior, 0.0);
    let mut poses = Vec::with_capacity(per_view.len());
    for (f, h, g, p) in per_view {
        fit += f;
        hinge += h;
        for (c, v) in g {
            total[c] += v;
        }
        poses.push(p);
    }
    Misfit {
        fit: fit / readings as f64,
        hinge: hinge / readings as f64,
        lattice: total,
        poses,
        readings,
    }
}

/// The gain a_j of each channel that best explains the measured readings
/// with the predicted ones, pulled towards 1 by κ and held in [0, 2]; all 1
/// when gains are not fitted. Closed form: the least-squares gain of
/// Σ_i (a ĝ_ij − g_ij)² + κ (a − 1)².
/// `predicted` is ĝ, [views][N].
pub fn channel_gains(
    predicted: &[Vec<f64>],
    measured: &[Vec<f32>],
    cfg: &RefineConfig,
) -> Vec<f64> {
    let n = predicted.first().map_or(0, Vec::len);
    if !cfg.gains {
        return vec![1.0; n];
    }
    let (mut gm, mut gg) = (vec![0f64; n], vec![0f64; n]);
    for (view, meas) in predicted.iter().zip(measured) {
        for (j, (&g, &m)) in view.iter().zip(meas).enumerate() {
            gm[j] += g * m as f64;
            gg[j] += g * g;
        }
    }
    let k = cfg.gain_prior.max(1e-12);
    gm.iter()
        .zip(&gg)
        .map(|(gm, gg)| ((gm + k) / (gg + k)).clamp(0.0, 2.0))
        .collect()
}

/// An input that refinement cannot use.
#[derive(Debug, thiserror::Error)]
pub enum RefineError {
    /// The latent does not fit the prior, or the fields do not fit the sensor.
    #[error("refinement: {0}")]
    Input(String),
}

/// The measurements one refinement fits.
pub struct Measured<'a> {
    /// The sensor.
    pub sensor: &'a SensingManifold,
    /// The views' poses (object frame).
    pub poses: &'a [Pose],
    /// The views' proximity fields, [views][N].
    pub fields: &'a [Vec<f32>],
    /// The network's input scale σ (1 for proximity inputs).
    pub scale: f64,
}

/// Refines `z` (the network's ẑ) against `m` through `prior`'s frozen decoder.
/// `feature_std` is σ_f per latent channel. `progress` is told each step.
/// Deterministic: nothing is drawn at random, and sums run in a fixed order.
pub fn refine(
    prior: &Prior,
    z: &Latent,
    feature_std: &[f32],
    m: &Measured,
    cfg: &RefineConfig,
    progress: &mut dyn FnMut(usize, f64),
) -> Result<(Latent, RefineReport), RefineError> {
    let grid = prior.file.grid;
    if z.grid != grid || z.features.len() != z.cells.len() * z.width || feature_std.len() != z.width
    {
        return Err(RefineError::Input(format!(
            "the latent ({} cells × {} features, {} scales) does not fit this prior",
            z.cells.len(),
            z.width,
            feature_std.len()
        )));
    }
    if m.poses.len() != m.fields.len() || m.fields.iter().any(|f| f.len() != m.sensor.len()) {
        return Err(RefineError::Input(format!(
            "{} poses and {} fields for a sensor of {} channels",
            m.poses.len(),
            m.fields.len(),
            m.sensor.len()
        )));
    }
    if cfg.lattice == 0 || !cfg.lattice.is_multiple_of(grid.res) {
        return Err(RefineError::Input(format!(
            "the lattice ({}) must be a multiple of the latent grid's {} cells per side",
            cfg.lattice, grid.res
        )));
    }
    if cfg.band == 0 || cfg.band > 8 {
        return Err(RefineError::Input(format!(
            "band = {}: each lattice cell is split 1 (off) to 8 times per side",
            cfg.band
        )));
    }
    let mut report = RefineReport::default();
    if cfg.steps == 0 || z.cells.is_empty() {
        return Ok((z.clone(), report));
    }
    let tau = prior.model.decoder.truncation();
    let mut fwd = LatticeForward::new(m.sensor, m.poses, cfg.rays, cfg.ray_seed, cfg.d_max, tau);
    let mut poses = PoseCorrections::new(m.poses, cfg);
    let neighbours = m.sensor.neighbours();
    let free: Vec<Vec<bool>> = m
        .fields
        .iter()
        .map(|f| free_among(&neighbours, f))
        .collect();
    let mut lat = SdfLattice::layout(&grid, z, cfg.lattice, tau);
    let points: Vec<DVec3> = lat.decoded.iter().map(|&i| lat.vertex(i)).collect();
    let device = &prior.device;
    let (a, width) = (z.cells.len(), z.width);
    let z0 = Tensor::<3>::from_data(TensorData::new(z.features.clone(), [1, a, width]), device);
    let sigma =
        Tensor::<3>::from_data(TensorData::new(feature_std.to_vec(), [1, 1, width]), device);
    let mut zt = z0.clone();
    let mut adam = TensorAdam::new(&z0);
    let mut latent = z.clone();
    // The decoder's cell inputs (the layout does not change across steps;
    // the one query is not read).
    let cells_in = decoder_inputs(&grid, z, vec![DVec3::ZERO], device);
    for step in 0..=cfg.steps {
        let t0 = Instant::now();
        latent.features = host(zt.clone());
        let shape = prior.decoded(&latent);
        let fine = decode_lattice(&shape, &mut lat, &points, cfg.band);
        let rays_on = fine.as_ref().unwrap_or(&lat);
        report.decode_s += t0.elapsed().as_secs_f64();
        let t0 = Instant::now();
        if let Some(p) = &poses {
            fwd.repose(m.sensor, &p.poses());
        }
        if cfg.ray_resample && step > 0 {
            fwd.directions =
                hemisphere_directions(cfg.rays.max(1), cfg.ray_seed.wrapping_add(step as u64));
        }
        let o = misfit(&fwd, rays_on, m.fields, &free, m.scale, cfg);
        let (fit, hinge, grad) = (
            o.fit + poses.as_ref().map_or(0.0, |p| p.prior(o.readings)),
            o.hinge,
            o.lattice,
        );
        report.rays_s += t0.elapsed().as_secs_f64();
        if step == 0 {
            report.misfit[0] = fit;
            report.hinge[0] = hinge;
        }
        report.misfit[1] = fit;
        report.hinge[1] = hinge;
        report.vertices = [
            lat.decoded.len(),
            fine.as_ref().map_or(0, |f| f.decoded.len()),
        ];
        if step == cfg.steps {
            break;
        }
        progress(step, fit);
        // The decoder once over the vertices that got a gradient: Σ f_v · ∂L/∂f_v
        // has the misfit's gradient in the latent.
        let t1 = Instant::now();
        // (point, ∂L/∂f there): the decoded vertices that got a gradient; on
        // the finer lattice, a vertex interpolated from the coarse one passes
        // its gradient on to the coarse corners.
        let touched: Vec<(DVec3, f64)> = match &fine {
            None => lat
                .decoded
                .iter()
                .filter(|&&i| grad[i] != 0.0)
                .map(|&i| (lat.vertex(i), grad[i]))
                .collect(),
            Some(f) => {
                let mut exact = vec![false; f.values.len()];
                for &i in &f.decoded {
                    exact[i] = true;
                }
                let mut coarse = vec![0f64; lat.values.len()];
                let mut out = Vec::new();
                for (i, &g) in grad.iter().enumerate().filter(|(_, &g)| g != 0.0) {
                    if exact[i] {
                        out.push((f.vertex(i), g));
                    } else {
                        let (corners, weights) = lat.parent_weights(i, f.factor);
                        for (c, w) in corners.into_iter().zip(weights) {
                            coarse[c] += w * g;
                        }
                    }
                }
                out.extend(
                    lat.decoded
                        .iter()
                        .filter(|&&i| coarse[i] != 0.0)
                        .map(|&i| (lat.vertex(i), coarse[i])),
                );
                out
            }
        };
        let zg = zt.clone().autodiff().require_grad();
        let anchor = ((zg.clone() - z0.clone()) / sigma.clone())
            .powf_scalar(2.0)
            .mean()
            .mul_scalar(cfg.anchor);
        let loss = if touched.is_empty() {
            anchor
        } else {
            // The query MLP's part by hand (∂L/∂h per cell), then burn from
            // the cells' first-layer terms h back to the latent.
            let q: Vec<DVec3> = touched.iter().map(|t| t.0).collect();
            let g: Vec<f64> = touched.iter().map(|t| t.1).collect();
            let dh = shape.mlp.hidden_gradient(&grid, &q, &g);
            let dense = prior.model.decoder.cell_features(zg.clone(), &cells_in);
            let h = prior.model.decoder.cell_hidden(dense);
            let dims = h.dims();
            let dh = Tensor::<3>::from_data(TensorData::new(dh, dims), device);
            (h * dh).sum() + anchor
        };
        let grads = loss.backward();
        let g = zg
            .grad(&grads)
            .ok_or_else(|| RefineError::Input("no gradient reached the latent".into()))?;
        report.backward_s += t1.elapsed().as_secs_f64();
        // Adam on the one tensor, in standardised units (steps scaled by σ_f).
        let t2 = Instant::now();
        let lr = learning_rate(step, cfg.lr, 0, cfg.steps, 0.1);
        zt = zt - (adam.direction(g) * sigma.clone()).mul_scalar(lr);
        if let Some(p) = &mut poses {
            p.step(&o.poses, o.readings, lr);
        }
        report.optimiser_s += t2.elapsed().as_secs_f64();
        report.steps = step + 1;
    }
    if let Some(p) = &poses {
        report.pose_correction = p.mean_correction();
    }
    report.cells = [z.cells.len(); 3];
    if cfg.grows() {
        // Shrink: the cells the decoded surface left, kept only if the fields
        // are explained no worse without them (the decoder attends across
        // cells, so dropping one moves the rest a little).
        if let Some(smaller) = without_empty(&latent, &lat) {
            let mut lat2 = SdfLattice::layout(&grid, &smaller, cfg.lattice, tau);
            let points: Vec<DVec3> = lat2.decoded.iter().map(|&i| lat2.vertex(i)).collect();
            let fine2 = decode_lattice(&prior.decoded(&smaller), &mut lat2, &points, cfg.band);
            let o = misfit(
                &fwd,
                fine2.as_ref().unwrap_or(&lat2),
                m.fields,
                &free,
                m.scale,
                cfg,
            );
            let fit = o.fit + poses.as_ref().map_or(0.0, |p| p.prior(o.readings));
            let before = report.misfit[1] + cfg.hinge * report.hinge[1];
            if fit + cfg.hinge * o.hinge <= before {
                report.misfit[1] = fit;
                report.hinge[1] = o.hinge;
                latent = smaller;
            }
        }
    }
    report.cells[2] = latent.cells.len();
    Ok((latent, report))
}

/// Decodes `shape` into `lat` at its decoded vertices (`points`, their
/// positions), and returns the lattice `band` times finer in the band
/// ([`SdfLattice::banded`]) decoded at its new vertices; `None` for a band
/// of 1.
fn decode_lattice(
    shape: &DecodedShape,
    lat: &mut SdfLattice,
    points: &[DVec3],
    band: usize,
) -> Option<SdfLattice> {
    for (&i, v) in lat.decoded.iter().zip(shape.distances(points)) {
        lat.values[i] = v as f32;
    }
    (band > 1).then(|| {
        let mut f = lat.banded(band);
        let q: Vec<DVec3> = f.decoded.iter().map(|&i| f.vertex(i)).collect();
        for (&i, v) in f.decoded.iter().zip(shape.distances(&q)) {
            f.values[i] = v as f32;
        }
        f
    })
}

/// `z` without the active cells whose lattice values all lie farther from
/// the surface than the lattice can hide a zero (f > L h √3 / 2 at every
/// vertex), or `None` when there are none (or only such cells).
pub fn without_empty(z: &Latent, lat: &SdfLattice) -> Option<Latent> {
    let grid = z.grid;
    let per = (lat.n - 1) / grid.res;
    let margin = lat.hiding_margin();
    let empty = |l: usize| {
        let [i, j, k] = grid.coords(l);
        (k * per..=(k + 1) * per).all(|c| {
            (j * per..=(j + 1) * per).all(|b| {
                (i * per..=(i + 1) * per)
                    .all(|a| lat.values[a + lat.n * (b + lat.n * c)] as f64 > margin)
            })
        })
    };
    let keep: Vec<usize> = (0..z.cells.len()).filter(|&t| !empty(z.cells[t])).collect();
    if keep.len() == z.cells.len() || keep.is_empty() {
        return None;
    }
    Some(z.subset(&keep))
}

/// Each view's pose refined beside the shape: a shift u and a turn ω about
/// the sensor's origin, in units of their σ, by Adam, pulled towards the
/// poses given by κ_p ½ |q|² per view (against one felt reading's misfit).
struct PoseCorrections {
    /// The poses given.
    given: Vec<Pose>,
    /// q = (u / σ_t, ω / σ_r) per view.
    q: Vec<[f64; 6]>,
    /// Adam's moments.
    m: Vec<[f64; 6]>,
    v: Vec<[f64; 6]>,
    k: i32,
    sigma: [f64; 2],
    kappa: f64,
}

impl PoseCorrections {
    /// `None` when the poses are held.
    fn new(given: &[Pose], cfg: &RefineConfig) -> Option<Self> {
        cfg.refines_poses().then(|| PoseCorrections {
            given: given.to_vec(),
            q: vec![[0.0; 6]; given.len()],
            m: vec![[0.0; 6]; given.len()],
            v: vec![[0.0; 6]; given.len()],
            k: 0,
            sigma: [cfg.pose_translation, cfg.pose_rotation],
            kappa: cfg.pose_prior,
        })
    }

    /// (u, ω) of view `i`, in metres and radians.
    fn correction(&self, i: usize) -> (DVec3, DVec3) {
        let q = &self.q[i];
        (
            DVec3::new(q[0], q[1], q[2]) * self.sigma[0],
            DVec3::new(q[3], q[4], q[5]) * self.sigma[1],
        )
    }

    /// The corrected poses: (exp(ω) R̄, b + u).
    fn poses(&self) -> Vec<Pose> {
        (0..self.given.len())
            .map(|i| {
                let (u, w) = self.correction(i);
                let turn = if w.length() > 0.0 {
                    DMat3::from_axis_angle(w.normalize(), w.length())
                } else {
                    DMat3::IDENTITY
                };
                let p = &self.given[i];
                Pose::new(turn * p.rotation, p.translation + u)
            })
            .collect()
    }

    /// κ_p Σ_views ½ |q|², per felt reading like the misfit.
    fn prior(&self, readings: usize) -> f64 {
        let s: f64 = self.q.iter().flatten().map(|x| 0.5 * x * x).sum();
        self.kappa * s / readings.max(1) as f64
    }

    /// One Adam step of size `lr` (in σ) on the misfit's gradient `grad`
    /// (∂/∂(u, ω) per view) and the prior's.
    fn step(&mut self, grad: &[[f64; 6]], readings: usize, lr: f64) {
        const B1: f64 = 0.9;
        const B2: f64 = 0.999;
        self.k += 1;
        let (c1, c2) = (1.0 - B1.powi(self.k), 1.0 - B2.powi(self.k));
        let n = readings.max(1) as f64;
        for (g, ((q, m), v)) in grad
            .iter()
            .zip(self.q.iter_mut().zip(&mut self.m).zip(&mut self.v))
        {
            for d in 0..6 {
                // ∂/∂q = σ ∂/∂(u, ω), plus the prior's κ_p q / n.
                let gq = g[d] * self.sigma[d / 3] + self.kappa * q[d] / n;
                m[d] = B1 * m[d] + (1.0 - B1) * gq;
                v[d] = B2 * v[d] + (1.0 - B2) * gq * gq;
                q[d] -= lr * (m[d] / c1) / ((v[d] / c2).sqrt() + 1e-12);
            }
        }
    }

    /// The mean turn (degrees) and shift (mm) over the views.
    fn mean_correction(&self) -> [f64; 2] {
        let n = self.given.len().max(1) as f64;
        let (mut r, mut t) = (0.0, 0.0);
        for i in 0..self.given.len() {
            let (u, w) = self.correction(i);
            r += w.length().to_degrees();
            t += 1000.0 * u.length();
        }
        [r / n, t / n]
    }
}

/// The decoder's inputs for latent `z`'s layout and query points `q`.
fn decoder_inputs(grid: &LatentGrid, z: &Latent, q: Vec<DVec3>, device: &Device) -> BatchTensors {
    let s = z.layout_samples(grid, q);
    let b = PriorBatch::new(grid, &[&s], 0.0, 1.0);
    BatchTensors::new(&b, device)
}

fn host(t: Tensor<3>) -> Vec<f32> {
    crate::host::host_f32(t.into_data())
}
