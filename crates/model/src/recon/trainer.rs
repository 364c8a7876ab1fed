//! Training the reconstructor against the frozen shape prior: objects from a
//! dataset (scans + ground truth, targets from the prior's encoder), a fresh
//! random V-subset of each object's views and field noise per sample, AdamW with
//! warm-up and cosine decay, global-norm clipping, a validation loss, and
//! checkpoints of the last and the best step that resume exactly after a kill.

use std::path::{Path, PathBuf};

use burn::optim::{AdamWConfig, GradientsParams};
use burn::prelude::*;
use proximity3d_geometry::{read_mesh, sample_surface};
use proximity3d_sensor::{FieldUnits, SensingManifold};
use proximity3d_sim::dataset::DatasetManifest;
use proximity3d_sim::scan_set::ScanSet;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::batch::{
    make_batch, pick_views, BatchSpec, FeatureScale, FieldNoise, InputScale, ReconObject,
};
use super::loss::{FeatureUnits, LossWeights, ReconTensors};
use super::net::{ReconNet, ReconNetConfig, SensorInputs};
use crate::prior::net::ShapePrior;
use crate::prior::Prior;
use crate::train::{
    clip_global_norm, learning_rate, load_checkpoint, save_checkpoint_with, Monitor,
};

/// Everything a reconstructor training run is made of (`config.toml`).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct TrainReconConfig {
    /// The network.
    #[serde(deserialize_with = "super::net::net_config_with_defaults")]
    pub net: ReconNetConfig,
    /// The schedule, loss and noise.
    pub train: ReconSettings,
    /// A trained reconstructor whose weights a new run starts from (for
    /// another sensor layout, say); absent: a fresh initialisation.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub init_from: Option<InitFrom>,
    /// The calibration the training fields were mapped through into g's
    /// units (`train recon --calibrate-on`); absent: the fields as stored.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub calibrate_on: Option<CalibrateOn>,
}

/// The per-channel calibration g ≈ a·C + b a run's fields went through
/// (`train recon --calibrate-on DATASET`), fitted on DATASET's train split.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct CalibrateOn {
    /// The dataset it was fitted on.
    pub dataset: PathBuf,
    /// SHA-256 of its coefficients, checked when the run goes on.
    pub sha256: String,
}

/// The model a run starts from (`train recon --init-from`).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct InitFrom {
    /// Its folder.
    pub model: PathBuf,
    /// SHA-256 of its weights, checked when the run starts.
    pub weights_sha256: String,
}

/// The schedule, loss and noise of a reconstructor training run.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
pub struct ReconSettings {
    /// Seed of the initialisation and of every draw.
    pub seed: u64,
    /// Steps to run.
    pub steps: usize,
    /// Objects per step.
    pub batch: usize,
    /// V per sample is drawn from [views_min, views_max] each step.
    pub views_min: usize,
    /// (see `views_min`)
    pub views_max: usize,
    /// V of the validation batches.
    pub val_views: usize,
    /// Peak learning rate.
    pub lr: f64,
    /// AdamW's weight decay.
    pub weight_decay: f64,
    /// Global gradient-norm clip.
    pub clip: f64,
    /// Warm-up steps.
    pub warmup: usize,
    /// λ of the loss terms.
    pub weights: LossWeights,
    /// Ground-truth surface points per object for the decoder term.
    pub surface_points: usize,
    /// Noise on the training fields.
    pub noise: FieldNoise,
    /// Steps between validations.
    pub val_every: usize,
    /// Steps between checkpoints.
    pub checkpoint_every: usize,
    /// The cosine schedule decays to this share of the peak learning rate.
    /// Absent in older files: 0.05.
    #[serde(default = "default_lr_floor")]
    pub lr_floor: f64,
    /// Two-split views (the reference code's): each sample's V views are split
    /// at s drawn from [lo, hi] into two forward passes whose losses are
    /// averaged, so one step sees two view counts. Absent: one pass.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub split_views: Option<[usize; 2]>,
    /// β of the weights' exponential moving average: after every step
    /// θ̄ ← β θ̄ + (1 − β) θ, starting from the first weights, and validation,
    /// `best/` and the model folder use θ̄ (the checkpoint keeps both). 0, the
    /// default (and absent in older files): off. From scratch, a run with the
    /// average draws its initial weights in another order than one without
    /// (`train::ema_start`); from `init_from` both start alike.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub ema: f64,
}

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

impl ReconSettings {
    /// The fewest and most views one forward pass sees in training: V drawn
    /// from [views_min, views_max], and with two-split views each of the two
    /// passes ([`split_passes`]). What `model.toml` records as `trained_views`.
    pub fn pass_views(&self) -> [usize; 2] {
        let (mut lo, mut hi) = (usize::MAX, 0);
        for v in self.views_min..=self.views_max.max(self.views_min) {
            let sizes = match cut_range(v, self.split_views) {
                Some((a, b)) => [a.min(v - b), b.max(v - a)],
                None => [v, v],
            };
            lo = lo.min(sizes[0]);
            hi = hi.max(sizes[1]);
        }
        [lo, hi]
    }
}

fn default_lr_floor() -> f64 {
    0.05
}

impl TrainReconConfig {
    /// The paper's network and schedule (docs/recon.md, `paper`).
    pub fn paper() -> Self {
        TrainReconConfig {
            net: ReconNetConfig::paper(),
            train: ReconSettings {
                seed: 0,
                steps: 100_000,
                batch: 8,
                views_min: 64,
                views_max: 64,
                val_views: 64,
                lr: 1e-4,
                weight_decay: 0.05,
                clip: 1.0,
                warmup: 2000,
                weights: LossWeights::default(),
                surface_points: 512,
                noise: FieldNoise::default(),
                val_every: 500,
                checkpoint_every: 250,
                lr_floor: default_lr_floor(),
                split_views: None,
                ema: 0.0,
            },
            init_from: None,
            calibrate_on: None,
        }
    }

    /// The small network with a schedule for two CPU cores: views drawn from
    /// 16–96 per step so one model serves the whole V sweep.
    pub fn cpu() -> Self {
        let p = Self::paper();
        TrainReconConfig {
            net: ReconNetConfig::cpu(),
            train: ReconSettings {
                steps: 4000,
                batch: 8,
                views_min: 16,
                views_max: 96,
                lr: 5e-4,
                warmup: 200,
                val_every: 200,
                checkpoint_every: 100,
                ..p.train
            },
            init_from: None,
            calibrate_on: None,
        }
    }

    /// The reference code's recipe where two cores allow (docs/recon.md,
    /// `reference`): cell self-attention, the raw-unit summed feature loss, the
    /// shape tokens' norm and projection, post-norm ReLU fusion layers, the pose
    /// encoded by 10 frequencies, per-channel input standardisation, a per-sample
    /// field offset and pose jitter, 128 views split at s ∈ [32, 96] into two
    /// passes, weight decay 1e-6 and a cosine decay to 0.1×; no cell evidence
    /// (the cells see only the shape tokens) and no decoder Chamfer term (off in
    /// the reference's config). Width and steps are the cpu preset's.
    pub fn reference() -> Self {
        let c = Self::cpu();
        TrainReconConfig {
            net: c
                .net
                .clone()
                .with_evidence(false)
                .with_cell_self_attention(true)
                .with_shape_projection(true)
                .with_fusion_post_norm(true)
                .with_fourier(10)
                .with_standardise_inputs(true),
            train: ReconSettings {
                views_min: 128,
                views_max: 128,
                val_views: 64,
                weight_decay: 1e-6,
                lr_floor: 0.1,
                split_views: Some([32, 96]),
                weights: LossWeights {
                    occupancy: 1.0,
                    feature: 1.0,
                    chamfer: 0.0,
                    feature_units: FeatureUnits::Raw,
                },
                noise: FieldNoise {
                    offset_per_sample: true,
                    pose_rotation: 1f64.to_radians(),
                    pose_translation: 2.0 / 120.0 * c.net.position_scale,
                    ..c.train.noise
                },
                ..c.train
            },
            init_from: None,
            calibrate_on: None,
        }
    }

    /// A preset by name: `cpu`, `paper` or `reference`.
    pub fn preset(name: &str) -> Option<Self> {
        match name {
            "cpu" => Some(Self::cpu()),
            "paper" => Some(Self::paper()),
            "reference" => Some(Self::reference()),
            _ => None,
        }
    }

    /// A config file over `preset`: the fields it leaves out keep the preset's
    /// values, and a field the config does not have is an error that names it.
    pub fn from_toml_over(preset: &TrainReconConfig, text: &str) -> Result<Self, String> {
        crate::train::config_over(preset, text, OPTIONAL_FIELDS)
    }
}

/// Fields a preset may leave out (TOML has no "none"), which a file may still set.
const OPTIONAL_FIELDS: &[&str] = &[
    "train.split_views",
    "train.ema",
    "init_from",
    "calibrate_on",
];

/// A reconstructor training run that could not go on.
#[derive(Debug, thiserror::Error)]
pub enum ReconTrainError {
    /// A file of the run could not be read or written.
    #[error("{path}: {reason}")]
    File {
        /// The file or folder.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The data can't be trained on.
    #[error("{0}")]
    Data(String),
}

impl From<crate::train::RunError> for ReconTrainError {
    fn from(e: crate::train::RunError) -> Self {
        ReconTrainError::File {
            path: e.path,
            reason: e.reason,
        }
    }
}

fn ferr(path: &Path, e: impl std::fmt::Display) -> ReconTrainError {
    ReconTrainError::File {
        path: path.into(),
        reason: e.to_string(),
    }
}

/// The dataset's sensor, checked against the hash the dataset recorded.
pub fn dataset_sensor(dir: &Path) -> Result<(DatasetManifest, SensingManifold), ReconTrainError> {
    let m = DatasetManifest::read(dir).map_err(|e| ferr(dir, e))?;
    let sensor = m.load_sensor(dir).map_err(|e| ferr(dir, e))?;
    Ok((m, sensor))
}

/// The objects of one split, with their targets from `prior`'s encoder.
pub fn load_objects(
    dir: &Path,
    split: &str,
    prior: &Prior,
    surface_points: usize,
) -> Result<Vec<ReconObject>, ReconTrainError> {
    let m = DatasetManifest::read(dir).map_err(|e| ferr(dir, e))?;
    let plans = m.split(split);
    // Scans and meshes in parallel; encoding after (the prior runs one at a time).
    let loaded: Vec<(String, ScanSet, proximity3d_geometry::TriMesh)> = plans
        .par_iter()
        .map(|o| {
            let sp = DatasetManifest::scans_path(dir, &o.id);
            let scans = ScanSet::read(&sp).map_err(|e| ferr(&sp, e))?;
            scans
                .check_field_units(&FieldUnits::Proximity)
                .map_err(|e| {
                    ferr(
                        &sp,
                        format!("{e} (the trainer learns from proximity fields)"),
                    )
                })?;
            if scans.channels != m.channels {
                return Err(ferr(
                    &sp,
                    format!(
                        "{} channels, the dataset has {}",
                        scans.channels, m.channels
                    ),
                ));
            }
            let mp = DatasetManifest::mesh_path(dir, &o.id);
            let mesh = read_mesh(&mp).map_err(|e| ferr(&mp, e))?;
            Ok((o.id.clone(), scans, mesh))
        })
        .collect::<Result<_, _>>()?;
    loaded
        .into_iter()
        .enumerate()
        .map(|(i, (name, scans, mesh))| {
            let target = prior
                .encode(&mesh)
                .map_err(|e| ReconTrainError::Data(format!("{name}: {e}")))?;
            let s = sample_surface(&mesh, surface_points.max(1), 1_000 + i as u64);
            Ok(ReconObject {
                name,
                fields: scans.fields,
                poses: scans.poses,
                target,
                surface: s.points,
            })
        })
        .collect()
}

/// The history of a run (`state.json` in the checkpoint).
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct ReconHistory {
    /// The next step to run.
    pub step: usize,
    /// Every step's record.
    pub train: Vec<ReconStep>,
    /// The losses on the validation batches, at every validation.
    pub val: Vec<ReconVal>,
    /// The step and validation loss of the best checkpoint.
    pub best: Option<(usize, f32)>,
    /// Wall-clock seconds of training so far, summed over every session of the
    /// run (0 in runs checkpointed before it was recorded).
    #[serde(default)]
    pub seconds: f64,
}

/// One training step's record.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
pub struct ReconStep {
    /// The step.
    pub step: usize,
    /// The total loss.
    pub total: f32,
    /// The SoftIoU term.
    pub occupancy: f32,
    /// The feature term.
    pub feature: f32,
    /// The decoder's Chamfer term.
    pub chamfer: f32,
    /// The learning rate.
    pub lr: f64,
    /// The global gradient norm before clipping.
    pub grad_norm: f64,
    /// V of this step.
    pub views: usize,
}

/// One validation's record: the losses on the validation batches.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
pub struct ReconVal {
    /// The step after which it ran.
    pub step: usize,
    /// The total loss.
    pub total: f32,
    /// The SoftIoU term.
    pub occupancy: f32,
    /// The feature term.
    pub feature: f32,
    /// The decoder's Chamfer term.
    pub chamfer: f32,
}

/// The views and noise of step `step`: drawn from (seed, step) only.
fn step_inputs(
    objects: &[ReconObject],
    cfg: &TrainReconConfig,
    step: usize,
) -> (Vec<usize>, Vec<Vec<usize>>, ChaCha8Rng) {
    let t = &cfg.train;
    let mut rng =
        ChaCha8Rng::seed_from_u64(t.seed ^ (step as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    let v = rng.random_range(t.views_min.max(1)..=t.views_max.max(t.views_min.max(1)));
    let which: Vec<usize> = (0..t.batch.max(1))
        .map(|_| rng.random_range(0..objects.len()))
        .collect();
    let views = which
        .iter()
        .map(|&i| pick_views(objects[i].fields.len(), v, &mut rng))
        .collect();
    (which, views, rng)
}

/// The cuts s a two-split of `v` views may take: `split` kept inside 1..v, or
/// none when there is no split or too few views to cut.
fn cut_range(v: usize, split: Option<[usize; 2]>) -> Option<(usize, usize)> {
    match split {
        Some([lo, hi]) if v >= 2 => {
            let lo = lo.clamp(1, v - 1);
            Some((lo, hi.clamp(lo, v - 1)))
        }
        _ => None,
    }
}

/// The view subsets of one step's passes: all views in one pass, or with
/// `split` = [lo, hi] every sample's views cut at one s drawn from [lo, hi]
/// (kept inside 1..V) into two passes.
pub fn split_passes(
    views: Vec<Vec<usize>>,
    split: Option<[usize; 2]>,
    rng: &mut ChaCha8Rng,
) -> Vec<Vec<Vec<usize>>> {
    let v = views.first().map_or(0, Vec::len);
    match cut_range(v, split) {
        Some((lo, hi)) => {
            let s = rng.random_range(lo..=hi);
            let (a, b) = views
                .iter()
                .map(|vs| (vs[..s].to_vec(), vs[s..].to_vec()))
                .unzip();
            vec![a, b]
        }
        _ => vec![views],
    }
}

/// How the batches of a run are built.
pub fn batch_spec<'a>(
    cfg: &TrainReconConfig,
    grid: &'a crate::LatentGrid,
    scale: &'a FeatureScale,
    sensor: &'a SensingManifold,
    input_scale: Option<&'a InputScale>,
) -> BatchSpec<'a> {
    BatchSpec {
        input_scale,
        grid,
        position_scale: cfg.net.position_scale,
        queries: cfg.train.surface_points,
        feature_scale: scale,
        evidence: cfg
            .net
            .evidence
            .then(|| (sensor, cfg.net.evidence_options())),
    }
}

/// Fixed validation batches (views seeded per object, no noise).
pub fn validation_batches(
    objects: &[ReconObject],
    cfg: &TrainReconConfig,
    spec: &BatchSpec,
    device: &Device,
) -> Vec<ReconTensors> {
    let t = &cfg.train;
    objects
        .chunks(t.batch.max(1))
        .enumerate()
        .map(|(c, chunk)| {
            let mut rng = ChaCha8Rng::seed_from_u64(t.seed.wrapping_add(0xfeed + c as u64));
            let views: Vec<Vec<usize>> = chunk
                .iter()
                .map(|o| pick_views(o.fields.len(), t.val_views, &mut rng))
                .collect();
            let refs: Vec<&ReconObject> = chunk.iter().collect();
            ReconTensors::new(&make_batch(&refs, &views, spec, None), device)
        })
        .collect()
}

/// Mean loss terms (total, occupancy, feature, chamfer) over validation batches.
pub fn validate(
    net: &ReconNet,
    batches: &[ReconTensors],
    sensor: &SensorInputs,
    prior: &ShapePrior,
    w: &LossWeights,
) -> (f32, f32, f32, f32) {
    if batches.is_empty() {
        return (f32::NAN, f32::NAN, f32::NAN, f32::NAN);
    }
    let terms = net.sensor_terms(sensor);
    let mut s = [0f32; 4];
    for b in batches {
        let (l, _) = net.loss(b, sensor, &terms, &prior.decoder, w);
        for (acc, t) in s
            .iter_mut()
            .zip([l.total, l.occupancy, l.feature, l.chamfer])
        {
            *acc += t.into_scalar::<f32>();
        }
    }
    let n = batches.len() as f32;
    (s[0] / n, s[1] / n, s[2] / n, s[3] / n)
}

/// Runs (or resumes) training in `out`: `checkpoint/` (the last step, for
/// resuming) and `best/` (the weights with the lowest validation loss).
/// `prior` is the frozen shape prior on the training device.
#[allow(clippy::too_many_arguments)]
pub fn train_recon(
    cfg: &TrainReconConfig,
    train: &[ReconObject],
    val: &[ReconObject],
    sensor: &SensingManifold,
    prior: &ShapePrior,
    grid: &crate::LatentGrid,
    out: &Path,
    monitor: &mut dyn Monitor<ReconHistory>,
) -> Result<(ReconNet, ReconHistory), ReconTrainError> {
    let t = cfg.train;
    if train.is_empty() {
        return Err(ReconTrainError::Data("no training objects".into()));
    }
    if let Some(o) = train
        .iter()
        .chain(val)
        .find(|o| o.fields.first().map(Vec::len) != Some(sensor.len()))
    {
        return Err(ReconTrainError::Data(format!(
            "{}: its fields do not have the sensor's {} channels",
            o.name,
            sensor.len()
        )));
    }
    let device = Device::flex().autodiff();
    std::fs::create_dir_all(out).map_err(|e| ferr(out, e))?;
    let ckpt = out.join("checkpoint");
    device.seed(t.seed);
    let mut net = cfg.net.init(&device);
    let mut opt = AdamWConfig::new()
        .with_weight_decay(t.weight_decay as f32)
        .init();
    let mut hist = ReconHistory::default();
    let resumed = ckpt.join("state.json").exists();
    if resumed {
        (net, opt, hist) = load_checkpoint(net, opt, &ckpt).map_err(|e| ferr(&ckpt, e))?;
        monitor.message(&format!("resuming at step {}", hist.step));
    } else if let Some(init) = &cfg.init_from {
        net = init_weights(net, init)?;
        monitor.message(&format!("starting from {}", init.model.display()));
    }
    // The errors name the checkpoint's file, or the config field.
    let mut ema =
        crate::train::ema_resume(&net, t.ema, &ckpt, resumed).map_err(ReconTrainError::Data)?;
    let prior = prior.clone().no_grad();
    let inputs = SensorInputs::new(sensor, cfg.net.position_scale, &device);
    // Targets are standardised by the training objects' statistics (the same on resume).
    let scale = FeatureScale::of(train);
    let input_scale = cfg.net.standardise_inputs.then(|| InputScale::of(train));
    let spec = batch_spec(cfg, grid, &scale, sensor, input_scale.as_ref());
    let val_batches = validation_batches(val, cfg, &spec, &device);
    // Wall time since it was last added to `hist.seconds`.
    let mut mark = std::time::Instant::now();
    while hist.step < t.steps {
        let step = hist.step;
        let (which, views, mut rng) = step_inputs(train, cfg, step);
        let refs: Vec<&ReconObject> = which.iter().map(|&i| &train[i]).collect();
        let v_total = views.first().map_or(0, Vec::len);
        let passes = split_passes(views, t.split_views, &mut rng);
        // ψ_g, ψ_s and m_jk once per batch: they depend on the sensor alone.
        let terms = net.sensor_terms(&inputs);
        // The loss terms, averaged over the passes.
        let mut sums: Option<[Tensor<1>; 4]> = None;
        for vs in &passes {
            let b = make_batch(&refs, vs, &spec, Some((&t.noise, &mut rng)));
            let bt = ReconTensors::new(&b, &device);
            let (l, _) = net.loss(&bt, &inputs, &terms, &prior.decoder, &t.weights);
            let cur = [l.total, l.occupancy, l.feature, l.chamfer];
            sums = Some(match sums {
                None => cur,
                Some(acc) => {
                    let [a, b, c, d] = acc;
                    let [e, f, g, h] = cur;
                    [a + e, b + f, c + g, d + h]
                }
            });
        }
        let Some(sums) = sums else {
            return Err(ReconTrainError::Data(format!("step {step}: no views")));
        };
        let [total, occupancy, feature, chamfer] = sums.map(|x| x.div_scalar(passes.len() as f64));
        let loss = super::loss::ReconLoss {
            total,
            occupancy,
            feature,
            chamfer,
        };
        let vals = [&loss.total, &loss.occupancy, &loss.feature, &loss.chamfer]
            .map(|x| x.clone().into_scalar::<f32>());
        if !vals[0].is_finite() {
            return Err(ReconTrainError::Data(format!(
                "step {step}: the loss is not finite ({})",
                vals[0]
            )));
        }
        let mut grads = GradientsParams::from_grads(loss.total.backward(), &net);
        let gnorm = clip_global_norm(&net, &mut grads, t.clip);
        let lr = learning_rate(step, t.lr, t.warmup, t.steps, t.lr_floor);
        net = opt.step(lr, net, grads);
        crate::train::ema_step(&mut ema, &net, t.ema)
            .map_err(|e| ReconTrainError::Data(format!("step {step}: {e}")))?;
        hist.train.push(ReconStep {
            step,
            total: vals[0],
            occupancy: vals[1],
            feature: vals[2],
            chamfer: vals[3],
            lr,
            grad_norm: gnorm,
            views: v_total,
        });
        hist.step = step + 1;
        let last = hist.step == t.steps;
        if (hist.step % t.val_every.max(1) == 0 || last) && !val_batches.is_empty() {
            let shipped = ema.as_ref().unwrap_or(&net);
            let v = validate(shipped, &val_batches, &inputs, &prior, &t.weights);
            hist.val.push(ReconVal {
                step: hist.step,
                total: v.0,
                occupancy: v.1,
                feature: v.2,
                chamfer: v.3,
            });
            crate::train::keep_best(shipped, &mut hist.best, hist.step, v.0, out)?;
        }
        if hist.step % t.checkpoint_every.max(1) == 0 || last {
            hist.seconds += mark.elapsed().as_secs_f64();
            mark = std::time::Instant::now();
            save_checkpoint_with(&net, ema.as_ref(), &opt, &hist, &ckpt)
                .map_err(|e| ferr(&ckpt, e))?;
        }
        if !monitor.step(&hist) {
            break;
        }
    }
    hist.seconds += mark.elapsed().as_secs_f64();
    Ok((ema.unwrap_or(net), hist))
}

/// `init`'s weights in `net` (its hash checked, so a model replaced since the
/// run was set up is refused).
fn init_weights(net: ReconNet, init: &InitFrom) -> Result<ReconNet, ReconTrainError> {
    let w = init.model.join("weights.safetensors");
    let sha = super::model::sha256_file(&w).map_err(|e| ReconTrainError::Data(e.to_string()))?;
    if sha != init.weights_sha256 {
        return Err(ferr(
            &w,
            format!(
                "its SHA-256 is {sha}, not the {} the run was started from",
                init.weights_sha256
            ),
        ));
    }
    crate::store::load_into(net, &w).map_err(|e| ferr(&w, e))
}

/// The frozen prior on the training device, from its folder.
pub fn frozen_prior(dir: &Path, prior: &Prior) -> Result<ShapePrior, ReconTrainError> {
    let w = dir.join("weights.safetensors");
    crate::store::load_into(prior.file.net.init(&Device::flex().autodiff()), &w)
        .map_err(|e| ferr(&w, e))
}

/// The run's best weights so far (`best/`), on the CPU device.
pub fn best_net(cfg: &TrainReconConfig, out: &Path) -> Result<ReconNet, ReconTrainError> {
    let best = crate::train::best_weights(out);
    crate::store::load_into(cfg.net.init(&Device::flex()), &best).map_err(|e| ferr(&best, e))
}

/// What `train recon --export` writes from a run in progress: its best weights
/// and their step (from `best/best.json`, which can be ahead of the checkpoint's
/// history), with their validation loss, or the checkpoint's (its last step,
/// and no loss) when no validation has run.
pub fn snapshot_net(
    cfg: &TrainReconConfig,
    out: &Path,
    hist: &ReconHistory,
) -> Result<(ReconNet, usize, Option<f32>), ReconTrainError> {
    match crate::train::read_best_record(out).or(hist.best) {
        Some((step, loss)) => Ok((best_net(cfg, out)?, step, Some(loss))),
        None => {
            let ckpt = out.join("checkpoint");
            let fresh = || cfg.net.init(&Device::flex());
            let ema = if cfg.train.ema > 0.0 {
                crate::train::checkpoint_ema(fresh(), &ckpt).map_err(|e| ferr(&ckpt, e))?
            } else {
                None
            };
            let net = match ema {
                Some(m) => m,
                None => {
                    crate::train::checkpoint_model(fresh(), &ckpt).map_err(|e| ferr(&ckpt, e))?
                }
            };
            Ok((net, hist.step, None))
        }
    }
}

/// The weights to ship from a finished run: `best/` when validation ran, else
/// the last step's, on the CPU device.
pub fn final_net(
    cfg: &TrainReconConfig,
    out: &Path,
    last: &ReconNet,
) -> Result<ReconNet, ReconTrainError> {
    crate::train::final_weights(cfg.net.init(&Device::flex()), out, last).map_err(Into::into)
}
