use std::path::PathBuf;

use anyhow::{Context, Result};
use proximity3d_geometry::metrics::{evaluate, sampling_floor, MetricOptions, Metrics};
use proximity3d_geometry::read_mesh;
use serde::Serialize;

/// Both meshes are normalised by the ground truth's transform (TouchSDF: its
/// longest side spans [-1, 1]), then sampled by area with the given seed.
/// CD-L2² and CD-L1 sum both directions' means; EMD is the exact optimal
/// assignment's mean matched distance; the surface error, F-score and Hausdorff
/// distance are measured to the triangles. See docs/metrics.md.
#[derive(clap::Args)]
pub struct Args {
    /// The predicted (reconstructed) mesh.
    #[arg(long)]
    pred: PathBuf,
    /// The ground-truth mesh.
    #[arg(long)]
    gt: PathBuf,
    /// Points sampled on each surface.
    #[arg(long, default_value_t = 4096)]
    points: usize,
    /// Points per cloud for the exact EMD: the first of the sampled points, so at
    /// most --points, and at most 16,384 (its cost matrix grows as the square).
    #[arg(long, default_value_t = 2048)]
    emd_points: usize,
    /// Seed of the surface sampling.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// F-score threshold as a fraction of the ground truth's longest side.
    #[arg(long, default_value_t = 0.01)]
    fscore_fraction: f64,
    /// Also compute the sampling floor: the ground truth against an independent
    /// resampling of itself, with the same point counts.
    #[arg(long)]
    floor: bool,
    /// Print one JSON object on stdout.
    #[arg(long)]
    json: bool,
}

#[derive(Serialize)]
struct Output {
    #[serde(flatten)]
    metrics: Metrics,
    pred: PathBuf,
    gt: PathBuf,
    seed: u64,
    normalization: &'static str,
    #[serde(skip_serializing_if = "Option::is_none")]
    floor: Option<Metrics>,
}

pub fn run(a: Args) -> Result<()> {
    let pred = read_mesh(&a.pred).context("reading the predicted mesh")?;
    let gt = read_mesh(&a.gt).context("reading the ground-truth mesh")?;
    let opts = MetricOptions {
        points: a.points,
        emd_points: a.emd_points,
        seed: a.seed,
        fscore_fraction: a.fscore_fraction,
    };
    let m = evaluate(&pred, &gt, &opts)
        .with_context(|| format!("comparing {} with {}", a.pred.display(), a.gt.display()))?;
    let floor = if a.floor {
        Some(sampling_floor(&gt, &opts)?)
    } else {
        None
    };
    let out = Output {
        metrics: m,
        pred: a.pred,
        gt: a.gt,
        seed: a.seed,
        normalization: "touchsdf: ground-truth bbox centred, longest side spans [-1, 1]",
        floor,
    };
    if a.json {
        return super::print_json(&out);
    }
    println!(
        "{} vs {} ({} points, EMD on {}, seed {}; ground truth's longest side spans [-1, 1])",
        out.pred.display(),
        out.gt.display(),
        m.points,
        m.emd_points,
        out.seed
    );
    let row = |name: &str, v: f64, f: Option<f64>| match f {
        Some(f) => println!("  {name:<16} {v:>12.6}   floor {f:>10.6}"),
        None => println!("  {name:<16} {v:>12.6}"),
    };
    let fl = out.floor;
    row("CD-L2²", m.cd_l2, fl.map(|f| f.cd_l2));
    row("CD-L1", m.cd_l1, fl.map(|f| f.cd_l1));
    row("EMD", m.emd, fl.map(|f| f.emd));
    row(
        "surface error",
        m.surface_error,
        fl.map(|f| f.surface_error),
    );
    row(
        &format!("F-score@{:.3}", m.fscore_threshold),
        m.fscore,
        fl.map(|f| f.fscore),
    );
    row("Hausdorff", m.hausdorff, fl.map(|f| f.hausdorff));
    row("area error %", m.area_error, None);
    Ok(())
}
