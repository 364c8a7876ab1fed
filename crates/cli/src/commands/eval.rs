//! `eval`: the evaluation harness of docs/metrics.md on a dataset split.

use std::path::PathBuf;

use anyhow::{Context, Result};
use proximity3d_eval::{gallery, write_report, EvalSpec, Method};
use proximity3d_geometry::metrics::MetricOptions;
use proximity3d_model::recon::{Reconstructor, RefineConfig};

#[derive(clap::Args)]
pub struct Args {
    /// Reconstructors to compare (repeatable: one table row per model and V; a
    /// model is named by its aggregation, msa, gat or full). Default: the bundled
    /// model for the dataset's sensor, unless only --baseline is asked for.
    #[arg(long)]
    model: Vec<PathBuf>,
    /// Also evaluate a classical baseline: `hull` (the proximity hull).
    #[arg(long)]
    baseline: Option<String>,
    /// The dataset (`dataset build`).
    #[arg(long)]
    data: PathBuf,
    /// The split to evaluate (test, val or train).
    #[arg(long, default_value = "test")]
    split: String,
    /// View counts V, comma separated.
    #[arg(long, default_value = "8,16,32,64,96,128", value_delimiter = ',')]
    views: Vec<usize>,
    /// The report folder: report.md, table.md, results.csv, summary.json,
    /// gallery PNGs, and results/ (the cache a rerun reuses).
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    prior: super::PriorArg,
    #[command(flatten)]
    resolution: super::ResolutionArg,
    /// Lattice resolution of the proximity hull.
    #[arg(long, default_value_t = 96)]
    hull_resolution: usize,
    #[command(flatten)]
    hull: super::HullArg,
    /// Only the first N objects of the split.
    #[arg(long)]
    limit: Option<usize>,
    /// Seed of the V-subsets and of the metric sampling.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Surface points per mesh for Chamfer, F-score and surface error.
    #[arg(long, default_value_t = 4096)]
    points: usize,
    /// Points per mesh for the exact EMD (docs/metrics.md).
    #[arg(long, default_value_t = 2048)]
    emd_points: usize,
    /// Objects per gallery (spread from the best to the worst).
    #[arg(long, default_value_t = 12)]
    gallery: usize,
    /// Keep every reconstructed mesh (PLY) under results/.
    #[arg(long)]
    keep_meshes: bool,
    /// Perturb every scan as a real sensor would before any method sees it:
    /// gain ×(1 ± 0.1) per channel, N(0, 0.01²) per reading, 2 % dead
    /// channels, poses told 1° and 1 mm off (docs/metrics.md). Use its own --out.
    #[arg(long)]
    perturbed: bool,
    /// The perturbation's settings, implying --perturbed: a TOML file with any
    /// of gain, noise, dead (a share of the channels), rotation (rad) and
    /// translation (m), the rest at --perturbed's values; 0 turns one off.
    #[arg(long, value_name = "FILE")]
    perturb_config: Option<PathBuf>,
    /// Map every scan's fields into the prior's units before any method sees
    /// them, for fields the network was not trained on (physics, a sensor): a
    /// per-channel linear fit g ≈ a·C + b over this dataset's `train` split,
    /// whose scans keep g beside C (`--response physics`, or `dataset import`).
    /// It must use the evaluated dataset's sensor.
    #[arg(long, value_name = "DATASET")]
    calibrate_on: Option<PathBuf>,
    /// Refinement steps (docs/recon.md, "Refinement"): each model is evaluated
    /// refined too, as a row of its own (`msa+refine`); 0 for the network alone.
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

pub fn run(a: Args) -> Result<()> {
    let hull = a.hull.options(a.hull_resolution)?;
    let prior = a.prior.load()?;
    let mut methods = Vec::new();
    let mut paths = a.model.clone();
    if paths.is_empty() && a.baseline.is_none() {
        let m = proximity3d_sim::dataset::DatasetManifest::read(&a.data)?;
        let sensor = m.load_sensor(&a.data)?;
        paths.push(super::bundled_model(&format!("recon-{}", sensor.name))?);
    }
    for p in &paths {
        let model = Reconstructor::load(p)
            .with_context(|| format!("loading the model in {}", p.display()))?;
        let base = model.file.net.aggregation.name().to_string();
        let mut name = base.clone();
        let mut k = 2;
        while methods.iter().any(|m: &Method| m.name() == name) {
            name = format!("{base}-{k}");
            k += 1;
        }
        let model = std::sync::Arc::new(model);
        if a.refine > 0 {
            methods.push(Method::Model {
                name: format!("{name}+refine"),
                model: model.clone(),
                refine: Some(RefineConfig {
                    steps: a.refine,
                    ..super::refine_config(a.refine_config.as_deref())?
                }),
            });
        }
        methods.push(Method::Model {
            name,
            model,
            refine: None,
        });
    }
    if let Some(b) = &a.baseline {
        anyhow::ensure!(b == "hull", "--baseline {b}: the only baseline is `hull`");
        methods.push(Method::Hull);
    }
    let calibration = match &a.calibrate_on {
        Some(d) => Some(super::calibration(d, &a.data, "evaluated")?),
        None => None,
    };
    let spec = EvalSpec {
        calibration,
        perturb: match (&a.perturb_config, a.perturbed) {
            (Some(f), _) => Some(super::settings_file(Some(f), "a perturbation")?),
            (None, true) => Some(proximity3d_sim::perturb::Perturbation::default()),
            (None, false) => None,
        },
        data: a.data.clone(),
        split: a.split.clone(),
        views: a.views.clone(),
        resolution: a.resolution.voxels,
        hull,
        limit: a.limit,
        seed: a.seed,
        metrics: MetricOptions {
            points: a.points,
            emd_points: a.emd_points,
            seed: a.seed,
            ..Default::default()
        },
        keep_meshes: a.keep_meshes,
    };
    let total = proximity3d_sim::dataset::DatasetManifest::read(&a.data)?
        .split(&a.split)
        .len()
        .min(a.limit.unwrap_or(usize::MAX))
        * a.views.len()
        * methods.len();
    let pb = super::progress(total as u64, "eval");
    let reused = std::sync::atomic::AtomicUsize::new(0);
    let report = proximity3d_eval::run(&spec, &methods, &prior, &a.out, &|r, cached| {
        if cached {
            reused.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        }
        pb.set_message(format!("{} V={}", r.method, r.views));
        pb.inc(1);
    })?;
    pb.finish_and_clear();
    // Galleries: each method at V = 64 (or the V closest to it).
    let v = *a
        .views
        .iter()
        .min_by_key(|v| (**v as i64 - 64).abs())
        .unwrap_or(&64);
    let mut galleries = Vec::new();
    for m in &methods {
        let name = format!("gallery_{}_v{v}.png", m.name());
        gallery(
            &report,
            &spec,
            &methods,
            &prior,
            m.name(),
            v,
            a.gallery,
            &a.out.join(&name),
        )?;
        if a.out.join(&name).exists() {
            galleries.push(name);
        }
    }
    write_report(&report, &spec, &galleries, &a.out)?;
    let reused = reused.into_inner();
    if a.json {
        return super::print_json(&serde_json::json!({
            "out": a.out,
            "split": report.split,
            "objects": report.objects.len(),
            "rows": report.rows,
            "floor": report.floor,
            "by_source": report.by_source,
            "reused": reused,
            "computed": report.results.len() - reused,
        }));
    }
    print!("{}", proximity3d_eval::table_markdown(&report));
    print!("{}", proximity3d_eval::sweep_markdown(&report));
    println!(
        "{} objects of the {} split; {} results computed, {} reused; wrote {}/report.md",
        report.objects.len(),
        report.split,
        report.results.len() - reused,
        reused,
        a.out.display()
    );
    Ok(())
}
