//! Training the surrogate: the noise-prediction loss L = E‖ε − ε_θ(C_t, g, t)‖²
//! over (object, view) pairs of a physics dataset, t uniform over the T steps,
//! AdamW with warm-up and cosine decay, global-norm clipping, a validation loss on
//! fixed pairs, steps and noise, DDIM samples of those pairs scored against the
//! truth, and checkpoints of the last and the best step that resume exactly.
//! Fine-tuning starts from a trained surrogate's weights and keeps its scales.

use std::path::{Path, PathBuf};

use burn::optim::{AdamWConfig, GradientsParams};
use burn::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::data::SurrogateObject;
use super::net::{SurrogateNet, SurrogateNetConfig};
use super::sample::{normal, sample_standardised};
use super::schedule::{Sampler, Schedule};
use crate::recon::batch::InputScale;
use crate::recon::net::SensorInputs;
use crate::train::{
    clip_global_norm, learning_rate, load_checkpoint, save_checkpoint_with, Monitor,
};
use proximity3d_sensor::SensingManifold;

/// Everything a surrogate training run is made of (`config.toml`).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct TrainSurrogateConfig {
    /// The network.
    pub net: SurrogateNetConfig,
    /// The schedule and validation.
    pub train: SurrogateSettings,
}

/// The schedule and validation of a surrogate training run.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
pub struct SurrogateSettings {
    /// Seed of the initialisation and of every draw.
    pub seed: u64,
    /// Steps to run.
    pub steps: usize,
    /// Views per step.
    pub batch: usize,
    /// Peak learning rate.
    pub lr: f64,
    /// AdamW's weight decay.
    pub weight_decay: f64,
    /// Global gradient-norm clip.
    pub clip: f64,
    /// Warm-up steps.
    pub warmup: usize,
    /// The cosine schedule decays to this share of the peak learning rate.
    pub lr_floor: f64,
    /// Steps between validations.
    pub val_every: usize,
    /// Steps between checkpoints.
    pub checkpoint_every: usize,
    /// Validation pairs (drawn once from the validation objects).
    pub val_views: usize,
    /// DDIM steps of the validation samples.
    pub val_sampler_steps: usize,
    /// The power p the network sees the fields at (C^p, in (0, 1]; 1: C
    /// itself). Training from fresh weights only: a fine-tune or a student
    /// keeps its start's.
    #[serde(default = "unit_power")]
    pub field_power: f32,
    /// β of the weights' exponential moving average (as `train recon`'s):
    /// after every step θ̄ ← β θ̄ + (1 − β) θ, and validation, `best/` and the
    /// model folder use θ̄ (the checkpoint keeps both). 0, the default (and
    /// absent in older files): off. Not for `--distill-from`.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub ema: f64,
}

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

impl TrainSurrogateConfig {
    /// Pre-training on physics fields on two CPU cores: the bundled
    /// `models/surrogate`'s recipe, four MSA blocks then two of global
    /// attention, with v-prediction (docs/surrogate.md, "Pre-training").
    pub fn cpu() -> Self {
        TrainSurrogateConfig {
            net: SurrogateNetConfig::new()
                .with_global_layers(2)
                .with_v_prediction(true),
            train: SurrogateSettings {
                seed: 0,
                steps: 20_000,
                batch: 64,
                lr: 5e-4,
                weight_decay: 1e-6,
                clip: 1.0,
                warmup: 500,
                lr_floor: 0.1,
                val_every: 500,
                checkpoint_every: 250,
                val_views: 256,
                val_sampler_steps: 20,
                field_power: 1.0,
                ema: 0.0,
            },
        }
    }

    /// Fine-tuning on a small measured (or stand-in) set: pre-training's
    /// learning rate for 12,000 steps. A tenth of it for 3,000 steps (the
    /// bundled `models/surrogate-standin`'s recipe), and the same rate for
    /// 6,000, scored lower on all four of Table 2's scores (docs/surrogate.md,
    /// "What limits the fine-tune").
    pub fn finetune() -> Self {
        let c = Self::cpu();
        TrainSurrogateConfig {
            train: SurrogateSettings {
                steps: 12_000,
                ..c.train
            },
            ..c
        }
    }

    /// One-step distillation of a trained surrogate (`distill`): the
    /// teacher's network (set by the caller) with v-prediction, 3,000 steps at
    /// a fifth of pre-training's learning rate, validated on one-step draws.
    pub fn distill() -> Self {
        let c = Self::cpu();
        TrainSurrogateConfig {
            net: SurrogateNetConfig {
                v_prediction: true,
                ..c.net
            },
            train: SurrogateSettings {
                steps: 3000,
                lr: 1e-4,
                warmup: 100,
                val_every: 250,
                val_sampler_steps: 1,
                ..c.train
            },
        }
    }

    /// A preset by name: `cpu`, `finetune` or `distill`.
    pub fn preset(name: &str) -> Option<Self> {
        match name {
            "cpu" => Some(Self::cpu()),
            "finetune" => Some(Self::finetune()),
            "distill" => Some(Self::distill()),
            _ => None,
        }
    }

    /// A config file over `preset`; a field the config does not have is an
    /// error that names it.
    pub fn from_toml_over(preset: &TrainSurrogateConfig, text: &str) -> Result<Self, String> {
        // A preset leaves `train.ema` out when it is 0 (off).
        crate::train::config_over(preset, text, &["train.ema"])
    }
}

/// The standardisations of the fields C and the conditions g (a mean per
/// channel, one standard deviation each), and the range each channel's field
/// took in training.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct SurrogateScales {
    /// Of C.
    pub field: InputScale,
    /// Of g.
    pub prior: InputScale,
    /// The smallest and largest field each channel took in training (proximity
    /// units).
    pub field_range: Vec<[f32; 2]>,
    /// The power p the network sees the field at: it is trained on C^p,
    /// standardised, and its draws are raised to 1/p (1: C itself). A p below
    /// 1 spreads the weak readings of channels far from the object, whose ranks
    /// weigh on Spearman as much as the strong ones' (docs/surrogate.md).
    #[serde(default = "unit_power", skip_serializing_if = "is_unit_power")]
    pub field_power: f32,
}

fn unit_power() -> f32 {
    1.0
}

fn is_unit_power(p: &f32) -> bool {
    *p == 1.0
}

/// C^p for C in proximity units (negative readings count as 0).
fn to_power(c: f32, p: f32) -> f32 {
    if p == 1.0 {
        c
    } else {
        c.max(0.0).powf(p)
    }
}

impl SurrogateScales {
    /// The bounds x̂_0 is clipped to while sampling, standardised per channel:
    /// each channel's training range, widened by a tenth of it on either side
    /// and kept inside the physical [0, 1].
    ///
    /// The physical range alone is too loose a bound: a field's σ is about 0.01,
    /// so [0, 1] spans some 100σ, and the first step's x̂_0 = (x_t − √(1−ᾱ) ε̂)/√ᾱ,
    /// with √ᾱ about 10⁻⁴, carries any error in ε̂ that far (a pre-training
    /// run sampled this way had an RMSE of 0.18 against fields of σ 0.01).
    pub fn field_bounds(&self) -> (Vec<f32>, Vec<f32>) {
        let f = &self.field;
        let p = self.field_power;
        let widen = |[lo, hi]: [f32; 2]| {
            let (lo, hi) = (to_power(lo, p), to_power(hi, p));
            let pad = 0.1 * (hi - lo);
            ((lo - pad).max(0.0), (hi + pad).min(1.0))
        };
        f.mean
            .iter()
            .zip(&self.field_range)
            .map(|(m, &r)| {
                let (lo, hi) = widen(r);
                ((lo - m) / f.std, (hi - m) / f.std)
            })
            .unzip()
    }

    /// Fields C [V · N] (proximity units) as the network sees them: C^p,
    /// standardised.
    pub fn encode_fields(&self, c: &mut [f32]) {
        c.iter_mut()
            .for_each(|x| *x = to_power(*x, self.field_power));
        self.field.apply(c);
    }

    /// [`SurrogateScales::encode_fields`] undone on a draw, kept inside the
    /// physical [0, 1].
    pub fn decode_fields(&self, x: &mut [f32]) {
        self.field.restore(x);
        let q = 1.0 / self.field_power;
        for v in x {
            *v = to_power(v.clamp(0.0, 1.0), q);
        }
    }

    /// From every view of `objects`, the network seeing C at `field_power`
    /// (in (0, 1]).
    pub fn of(objects: &[SurrogateObject], field_power: f32) -> Self {
        let fields = objects.iter().flat_map(|o| &o.fields);
        // A powered copy of the fields only when the power changes them.
        let field = if field_power == 1.0 {
            InputScale::of_views(fields)
        } else {
            let powered: Vec<Vec<f32>> = fields
                .map(|v| v.iter().map(|&x| to_power(x, field_power)).collect())
                .collect();
            InputScale::of_views(powered.iter())
        };
        SurrogateScales {
            field,
            prior: InputScale::of_views(objects.iter().flat_map(|o| &o.prior)),
            field_range: field_range(objects),
            field_power,
        }
    }
}

/// The smallest and largest field each channel took in `objects` (proximity
/// units).
fn field_range(objects: &[SurrogateObject]) -> Vec<[f32; 2]> {
    let n = objects
        .iter()
        .flat_map(|o| &o.fields)
        .next()
        .map_or(0, Vec::len);
    let mut range = vec![[f32::INFINITY, f32::NEG_INFINITY]; n];
    for view in objects.iter().flat_map(|o| &o.fields) {
        for (r, &x) in range.iter_mut().zip(view) {
            *r = [r[0].min(x), r[1].max(x)];
        }
    }
    range
}

/// A surrogate training run that could not go on.
#[derive(Debug, thiserror::Error)]
pub enum SurrogateTrainError {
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

impl From<crate::train::RunError> for SurrogateTrainError {
    fn from(e: crate::train::RunError) -> Self {
        SurrogateTrainError::File {
            path: e.path,
            reason: e.reason,
        }
    }
}

pub(crate) fn ferr(path: &Path, e: impl std::fmt::Display) -> SurrogateTrainError {
    SurrogateTrainError::File {
        path: path.into(),
        reason: e.to_string(),
    }
}

/// The history of a run (`state.json` in the checkpoint).
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct SurrogateHistory {
    /// The next step to run.
    pub step: usize,
    /// Every step's record.
    pub train: Vec<SurrogateStep>,
    /// Every validation.
    pub val: Vec<SurrogateVal>,
    /// The step and validation loss of the best checkpoint.
    pub best: Option<(usize, f32)>,
}

/// One training step's record.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
pub struct SurrogateStep {
    /// The step.
    pub step: usize,
    /// ‖ε − ε̂‖² averaged over views and channels.
    pub loss: f32,
    /// The learning rate.
    pub lr: f64,
    /// The global gradient norm before clipping.
    pub grad_norm: f64,
}

/// One validation's record.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
pub struct SurrogateVal {
    /// The step after which it ran.
    pub step: usize,
    /// The noise-prediction loss on the fixed pairs, steps and noise.
    pub loss: f32,
    /// RMSE of the DDIM samples against the truth (proximity units).
    pub rmse: f32,
    /// Mean per-view Pearson correlation of the samples with the truth.
    pub pearson: f32,
}

/// (object, view) pairs of `objects`, in order.
pub(crate) fn pairs(objects: &[SurrogateObject]) -> Vec<(u32, u32)> {
    objects
        .iter()
        .enumerate()
        .flat_map(|(o, ob)| (0..ob.len()).map(move |v| (o as u32, v as u32)))
        .collect()
}

/// Standardised C and g of `picked` pairs, flattened [P · N] each.
fn gather(
    objects: &[SurrogateObject],
    picked: &[(u32, u32)],
    scales: &SurrogateScales,
) -> (Vec<f32>, Vec<f32>) {
    let (mut c, mut g) = (Vec::new(), Vec::new());
    for &(o, v) in picked {
        c.extend_from_slice(&objects[o as usize].fields[v as usize]);
        g.extend_from_slice(&objects[o as usize].prior[v as usize]);
    }
    scales.encode_fields(&mut c);
    scales.prior.apply(&mut g);
    (c, g)
}

/// One batch of the loss: pairs, their steps t and noise ε.
struct LossBatch {
    x0: Vec<f32>,
    g: Vec<f32>,
    t: Vec<usize>,
    eps: Vec<f32>,
    views: usize,
    channels: usize,
}

impl LossBatch {
    /// Steps and noise for the pairs drawn from `rng`.
    fn draw(
        objects: &[SurrogateObject],
        picked: &[(u32, u32)],
        scales: &SurrogateScales,
        steps: usize,
        rng: &mut ChaCha8Rng,
    ) -> LossBatch {
        let (x0, g) = gather(objects, picked, scales);
        let views = picked.len();
        let channels = x0.len() / views.max(1);
        let t = (0..views).map(|_| rng.random_range(0..steps)).collect();
        let eps = (0..x0.len()).map(|_| normal(rng)).collect();
        LossBatch {
            x0,
            g,
            t,
            eps,
            views,
            channels,
        }
    }

    /// ‖ε − ε_θ(x_t, g, t)‖², the mean over views and channels; with
    /// v-prediction ‖v − v_θ‖², v = √ᾱ_t ε − √(1 − ᾱ_t) x_0.
    fn loss(&self, net: &SurrogateNet, sensor: &SensorInputs, schedule: &Schedule) -> Tensor<1> {
        let n = self.channels;
        let device = sensor.chi.device();
        let mut xt = self.x0.clone();
        let mut target = self.eps.clone();
        for (((view, eps), tgt), &t) in xt
            .chunks_mut(n)
            .zip(self.eps.chunks(n))
            .zip(target.chunks_mut(n))
            .zip(&self.t)
        {
            let (a, s) = schedule.noising(t);
            for ((x, e), v) in view.iter_mut().zip(eps).zip(tgt) {
                if net.predicts_v() {
                    *v = a as f32 * e - s as f32 * *x;
                }
                *x = a as f32 * *x + s as f32 * e;
            }
        }
        let shape = [self.views, n];
        let t2 = |v: &[f32]| Tensor::<2>::from_data(TensorData::new(v.to_vec(), shape), &device);
        let pred = net.forward(t2(&xt), t2(&self.g), &self.t, sensor);
        (pred - t2(&target)).powi_scalar(2).mean()
    }
}

/// The draws of step `step`: from (seed, step) only.
pub(crate) fn step_rng(seed: u64, step: usize) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed ^ (step as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15))
}

/// The fixed validation pairs: `count` drawn without replacement under `seed`.
pub fn validation_pairs(objects: &[SurrogateObject], count: usize, seed: u64) -> Vec<(u32, u32)> {
    let all = pairs(objects);
    let mut rng = ChaCha8Rng::seed_from_u64(seed.wrapping_add(0xfeed));
    let k = count.min(all.len());
    let mut pick: Vec<usize> = rand::seq::index::sample(&mut rng, all.len(), k).into_vec();
    pick.sort_unstable();
    pick.into_iter().map(|i| all[i]).collect()
}

/// RMSE over all values and the mean per-view Pearson correlation of `a`
/// against `b`, views of `n` channels.
pub fn field_agreement(a: &[f32], b: &[f32], n: usize) -> (f32, f32) {
    let se: f64 = a.iter().zip(b).map(|(x, y)| ((x - y) as f64).powi(2)).sum();
    let rmse = (se / a.len().max(1) as f64).sqrt();
    let views = a.len() / n.max(1);
    let mut r_sum = 0.0;
    for v in 0..views {
        r_sum += pearson(&a[v * n..(v + 1) * n], &b[v * n..(v + 1) * n]);
    }
    (rmse as f32, (r_sum / views.max(1) as f64) as f32)
}

/// Pearson's r of two equal-length samples (0 when either is constant).
pub fn pearson(a: &[f32], b: &[f32]) -> f64 {
    let n = a.len().max(1) as f64;
    let ma = a.iter().map(|&x| x as f64).sum::<f64>() / n;
    let mb = b.iter().map(|&x| x as f64).sum::<f64>() / n;
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (&x, &y) in a.iter().zip(b) {
        let (dx, dy) = (x as f64 - ma, y as f64 - mb);
        sab += dx * dy;
        saa += dx * dx;
        sbb += dy * dy;
    }
    if saa <= 0.0 || sbb <= 0.0 {
        return 0.0;
    }
    sab / (saa * sbb).sqrt()
}

/// Where fine-tuning starts: a trained surrogate's weights and scales.
pub struct Start<'a> {
    /// Its weights file.
    pub weights: &'a Path,
    /// Its scales (kept: the conditions keep their meaning).
    pub scales: SurrogateScales,
}

/// Runs (or resumes) training in `out`: `checkpoint/` (the last step) and
/// `best/` (the weights with the lowest validation loss). Returns the network,
/// the history and the scales it was trained with.
#[allow(clippy::too_many_arguments)]
pub fn train_surrogate(
    cfg: &TrainSurrogateConfig,
    train: &[SurrogateObject],
    val: &[SurrogateObject],
    sensor: &SensingManifold,
    start: Option<Start>,
    out: &Path,
    monitor: &mut dyn Monitor<SurrogateHistory>,
) -> Result<(SurrogateNet, SurrogateHistory, SurrogateScales), SurrogateTrainError> {
    let t = cfg.train;
    let all = pairs(train);
    if all.is_empty() {
        return Err(SurrogateTrainError::Data("no training views".into()));
    }
    let n = sensor.len();
    if let Some(o) = train
        .iter()
        .chain(val)
        .find(|o| o.fields.first().map(Vec::len) != Some(n))
    {
        return Err(SurrogateTrainError::Data(format!(
            "{}: its fields do not have the sensor's {n} channels",
            o.name
        )));
    }
    if !(t.field_power > 0.0 && t.field_power <= 1.0) {
        return Err(SurrogateTrainError::Data(format!(
            "train.field_power is {}; it must be in (0, 1]",
            t.field_power
        )));
    }
    if let Some(s) = &start {
        let p = s.scales.field_power;
        if t.field_power != 1.0 && t.field_power != p {
            return Err(SurrogateTrainError::Data(format!(
                "train.field_power is {}, but a fine-tune keeps its start's ({p}): leave it out",
                t.field_power
            )));
        }
    }
    let device = Device::flex().autodiff();
    std::fs::create_dir_all(out).map_err(|e| ferr(out, e))?;
    let ckpt = out.join("checkpoint");
    device.seed(t.seed);
    let mut net = cfg.net.init(&device);
    let scales = match start {
        Some(s) => {
            net = crate::store::load_into(net, s.weights).map_err(|e| ferr(s.weights, e))?;
            // The standardisations stay (g keeps its meaning); the range grows to
            // hold the new fields too.
            let mut scales = s.scales;
            for (r, new) in scales.field_range.iter_mut().zip(field_range(train)) {
                *r = [r[0].min(new[0]), r[1].max(new[1])];
            }
            scales
        }
        None => SurrogateScales::of(train, t.field_power),
    };
    let mut opt = AdamWConfig::new()
        .with_weight_decay(t.weight_decay as f32)
        .init();
    let mut hist = SurrogateHistory::default();
    let resumed = ckpt.join("state.json").exists();
    if resumed {
        (net, opt, hist) = load_checkpoint(net, opt, &ckpt).map_err(|e| ferr(&ckpt, e))?;
        monitor.message(&format!("resuming at step {}", hist.step));
    }
    // The errors name the checkpoint's file, or the config field.
    let mut ema =
        crate::train::ema_resume(&net, t.ema, &ckpt, resumed).map_err(SurrogateTrainError::Data)?;
    let schedule = Schedule::cosine(cfg.net.diffusion_steps);
    let inputs = SensorInputs::new(sensor, cfg.net.position_scale, &device);
    let val_pairs = validation_pairs(val, t.val_views, t.seed);
    let val_batch = (!val_pairs.is_empty()).then(|| {
        let mut rng = ChaCha8Rng::seed_from_u64(t.seed.wrapping_add(0xbeef));
        LossBatch::draw(val, &val_pairs, &scales, schedule.len(), &mut rng)
    });
    while hist.step < t.steps {
        let step = hist.step;
        let mut rng = step_rng(t.seed, step);
        let picked: Vec<(u32, u32)> = (0..t.batch.max(1))
            .map(|_| all[rng.random_range(0..all.len())])
            .collect();
        let batch = LossBatch::draw(train, &picked, &scales, schedule.len(), &mut rng);
        let loss = batch.loss(&net, &inputs, &schedule);
        net = optimise(net, &mut opt, loss, t, &mut hist)?;
        crate::train::ema_step(&mut ema, &net, t.ema)
            .map_err(|e| SurrogateTrainError::Data(format!("step {step}: {e}")))?;
        let shipped = ema.as_ref().unwrap_or(&net);
        let last = hist.step == t.steps;
        if let (true, Some(vb)) = (hist.step % t.val_every.max(1) == 0 || last, &val_batch) {
            let v = validate(
                shipped, vb, val, &val_pairs, &scales, t, &schedule, &inputs, hist.step,
            )
            .map_err(|e| ferr(out, e))?;
            monitor.message(&format!(
                "step {}: val loss {:.4}, samples RMSE {:.4}, Pearson {:.4}",
                hist.step, v.loss, v.rmse, v.pearson
            ));
            keep_validation(shipped, &mut hist, v, out)?;
        }
        if !end_step(&net, ema.as_ref(), &opt, &hist, &ckpt, t, monitor)? {
            break;
        }
    }
    Ok((ema.unwrap_or(net), hist, scales))
}

/// One optimiser step on `loss` (refused when it is not finite): clipping, the
/// learning rate of step `hist.step`, AdamW, and the step's record.
pub(crate) fn optimise(
    net: SurrogateNet,
    opt: &mut burn::optim::ModuleOptimizer,
    loss: Tensor<1>,
    t: SurrogateSettings,
    hist: &mut SurrogateHistory,
) -> Result<SurrogateNet, SurrogateTrainError> {
    let step = hist.step;
    let value = loss.clone().into_scalar::<f32>();
    if !value.is_finite() {
        return Err(SurrogateTrainError::Data(format!(
            "step {step}: the loss is not finite ({value})"
        )));
    }
    let mut grads = GradientsParams::from_grads(loss.backward(), &net);
    let gnorm = clip_global_norm(&net, &mut grads, t.clip);
    let lr = learning_rate(step, t.lr, t.warmup, t.steps, t.lr_floor);
    let net = opt.step(lr, net, grads);
    hist.train.push(SurrogateStep {
        step,
        loss: value,
        lr,
        grad_norm: gnorm,
    });
    hist.step = step + 1;
    Ok(net)
}

/// Records validation `v`, and saves the weights to `best/` when its loss is the
/// lowest so far.
pub(crate) fn keep_validation(
    net: &SurrogateNet,
    hist: &mut SurrogateHistory,
    v: SurrogateVal,
    out: &Path,
) -> Result<(), SurrogateTrainError> {
    hist.val.push(v);
    crate::train::keep_best(net, &mut hist.best, v.step, v.loss, out).map_err(Into::into)
}

/// The end of a step: the checkpoint when one is due (and after the last step),
/// then the monitor; false when the monitor asks to stop.
pub(crate) fn end_step(
    net: &SurrogateNet,
    ema: Option<&SurrogateNet>,
    opt: &burn::optim::ModuleOptimizer,
    hist: &SurrogateHistory,
    ckpt: &Path,
    t: SurrogateSettings,
    monitor: &mut dyn Monitor<SurrogateHistory>,
) -> Result<bool, SurrogateTrainError> {
    if hist.step.is_multiple_of(t.checkpoint_every.max(1)) || hist.step == t.steps {
        save_checkpoint_with(net, ema, opt, hist, ckpt).map_err(|e| ferr(ckpt, e))?;
    }
    Ok(monitor.step(hist))
}

/// The validation loss on the fixed batch, and DDIM samples of the same pairs
/// (seeded) against their true fields.
#[allow(clippy::too_many_arguments)]
fn validate(
    net: &SurrogateNet,
    batch: &LossBatch,
    val: &[SurrogateObject],
    picked: &[(u32, u32)],
    scales: &SurrogateScales,
    t: SurrogateSettings,
    schedule: &Schedule,
    inputs: &SensorInputs,
    step: usize,
) -> Result<SurrogateVal, String> {
    let loss = batch.loss(net, inputs, schedule).into_scalar::<f32>();
    // The samples run on a copy of the weights that records no graph.
    let plain = net.clone().no_grad();
    let n = batch.channels;
    let (lo, hi) = scales.field_bounds();
    let mut x = sample_standardised(
        &plain,
        &batch.g,
        n,
        &Sampler::Ddim {
            steps: t.val_sampler_steps,
        },
        t.seed,
        0,
        Some((&lo, &hi)),
        inputs,
    );
    scales.decode_fields(&mut x);
    let truth: Vec<f32> = picked
        .iter()
        .flat_map(|&(o, v)| val[o as usize].fields[v as usize].iter().copied())
        .collect();
    let (rmse, pearson) = field_agreement(&x, &truth, n);
    Ok(SurrogateVal {
        step,
        loss,
        rmse,
        pearson,
    })
}

/// The weights to ship from a finished run: `best/` when validation ran, else
/// the last step's, on the CPU device.
pub fn final_net(
    cfg: &TrainSurrogateConfig,
    out: &Path,
    last: &SurrogateNet,
) -> Result<SurrogateNet, SurrogateTrainError> {
    crate::train::final_weights(cfg.net.init(&Device::flex()), out, last).map_err(Into::into)
}
