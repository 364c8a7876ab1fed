use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use proximity3d_eval::field_eval::{first_pose_mismatch, scores, Calibration, FieldScores};
use proximity3d_model::surrogate::data::{load_split, SurrogateObject};
use proximity3d_model::surrogate::{Sampler, Surrogate};
use proximity3d_sim::dataset::DatasetManifest;
use serde::Serialize;

/// Scores ways of predicting a field without measuring it against a reference
/// dataset's fields at the same poses, in the layout of the paper's Table 2
/// (docs/surrogate.md): the prior g with a per-channel linear calibration,
/// physics, and surrogates drawn given g (DDIM with a fixed seed, and the mean
/// of --samples draws). MAE and RMSE over all readings; Pearson and Spearman of
/// each view's field across the channels, averaged over the views.
#[derive(clap::Args)]
pub struct Args {
    /// The fields to match: a dataset whose scans keep the prior's fields
    /// beside their own (physics or bench-stand-in).
    #[arg(long, value_name = "DATASET")]
    reference: PathBuf,
    /// The reference's split that is scored.
    #[arg(long, default_value = "test")]
    split: String,
    /// Fit the calibrated-g row on this dataset's `train` split (C against g,
    /// per channel).
    #[arg(long, value_name = "DATASET")]
    calibrate_on: Option<PathBuf>,
    /// A physics dataset of the same objects and poses (the same meshes, seed
    /// and scan settings): the physics-only row.
    #[arg(long, value_name = "DATASET")]
    physics: Option<PathBuf>,
    /// A surrogate row, as LABEL=DIR (repeatable).
    #[arg(long, value_name = "LABEL=DIR")]
    surrogate: Vec<String>,
    /// The surrogate rows' sampler: `ddim` (η = 0) or `ancestral`.
    #[arg(long, default_value = "ddim", value_parser = ["ddim", "ancestral"])]
    sampler: String,
    /// The sampler's steps (default: each model's own, 1 for a distilled one,
    /// else 20).
    #[arg(long)]
    sampler_steps: Option<usize>,
    /// Draws averaged in each surrogate's second row.
    #[arg(long, default_value_t = 8)]
    samples: usize,
    /// The draws' seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Draw one view of the split: the reference's field beside physics, each
    /// surrogate's draw (seed 0) and g on the sensor, and a scatter of each
    /// surrogate's draw against the reference per channel.
    #[arg(long, value_name = "FILE.png")]
    figure: Option<PathBuf>,
    /// The view drawn: its index among the split's views (objects in order).
    #[arg(long, default_value_t = 0)]
    figure_view: usize,
    /// Print one JSON object on stdout.
    #[arg(long)]
    json: bool,
}

#[derive(Serialize)]
struct Row {
    model: String,
    #[serde(flatten)]
    scores: FieldScores,
}

#[derive(Serialize)]
struct Output {
    reference: PathBuf,
    response_model: String,
    split: String,
    objects: usize,
    rows: Vec<Row>,
}

/// The built objects of `split` (a build's failed objects are left out and
/// counted on stderr).
fn split_of(dir: &Path, split: &str) -> Result<Vec<SurrogateObject>> {
    let (objects, missing) = load_split(dir, split, true)?;
    if missing > 0 {
        eprintln!(
            "{}: left out {missing} {split} objects that are not built (failed or still building)",
            dir.display()
        );
    }
    anyhow::ensure!(
        !objects.is_empty(),
        "{}: no objects in split {split}",
        dir.display()
    );
    Ok(objects)
}

pub fn run(a: Args) -> Result<()> {
    anyhow::ensure!(
        a.sampler_steps != Some(0) && a.samples > 0,
        "--sampler-steps and --samples must be at least 1"
    );
    let manifest = DatasetManifest::read(&a.reference)
        .with_context(|| format!("--reference {}", a.reference.display()))?;
    let reference = split_of(&a.reference, &a.split)
        .with_context(|| format!("--reference {}", a.reference.display()))?;
    let truth: Vec<Vec<f32>> = reference.iter().flat_map(|o| o.fields.clone()).collect();
    let g: Vec<Vec<f32>> = reference.iter().flat_map(|o| o.prior.clone()).collect();
    if let Some(f) = &a.figure {
        super::check_output("--figure", f, super::Output::Ext(&["png"]))?;
        anyhow::ensure!(
            a.figure_view < truth.len(),
            "--figure-view {}: the split has {} views",
            a.figure_view,
            truth.len()
        );
    }
    // The figure's panels: (title, field, colour-bar label).
    let mut shown: Vec<(String, Vec<f32>, &str)> = vec![(
        format!("{} (reference)", manifest.response_model),
        truth.get(a.figure_view).cloned().unwrap_or_default(),
        "C",
    )];
    let mut scatter: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
    let mut rows = Vec::new();
    if let Some(d) = &a.calibrate_on {
        let train =
            split_of(d, "train").with_context(|| format!("--calibrate-on {}", d.display()))?;
        let cal = Calibration::fit(&train);
        rows.push(Row {
            model: "g, calibrated per channel".into(),
            scores: scores(&cal.apply(&g), &truth),
        });
    }
    if let Some(d) = &a.physics {
        let physics =
            split_of(d, &a.split).with_context(|| format!("--physics {}", d.display()))?;
        if let Some(why) = first_pose_mismatch(&physics, &reference) {
            bail!(
                "--physics {}: not the reference's objects and poses ({why}); build it from the same meshes with the same seed",
                d.display()
            );
        }
        let p: Vec<Vec<f32>> = physics.iter().flat_map(|o| o.fields.clone()).collect();
        shown.push((
            "physics".into(),
            p[a.figure_view.min(p.len() - 1)].clone(),
            "C",
        ));
        rows.push(Row {
            model: "physics".into(),
            scores: scores(&p, &truth),
        });
    }
    for spec in &a.surrogate {
        let Some((label, dir)) = spec.split_once('=') else {
            bail!("--surrogate {spec}: write it as LABEL=DIR");
        };
        let model =
            Surrogate::load(Path::new(dir)).with_context(|| format!("--surrogate {dir}"))?;
        model
            .check_for(&manifest.sensor, &manifest.sensor_hash, &manifest.prior)
            .with_context(|| format!("--surrogate {dir} for the reference"))?;
        let sampler = Sampler::parse(
            &a.sampler,
            super::surrogate::steps_for(a.sampler_steps, &model),
        )
        .with_context(|| format!("--sampler {}", a.sampler))?;
        let pb = super::progress(2, label);
        for (i, (k, name)) in [
            (1, format!("{label}, seed {}", a.seed)),
            (a.samples, format!("{label}, mean of {}", a.samples)),
        ]
        .into_iter()
        .enumerate()
        {
            let drawn = model
                .generate(&g, &sampler, k, a.seed)
                .with_context(|| format!("--surrogate {dir}"))?;
            if i == 0 && a.figure.is_some() {
                let f = drawn[a.figure_view].clone();
                let pts = f
                    .iter()
                    .zip(&truth[a.figure_view])
                    .map(|(p, t)| (*t as f64, *p as f64))
                    .collect();
                scatter.push((name.clone(), pts));
                shown.push((name.clone(), f, "C"));
            }
            rows.push(Row {
                model: name,
                scores: scores(&drawn, &truth),
            });
            pb.inc(1);
        }
        pb.finish_and_clear();
    }
    if rows.is_empty() {
        bail!("nothing to compare: give --calibrate-on, --physics or --surrogate");
    }
    if let Some(f) = &a.figure {
        shown.push(("g (prior)".into(), g[a.figure_view].clone(), "g"));
        draw_figure(f, &a.reference, &manifest, &shown, &scatter, a.figure_view)?;
    }
    let out = Output {
        reference: a.reference.clone(),
        response_model: manifest.response_model.clone(),
        split: a.split.clone(),
        objects: reference.len(),
        rows,
    };
    if a.json {
        return super::print_json(&out);
    }
    println!(
        "{} views of {} objects ({} split of {}, {} fields)",
        truth.len(),
        out.objects,
        out.split,
        out.reference.display(),
        out.response_model
    );
    println!("| model | MAE | RMSE | PCC | SRC |\n|---|---|---|---|---|");
    for r in &out.rows {
        let s = &r.scores;
        println!(
            "| {} | {:.5} | {:.5} | {:.4} | {:.4} |",
            r.model, s.mae, s.rmse, s.pearson, s.spearman
        );
    }
    Ok(())
}

/// The figure of `--figure`: the fields of one view on the sensor (every C
/// panel on one colour scale, g on its own) and the scatter.
fn draw_figure(
    path: &Path,
    dir: &Path,
    manifest: &DatasetManifest,
    shown: &[(String, Vec<f32>, &str)],
    scatter: &[(String, Vec<(f64, f64)>)],
    view: usize,
) -> Result<()> {
    use proximity3d_render::figures;
    let sensor = manifest.load_sensor(dir)?;
    let top = |label: &str| {
        shown
            .iter()
            .filter(|s| s.2 == label)
            .flat_map(|s| s.1.iter())
            .fold(0.0f32, |a, &b| a.max(b)) as f64
    };
    let mut panels: Vec<_> = shown
        .iter()
        .map(|(title, f, label)| {
            figures::field_labelled(&sensor, f, top(label), title, label, 360, 320)
        })
        .collect();
    if !scatter.is_empty() {
        let series: Vec<(&str, Vec<(f64, f64)>)> = scatter
            .iter()
            .map(|(n, p)| (n.as_str(), p.clone()))
            .collect();
        panels.push(figures::scatter(
            &series,
            "reference C per channel",
            "drawn C",
            &format!("view {view}, per channel"),
            360,
            320,
        ));
    }
    let cols = panels.len().min(4);
    figures::grid(&panels, cols)
        .save_png(path)
        .with_context(|| format!("--figure {}", path.display()))?;
    eprintln!("wrote {}", path.display());
    Ok(())
}
