//! `train surrogate`: the surrogate forward model (docs/surrogate.md).

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use proximity3d_model::recon::model::SensorRecord;
use proximity3d_model::surrogate::data::load_split;
use proximity3d_model::surrogate::model::KIND;
use proximity3d_model::surrogate::trainer::{final_net, Start, SurrogateHistory};
use proximity3d_model::surrogate::{
    train_surrogate, Surrogate, SurrogateModelFile, TrainSurrogateConfig,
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
    #[arg(long)]
    finetune_from: Option<PathBuf>,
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
    let base = a
        .finetune_from
        .as_ref()
        .map(|d| Surrogate::load(d).with_context(|| format!("--finetune-from {}", d.display())))
        .transpose()?;
    let preset = if base.is_some() {
        TrainSurrogateConfig::finetune()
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
    if let Some(s) = a.steps {
        cfg.train.steps = s;
    }
    if let Some(s) = a.seed {
        cfg.train.seed = s;
    }
    let run = RunFolder::open(&a.out, &cfg)?;
    let (manifest, sensor) = proximity3d_model::recon::trainer::dataset_sensor(&a.data)?;
    if let Some(b) = &base {
        if b.sensor.content_hash() != sensor.content_hash() {
            bail!(
                "--finetune-from {}: trained for sensor {}, the dataset's is {}",
                a.finetune_from
                    .as_ref()
                    .map_or(String::new(), |p| p.display().to_string()),
                b.sensor.name,
                sensor.name
            );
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
    let (net, hist, scales) = train_surrogate(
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
    )?;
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
        "surrogate: noise prediction ‖ε − ε̂‖²",
        (
            "train",
            hist.train
                .iter()
                .map(|x| (x.step as f64, x.loss as f64))
                .collect(),
        ),
        (
            "val",
            hist.val
                .iter()
                .map(|x| (x.step as f64, x.loss as f64))
                .collect(),
        ),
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
    /// bundled `models/surrogate`).
    #[arg(long, value_name = "DIR")]
    pub surrogate: Option<PathBuf>,
    /// The surrogate's sampler: `ddim` (deterministic) or `ancestral`.
    #[arg(long, default_value = "ddim", value_parser = ["ddim", "ancestral"])]
    pub sampler: String,
    /// The sampler's steps.
    #[arg(long, default_value_t = 20)]
    pub sampler_steps: usize,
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
            self.sampler_steps > 0 && self.samples > 0,
            "--sampler-steps and --samples must be at least 1"
        );
        let dir = match &self.surrogate {
            Some(d) => d.clone(),
            None => super::bundled_model("surrogate")?,
        };
        let surrogate =
            Surrogate::load(&dir).with_context(|| format!("--surrogate {}", dir.display()))?;
        anyhow::ensure!(
            surrogate.sensor.content_hash() == sensor.content_hash(),
            "--surrogate {}: trained for sensor {}, not {}",
            dir.display(),
            surrogate.sensor.name,
            sensor.name
        );
        let want = surrogate.file.prior;
        anyhow::ensure!(
            want == *prior,
            "--surrogate {}: conditioned on prior fields with K = {}, d_max = {} m, direction seed {}; these are K = {}, d_max = {} m, direction seed {} (set --k and --d-max to match)",
            dir.display(),
            want.k,
            want.d_max,
            want.direction_seed,
            prior.k,
            prior.d_max,
            prior.direction_seed
        );
        let sampler = Sampler::parse(&self.sampler, self.sampler_steps)
            .with_context(|| format!("--sampler {}", self.sampler))?;
        Ok(Loaded {
            surrogate,
            dir,
            sampler,
        })
    }

    /// How the fields are drawn, as files record it.
    pub fn describe(&self) -> String {
        format!(
            "{} {} steps, mean of {}",
            self.sampler, self.sampler_steps, self.samples
        )
    }
}
