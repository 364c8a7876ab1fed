//! One-step distillation of a trained surrogate (Luhman & Luhman 2021,
//! "Knowledge distillation in iterative generative models"): a student learns
//! to map the teacher's starting noise x_T and the condition g straight to the
//! field the teacher's deterministic DDIM sampler makes from them, so that one
//! forward pass replaces the sampler's K.
//!
//! - The targets: every training view i gets one noise x_T,i (drawn from
//!   [`view_rng`] under the run's seed, as the sampler draws it) and the
//!   teacher's DDIM-K field x̂_0,i from it, computed once when the run starts and
//!   kept in the run folder (`targets.bin`), so a resumed run reuses them.
//! - The student is the teacher's network with v-prediction, started from the
//!   teacher's weights. At the first step t = T − 1 of the one-step sampler,
//!   x̂_0 = √ᾱ x_T − √(1 − ᾱ) v̂, which stays well conditioned where ε-prediction's
//!   x̂_0 = (x_T − √(1 − ᾱ) ε̂) / √ᾱ would divide by √ᾱ ≈ 10⁻⁴.
//! - The loss is ‖x̂_0(student) − x̂_0(teacher)‖², standardised units, the mean
//!   over views and channels. Validation scores the student's one-step draws
//!   of fixed val pairs against their true fields, as pre-training does.

use std::path::Path;

use burn::optim::AdamWConfig;
use burn::prelude::*;
use rand::Rng;

use super::data::SurrogateObject;
use super::net::SurrogateNet;
use super::sample::{normal, sample_standardised, view_rng};
use super::schedule::{Sampler, Schedule};
use super::trainer::{
    end_step, ferr, field_agreement, keep_validation, optimise, pairs, step_rng, validation_pairs,
    SurrogateHistory, SurrogateScales, SurrogateTrainError, SurrogateVal, TrainSurrogateConfig,
};
use crate::recon::net::SensorInputs;
use crate::train::{load_checkpoint, Monitor};
use proximity3d_sensor::SensingManifold;

/// Teacher draws per write of the targets file (`RUN/targets.part`): a run
/// killed while drawing resumes from its last whole chunk.
const CHUNK: usize = 512;

/// The teacher of a distillation: a trained surrogate on the plain device, its
/// scales (the student keeps them) and the sampler whose draws it learns.
pub struct Teacher<'a> {
    /// The teacher's network.
    pub net: &'a SurrogateNet,
    /// Its weights file (the student starts from them).
    pub weights: &'a Path,
    /// Its SHA-256 (the targets are kept under it).
    pub sha256: &'a str,
    /// Its standardisations.
    pub scales: SurrogateScales,
    /// The deterministic sampler the student replaces (DDIM with η = 0).
    pub sampler: Sampler,
}

/// The (object, view) pairs of `objects`, their standardised conditions g and
/// starting noise x_T (view i drawn from [`view_rng`]`(seed, i)`), flattened.
struct Views {
    pairs: Vec<(u32, u32)>,
    g: Vec<f32>,
    noise: Vec<f32>,
}

impl Views {
    fn of(
        objects: &[SurrogateObject],
        pairs: Vec<(u32, u32)>,
        scales: &SurrogateScales,
        seed: u64,
    ) -> Views {
        let mut g = Vec::new();
        for &(o, v) in &pairs {
            g.extend_from_slice(&objects[o as usize].prior[v as usize]);
        }
        scales.prior.apply(&mut g);
        let n = scales.prior.mean.len();
        let noise = (0..pairs.len())
            .flat_map(|i| {
                let mut r = view_rng(seed, i as u64);
                (0..n).map(move |_| normal(&mut r)).collect::<Vec<_>>()
            })
            .collect();
        Views { pairs, g, noise }
    }
}

/// The teacher's x̂_0 for every view of `views` (standardised), read from
/// `path` when a file made by the same teacher, sampler, seed and views is
/// there, else computed and written. The draws go chunk by chunk into
/// `path.part` (the same header, then the values), so a run killed while
/// drawing resumes from the last whole chunk: each chunk's draws depend only on
/// the seed and the chunk's first view, so the result is the same. The finished
/// file is renamed into place. `tick(done, total)` reports progress in views.
fn targets(
    teacher: &Teacher,
    views: &Views,
    n: usize,
    seed: u64,
    inputs: &SensorInputs,
    path: &Path,
    tick: &mut dyn FnMut(usize, usize),
) -> Result<Vec<f32>, SurrogateTrainError> {
    use std::io::Write;
    let key = format!(
        "teacher {} sampler {:?} seed {} views {} channels {n}\n",
        teacher.sha256,
        teacher.sampler,
        seed,
        views.pairs.len()
    );
    let values = |bytes: &[u8]| -> Vec<f32> {
        bytes[key.len()..]
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect()
    };
    if let Ok(bytes) = std::fs::read(path) {
        if bytes.len() == key.len() + 4 * views.g.len() && bytes.starts_with(key.as_bytes()) {
            return Ok(values(&bytes));
        }
    }
    let total = views.pairs.len();
    let part = path.with_extension("part");
    // The whole chunks a killed run left, if it drew for these same views.
    let mut out = match std::fs::read(&part) {
        Ok(bytes) if bytes.starts_with(key.as_bytes()) => {
            let mut v = values(&bytes);
            let whole = (v.len() / n / CHUNK * CHUNK).min(total);
            v.truncate(whole * n);
            v
        }
        _ => Vec::new(),
    };
    let mut bytes = key.clone().into_bytes();
    bytes.extend(out.iter().flat_map(|x| x.to_le_bytes()));
    std::fs::write(&part, &bytes).map_err(|e| ferr(&part, e))?;
    let mut file = std::fs::OpenOptions::new()
        .append(true)
        .open(&part)
        .map_err(|e| ferr(&part, e))?;
    let (lo, hi) = teacher.scales.field_bounds();
    let done = out.len() / n;
    if done > 0 {
        tick(done, total);
    }
    for start in (done..total).step_by(CHUNK) {
        let end = (start + CHUNK).min(total);
        let chunk = sample_standardised(
            teacher.net,
            &views.g[start * n..end * n],
            n,
            &teacher.sampler,
            seed,
            start as u64,
            Some((&lo, &hi)),
            inputs,
        );
        let b: Vec<u8> = chunk.iter().flat_map(|x| x.to_le_bytes()).collect();
        file.write_all(&b).map_err(|e| ferr(&part, e))?;
        out.extend(chunk);
        tick(end, total);
    }
    file.sync_all().map_err(|e| ferr(&part, e))?;
    drop(file);
    std::fs::rename(&part, path).map_err(|e| ferr(path, e))?;
    Ok(out)
}

/// ‖x̂_0 − target‖² of the student's one-step prediction for the views `idx`
/// of `views`, the mean over views and channels.
fn loss(
    net: &SurrogateNet,
    views: &Views,
    target: &[f32],
    idx: &[usize],
    n: usize,
    schedule: &Schedule,
    inputs: &SensorInputs,
) -> Tensor<1> {
    let device = inputs.chi.device();
    let t = schedule.len() - 1;
    let (a, s) = schedule.noising(t);
    let pick = |v: &[f32]| -> Tensor<2> {
        let data: Vec<f32> = idx
            .iter()
            .flat_map(|&i| v[i * n..(i + 1) * n].iter().copied())
            .collect();
        Tensor::from_data(TensorData::new(data, [idx.len(), n]), &device)
    };
    let xt = pick(&views.noise);
    let v = net.forward(xt.clone(), pick(&views.g), &vec![t; idx.len()], inputs);
    let x0 = xt.mul_scalar(a) - v.mul_scalar(s);
    (x0 - pick(target)).powi_scalar(2).mean()
}

/// Runs (or resumes) a one-step distillation of `teacher` into a v-prediction
/// student in `out`, with the checkpoint, `best/` and history of
/// [`super::train_surrogate`]. `cfg.net` must be the teacher's network with
/// `v_prediction = true`. `tick(done, total)` reports the targets' progress.
#[allow(clippy::too_many_arguments)]
pub fn distill_surrogate(
    cfg: &TrainSurrogateConfig,
    train: &[SurrogateObject],
    val: &[SurrogateObject],
    sensor: &SensingManifold,
    teacher: &Teacher,
    out: &Path,
    monitor: &mut dyn Monitor<SurrogateHistory>,
    tick: &mut dyn FnMut(usize, usize),
) -> Result<(SurrogateNet, SurrogateHistory, SurrogateScales), SurrogateTrainError> {
    let t = cfg.train;
    if !cfg.net.v_prediction {
        return Err(SurrogateTrainError::Data(
            "a distilled student predicts v (net.v_prediction = true)".into(),
        ));
    }
    if t.ema != 0.0 {
        return Err(SurrogateTrainError::Data(
            "train.ema is for training and fine-tuning, not for distillation: leave it out".into(),
        ));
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
    let scales = teacher.scales.clone();
    let all = pairs(train);
    if all.is_empty() {
        return Err(SurrogateTrainError::Data("no training views".into()));
    }
    std::fs::create_dir_all(out).map_err(|e| ferr(out, e))?;
    // The teacher's draws, on the plain device.
    let plain_inputs = SensorInputs::new(sensor, cfg.net.position_scale, &Device::flex());
    let views = Views::of(train, all, &scales, t.seed);
    let target = targets(
        teacher,
        &views,
        n,
        t.seed,
        &plain_inputs,
        &out.join("targets.bin"),
        tick,
    )?;
    let device = Device::flex().autodiff();
    let ckpt = out.join("checkpoint");
    device.seed(t.seed);
    let mut net = crate::store::load_into(cfg.net.init(&device), teacher.weights)
        .map_err(|e| ferr(teacher.weights, e))?;
    let mut opt = AdamWConfig::new()
        .with_weight_decay(t.weight_decay as f32)
        .init();
    let mut hist = SurrogateHistory::default();
    if ckpt.join("state.json").exists() {
        (net, opt, hist) = load_checkpoint(net, opt, &ckpt).map_err(|e| ferr(&ckpt, e))?;
        monitor.message(&format!("resuming at step {}", hist.step));
    }
    let schedule = Schedule::cosine(cfg.net.diffusion_steps);
    let inputs = SensorInputs::new(sensor, cfg.net.position_scale, &device);
    // Validation: fixed val pairs, their own noise and the teacher's draws of it.
    let vp = validation_pairs(val, t.val_views, t.seed);
    let val_views = Views::of(val, vp, &scales, t.seed.wrapping_add(0xbeef));
    let val_target = if val_views.pairs.is_empty() {
        Vec::new()
    } else {
        targets(
            teacher,
            &val_views,
            n,
            t.seed.wrapping_add(0xbeef),
            &plain_inputs,
            &out.join("val_targets.bin"),
            &mut |_, _| {},
        )?
    };
    let truth: Vec<f32> = val_views
        .pairs
        .iter()
        .flat_map(|&(o, v)| val[o as usize].fields[v as usize].iter().copied())
        .collect();
    let (lo, hi) = scales.field_bounds();
    while hist.step < t.steps {
        let mut rng = step_rng(t.seed, hist.step);
        let idx: Vec<usize> = (0..t.batch.max(1))
            .map(|_| rng.random_range(0..views.pairs.len()))
            .collect();
        let l = loss(&net, &views, &target, &idx, n, &schedule, &inputs);
        net = optimise(net, &mut opt, l, t, &mut hist)?;
        let last = hist.step == t.steps;
        if (hist.step % t.val_every.max(1) == 0 || last) && !val_views.pairs.is_empty() {
            let plain = net.clone().no_grad();
            let all_val: Vec<usize> = (0..val_views.pairs.len()).collect();
            let vloss = loss(
                &plain,
                &val_views,
                &val_target,
                &all_val,
                n,
                &schedule,
                &inputs,
            )
            .into_scalar::<f32>();
            // The student's own one-step draws, scored against the true fields.
            let mut x = sample_standardised(
                &plain,
                &val_views.g,
                n,
                &Sampler::Ddim { steps: 1 },
                t.seed.wrapping_add(0xbeef),
                0,
                Some((&lo, &hi)),
                &inputs,
            );
            scales.decode_fields(&mut x);
            let (rmse, pearson) = field_agreement(&x, &truth, n);
            let v = SurrogateVal {
                step: hist.step,
                loss: vloss,
                rmse,
                pearson,
            };
            monitor.message(&format!(
                "step {}: val distillation loss {:.4}, one-step RMSE {:.4}, Pearson {:.4}",
                v.step, v.loss, v.rmse, v.pearson
            ));
            keep_validation(&net, &mut hist, v, out)?;
        }
        if !end_step(&net, None, &opt, &hist, &ckpt, t, monitor)? {
            break;
        }
    }
    Ok((net, hist, scales))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `objects` objects of `views` views each, with patterned fields and g.
    fn fixture(objects: usize, views: usize, n: usize) -> Vec<SurrogateObject> {
        (0..objects)
            .map(|o| SurrogateObject {
                name: format!("o{o}"),
                fields: (0..views)
                    .map(|v| (0..n).map(|j| ((j + v + o) % 7) as f32 * 0.1).collect())
                    .collect(),
                prior: (0..views)
                    .map(|v| (0..n).map(|j| ((j * 3 + v + o) % 5) as f32 * 0.1).collect())
                    .collect(),
            })
            .collect()
    }

    #[test]
    fn the_students_noise_is_the_one_the_teachers_sampler_starts_from() {
        // A fresh v-prediction network outputs v̂ = 0 (zero-initialised head), so
        // its one-step DDIM draw is √ᾱ x_T: the sampler's own starting noise,
        // which must be the noise the student is trained on.
        let sensor = proximity3d_sensor::Preset::Hemisphere.build();
        let n = sensor.len();
        let objects = fixture(2, 3, n);
        let scales = SurrogateScales::of(&objects, 1.0);
        let pairs = vec![(0, 0), (0, 2), (1, 1)];
        let views = Views::of(&objects, pairs, &scales, 7);
        let cfg = super::super::net::SurrogateNetConfig::new()
            .with_d_model(16)
            .with_msa_layers(1)
            .with_v_prediction(true);
        let device = Device::flex();
        let net = cfg.init(&device);
        let inputs = SensorInputs::new(&sensor, cfg.position_scale, &device);
        let x = sample_standardised(
            &net,
            &views.g,
            n,
            &Sampler::Ddim { steps: 1 },
            7,
            0,
            None,
            &inputs,
        );
        let (a, _) = Schedule::cosine(cfg.diffusion_steps).noising(cfg.diffusion_steps - 1);
        for (got, z) in x.iter().zip(&views.noise) {
            let want = a as f32 * z;
            assert!(
                (got - want).abs() <= 1e-5 * want.abs().max(1e-12),
                "{got} vs {want}"
            );
        }
    }

    #[test]
    fn teacher_draws_killed_midway_resume_to_the_same_targets() {
        let sensor = proximity3d_sensor::Preset::Hemisphere.build();
        let n = sensor.len();
        // Over two chunks of views.
        let per = 2 * CHUNK / 3 + 20;
        let objects = fixture(3, per, n);
        let scales = SurrogateScales::of(&objects, 1.0);
        let pairs: Vec<(u32, u32)> = (0..3u32)
            .flat_map(|o| (0..per as u32).map(move |v| (o, v)))
            .collect();
        let total = pairs.len();
        assert!(total > 2 * CHUNK);
        let views = Views::of(&objects, pairs, &scales, 3);
        let cfg = super::super::net::SurrogateNetConfig::new()
            .with_d_model(16)
            .with_msa_layers(1);
        let device = Device::flex();
        let net = cfg.init(&device);
        let inputs = SensorInputs::new(&sensor, cfg.position_scale, &device);
        let dir = std::env::temp_dir().join(format!("p3d-distill-part-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let teacher = Teacher {
            net: &net,
            weights: &dir,
            sha256: "abc",
            scales: scales.clone(),
            sampler: Sampler::Ddim { steps: 2 },
        };
        let draw = |t: &Teacher, name: &str| {
            let mut ticks = Vec::new();
            let path = dir.join(name);
            let x = targets(t, &views, n, 3, &inputs, &path, &mut |d, _| ticks.push(d)).unwrap();
            assert!(!path.with_extension("part").exists());
            (x, ticks, std::fs::read(&path).unwrap())
        };
        let (a, ticks, bytes) = draw(&teacher, "whole.bin");
        assert_eq!(ticks, [CHUNK, 2 * CHUNK, total]);
        // Killed in the second chunk: one whole chunk (marked: every value 7)
        // and part of the next.
        let key_len = bytes.iter().position(|&b| b == b'\n').unwrap() + 1;
        let mut left = bytes[..key_len].to_vec();
        left.extend((0..CHUNK * n).flat_map(|_| 7f32.to_le_bytes()));
        left.extend(&bytes[key_len + 4 * n * CHUNK..key_len + 4 * n * (CHUNK + 10)]);
        std::fs::write(dir.join("resumed.part"), &left).unwrap();
        let (b, ticks, _) = draw(&teacher, "resumed.bin");
        // The whole chunk is kept, the rest drawn again, the same as before.
        assert_eq!(ticks, [CHUNK, 2 * CHUNK, total]);
        assert!(b[..CHUNK * n].iter().all(|&x| x == 7.0));
        assert_eq!(b[CHUNK * n..], a[CHUNK * n..]);
        // Another teacher's leftovers are not used.
        let other = Teacher {
            sha256: "def",
            ..teacher
        };
        std::fs::write(dir.join("other.part"), &left).unwrap();
        let (c, _, _) = draw(&other, "other.bin");
        assert_eq!(c, a);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
