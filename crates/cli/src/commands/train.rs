use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use proximity3d_model::prior::trainer::{
    load_sources, procedural_sources, sample_sets, thin_wall_sources, train_prior, History,
    TrainPriorConfig,
};
use proximity3d_model::prior::{Prior, PriorModelFile};
use proximity3d_model::train::RunFolder;
use serde::Serialize;

#[derive(clap::Subcommand)]
pub enum TrainCommand {
    /// Train the shape prior (encoder and decoder of the 8³ structured latent).
    ///
    /// Data: datasets (their train split; val split for validation), mesh files or
    /// folders (randomly rotated and sized), and procedural shapes. Settings come
    /// from --config (TOML, the fields of `config.toml` in a run folder; missing
    /// ones take their defaults) and the flags. A run killed at any point resumes
    /// exactly from its last checkpoint when the same command is run again.
    Prior(PriorArgs),
    /// Train the reconstructor (docs/recon.md) on a dataset against a frozen prior.
    ///
    /// Each step draws objects, a random V-subset of their views and field noise
    /// from (seed, step); a run killed at any point resumes exactly when the same
    /// command is run again. `best/` keeps the weights with the lowest validation
    /// loss, and the model folder is written from them at the end.
    Recon(super::recon::ReconArgs),
    /// Train the surrogate forward model p(C | g) (docs/surrogate.md) on a
    /// physics dataset, or fine-tune one (--finetune-from) on measured fields.
    ///
    /// A diffusion transformer over the channels, conditioned on the geometric
    /// prior's field at the same pose. Each step draws (object, view) pairs, a
    /// diffusion step and noise from (seed, step); a run killed at any point
    /// resumes exactly when the same command is run again. Validation scores
    /// DDIM samples of fixed validation views against their true fields.
    Surrogate(super::surrogate::SurrogateArgs),
    /// Average the weights of reconstructors trained from one start (a model
    /// soup; docs/recon.md, "A weight-space average").
    ///
    /// θ = Σ w_i θ_i over the --model folders, the weights normalised to sum to 1.
    /// They must share the network's settings, grid, sensor, prior and field
    /// units: a fine-tune (`train recon --init-from`) and its start, say. Each
    /// member's output head is first rewritten into the first model's feature
    /// scale, so its raw predictions are unchanged; the result keeps the first
    /// model's model.toml and lists the members in `averaged_from`.
    Average(AverageArgs),
}

#[derive(clap::Args)]
pub struct AverageArgs {
    /// A reconstructor's folder; give two or more. The first one's scales and
    /// training record are kept.
    #[arg(long = "model", value_name = "DIR", required = true, num_args = 1)]
    models: Vec<PathBuf>,
    /// The members' weights, comma-separated, in --model order (default: equal).
    #[arg(long, value_delimiter = ',', value_name = "W,W,…")]
    weights: Vec<f64>,
    /// The model folder to write (model.toml, weights.safetensors, sensor.json).
    #[arg(long)]
    out: PathBuf,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
pub struct PriorArgs {
    /// Datasets, mesh files or folders of meshes.
    #[arg(long, required = true)]
    data: Vec<PathBuf>,
    /// Validation data (default: the val split of the datasets given).
    #[arg(long)]
    val: Vec<PathBuf>,
    /// The run folder: config.toml, checkpoint/, model.toml, weights.safetensors, loss.png.
    #[arg(long)]
    out: PathBuf,
    /// A TOML config file.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Override the number of steps.
    #[arg(long)]
    steps: Option<usize>,
    /// Override the number of procedural training shapes.
    #[arg(long)]
    procedural: Option<usize>,
    /// The seed of the initialisation and of every draw (over the config's).
    #[arg(long)]
    seed: Option<u64>,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
}

/// The prior's losses for the training bar.
fn describe(h: &History) -> Option<(usize, usize, String)> {
    let r = h.train.last()?;
    let val = h
        .val
        .last()
        .map_or(String::new(), |v| format!(" val {:.4}", v.1));
    Some((
        h.step,
        h.step,
        format!(
            "loss {:.4} (sdf {:.4}, kl {:.3}) lr {:.1e}{val}",
            r.total, r.sdf, r.kl, r.lr
        ),
    ))
}

#[derive(Serialize)]
struct Summary {
    out: PathBuf,
    steps: usize,
    train_objects: usize,
    val_objects: usize,
    final_train_loss: f32,
    final_val_loss: f32,
    seconds: f64,
}

pub fn run(c: TrainCommand) -> Result<()> {
    match c {
        TrainCommand::Prior(a) => prior(a),
        TrainCommand::Recon(a) => super::recon::train(a),
        TrainCommand::Surrogate(a) => super::surrogate::train(a),
        TrainCommand::Average(a) => average(a),
    }
}

fn average(a: AverageArgs) -> Result<()> {
    let weights = if a.weights.is_empty() {
        vec![1.0; a.models.len()]
    } else {
        a.weights.clone()
    };
    if weights.len() != a.models.len() {
        anyhow::bail!(
            "--weights has {} values for {} --model folders",
            weights.len(),
            a.models.len()
        );
    }
    let members: Vec<(PathBuf, f64)> = a.models.iter().cloned().zip(weights).collect();
    let r = proximity3d_model::recon::average(&members, &a.out)
        .with_context(|| format!("averaging into {}", a.out.display()))?;
    if a.json {
        return super::print_json(&r);
    }
    let list: Vec<String> = r
        .members
        .iter()
        .map(|m| format!("{:.3} × {}…", m.weight, &m.weights_sha256[..12]))
        .collect();
    println!(
        "averaged {} into {} (weights {}…; inputs standardised as the first model's, the others' differ by up to {:.3} σ)",
        list.join(" + "),
        r.out.display(),
        &r.weights_sha256[..12],
        r.input_scale_shift
    );
    Ok(())
}

fn prior(a: PriorArgs) -> Result<()> {
    let t0 = Instant::now();
    let mut cfg: TrainPriorConfig = match &a.config {
        Some(p) => toml::from_str(
            &std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?,
        )
        .with_context(|| format!("parsing {}", p.display()))?,
        None => TrainPriorConfig::default(),
    };
    if let Some(s) = a.steps {
        cfg.train.steps = s;
    }
    if let Some(p) = a.procedural {
        cfg.train.procedural = p;
    }
    if let Some(s) = a.seed {
        cfg.train.seed = s;
    }
    let run = RunFolder::open(&a.out, &cfg)?;
    eprintln!("preparing samples …");
    let t = cfg.train;
    let mut train_src = load_sources(&a.data, "train")?;
    train_src.extend(procedural_sources(
        0,
        t.procedural,
        t.seed,
        t.procedural_resolution,
    ));
    train_src.extend(thin_wall_sources(t.thin_walls, t.seed, t.thin_wall));
    let val_paths: Vec<PathBuf> = if a.val.is_empty() {
        a.data
            .iter()
            .filter(|p| p.join("dataset.toml").exists())
            .cloned()
            .collect()
    } else {
        a.val.clone()
    };
    let mut val_src = load_sources(&val_paths, "val")?;
    if a.val.is_empty() {
        val_src.retain(|s| s.fixed); // from datasets only
    }
    val_src.extend(procedural_sources(
        t.procedural,
        t.procedural_val,
        t.seed,
        t.procedural_resolution,
    ));
    let train_sets = sample_sets(&train_src, &cfg, t.variants)?;
    let val_sets = sample_sets(&val_src, &cfg, 1)?;
    eprintln!(
        "{} training sample sets from {} objects, {} for validation",
        train_sets.len(),
        train_src.len(),
        val_sets.len()
    );
    // A decoder fine-tune keeps the latent space of the prior it starts from.
    let latent_space = match &cfg.finetune {
        Some(f) if f.freeze_encoder => Some(
            Prior::load(&f.from)
                .with_context(|| format!("the prior to fine-tune, {}", f.from.display()))?
                .latent_space()
                .to_string(),
        ),
        _ => None,
    };
    let mut bar = super::TrainingBar::new(t.steps, run.resume_step(), t.batch, 100, describe);
    let (model, hist) = train_prior(&cfg, &train_sets, &val_sets, &a.out, &mut bar)?;
    bar.finish();
    let last_train = hist.train.iter().rev().take(50).map(|x| x.sdf).sum::<f32>()
        / hist.train.len().clamp(1, 50) as f32;
    let last_val = hist.val.last().map_or(f32::NAN, |v| v.1);
    let file = PriorModelFile::new(
        &cfg,
        latent_space,
        super::provenance(
            a.data.iter().map(|p| p.display().to_string()).collect(),
            (train_src.len(), val_src.len()),
            hist.step,
            t.seed,
            (last_train, last_val),
            t0,
        ),
    );
    Prior::save(&model, file, &a.out)?;
    super::save_loss_curve(
        &a.out.join("loss.png"),
        "shape prior: weighted L1 of the truncated SDF",
        super::curve("train (sdf, /tau)", &hist.train, |x| (x.step, x.sdf)),
        super::curve("val (sdf, /tau)", &hist.val, |x| (x.0, x.1)),
    )?;
    let s = Summary {
        out: a.out.clone(),
        steps: hist.step,
        train_objects: train_src.len(),
        val_objects: val_src.len(),
        final_train_loss: last_train,
        final_val_loss: last_val,
        seconds: t0.elapsed().as_secs_f64(),
    };
    if a.json {
        return super::print_json(&s);
    }
    println!(
        "trained the prior for {} steps in {:.0} s: train {:.4}, val {:.4}; wrote {}",
        s.steps,
        s.seconds,
        s.final_train_loss,
        s.final_val_loss,
        a.out.display()
    );
    Ok(())
}
