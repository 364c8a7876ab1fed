use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use proximity3d_geometry::procedural::Family;
use proximity3d_sim::dataset::{
    verify_object, Augment, BuildReport, BuildSpec, DatasetManifest, Problem,
};
use proximity3d_sim::{GeometricPriorConfig, ScanConfig};
use rayon::prelude::*;
use serde::Serialize;

#[derive(clap::Subcommand)]
pub enum DatasetCommand {
    /// Build a dataset: normalised, augmented objects with their valid views.
    ///
    /// Resumable: objects already built are kept (every file is written
    /// atomically and is the same for the same seed), so an interrupted build can
    /// simply be run again. `--shard i/n` builds every n-th object, for several
    /// machines writing into one folder.
    Build(Box<BuildArgs>),
    /// Import a sensor's captures of real objects as a dataset (docs/formats.md,
    /// "Measured captures").
    ///
    /// Each capture is one object's scans in the JSON form, `NAME.json`, with
    /// the object's mesh beside it (`NAME.ply`, `.obj`, `.stl` or `.off`) in the
    /// frame its poses use. Raw capacitances with their no-object baseline
    /// become the relative change |C̃ − C₀| / C₀ (the physics model's units);
    /// readouts are standardised by the reference's sensor config (`--sensor
    /// CONFIG.toml`). The geometric prior's fields at the captured poses are kept
    /// beside them, so `train surrogate --finetune-from` can learn from the pairs.
    /// Every capture is checked before anything is written; an interrupted
    /// import resumes.
    Import(ImportArgs),
    /// Write a dataset of some of another's built objects, chosen by id,
    /// without simulating again (docs/formats.md, "Subsets").
    ///
    /// For training mixtures: leave out part of a large dataset's train split,
    /// say, and train on the rest. The objects' files are hard-linked (copied
    /// where the file system cannot link), so a subset costs no disk; its
    /// `dataset.toml` is the source's with the other objects left out and the
    /// selection added to `sources`. Resumable.
    Subset(SubsetArgs),
    /// Summarise a dataset: settings, splits, how much is built.
    Info {
        /// The dataset folder.
        dir: PathBuf,
        /// Print the result as one JSON object on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Check every object of a dataset and name what is missing or broken.
    Verify {
        /// The dataset folder.
        dir: PathBuf,
        /// Print the result as one JSON object on stdout.
        #[arg(long)]
        json: bool,
    },
}

#[derive(clap::Args)]
pub struct BuildArgs {
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// A folder of meshes (searched recursively), optionally with its split:
    /// DIR or DIR:SPLIT. Without a split, a folder named train, val or test goes
    /// to that split and any other to train. Repeatable.
    #[arg(long = "meshes", value_name = "DIR[:SPLIT]")]
    meshes: Vec<String>,
    /// Add this many procedural shapes (cycling through the families).
    #[arg(long, default_value_t = 0)]
    procedural: usize,
    /// Add COUNT more procedural shapes of FAMILY, all to the train split and
    /// numbered after the --procedural ones, which stay as they are: to weight
    /// training toward a kind of shape (thin_part, concave, ...) without
    /// changing val or test. Repeatable.
    #[arg(long = "procedural-train", value_name = "FAMILY:COUNT", value_parser = family_count)]
    procedural_train: Vec<(Family, usize)>,
    /// Share of the procedural shapes in the val split.
    #[arg(long, default_value_t = 0.1)]
    procedural_val: f64,
    /// Share of the procedural shapes in the test split.
    #[arg(long, default_value_t = 0.1)]
    procedural_test: f64,
    /// Marching-cubes resolution of the procedural shapes.
    #[arg(long, default_value_t = 96)]
    resolution: usize,
    /// Valid views per object.
    #[arg(long, default_value_t = 512)]
    views: usize,
    /// The seed every object's draws derive from: the procedural shapes, the
    /// splits and the poses.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// hemisphere, palm, elbow, or a manifold file.
    #[arg(long, default_value = "hemisphere")]
    sensor: String,
    /// Smallest longest side of an object (m).
    #[arg(long, default_value_t = 0.07)]
    size_min: f64,
    /// Largest longest side of an object (m).
    #[arg(long, default_value_t = 0.12)]
    size_max: f64,
    /// Keep the source orientation (no random rotation).
    #[arg(long)]
    no_rotate: bool,
    /// The response model: `prior`, or `physics` (electrostatic fields at the
    /// prior's valid views; the scans also keep the prior's fields and the raw
    /// capacitances; docs/physics.md), or `bench-stand-in`: physics with a
    /// floating object, the electrodes' fabrication spread and a readout's gain,
    /// offset, crosstalk and noise, standing in for a bench sensor's measured
    /// fields (docs/surrogate.md), or `surrogate`: fields drawn from a trained
    /// surrogate p(C | g) given the prior's fields, which the scans keep.
    #[arg(long, default_value = "prior", value_parser = ["prior", "physics", "bench-stand-in", "surrogate"])]
    response: String,
    #[command(flatten)]
    draw: super::surrogate::DrawArgs,
    /// The physics settings (TOML; see `simulate --physics`). With
    /// `--response bench-stand-in`, a file with a `[readout]` section replaces the
    /// stand-in's settings.
    #[arg(long, value_name = "FILE.toml")]
    physics: Option<PathBuf>,
    /// Rays per site (K).
    #[arg(long, default_value_t = 512)]
    k: usize,
    /// d_max in metres.
    #[arg(long, default_value_t = 0.03)]
    d_max: f64,
    /// Build only objects i, i + n, i + 2n, ... (as i/n).
    #[arg(long, value_name = "I/N")]
    shard: Option<String>,
    /// Build only the objects of these splits (comma separated, e.g. `test`);
    /// the rest of the plan can be built into the same folder later.
    #[arg(long, value_name = "SPLIT,...", value_delimiter = ',')]
    splits: Option<Vec<String>>,
    /// Print the result as one JSON object on stdout.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
pub struct ImportArgs {
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// A folder of captures (`*.json`, searched recursively, each with its mesh
    /// beside it), optionally with its split: DIR or DIR:SPLIT, as `build
    /// --meshes` takes them. Repeatable.
    #[arg(long = "captures", value_name = "DIR[:SPLIT]", required = true)]
    captures: Vec<String>,
    /// The sensor that made them: a preset, a manifold file, or the reference's
    /// sensor config (.toml), which readouts need.
    #[arg(long, default_value = "hemisphere")]
    sensor: String,
    /// With the reference's files: their unitless positions are scaled by this
    /// radius (m).
    #[arg(long, default_value_t = proximity3d_sensor::reference::DEFAULT_RADIUS)]
    radius: f64,
    /// Keep each capture's first N views (default: all, which must then be as
    /// many in every capture).
    #[arg(long)]
    views: Option<usize>,
    /// Rays per site (K) of the prior's fields computed at the captured poses.
    #[arg(long, default_value_t = 512)]
    k: usize,
    /// d_max in metres of the prior's fields.
    #[arg(long, default_value_t = 0.03)]
    d_max: f64,
    /// Print the result as one JSON object on stdout.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
pub struct SubsetArgs {
    /// The source dataset (`dataset build` or `dataset import`).
    #[arg(long)]
    data: PathBuf,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Keep only the objects whose id matches this shell glob (`*`, `?`,
    /// `[0-4]`; ids as `dataset info` and `objects/` show them). Repeatable:
    /// an object matching any is kept. Default: every object.
    #[arg(long, value_name = "GLOB")]
    keep: Vec<String>,
    /// Leave out the objects whose id matches this glob, after --keep, such as
    /// `proc_00[5-6]*`. Repeatable.
    #[arg(long, value_name = "GLOB")]
    drop: Vec<String>,
    /// Print the result as one JSON object on stdout.
    #[arg(long)]
    json: bool,
}

fn subset(a: SubsetArgs) -> Result<()> {
    use proximity3d_sim::subset::{subset, Selection};
    let sel = Selection::parse(&a.keep, &a.drop)?;
    let pb = super::progress(0, "subset");
    let r = subset(&a.data, &a.out, &sel, &|done, total| {
        pb.set_length(total as u64);
        pb.set_position(done as u64);
    })?;
    pb.finish_and_clear();
    if a.json {
        return super::print_json(&r);
    }
    let splits = r
        .splits
        .iter()
        .map(|s| format!("{} {}", s.objects, s.name))
        .collect::<Vec<_>>()
        .join(", ");
    println!(
        "wrote {}: {} objects ({splits}), {} of the source's left out; {} linked, {} copied, {} already there",
        a.out.display(),
        r.objects,
        r.left_out,
        r.linked,
        r.copied,
        r.existing
    );
    Ok(())
}

fn parse_shard(s: &str) -> Result<(usize, usize)> {
    let (i, n) = s
        .split_once('/')
        .with_context(|| format!("--shard '{s}' must look like i/n"))?;
    let (i, n): (usize, usize) = (
        i.trim().parse().context("--shard i")?,
        n.trim().parse().context("--shard n")?,
    );
    anyhow::ensure!(n > 0 && i < n, "--shard {i}/{n}: need 0 ≤ i < n");
    Ok((i, n))
}

/// `--procedural-train FAMILY:COUNT`.
fn family_count(s: &str) -> Result<(Family, usize), String> {
    let (f, n) = s
        .split_once(':')
        .ok_or_else(|| format!("'{s}': want FAMILY:COUNT, e.g. thin_part:200"))?;
    let family: Family = f.trim().parse()?;
    let count = n
        .trim()
        .parse()
        .map_err(|_| format!("'{s}': the count '{n}' is not a whole number"))?;
    if count == 0 {
        return Err(format!("'{s}': the count is 0; leave the flag out instead"));
    }
    Ok((family, count))
}

fn mesh_dir(spec: &str) -> (PathBuf, String) {
    if let Some((d, s)) = spec.rsplit_once(':') {
        if !s.is_empty() && !s.contains('/') && Path::new(d).is_dir() {
            return (PathBuf::from(d), s.to_string());
        }
    }
    let p = PathBuf::from(spec);
    let name = p
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let split = if ["train", "val", "test"].contains(&name.as_str()) {
        name
    } else {
        "train".into()
    };
    (p, split)
}

#[derive(Serialize)]
struct BuildSummary {
    out: PathBuf,
    #[serde(flatten)]
    report: BuildReport,
    seconds: f64,
}

pub fn run(c: DatasetCommand) -> Result<()> {
    match c {
        DatasetCommand::Build(a) => build(*a),
        DatasetCommand::Import(a) => import(a),
        DatasetCommand::Subset(a) => subset(a),
        DatasetCommand::Info { dir, json } => info(&dir, json),
        DatasetCommand::Verify { dir, json } => verify(&dir, json),
    }
}

fn build(a: BuildArgs) -> Result<()> {
    let t0 = Instant::now();
    anyhow::ensure!(
        !a.meshes.is_empty() || a.procedural > 0 || a.procedural_train.iter().any(|&(_, n)| n > 0),
        "give --meshes DIR and/or --procedural N (or --procedural-train FAMILY:COUNT)"
    );
    anyhow::ensure!(a.views > 0, "--views must be at least 1");
    anyhow::ensure!(
        0.0 < a.size_min && a.size_min <= a.size_max,
        "--size-min and --size-max must satisfy 0 < min ≤ max"
    );
    anyhow::ensure!(
        (0.0..=1.0).contains(&(a.procedural_val + a.procedural_test)),
        "--procedural-val + --procedural-test must be within [0, 1]"
    );
    let (shard, shards) = a
        .shard
        .as_deref()
        .map(parse_shard)
        .transpose()?
        .unwrap_or((0, 1));
    let sensor = super::load_sensor(&a.sensor)?;
    let prior = GeometricPriorConfig {
        k: a.k,
        d_max: a.d_max,
        direction_seed: 0,
    };
    if a.draw.surrogate.is_some() && a.response != "surrogate" {
        anyhow::bail!("--surrogate needs --response surrogate");
    }
    let learned = if a.response == "surrogate" {
        Some(surrogate_fields(&a, &sensor, &prior)?)
    } else {
        None
    };
    let spec = BuildSpec {
        mesh_dirs: a.meshes.iter().map(|m| mesh_dir(m)).collect(),
        procedural: a.procedural,
        procedural_train: a.procedural_train.clone(),
        procedural_val: a.procedural_val,
        procedural_test: a.procedural_test,
        procedural_resolution: a.resolution,
        seed: a.seed,
        views: a.views,
        prior,
        scan: ScanConfig::default(),
        augment: Augment {
            size_min: a.size_min,
            size_max: a.size_max,
            rotate: !a.no_rotate,
        },
        physics: super::physics::for_response(&a.response, a.physics.as_deref())?,
        learned,
    };
    for (d, _) in &spec.mesh_dirs {
        anyhow::ensure!(d.is_dir(), "--meshes {}: not a folder", d.display());
    }
    run_objects(
        &a.out,
        a.json,
        t0,
        |tick| {
            proximity3d_sim::dataset::build_splits(
                &spec,
                &sensor,
                &a.out,
                (shard, shards),
                a.splits.as_deref(),
                tick,
            )
        },
        |s| {
            format!(
            "{}: built {} objects, kept {} already built, {} failed ({} in this shard of {} planned) in {:.1} s",
            s.out.display(),
            s.report.built,
            s.report.skipped_existing,
            s.report.failed.len(),
            s.report.in_shard,
            s.report.objects,
            s.seconds
        )
        },
    )
}

/// Runs `job` (a build or an import) with a progress bar over its objects,
/// then prints its summary (`line`, or the JSON), and fails if any object did.
fn run_objects(
    out: &Path,
    json: bool,
    t0: Instant,
    job: impl FnOnce(
        &proximity3d_sim::dataset::BuildTick<'_>,
    ) -> Result<BuildReport, proximity3d_sim::dataset::DatasetError>,
    line: impl Fn(&BuildSummary) -> String,
) -> Result<()> {
    let pb = super::progress(0, "objects");
    let report = job(&|o, todo, r| match r {
        None => {
            pb.set_length(todo as u64);
            pb.set_message(o.id.chars().take(24).collect::<String>());
        }
        Some(r) => {
            if let Err(e) = r {
                pb.suspend(|| eprintln!("error: {e}"));
            }
            pb.inc(1);
        }
    })?;
    pb.finish_and_clear();
    let s = BuildSummary {
        out: out.into(),
        report,
        seconds: t0.elapsed().as_secs_f64(),
    };
    if json {
        super::print_json(&s)?;
    } else {
        println!("{}", line(&s));
    }
    if !s.report.failed.is_empty() {
        bail!(
            "{} objects failed; run the same command again to retry them",
            s.report.failed.len()
        );
    }
    Ok(())
}

fn import(a: ImportArgs) -> Result<()> {
    use proximity3d_sim::import::{import, ImportSpec};
    let t0 = Instant::now();
    let config_file = Path::new(&a.sensor).extension().and_then(|e| e.to_str()) == Some("toml")
        && std::fs::read_to_string(&a.sensor)
            .is_ok_and(|t| proximity3d_sensor::reference::is_reference_config(&t));
    let reference = if config_file {
        let (m, manifold, config) =
            proximity3d_sensor::reference::load(Path::new(&a.sensor), a.radius)?;
        let config = config.context("a sensor config names its manifold")?;
        Some((m, manifold, config))
    } else {
        None
    };
    let sensor = match &reference {
        Some((m, _, _)) => m.clone(),
        None => super::load_sensor(&a.sensor)?,
    };
    let spec = ImportSpec {
        capture_dirs: a.captures.iter().map(|c| mesh_dir(c)).collect(),
        prior: GeometricPriorConfig {
            k: a.k,
            d_max: a.d_max,
            direction_seed: 0,
        },
        views: a.views,
        sensor_config: reference.as_ref().map(|_| a.sensor.clone()),
    };
    for (d, _) in &spec.capture_dirs {
        anyhow::ensure!(d.is_dir(), "--captures {}: not a folder", d.display());
    }
    let reference =
        reference
            .as_ref()
            .map(|(m, manifold, config)| proximity3d_sim::ReferenceSensor {
                sensor: m,
                manifold,
                config,
            });
    run_objects(
        &a.out,
        a.json,
        t0,
        |tick| import(&spec, &sensor, reference, &a.out, tick),
        |s| {
            format!(
                "{}: imported {} objects, kept {} already imported, {} failed, in {:.1} s",
                s.out.display(),
                s.report.built,
                s.report.skipped_existing,
                s.report.failed.len(),
                s.seconds
            )
        },
    )
}

#[derive(Serialize)]
struct Info {
    dir: PathBuf,
    sensor: String,
    sensor_hash: String,
    channels: usize,
    response_model: String,
    views_per_object: usize,
    seed: u64,
    prior: GeometricPriorConfig,
    scan: ScanConfig,
    augment: Augment,
    sources: Vec<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    imported: Option<proximity3d_sim::dataset::ImportRecord>,
    objects: usize,
    built: usize,
    splits: Vec<SplitInfo>,
    bytes: u64,
}

#[derive(Serialize)]
struct SplitInfo {
    name: String,
    objects: usize,
    built: usize,
}

fn info(dir: &Path, json: bool) -> Result<()> {
    let m = DatasetManifest::read(dir)?;
    let built = |o: &proximity3d_sim::dataset::ObjectPlan| DatasetManifest::is_built(dir, &o.id);
    let mut bytes = 0;
    for o in &m.objects {
        for p in [
            DatasetManifest::scans_path(dir, &o.id),
            DatasetManifest::mesh_path(dir, &o.id),
        ] {
            bytes += std::fs::metadata(p).map(|x| x.len()).unwrap_or(0);
        }
    }
    let splits = m
        .split_counts()
        .into_iter()
        .map(|(name, n)| SplitInfo {
            built: m.split(&name).into_iter().filter(|o| built(o)).count(),
            name,
            objects: n,
        })
        .collect::<Vec<_>>();
    let i = Info {
        dir: dir.into(),
        sensor: m.sensor.clone(),
        sensor_hash: m.sensor_hash.clone(),
        channels: m.channels,
        response_model: m.response_model.clone(),
        views_per_object: m.views_per_object,
        seed: m.seed,
        prior: m.prior,
        scan: m.scan,
        augment: m.augment,
        sources: m.sources.clone(),
        imported: m.imported.clone(),
        objects: m.objects.len(),
        built: m.objects.iter().filter(|o| built(o)).count(),
        splits,
        bytes,
    };
    if json {
        return super::print_json(&i);
    }
    println!(
        "{} ({} objects, {} built, {:.1} MB)",
        dir.display(),
        i.objects,
        i.built,
        i.bytes as f64 / 1e6
    );
    println!(
        "  sensor {} ({} channels, {}), {} views per object, seed {}",
        i.sensor,
        i.channels,
        &i.sensor_hash[..12],
        i.views_per_object,
        i.seed
    );
    println!(
        "  prior: K = {}, d_max = {} m; band [{}, {}], clearance {} m",
        i.prior.k, i.prior.d_max, i.scan.band[0], i.scan.band[1], i.scan.clearance
    );
    println!(
        "  sizes {}–{} m, random rotation {}",
        i.augment.size_min, i.augment.size_max, i.augment.rotate
    );
    for s in &i.sources {
        println!("  source {s}");
    }
    if let Some(r) = &i.imported {
        println!(
            "  imported captures, fields: {}{}",
            r.normalisation,
            r.sensor_config
                .as_ref()
                .map_or(String::new(), |c| format!(" (sensor config {c})"))
        );
    }
    for s in &i.splits {
        println!(
            "  split {:<6} {:>5} objects, {:>5} built",
            s.name, s.objects, s.built
        );
    }
    Ok(())
}

#[derive(Serialize)]
struct Verify {
    dir: PathBuf,
    objects: usize,
    ok: usize,
    problems: Vec<Problem>,
}

fn verify(dir: &Path, json: bool) -> Result<()> {
    let m = DatasetManifest::read(dir)?;
    let pb = super::progress(m.objects.len() as u64, "verify");
    let problems: Vec<Problem> = m
        .objects
        .par_iter()
        .filter_map(|o| {
            let r = verify_object(&m, dir, o);
            pb.inc(1);
            r.err().map(|reason| Problem {
                id: o.id.clone(),
                reason,
            })
        })
        .collect();
    pb.finish_and_clear();
    let v = Verify {
        dir: dir.into(),
        objects: m.objects.len(),
        ok: m.objects.len() - problems.len(),
        problems,
    };
    if json {
        super::print_json(&v)?;
    } else {
        for p in &v.problems {
            println!("{}: {}", p.id, p.reason);
        }
        println!("{}: {} of {} objects OK", dir.display(), v.ok, v.objects);
    }
    if !v.problems.is_empty() {
        bail!("{} objects are missing or broken", v.problems.len());
    }
    Ok(())
}

/// The surrogate of `--surrogate` (or the bundled one), as the dataset builder takes it.
fn surrogate_fields(
    a: &BuildArgs,
    sensor: &proximity3d_sensor::SensingManifold,
    prior: &GeometricPriorConfig,
) -> Result<proximity3d_sim::dataset::LearnedFields> {
    let l = a.draw.load(sensor, prior)?;
    let draw = proximity3d_model::surrogate::SurrogateDraw {
        surrogate: l.surrogate,
        sampler: l.sampler,
        samples: a.draw.samples,
    };
    Ok(proximity3d_sim::dataset::LearnedFields {
        record: draw.record(),
        model: std::sync::Arc::new(draw),
    })
}
