//! `train surrogate`: the surrogate forward model (docs/surrogate.md).

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use proximity3d_model::recon::model::SensorRecord;
use proximity3d_model::surrogate::data::load_split;
use proximity3d_model::surrogate::distill::{distill_surrogate, Teacher};
use proximity3d_model::surrogate::model::KIND;
use proximity3d_model::surrogate::trainer::{final_net, Start, SurrogateHistory};
use proximity3d_model::surrogate::{
    train_surrogate, Sampler, Surrogate, SurrogateModelFile, TrainSurrogateConfig,
};
use proximity3d_model::train::RunFolder;
use serde::Serialize;

#[derive(clap::Args)]
pub struct SurrogateArgs {
    /// A physics dataset (`dataset build --response physics`): its train split
    /// trains, its val split validates (the test split is never read).
    #[arg(long)]
    data: PathBuf,
    /// `cpu` (pre-training), `finetune`, or a TOML file with any of the fields
    /// of a run's config.toml (the rest keep the preset's values: `finetune`'s
    /// with --finetune-from, else `cpu`'s; an unknown field is an error).
    #[arg(long)]
    config: Option<String>,
    /// Fine-tune this trained surrogate (a model folder) instead of starting
    /// from fresh weights; its network and its field scales are kept.
    #[arg(long, conflicts_with = "distill_from")]
    finetune_from: Option<PathBuf>,
    /// Distil this trained surrogate into a one-step student (docs/surrogate.md,
    /// "Distillation"): the student learns the fields the teacher's DDIM
    /// sampler makes from each noise, and draws them in one forward pass. The
    /// preset is then `distill`; the student keeps the teacher's network (with
    /// v-prediction) and scales.
    #[arg(long, value_name = "DIR")]
    distill_from: Option<PathBuf>,
    /// The teacher's DDIM steps whose draws the student learns.
    #[arg(long, default_value_t = 20, requires = "distill_from")]
    teacher_steps: usize,
    /// Train on the objects built so far, leaving out those not built yet (a
    /// dataset still being built, or one whose build reported failures).
    #[arg(long)]
    partial: bool,
    /// The run folder: config.toml, checkpoint/, best/, model.toml,
    /// weights.safetensors, sensor.json, loss.png.
    #[arg(long)]
    out: PathBuf,
    /// Steps to run (over the config's).
    #[arg(long)]
    steps: Option<usize>,
    /// The seed of the initialisation and of every draw (over the config's).
    #[arg(long)]
    seed: Option<u64>,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
}

fn describe(h: &SurrogateHistory) -> Option<(usize, usize, String)> {
    let r = h.train.last()?;
    let val = h.val.last().map_or(String::new(), |v| {
        format!(
            " val {:.4} (RMSE {:.4}, r {:.3})",
            v.loss, v.rmse, v.pearson
        )
    });
    Some((
        h.step,
        r.step + 1,
        format!("loss {:.4} lr {:.1e}{val}", r.loss, r.lr),
    ))
}

#[derive(Serialize)]
struct Summary {
    out: PathBuf,
    steps: usize,
    best_step: Option<usize>,
    best_val_loss: Option<f32>,
    best_val_rmse: Option<f32>,
    best_val_pearson: Option<f32>,
    train_objects: usize,
    val_objects: usize,
    left_out: usize,
    seconds: f64,
}

pub fn train(a: SurrogateArgs) -> Result<()> {
    let t0 = Instant::now();
    let (base, teacher) = {
        let load = |d: &PathBuf, flag: &str| {
            Surrogate::load(d).with_context(|| format!("{flag} {}", d.display()))
        };
        (
            a.finetune_from
                .as_ref()
                .map(|d| load(d, "--finetune-from"))
                .transpose()?,
            a.distill_from
                .as_ref()
                .map(|d| load(d, "--distill-from"))
                .transpose()?,
        )
    };
    let preset = if base.is_some() {
        TrainSurrogateConfig::finetune()
    } else if teacher.is_some() {
        TrainSurrogateConfig::distill()
    } else {
        TrainSurrogateConfig::cpu()
    };
    let mut cfg = match a.config.as_deref() {
        None => preset,
        Some(name) => match TrainSurrogateConfig::preset(name) {
            Some(c) => c,
            None => TrainSurrogateConfig::from_toml_over(
                &preset,
                &std::fs::read_to_string(name).with_context(|| format!("reading config {name}"))?,
            )
            .map_err(|e| anyhow::anyhow!("config {name}: {e}"))?,
        },
    };
    if let Some(b) = &base {
        cfg.net = b.file.net.clone();
    }
    if let Some(t) = &teacher {
        cfg.net = t.file.net.clone();
        cfg.net.v_prediction = true;
    }
    if let Some(s) = a.steps {
        cfg.train.steps = s;
    }
    if let Some(s) = a.seed {
        cfg.train.seed = s;
    }
    let run = RunFolder::open(&a.out, &cfg)?;
    let (manifest, sensor) = proximity3d_model::recon::trainer::dataset_sensor(&a.data)?;
    for (m, flag, dir) in [
        (&base, "--finetune-from", &a.finetune_from),
        (&teacher, "--distill-from", &a.distill_from),
    ] {
        if let (Some(m), Some(dir)) = (m, dir) {
            m.check_for(&sensor.name, &sensor.content_hash(), &manifest.prior)
                .with_context(|| format!("{flag} {} for the dataset", dir.display()))?;
        }
    }
    let (train_objs, miss_t) = load_split(&a.data, "train", a.partial)?;
    let (val_objs, miss_v) = load_split(&a.data, "val", a.partial)?;
    if train_objs.is_empty() {
        bail!("{}: no built objects in the train split", a.data.display());
    }
    if miss_t + miss_v > 0 {
        eprintln!(
            "--partial: leaving out {miss_t} training and {miss_v} validation objects not built yet"
        );
    }
    eprintln!(
        "{} training and {} validation objects, {} views each, sensor {} ({} channels)",
        train_objs.len(),
        val_objs.len(),
        manifest.views_per_object,
        sensor.name,
        sensor.len()
    );
    let start = match (&base, &a.finetune_from) {
        (Some(b), Some(dir)) => Some((dir.join("weights.safetensors"), b.file.scales.clone())),
        _ => None,
    };
    let mut bar = super::TrainingBar::new(
        cfg.train.steps,
        run.resume_step(),
        cfg.train.batch,
        100,
        describe,
    );
    let (net, hist, scales) = match (&teacher, &a.distill_from) {
        (Some(t), Some(dir)) => {
            let weights = dir.join("weights.safetensors");
            if !a.out.join("targets.bin").exists() {
                eprintln!(
                    "drawing the teacher's DDIM-{} fields of every training view (once: kept in {}) …",
                    a.teacher_steps,
                    a.out.join("targets.bin").display()
                );
            }
            let pb = super::progress(0, "teacher's draws");
            let r = distill_surrogate(
                &cfg,
                &train_objs,
                &val_objs,
                &sensor,
                &Teacher {
                    net: &t.net,
                    weights: &weights,
                    sha256: &t.file.weights_sha256,
                    scales: t.file.scales.clone(),
                    sampler: Sampler::Ddim {
                        steps: a.teacher_steps,
                    },
                },
                &a.out,
                &mut bar,
                &mut |done, total| {
                    pb.set_length(total as u64);
                    pb.set_position(done as u64);
                },
            );
            pb.finish_and_clear();
            r?
        }
        _ => train_surrogate(
            &cfg,
            &train_objs,
            &val_objs,
            &sensor,
            start.as_ref().map(|(w, s)| Start {
                weights: w,
                scales: s.clone(),
            }),
            &a.out,
            &mut bar,
        )?,
    };
    bar.finish();
    let shipped = final_net(&cfg, &a.out, &net)?;
    let last_train = hist
        .train
        .iter()
        .rev()
        .take(100)
        .map(|x| x.loss)
        .sum::<f32>()
        / hist.train.len().clamp(1, 100) as f32;
    let best_val = hist
        .best
        .and_then(|(s, _)| hist.val.iter().find(|v| v.step == s).copied());
    let file = SurrogateModelFile {
        kind: KIND.into(),
        version: 1,
        net: cfg.net.clone(),
        sensor: SensorRecord {
            name: sensor.name.clone(),
            hash: sensor.content_hash(),
            channels: sensor.len(),
        },
        prior: manifest.prior,
        scales,
        trained_on: manifest.response_model.clone(),
        finetuned_from: base.as_ref().map(|b| b.file.weights_sha256.clone()),
        distilled_from: teacher.as_ref().map(|t| t.file.weights_sha256.clone()),
        sampler_steps: teacher.is_some().then_some(1),
        weights_sha256: String::new(),
        training: super::provenance(
            vec![a.data.display().to_string()],
            (train_objs.len(), val_objs.len()),
            hist.step,
            cfg.train.seed,
            (last_train, hist.best.map_or(f32::NAN, |b| b.1)),
            t0,
        ),
    };
    Surrogate::save(&shipped, file, &sensor, &a.out)?;
    super::save_loss_curve(
        &a.out.join("loss.png"),
        &format!("surrogate: {}", cfg.net.objective(teacher.is_some())),
        super::curve("train", &hist.train, |x| (x.step, x.loss)),
        super::curve("val", &hist.val, |x| (x.step, x.loss)),
    )?;
    let s = Summary {
        out: a.out.clone(),
        steps: hist.step,
        best_step: hist.best.map(|b| b.0),
        best_val_loss: hist.best.map(|b| b.1),
        best_val_rmse: best_val.map(|v| v.rmse),
        best_val_pearson: best_val.map(|v| v.pearson),
        train_objects: train_objs.len(),
        val_objects: val_objs.len(),
        left_out: miss_t + miss_v,
        seconds: t0.elapsed().as_secs_f64(),
    };
    if a.json {
        return super::print_json(&s);
    }
    println!(
        "trained the surrogate for {} steps in {:.0} s (best val {:.4} at step {}: samples RMSE {:.4}, Pearson {:.3}); wrote {}",
        s.steps,
        s.seconds,
        s.best_val_loss.unwrap_or(f32::NAN),
        s.best_step.unwrap_or(0),
        s.best_val_rmse.unwrap_or(f32::NAN),
        s.best_val_pearson.unwrap_or(f32::NAN),
        a.out.display()
    );
    Ok(())
}

/// How a surrogate draws fields: its folder and sampler (`simulate` and
/// `dataset build` with `--response surrogate`).
#[derive(clap::Args)]
pub struct DrawArgs {
    /// The surrogate model folder (with --response surrogate; default: the
    /// bundled `models/surrogate-distilled`, the one-step student of the
    /// pre-trained `models/surrogate`).
    #[arg(long, value_name = "DIR")]
    pub surrogate: Option<PathBuf>,
    /// The surrogate's sampler: `ddim` (deterministic) or `ancestral`.
    #[arg(long, default_value = "ddim", value_parser = ["ddim", "ancestral"])]
    pub sampler: String,
    /// The sampler's steps (default: the model's own, 1 for a distilled one,
    /// else 20).
    #[arg(long)]
    pub sampler_steps: Option<usize>,
    /// Draws averaged per view (1: one sample of p(C | g)).
    #[arg(long, default_value_t = 1)]
    pub samples: usize,
}

/// A surrogate ready to draw: the model, its folder and its sampler.
pub struct Loaded {
    /// The model.
    pub surrogate: proximity3d_model::surrogate::Surrogate,
    /// Its folder.
    pub dir: PathBuf,
    /// The sampler of `--sampler` and `--sampler-steps`.
    pub sampler: proximity3d_model::surrogate::Sampler,
}

impl DrawArgs {
    /// The surrogate of `--surrogate` (or the bundled one) with its sampler,
    /// checked against the sensor and the prior settings its condition g is
    /// computed with.
    pub fn load(
        &self,
        sensor: &proximity3d_sensor::SensingManifold,
        prior: &proximity3d_sim::GeometricPriorConfig,
    ) -> Result<Loaded> {
        use proximity3d_model::surrogate::{Sampler, Surrogate};
        anyhow::ensure!(
            self.sampler_steps != Some(0) && self.samples > 0,
            "--sampler-steps and --samples must be at least 1"
        );
        let dir = match &self.surrogate {
            Some(d) => d.clone(),
            None => super::bundled_model("surrogate-distilled")?,
        };
        let surrogate =
            Surrogate::load(&dir).with_context(|| format!("--surrogate {}", dir.display()))?;
        surrogate
            .check_for(&sensor.name, &sensor.content_hash(), prior)
            .with_context(|| {
                format!(
                    "--surrogate {} (--k and --d-max set the prior fields)",
                    dir.display()
                )
            })?;
        let sampler = Sampler::parse(&self.sampler, steps_for(self.sampler_steps, &surrogate))
            .with_context(|| format!("--sampler {}", self.sampler))?;
        Ok(Loaded {
            surrogate,
            dir,
            sampler,
        })
    }
}

impl Loaded {
    /// How the fields are drawn, as files record it.
    pub fn describe(&self, samples: usize) -> String {
        let n = self.sampler.steps();
        let plural = if n == 1 { "" } else { "s" };
        format!(
            "{} {n} step{plural}, mean of {samples}",
            self.sampler.name()
        )
    }
}

/// The sampler steps asked for, else the model's own (20 for files that name none).
pub fn steps_for(asked: Option<usize>, model: &proximity3d_model::surrogate::Surrogate) -> usize {
    asked.or(model.file.sampler_steps).unwrap_or(20)
}
