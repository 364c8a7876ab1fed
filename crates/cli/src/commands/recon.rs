//! `train recon` and `reconstruct`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use proximity3d_geometry::TriMesh;
use proximity3d_model::prior::Prior;
use proximity3d_model::recon::model::ReconModelFile;
use proximity3d_model::recon::trainer::{
    dataset_sensor, final_net, frozen_prior, load_objects, snapshot_net, train_recon, CalibrateOn,
    InitFrom, ReconHistory, TrainReconConfig,
};
use proximity3d_model::recon::{Reconstructor, RefineConfig, RefineReport};
use proximity3d_model::train::RunFolder;
use proximity3d_sim::scan_set::ScanSet;
use serde::Serialize;

#[derive(clap::Args)]
pub struct ReconArgs {
    /// A dataset (`dataset build`): its train split trains, its val split validates.
    #[arg(long)]
    data: PathBuf,
    #[command(flatten)]
    prior: super::PriorArg,
    /// `cpu` (small, for two CPU cores), `paper` (d = 384), `reference` (the
    /// reference code's recipe at the cpu width; docs/recon.md) or a TOML file
    /// with any of the fields of a run's config.toml (the rest keep the cpu
    /// preset's values; an unknown field is an error).
    #[arg(long, default_value = "cpu")]
    config: String,
    /// Override the local aggregation: msa, gat or full.
    #[arg(long)]
    aggregation: Option<String>,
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
    /// Do not train: write the run's best weights so far (its `best/`, or the
    /// checkpoint's without validation) as a model folder in DIR, for `eval`,
    /// `reconstruct` or bundling a run that is still training or was stopped.
    /// Give the arguments the run was started with; its model.toml records
    /// that step as its steps.
    #[arg(long, value_name = "DIR")]
    export: Option<PathBuf>,
    /// Start the run from a trained reconstructor's weights (a model folder:
    /// the bundled hemisphere model, say, to train one for another sensor
    /// layout; the weights do not depend on the sensor). Its network settings
    /// replace the config's; the config's schedule, loss and noise are kept. It
    /// must predict the latents of --prior. A run that has a checkpoint goes on
    /// from that.
    #[arg(long, value_name = "DIR", conflicts_with = "aggregation")]
    init_from: Option<PathBuf>,
    /// Train on the fields mapped into the prior's units, g ≈ a·C + b per
    /// channel, fitted on this dataset's `train` split (its scans must keep g
    /// beside C: physics, bench-stand-in, surrogate or imported). The cell
    /// evidence reads fields in g's units (docs/recon.md), so train this way on
    /// fields that are not g, and evaluate with `eval --calibrate-on`. Often
    /// the training dataset itself. The run records it; resume with the same.
    #[arg(long, value_name = "DATASET")]
    calibrate_on: Option<PathBuf>,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
}

/// The reconstructor's losses for the training bar.
fn describe(h: &ReconHistory) -> Option<(usize, usize, String)> {
    let r = h.train.last()?;
    let val = h
        .val
        .last()
        .map_or(String::new(), |v| format!(" val {:.4}", v.total));
    Some((
        h.step,
        r.step + 1,
        format!(
            "loss {:.4} (iou {:.3}, feat {:.3}, cd {:.4}) V {} lr {:.1e}{val}",
            r.total, r.occupancy, r.feature, r.chamfer, r.views, r.lr
        ),
    ))
}

#[derive(Serialize)]
struct TrainSummary {
    out: PathBuf,
    steps: usize,
    best_step: Option<usize>,
    best_val_loss: Option<f32>,
    train_objects: usize,
    val_objects: usize,
    seconds: f64,
}

pub fn train(a: ReconArgs) -> Result<()> {
    let t0 = Instant::now();
    let mut cfg = match TrainReconConfig::preset(&a.config) {
        Some(c) => c,
        None => TrainReconConfig::from_toml_over(
            &TrainReconConfig::cpu(),
            &std::fs::read_to_string(&a.config)
                .with_context(|| format!("reading config {}", a.config))?,
        )
        .map_err(|e| anyhow::anyhow!("config {}: {e}", a.config))?,
    };
    if let Some(s) = a.steps {
        cfg.train.steps = s;
    }
    if let Some(s) = a.seed {
        cfg.train.seed = s;
    }
    if let Some(g) = &a.aggregation {
        cfg.net.aggregation = proximity3d_model::recon::Aggregation::parse(g)
            .with_context(|| format!("--aggregation {g}: expected msa, gat or full"))?;
    }
    if a.export.is_some() && !a.out.join("checkpoint/state.json").exists() {
        bail!("{}: no checkpoint to export from", a.out.display());
    }
    let pdir = a.prior.folder()?;
    let prior = Prior::load(&pdir)?;
    if let Some(m) = &a.init_from {
        let src = Reconstructor::load(m).with_context(|| format!("--init-from {}", m.display()))?;
        if !src.file.accepts(&prior) {
            bail!(
                "--init-from {}: it predicts the latents of another prior than {}",
                m.display(),
                pdir.display()
            );
        }
        if src.file.net != cfg.net {
            eprintln!(
                "--init-from: the network's settings are {}'s, not the config's",
                m.display()
            );
        }
        cfg.net = src.file.net.clone();
        cfg.init_from = Some(InitFrom {
            model: std::fs::canonicalize(m).with_context(|| m.display().to_string())?,
            weights_sha256: src.file.weights_sha256,
        });
    }
    let calibration = match &a.calibrate_on {
        Some(d) => {
            let c = super::calibration(d, &a.data, "training")?;
            cfg.calibrate_on = Some(CalibrateOn {
                dataset: std::fs::canonicalize(d).with_context(|| d.display().to_string())?,
                sha256: c.sha256(),
            });
            Some(c)
        }
        None => None,
    };
    let run = RunFolder::open(&a.out, &cfg)?;
    let hist: Option<ReconHistory> = a.export.is_some().then(|| run.history()).transpose()?;
    let (manifest, sensor) = dataset_sensor(&a.data)?;
    eprintln!("encoding the dataset's objects with the prior …");
    let mut train_objs = load_objects(&a.data, "train", &prior, cfg.train.surface_points)?;
    let mut val_objs = load_objects(&a.data, "val", &prior, cfg.train.surface_points)?;
    if let Some(c) = &calibration {
        for o in train_objs.iter_mut().chain(val_objs.iter_mut()) {
            o.fields = c.apply(&o.fields);
        }
    }
    if train_objs.is_empty() {
        bail!("{}: the dataset has no train split", a.data.display());
    }
    eprintln!(
        "{} training and {} validation objects, {} views each, sensor {} ({} channels)",
        train_objs.len(),
        val_objs.len(),
        manifest.views_per_object,
        sensor.name,
        sensor.len()
    );
    let model_file = |hist: &ReconHistory, steps: usize| {
        // The mean training loss over the 50 steps up to `steps`.
        let upto: Vec<f32> = hist
            .train
            .iter()
            .filter(|x| x.step < steps)
            .map(|x| x.total)
            .collect();
        let last = upto.iter().rev().take(50).sum::<f32>() / upto.len().clamp(1, 50) as f32;
        let mut file = ReconModelFile::new(
            &cfg,
            &sensor,
            &prior,
            proximity3d_model::recon::FeatureScale::of(&train_objs),
            cfg.net
                .standardise_inputs
                .then(|| proximity3d_model::recon::InputScale::of(&train_objs)),
            super::provenance(
                vec![a.data.display().to_string()],
                (train_objs.len(), val_objs.len()),
                steps,
                cfg.train.seed,
                (last, hist.best.map_or(f32::NAN, |b| b.1)),
                t0,
            ),
        );
        // The run's own training time, over all its sessions (0: not recorded).
        file.training.seconds = hist.seconds;
        file
    };
    if let (Some(dir), Some(hist)) = (&a.export, &hist) {
        let (net, step, val) = snapshot_net(&cfg, &a.out, hist)?;
        Reconstructor::save(&net, model_file(hist, step), &sensor, dir)?;
        if a.json {
            return super::print_json(&serde_json::json!({
                "out": dir, "run": a.out, "step": step, "of": cfg.train.steps, "best_val_loss": val,
            }));
        }
        println!(
            "exported step {step} of {} ({}) from {} to {}",
            cfg.train.steps,
            val.map_or("the last step; no validation yet".into(), |v| format!(
                "best val {v:.4}"
            )),
            a.out.display(),
            dir.display()
        );
        return Ok(());
    }
    let frozen = frozen_prior(&pdir, &prior)?;
    let mut bar = super::TrainingBar::new(
        cfg.train.steps,
        run.resume_step(),
        cfg.train.batch,
        50,
        describe,
    );
    let grid = prior.file.grid;
    let (net, hist) = train_recon(
        &cfg,
        &train_objs,
        &val_objs,
        &sensor,
        &frozen,
        &grid,
        &a.out,
        &mut bar,
    )?;
    bar.finish();
    // The model folder holds the best weights (the last ones without validation).
    let final_net = final_net(&cfg, &a.out, &net)?;
    Reconstructor::save(&final_net, model_file(&hist, hist.step), &sensor, &a.out)?;
    super::save_loss_curve(
        &a.out.join("loss.png"),
        &format!("reconstructor: {}", cfg.train.weights.describe()),
        super::curve("train (total)", &hist.train, |x| (x.step, x.total)),
        super::curve("val (total)", &hist.val, |x| (x.step, x.total)),
    )?;
    let s = TrainSummary {
        out: a.out.clone(),
        steps: hist.step,
        best_step: hist.best.map(|b| b.0),
        best_val_loss: hist.best.map(|b| b.1),
        train_objects: train_objs.len(),
        val_objects: val_objs.len(),
        seconds: t0.elapsed().as_secs_f64(),
    };
    if a.json {
        return super::print_json(&s);
    }
    println!(
        "trained the reconstructor for {} steps in {:.0} s (best val {:.4} at step {}); wrote {}",
        s.steps,
        s.seconds,
        s.best_val_loss.unwrap_or(f32::NAN),
        s.best_step.unwrap_or(0),
        a.out.display()
    );
    Ok(())
}

#[derive(clap::Args)]
pub struct ReconstructArgs {
    /// Scans: safetensors from `simulate`, or JSON (fields, or raw capacitance
    /// with a baseline).
    #[arg(long)]
    scans: PathBuf,
    /// A reconstructor; default: the bundled one for the scans' sensor.
    #[arg(long)]
    model: Option<PathBuf>,
    #[command(flatten)]
    prior: super::PriorArg,
    /// Use the first V views (default: all).
    #[arg(long)]
    views: Option<usize>,
    /// Output mesh (.ply, .obj or .glb), in the scans' object frame (metres).
    #[arg(long)]
    out: PathBuf,
    /// A picture of the reconstruction.
    #[arg(long)]
    png: Option<PathBuf>,
    /// Voxels per workspace side of the extraction (128, or 64 for speed).
    #[command(flatten)]
    resolution: super::ResolutionArg,
    /// Instead of a network: `hull`, the proximity hull (free-space carving: a zero
    /// response frees the half-ball of radius d_max over its site, the sensor body
    /// is free; what stays is meshed). Needs the sensor (`--sensor`, default:
    /// the scans' sensor name).
    #[arg(long)]
    baseline: Option<String>,
    /// The sensor for `--baseline` (a preset or a manifold file).
    #[arg(long)]
    sensor: Option<String>,
    #[command(flatten)]
    hull: super::HullArg,
    /// Refinement steps: the network's latent is fitted further until the
    /// decoded shape explains the measured fields (docs/recon.md,
    /// "Refinement"); 0 gives the network alone.
    #[arg(long, default_value_t = RefineConfig::default().steps)]
    refine: usize,
    /// The refinement's other settings: a TOML file with any fields of
    /// `RefineConfig` (lr, rays, ray_seed, ray_resample, lattice, band, anchor, hinge, huber, pull,
    /// gains, gain_prior, pose_rotation, pose_translation, pose_prior, grow;
    /// docs/recon.md), the rest at their defaults.
    #[arg(long, value_name = "FILE")]
    refine_config: Option<PathBuf>,
    /// Print the result as one JSON object on stdout.
    #[arg(long)]
    json: bool,
}

#[derive(Serialize)]
struct ReconstructSummary {
    out: PathBuf,
    /// The reconstructor's folder (absent for the hull).
    #[serde(skip_serializing_if = "Option::is_none")]
    model: Option<PathBuf>,
    views: usize,
    active_cells: usize,
    /// What the refinement did (absent for the hull and for --refine 0).
    #[serde(skip_serializing_if = "Option::is_none")]
    refine: Option<RefineReport>,
    vertices: usize,
    faces: usize,
    watertight: bool,
    seconds: f64,
}

pub fn reconstruct(a: ReconstructArgs) -> Result<()> {
    let t0 = Instant::now();
    super::check_output("--out", &a.out, super::Output::Mesh)?;
    if let Some(p) = &a.png {
        super::check_output("--png", p, super::Output::Png)?;
    }
    let scans = ScanSet::read(&a.scans)?;
    for w in scans.field_warnings() {
        eprintln!("warning: {}: {w}", a.scans.display());
    }
    if let Some(b) = &a.baseline {
        anyhow::ensure!(b == "hull", "--baseline {b}: the only baseline is `hull`");
        return hull(&a, &scans, t0);
    }
    let mdir = match &a.model {
        Some(p) => p.clone(),
        None => {
            let sensor = super::recorded_sensor(&scans.sensor_name, &scans.sensor_hash)
                .with_context(|| a.scans.display().to_string())?;
            super::bundled_model(&format!("recon-{}", sensor.name)).with_context(|| {
                format!(
                    "the scans come from sensor '{}', and no bundled model is made for it",
                    sensor.name
                )
            })?
        }
    };
    let model = Reconstructor::load(&mdir)?;
    let prior = a.prior.load()?;
    let v = view_count(&a, &scans)?;
    if let Some(w) = model.views_warning(v) {
        eprintln!("warning: {w}");
    }
    let views: Vec<usize> = (0..v).collect();
    let cfg = RefineConfig {
        steps: a.refine,
        ..super::refine_config(a.refine_config.as_deref())?
    };
    let pb = super::progress(a.refine as u64, "refining");
    let (mesh, p, report) = model
        .reconstruct_refined(
            &scans,
            &views,
            &prior,
            a.resolution.voxels,
            &cfg,
            &mut |step, misfit| {
                pb.set_position(step as u64 + 1);
                pb.set_message(format!("misfit {misfit:.2e}"));
            },
        )
        .with_context(|| format!("{} with the model in {}", a.scans.display(), mdir.display()))?;
    pb.finish_and_clear();
    if mesh.faces.is_empty() {
        bail!(
            "the model found no occupied cell in {} ({} views): nothing to mesh",
            a.scans.display(),
            v
        );
    }
    let made = Made {
        model: Some(&mdir),
        views: v,
        active_cells: p.latent.cells.len(),
        refine: (a.refine > 0).then_some(report),
        title: format!("reconstruction from {v} views"),
    };
    finish(&a, &mesh, made, t0)
}

/// `--views`, checked against the scans.
fn view_count(a: &ReconstructArgs, scans: &ScanSet) -> Result<usize> {
    let v = a.views.unwrap_or(scans.fields.len());
    if v == 0 || v > scans.fields.len() {
        bail!(
            "--views {v}: {} holds {} views",
            a.scans.display(),
            scans.fields.len()
        );
    }
    Ok(v)
}

/// Writes the mesh and the picture, prints the summary.
/// How a reconstruction was made, for its summary.
struct Made<'a> {
    /// The reconstructor (None for the hull).
    model: Option<&'a Path>,
    views: usize,
    active_cells: usize,
    refine: Option<RefineReport>,
    title: String,
}

fn finish(a: &ReconstructArgs, mesh: &TriMesh, made: Made, t0: Instant) -> Result<()> {
    let title = made.title.as_str();
    proximity3d_geometry::write_mesh(&a.out, mesh)?;
    if let Some(png) = &a.png {
        proximity3d_render::figures::mesh(mesh, [0.35, 0.55, 0.85], title, 800, 800)
            .save_png(png)?;
    }
    let r = mesh.report();
    let s = ReconstructSummary {
        out: a.out.clone(),
        model: made.model.map(Path::to_path_buf),
        views: made.views,
        active_cells: made.active_cells,
        refine: made.refine,
        vertices: r.vertices,
        faces: r.faces,
        watertight: r.watertight,
        seconds: t0.elapsed().as_secs_f64(),
    };
    if a.json {
        return super::print_json(&s);
    }
    if let Some(r) = &s.refine {
        println!(
            "refined for {} steps: field misfit {:.3e} → {:.3e} (decode {:.2} s, rays {:.2} s, backward {:.2} s)",
            r.steps, r.misfit[0], r.misfit[1], r.decode_s, r.rays_s, r.backward_s
        );
    }
    println!(
        "{}: {} ({} faces, watertight {}) in {:.2} s",
        title,
        a.out.display(),
        s.faces,
        s.watertight,
        s.seconds
    );
    Ok(())
}

fn hull(a: &ReconstructArgs, scans: &ScanSet, t0: Instant) -> Result<()> {
    use proximity3d_sim::hull::hull_of_scans;
    let sensor = match &a.sensor {
        Some(s) => super::load_sensor(s)?,
        None => super::recorded_sensor(&scans.sensor_name, &scans.sensor_hash)
            .with_context(|| a.scans.display().to_string())?,
    };
    scans
        .check_sensor(&sensor)
        .with_context(|| a.scans.display().to_string())?;
    let v = view_count(a, scans)?;
    let opts = a.hull.options(a.resolution.voxels)?;
    if scans.prior_config().ok().flatten().is_none() {
        eprintln!(
            "warning: {} records no sensing range (d_max); carving with {} mm",
            a.scans.display(),
            opts.d_max * 1e3
        );
    }
    let all: Vec<usize> = (0..v).collect();
    let mesh = hull_of_scans(&sensor, scans, &all, &opts)
        .map_err(|e| anyhow::anyhow!("{}: {e}", a.scans.display()))?;
    if mesh.faces.is_empty() {
        bail!("the views carved the whole workspace: nothing is left to mesh");
    }
    let made = Made {
        model: None,
        views: v,
        active_cells: 0,
        refine: None,
        title: format!("proximity hull of {v} views"),
    };
    finish(a, &mesh, made, t0)
}
