//! Training the shape prior: sample sets from meshes (randomly rotated and
//! sized), batches drawn deterministically per step, AdamW with warm-up and
//! cosine decay, global-norm clipping, validation, and checkpoints from which a
//! killed run resumes exactly (the batches depend only on the seed and the step,
//! and the model, optimizer state and history are restored bit for bit).

use std::path::{Path, PathBuf};

use burn::optim::{AdamWConfig, GradientsParams};
use burn::prelude::*;
use glam::DVec3;
use proximity3d_geometry::procedural::{
    generate, generate_thin_wall_with, random_rotation, thin_wall_resolution, Family,
    ProceduralOptions, THIN_WALL,
};
use proximity3d_geometry::{read_mesh, TriMesh};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::batch::PriorBatch;
use super::net::{BatchTensors, PriorNetConfig, ShapePrior};
use crate::grid::LatentGrid;
use crate::samples::{prior_samples, PriorSamples, SampleConfig};
use crate::train::{clip_global_norm, learning_rate, load_checkpoint, save_checkpoint, Monitor};

/// Everything a prior training run is made of (`config.toml`).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct TrainPriorConfig {
    /// The network's sizes.
    pub net: PriorNetConfig,
    /// The latent grid.
    pub grid: LatentGrid,
    /// The SDF samples per object.
    pub samples: SampleConfig,
    /// The schedule and data settings.
    pub train: TrainSettings,
    /// Start from a trained prior instead of a fresh initialisation.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub finetune: Option<Finetune>,
}

/// A run that starts from a trained prior's weights.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Finetune {
    /// The prior's folder (model.toml, weights.safetensors); its net must match `net`.
    pub from: PathBuf,
    /// Train the decoder only: the encoder, and so the latent space that
    /// reconstructors trained against `from` predict, stays bit for bit as it was.
    pub freeze_encoder: bool,
}

/// The schedule and data of a prior training run.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
pub struct TrainSettings {
    /// Seed of the initialisation and of every draw.
    pub seed: u64,
    /// Steps to run.
    pub steps: usize,
    /// Objects per step.
    pub batch: usize,
    /// Surface points per object and step (of `samples.surface`).
    pub points: usize,
    /// Queries per object and step (of the object's near + uniform queries).
    pub queries: usize,
    /// Peak learning rate.
    pub lr: f64,
    /// Warm-up steps.
    pub warmup: usize,
    /// Weight of the KL term.
    pub kl_weight: f64,
    /// Near-surface weight w = 1 + near_weight · exp(−|d| / near_sigma).
    pub near_weight: f64,
    /// (see `near_weight`)
    pub near_sigma: f64,
    /// Global gradient-norm clip.
    pub clip: f64,
    /// AdamW's weight decay.
    pub weight_decay: f64,
    /// Differently rotated and sized copies per training object.
    pub variants: usize,
    /// Smallest longest side of a copy (m).
    pub size_min: f64,
    /// Largest longest side of a copy (m).
    pub size_max: f64,
    /// Steps between validations.
    pub val_every: usize,
    /// Steps between checkpoints.
    pub checkpoint_every: usize,
    /// Procedural shapes added to the training objects, and held out for validation.
    pub procedural: usize,
    /// Procedural shapes held out for validation.
    pub procedural_val: usize,
    /// Marching-cubes resolution of the procedural shapes.
    pub procedural_resolution: usize,
    /// Thin-walled shapes (plates, bowls, trays, bent sheets) added to the
    /// training objects.
    #[serde(default)]
    pub thin_walls: usize,
    /// Their wall thickness range in m at a longest side of 0.10 m (before the
    /// size jitter); 1–3 mm by default. Each is meshed finely enough to keep its
    /// thinnest wall ([`thin_wall_resolution`]).
    #[serde(default = "default_thin_wall", deserialize_with = "thin_wall_range")]
    pub thin_wall: [f64; 2],
}

fn default_thin_wall() -> [f64; 2] {
    [0.1 * THIN_WALL.0, 0.1 * THIN_WALL.1]
}

/// Reads `thin_wall` as `[min, max]`: 0 < min ≤ max < 0.02 m.
fn thin_wall_range<'de, D: serde::Deserializer<'de>>(d: D) -> Result<[f64; 2], D::Error> {
    let v = Vec::<f64>::deserialize(d)?;
    match v[..] {
        [a, b] if a > 0.0 && a <= b && b < 0.02 => Ok([a, b]),
        _ => Err(serde::de::Error::custom(format!(
            "thin_wall takes [min, max] wall thickness in m at 0.10 m, with 0 < min ≤ max < 0.02, not {v:?}"
        ))),
    }
}

impl Default for TrainSettings {
    fn default() -> Self {
        TrainSettings {
            seed: 0,
            steps: 8000,
            batch: 4,
            points: 2048,
            queries: 2048,
            lr: 1e-3,
            warmup: 300,
            kl_weight: 1e-4,
            near_weight: 4.0,
            near_sigma: 0.002,
            clip: 1.0,
            weight_decay: 0.05,
            variants: 2,
            size_min: 0.07,
            size_max: 0.12,
            val_every: 250,
            checkpoint_every: 250,
            procedural: 300,
            procedural_val: 15,
            procedural_resolution: 80,
            thin_walls: 0,
            thin_wall: default_thin_wall(),
        }
    }
}

impl Default for TrainPriorConfig {
    fn default() -> Self {
        TrainPriorConfig {
            net: PriorNetConfig::new(),
            grid: LatentGrid::default(),
            samples: SampleConfig {
                surface: 4096,
                near: 4096,
                uniform: 2048,
                ..Default::default()
            },
            train: TrainSettings::default(),
            finetune: None,
        }
    }
}

/// A prior training run that could not go on.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// A file of the run could not be read or written.
    #[error("{path}: {reason}")]
    File {
        /// The file or folder.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The data can't be trained on (no objects, a loss that is not finite, ...).
    #[error("{0}")]
    Data(String),
}

fn file_err(path: &Path, e: impl std::fmt::Display) -> TrainError {
    TrainError::File {
        path: path.into(),
        reason: e.to_string(),
    }
}

/// One mesh to learn from.
#[derive(Debug, Clone)]
pub struct Source {
    /// A name for messages.
    pub name: String,
    /// The mesh.
    pub mesh: TriMesh,
    /// Already normalised and augmented (dataset objects): use as is.
    pub fixed: bool,
}

/// Meshes from files and folders (or a dataset's split), plus procedural shapes.
pub fn load_sources(paths: &[PathBuf], split: &str) -> Result<Vec<Source>, TrainError> {
    let mut out = Vec::new();
    for p in paths {
        if p.join("dataset.toml").exists() {
            let m =
                proximity3d_sim::dataset::DatasetManifest::read(p).map_err(|e| file_err(p, e))?;
            for o in m.split(split) {
                let f = proximity3d_sim::dataset::DatasetManifest::mesh_path(p, &o.id);
                let mesh = read_mesh(&f).map_err(|e| file_err(&f, e))?;
                out.push(Source {
                    name: o.id.clone(),
                    mesh,
                    fixed: true,
                });
            }
        } else if p.is_dir() {
            for f in proximity3d_sim::dataset::mesh_files(p).map_err(|e| file_err(p, e))? {
                let mesh = read_mesh(&f).map_err(|e| file_err(&f, e))?;
                out.push(Source {
                    name: f.display().to_string(),
                    mesh,
                    fixed: false,
                });
            }
        } else {
            let mesh = read_mesh(p).map_err(|e| file_err(p, e))?;
            out.push(Source {
                name: p.display().to_string(),
                mesh,
                fixed: false,
            });
        }
    }
    Ok(out)
}

/// `count` procedural shapes, indices from `first`, cycling through the families.
pub fn procedural_sources(first: usize, count: usize, seed: u64, resolution: usize) -> Vec<Source> {
    (first..first + count)
        .into_par_iter()
        .map(|i| {
            let f = Family::for_index(i as u64);
            let s = seed.wrapping_mul(7_919).wrapping_add(i as u64);
            let mesh = generate(
                f,
                s,
                &ProceduralOptions {
                    resolution,
                    size: 0.1,
                    rotate: true,
                },
            );
            Source {
                name: format!("procedural:{}:{s}", f.name()),
                mesh,
                fixed: false,
            }
        })
        .collect()
}

/// `count` thin-walled shapes ([`generate_thin_wall_with`]) of 0.10 m with walls
/// of `thickness` m, seeded from `seed`.
pub fn thin_wall_sources(count: usize, seed: u64, thickness: [f64; 2]) -> Vec<Source> {
    let rel = (10.0 * thickness[0], 10.0 * thickness[1]);
    (0..count)
        .into_par_iter()
        .map(|i| {
            let s = seed.wrapping_mul(7_919).wrapping_add(i as u64);
            let mesh = generate_thin_wall_with(
                s,
                rel,
                &ProceduralOptions {
                    resolution: thin_wall_resolution(rel.0),
                    size: 0.1,
                    rotate: true,
                },
            );
            Source {
                name: format!("thin_wall:{s}"),
                mesh,
                fixed: false,
            }
        })
        .collect()
}

/// Sample sets of every source: `variants` random rotations and sizes each
/// (fixed sources once), deterministic in (seed, name, variant).
pub fn sample_sets(
    sources: &[Source],
    cfg: &TrainPriorConfig,
    variants: usize,
) -> Result<Vec<PriorSamples>, TrainError> {
    let t = &cfg.train;
    let jobs: Vec<(usize, usize)> = sources
        .iter()
        .enumerate()
        .flat_map(|(i, s)| (0..if s.fixed { 1 } else { variants.max(1) }).map(move |v| (i, v)))
        .collect();
    jobs.par_iter()
        .map(|&(i, v)| {
            let s = &sources[i];
            let key = fnv(&format!("{}:{}:{v}", t.seed, s.name));
            let mut m = s.mesh.clone();
            if !s.fixed {
                let mut r = ChaCha8Rng::seed_from_u64(key);
                let size = r.random_range(t.size_min..=t.size_max);
                m.transform_affine(random_rotation(&mut r), DVec3::ZERO);
                m.normalize(size)
                    .map_err(|e| TrainError::Data(format!("{}: {e}", s.name)))?;
            }
            prior_samples(&m, &cfg.grid, &cfg.samples, key)
                .map_err(|e| TrainError::Data(format!("{}: {e}", s.name)))
        })
        .collect()
}

fn fnv(s: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in s.bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// A subset of a sample set: `points` surface points and `queries` queries.
fn subset(s: &PriorSamples, points: usize, queries: usize, rng: &mut ChaCha8Rng) -> PriorSamples {
    let pick = |n: usize, k: usize, rng: &mut ChaCha8Rng| -> Vec<usize> {
        rand::seq::index::sample(rng, n, k.min(n)).into_vec()
    };
    let pi = pick(s.surface_points.len(), points, rng);
    let qi = pick(s.query_points.len(), queries, rng);
    PriorSamples {
        surface_points: pi.iter().map(|&i| s.surface_points[i]).collect(),
        surface_normals: pi.iter().map(|&i| s.surface_normals[i]).collect(),
        query_points: qi.iter().map(|&i| s.query_points[i]).collect(),
        sdf: qi.iter().map(|&i| s.sdf[i]).collect(),
        active: s.active.clone(),
        state: s.state.clone(),
    }
}

/// The batch of step `step`: objects and subsets drawn from (seed, step) only.
pub fn step_batch(
    sets: &[PriorSamples],
    cfg: &TrainPriorConfig,
    step: usize,
) -> (PriorBatch, Vec<f32>) {
    let t = &cfg.train;
    let mut rng =
        ChaCha8Rng::seed_from_u64(t.seed ^ (step as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    let chosen: Vec<PriorSamples> = (0..t.batch)
        .map(|_| {
            let i = rng.random_range(0..sets.len());
            subset(&sets[i], t.points, t.queries, &mut rng)
        })
        .collect();
    let refs: Vec<&PriorSamples> = chosen.iter().collect();
    let b = PriorBatch::new(&cfg.grid, &refs, t.near_weight as f32, t.near_sigma as f32);
    // Reparameterisation noise, from the same stream.
    let n = b.batch * b.tokens * cfg.net.latent;
    let eps = (0..n)
        .map(|_| {
            let (u1, u2): (f64, f64) = (rng.random::<f64>().max(1e-300), rng.random());
            ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
        })
        .collect();
    (b, eps)
}

/// What a run has recorded so far (`state.json` in the checkpoint).
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct History {
    /// The next step to run.
    pub step: usize,
    /// Every step's record.
    pub train: Vec<PriorStep>,
    /// (step, validation sdf loss).
    pub val: Vec<(usize, f32)>,
}

/// One training step's record.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
pub struct PriorStep {
    /// The step.
    pub step: usize,
    /// The total loss.
    pub total: f32,
    /// The weighted L1 of the truncated SDF, in units of τ.
    pub sdf: f32,
    /// The KL term.
    pub kl: f32,
    /// The learning rate.
    pub lr: f64,
    /// The global gradient norm before clipping.
    pub grad_norm: f64,
}

/// Validation loss (weighted L1 in units of τ, mean latent) on fixed batches.
pub fn validate(model: &ShapePrior, val: &[BatchTensors]) -> f32 {
    if val.is_empty() {
        return f32::NAN;
    }
    let mut s = 0.0;
    for t in val {
        let [b, a, _] = t.token_pos.dims();
        let eps = Tensor::<3>::zeros([b, a, model.encoder_latent_width()], &t.token_pos.device());
        s += model.loss(t, eps, 0.0).sdf.into_scalar::<f32>();
    }
    s / val.len() as f32
}

/// Runs (or resumes) training in `out`. Returns the model and its history.
pub fn train_prior(
    cfg: &TrainPriorConfig,
    train_sets: &[PriorSamples],
    val_sets: &[PriorSamples],
    out: &Path,
    monitor: &mut dyn Monitor<History>,
) -> Result<(ShapePrior, History), TrainError> {
    let device = Device::flex().autodiff();
    let t = cfg.train;
    if train_sets.is_empty() {
        return Err(TrainError::Data("no training objects".into()));
    }
    std::fs::create_dir_all(out).map_err(|e| file_err(out, e))?;
    let ckpt = out.join("checkpoint");
    // Seeded initialisation: the same config gives the same run.
    device.seed(t.seed);
    let mut model = cfg.net.init(&device);
    let mut opt = AdamWConfig::new()
        .with_weight_decay(t.weight_decay as f32)
        .init();
    let mut hist = History::default();
    if let Some(f) = &cfg.finetune {
        let w = f.from.join("weights.safetensors");
        model = crate::store::load_into(model, &w).map_err(|e| file_err(&w, e))?;
    }
    let freeze = cfg.finetune.as_ref().is_some_and(|f| f.freeze_encoder);
    if ckpt.join("state.json").exists() {
        (model, opt, hist) = load_checkpoint(model, opt, &ckpt).map_err(|e| file_err(&ckpt, e))?;
        monitor.message(&format!("resuming at step {}", hist.step));
    }
    let val: Vec<BatchTensors> = val_sets
        .chunks(t.batch.max(1))
        .map(|c| {
            let refs: Vec<&PriorSamples> = c.iter().collect();
            BatchTensors::new(
                &PriorBatch::new(&cfg.grid, &refs, t.near_weight as f32, t.near_sigma as f32),
                &device,
            )
        })
        .collect();
    while hist.step < t.steps {
        let step = hist.step;
        let (b, eps) = step_batch(train_sets, cfg, step);
        let bt = BatchTensors::new(&b, &device);
        let eps = Tensor::<3>::from_data(
            TensorData::new(eps, [b.batch, b.tokens, cfg.net.latent]),
            &device,
        );
        let loss = model.loss_frozen(&bt, eps, t.kl_weight, freeze);
        let (total, sdf, kl) = (
            loss.total.clone().into_scalar::<f32>(),
            loss.sdf.clone().into_scalar::<f32>(),
            loss.kl.clone().into_scalar::<f32>(),
        );
        if !total.is_finite() {
            return Err(TrainError::Data(format!(
                "step {step}: the loss is not finite ({total})"
            )));
        }
        let mut grads = GradientsParams::from_grads(loss.total.backward(), &model);
        let gnorm = clip_global_norm(&model, &mut grads, t.clip);
        let lr = learning_rate(step, t.lr, t.warmup, t.steps, 0.05);
        model = opt.step(lr, model, grads);
        hist.train.push(PriorStep {
            step,
            total,
            sdf,
            kl,
            lr,
            grad_norm: gnorm,
        });
        hist.step = step + 1;
        if (hist.step % t.val_every.max(1) == 0 || hist.step == t.steps) && !val.is_empty() {
            let v = validate(&model.valid_copy(), &val);
            hist.val.push((hist.step, v));
        }
        if hist.step % t.checkpoint_every.max(1) == 0 || hist.step == t.steps {
            save_checkpoint(&model, &opt, &hist, &ckpt).map_err(|e| file_err(&ckpt, e))?;
        }
        if !monitor.step(&hist) {
            break;
        }
    }
    Ok((model, hist))
}

impl ShapePrior {
    /// The model without its autodiff graph, for evaluation.
    pub fn valid_copy(&self) -> ShapePrior {
        self.clone()
    }
}

/// Fits the prior to fixed batches for `steps` steps (the mean latent, no noise);
/// returns the model and the loss of every step. For tests and small fits.
pub fn fit(
    mut model: ShapePrior,
    batches: &[BatchTensors],
    steps: usize,
    peak_lr: f64,
    kl_weight: f64,
    device: &Device,
) -> (ShapePrior, Vec<f32>) {
    let mut opt = AdamWConfig::new().with_weight_decay(0.05).init();
    let mut losses = Vec::with_capacity(steps);
    for step in 0..steps {
        let t = &batches[step % batches.len()];
        let [b, a, _] = t.token_pos.dims();
        let latent = model.encoder_latent_width();
        let eps = Tensor::<3>::zeros([b, a, latent], device);
        let loss = model.loss(t, eps, kl_weight);
        losses.push(loss.total.clone().into_scalar::<f32>());
        let mut grads = GradientsParams::from_grads(loss.total.backward(), &model);
        clip_global_norm(&model, &mut grads, 1.0);
        let lr = learning_rate(step, peak_lr, steps / 20 + 1, steps, 0.05);
        model = opt.step(lr, model, grads);
    }
    (model, losses)
}

impl ShapePrior {
    /// Features per latent cell of the encoder.
    pub fn encoder_latent_width(&self) -> usize {
        self.encoder.latent_width()
    }
}
