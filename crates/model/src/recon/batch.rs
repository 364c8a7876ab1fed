//! Training objects for the reconstructor and the batches drawn from them: a
//! random V-subset of each object's views, field noise, and the targets from the
//! frozen shape prior (its latent of the ground truth).

use glam::DVec3;
use proximity3d_sensor::{rho, Pose, SensingManifold};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::evidence::{cell_evidence, EvidenceHost, EvidenceOptions};
use crate::grid::LatentGrid;
use crate::prior::{Latent, PriorBatch};
use crate::samples::PriorSamples;

/// One object to learn from: its scans and its targets.
#[derive(Debug, Clone)]
pub struct ReconObject {
    /// The object's id.
    pub name: String,
    /// \[views\]\[N\] proximity fields.
    pub fields: Vec<Vec<f32>>,
    /// Its views' poses.
    pub poses: Vec<Pose>,
    /// The prior's latent of the ground truth (A*, f*, cell states).
    pub target: Latent,
    /// Ground-truth surface samples for the decoder term.
    pub surface: Vec<DVec3>,
}

/// Noise on the fields (docs/recon.md: gain, offset, per-channel noise, dropped channels).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
pub struct FieldNoise {
    /// Gain drawn from [1 − gain, 1 + gain] per view.
    pub gain: f64,
    /// Offset drawn from N(0, offset²) per view.
    pub offset: f64,
    /// Per-channel Gaussian noise (standard deviation).
    pub noise: f64,
    /// Probability that a channel reads zero.
    pub drop: f64,
    /// The offset is drawn once per sample and shared by all its views (the
    /// reference code's), not once per view. Absent in older files: per view.
    #[serde(default)]
    pub offset_per_sample: bool,
    /// Pose jitter: each view's rotation turned by up to this angle (rad) about
    /// a random axis. Absent in older files: none.
    #[serde(default)]
    pub pose_rotation: f64,
    /// Pose jitter: each view's position moved by up to this (m) along each
    /// axis. Absent in older files: none.
    #[serde(default)]
    pub pose_translation: f64,
}

impl Default for FieldNoise {
    fn default() -> Self {
        FieldNoise {
            gain: 0.1,
            offset: 0.01,
            noise: 0.01,
            drop: 0.02,
            offset_per_sample: false,
            pose_rotation: 0.0,
            pose_translation: 0.0,
        }
    }
}

/// Per-channel mean and standard deviation of the target latents: the network
/// predicts standardised features f̃ = (f − μ) / σ.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct FeatureScale {
    /// Per channel, the mean of the training latents' features.
    pub mean: Vec<f32>,
    /// Per channel, their standard deviation.
    pub std: Vec<f32>,
}

impl FeatureScale {
    /// From the active cells' target features of `objects` (σ at least 1e-3).
    pub fn of(objects: &[ReconObject]) -> FeatureScale {
        let w = objects.first().map_or(0, |o| o.target.width);
        let mut sum = vec![0f64; w];
        let mut sq = vec![0f64; w];
        let mut n = 0usize;
        for o in objects {
            for row in o.target.features.chunks(w.max(1)) {
                for (c, &x) in row.iter().enumerate() {
                    sum[c] += x as f64;
                    sq[c] += (x as f64) * (x as f64);
                }
                n += 1;
            }
        }
        let n = n.max(1) as f64;
        FeatureScale {
            mean: sum.iter().map(|s| (s / n) as f32).collect(),
            std: sum
                .iter()
                .zip(&sq)
                .map(|(s, q)| ((q / n - (s / n).powi(2)).max(0.0).sqrt().max(1e-3)) as f32)
                .collect(),
        }
    }

    /// No scaling (mean 0, std 1).
    pub fn identity(width: usize) -> FeatureScale {
        FeatureScale {
            mean: vec![0.0; width],
            std: vec![1.0; width],
        }
    }
}

/// Per-channel standardisation of the fields the network reads (the reference
/// code's): (C_j − μ_j) / σ, a mean per channel and one standard deviation.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct InputScale {
    /// μ_j, per channel.
    pub mean: Vec<f32>,
    /// σ, over all channels (at least 1e-6).
    pub std: f32,
}

impl InputScale {
    /// From every view of `objects`.
    pub fn of(objects: &[ReconObject]) -> InputScale {
        Self::of_views(objects.iter().flat_map(|o| &o.fields))
    }

    /// From views of N channels each.
    pub fn of_views<'a, I>(views: I) -> InputScale
    where
        I: Iterator<Item = &'a Vec<f32>> + Clone,
    {
        let n = views.clone().next().map_or(0, Vec::len);
        let mut sum = vec![0f64; n];
        let mut count = 0usize;
        for f in views.clone() {
            for (s, &x) in sum.iter_mut().zip(f) {
                *s += x as f64;
            }
            count += 1;
        }
        let mean: Vec<f64> = sum.iter().map(|s| s / count.max(1) as f64).collect();
        let mut sq = 0f64;
        for f in views {
            for (m, &x) in mean.iter().zip(f) {
                sq += (x as f64 - m).powi(2);
            }
        }
        let std = (sq / (count * n).max(1) as f64).sqrt().max(1e-6);
        InputScale {
            mean: mean.iter().map(|&m| m as f32).collect(),
            std: std as f32,
        }
    }

    /// Standardises views of N channels in place (`fields` is \[V·N\]).
    pub fn apply(&self, fields: &mut [f32]) {
        for view in fields.chunks_mut(self.mean.len().max(1)) {
            for (x, m) in view.iter_mut().zip(&self.mean) {
                *x = (*x - m) / self.std;
            }
        }
    }

    /// Undoes [`InputScale::apply`] in place: x σ + μ_j.
    pub fn restore(&self, fields: &mut [f32]) {
        for view in fields.chunks_mut(self.mean.len().max(1)) {
            for (x, m) in view.iter_mut().zip(&self.mean) {
                *x = *x * self.std + m;
            }
        }
    }

    /// Whether it fits `channels` channels and every value is finite (σ > 0).
    pub fn is_valid(&self, channels: usize) -> bool {
        self.mean.len() == channels
            && self.mean.iter().all(|m| m.is_finite())
            && self.std.is_finite()
            && self.std > 0.0
    }
}

/// ξ_i = [b_i / scale, ρ(R̄_i)].
pub fn pose_input(p: &Pose, scale: f64) -> [f32; 9] {
    let b = p.translation / scale;
    let r = rho(&p.rotation);
    [b.x, b.y, b.z, r[0], r[1], r[2], r[3], r[4], r[5]].map(|v| v as f32)
}

use proximity3d_sim::perturb::normal;

/// A pose as a tracker would report it: turned by up to `pose_rotation` about a
/// random axis and moved by up to `pose_translation` along each axis.
fn jittered(p: &Pose, nz: &FieldNoise, rng: &mut ChaCha8Rng) -> Pose {
    let axis = DVec3::new(normal(rng), normal(rng), normal(rng)).normalize_or(DVec3::Z);
    let angle = nz.pose_rotation * (2.0 * rng.random::<f64>() - 1.0);
    let mut u = || nz.pose_translation * (2.0 * rng.random::<f64>() - 1.0);
    let shift = DVec3::new(u(), u(), u());
    Pose::new(
        glam::DMat3::from_axis_angle(axis, angle) * p.rotation,
        p.translation + shift,
    )
}

/// A batch on the host.
pub struct ReconBatch {
    /// Objects B.
    pub batch: usize,
    /// Views V per object.
    pub views: usize,
    /// Channels N per view.
    pub channels: usize,
    /// [B, V, N].
    pub fields: Vec<f32>,
    /// [B, V, 9].
    pub xi: Vec<f32>,
    /// [B, cells]: s*.
    pub occupancy: Vec<f32>,
    /// [B, cells, L]: f* on A*, standardised, 0 elsewhere.
    pub features: Vec<f32>,
    /// The standardisation (to map predictions back for the decoder).
    pub scale: FeatureScale,
    /// [B, cells]: 1 on A*.
    pub feature_mask: Vec<f32>,
    /// The frozen decoder's inputs: the true structure, surface points as queries.
    pub prior: PriorBatch,
    /// [B · A]: the flattened cell row (b · cells + ℓ) of each latent token.
    pub token_rows: Vec<i64>,
    /// The cell evidence of the (noisy) fields, when the network reads it.
    pub evidence: Option<EvidenceHost>,
}

/// What a batch is built against.
pub struct BatchSpec<'a> {
    /// The prior's latent grid.
    pub grid: &'a LatentGrid,
    /// Positions are divided by this (m).
    pub position_scale: f64,
    /// Ground-truth surface points per object for the decoder term.
    pub queries: usize,
    /// The scaling of the target features.
    pub feature_scale: &'a FeatureScale,
    /// The sensor and τ, d_max when the network reads cell evidence.
    pub evidence: Option<(&'a SensingManifold, EvidenceOptions)>,
    /// The fields' standardisation, when the network reads standardised fields.
    pub input_scale: Option<&'a InputScale>,
}

/// Builds a batch from objects and the views chosen for each (`noise` with its
/// random stream when augmenting).
pub fn make_batch(
    objects: &[&ReconObject],
    views: &[Vec<usize>],
    spec: &BatchSpec,
    mut noise: Option<(&FieldNoise, &mut ChaCha8Rng)>,
) -> ReconBatch {
    let BatchSpec {
        grid,
        position_scale: scale,
        queries,
        feature_scale,
        ..
    } = *spec;
    let b = objects.len();
    let v = views.first().map_or(0, Vec::len);
    let n = objects.first().map_or(0, |o| o.fields[0].len());
    let cells = grid.cells();
    let width = objects.first().map_or(0, |o| o.target.width);
    let mut fields = Vec::with_capacity(b * v * n);
    let mut xi = Vec::with_capacity(b * v * 9);
    let mut occupancy = vec![0.0; b * cells];
    let mut features = vec![0.0; b * cells * width];
    let mut samples = Vec::with_capacity(b);
    let mut poses = Vec::with_capacity(b * v);
    for (i, (o, vs)) in objects.iter().zip(views).enumerate() {
        let sample_offset = match noise.as_mut() {
            Some((nz, rng)) if nz.offset_per_sample => nz.offset * normal(rng),
            _ => 0.0,
        };
        for &k in vs {
            let f = &o.fields[k];
            let pose = match noise.as_mut() {
                Some((nz, rng)) if nz.pose_rotation > 0.0 || nz.pose_translation > 0.0 => {
                    jittered(&o.poses[k], nz, rng)
                }
                _ => o.poses[k],
            };
            poses.push(pose);
            match noise.as_mut() {
                Some((nz, rng)) => {
                    let gain = 1.0 + nz.gain * (2.0 * rng.random::<f64>() - 1.0);
                    let off = if nz.offset_per_sample {
                        sample_offset
                    } else {
                        nz.offset * normal(rng)
                    };
                    for &c in f {
                        let x = if rng.random::<f64>() < nz.drop {
                            0.0
                        } else {
                            (c as f64 * gain + off + nz.noise * normal(rng)).max(0.0)
                        };
                        fields.push(x as f32);
                    }
                }
                None => fields.extend_from_slice(f),
            }
            xi.extend_from_slice(&pose_input(&pose, scale));
        }
        for (t, &c) in o.target.cells.iter().enumerate() {
            occupancy[i * cells + c] = 1.0;
            let src = &o.target.features[t * width..(t + 1) * width];
            let dst = &mut features[(i * cells + c) * width..(i * cells + c + 1) * width];
            for (k, (d, x)) in dst.iter_mut().zip(src).enumerate() {
                *d = (x - feature_scale.mean[k]) / feature_scale.std[k];
            }
        }
        let mut active = vec![false; cells];
        for &c in &o.target.cells {
            active[c] = true;
        }
        let q: Vec<DVec3> = o.surface.iter().copied().take(queries).collect();
        samples.push(PriorSamples {
            // The decoder term needs no encoder input: one placeholder point.
            surface_points: vec![DVec3::ZERO],
            surface_normals: vec![DVec3::Z],
            sdf: vec![0.0; q.len()],
            query_points: q,
            active,
            state: o.target.state.clone(),
        });
    }
    let refs: Vec<&PriorSamples> = samples.iter().collect();
    let prior = PriorBatch::new(grid, &refs, 0.0, 1.0);
    let mut token_rows = Vec::with_capacity(b * prior.tokens);
    for (i, cells_i) in prior.active_cells.iter().enumerate() {
        for t in 0..prior.tokens {
            token_rows.push((i * cells + cells_i.get(t).copied().unwrap_or(0)) as i64);
        }
    }
    // Evidence reads proximity fields; the network may read standardised ones.
    let evidence = spec
        .evidence
        .map(|(sensor, opts)| cell_evidence(sensor, grid, &fields, &poses, b, &opts));
    if let Some(s) = spec.input_scale {
        s.apply(&mut fields);
    }
    ReconBatch {
        evidence,
        batch: b,
        views: v,
        channels: n,
        fields,
        xi,
        feature_mask: occupancy.clone(),
        occupancy,
        features,
        scale: feature_scale.clone(),
        prior,
        token_rows,
    }
}

/// `count` distinct views of `total`, drawn from `rng`.
pub fn pick_views(total: usize, count: usize, rng: &mut impl Rng) -> Vec<usize> {
    rand::seq::index::sample(rng, total, count.min(total)).into_vec()
}
