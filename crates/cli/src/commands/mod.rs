pub mod dataset;
pub mod demo;
pub mod eval;
pub mod fields;
pub mod grasp;
pub mod mesh;
pub mod metrics;
pub mod physics;
pub mod prior;
pub mod recon;
pub mod render;
pub mod scans;
pub mod sensor;
pub mod shapes;
pub mod simulate;
pub mod surrogate;
pub mod train;

/// `--resolution`: the decoder's mesh extraction, shared by every command that
/// decodes a latent.
#[derive(clap::Args, Clone, Copy)]
pub struct ResolutionArg {
    /// Voxels per workspace side of the decoder's mesh extraction (16 to 512; 128
    /// by default, 1.1 mm voxels; 64 is the fast option).
    #[arg(
        long = "resolution",
        value_name = "VOXELS",
        default_value_t = proximity3d_model::extract::DEFAULT_RESOLUTION,
        value_parser = extraction_resolution
    )]
    pub voxels: usize,
}

/// The proximity hull's reading of noisy or faulty fields, shared by `eval` and
/// `reconstruct --baseline hull`.
#[derive(clap::Args, Clone, Copy)]
pub struct HullArg {
    /// Readings at or below this count as zero for the hull (0 by default: exact
    /// zeros, as simulated fields have). On noisy fields, a few times the noise
    /// level, so that noise does not keep free space uncarved.
    #[arg(long = "hull-zero", value_name = "READING", default_value_t = 0.0)]
    pub zero: f32,
    /// A zero reading all of whose graph neighbours felt something is taken for
    /// a dead channel and carves nothing (docs/recon.md).
    #[arg(long = "hull-dead-channels")]
    pub dead_channels: bool,
    /// How far (metres) each carved half-ball is shrunk and lifted off its
    /// site's tangent plane (1 mm by default: the rays sample the hemisphere,
    /// they do not cover it). Poses known only to a few millimetres want more.
    #[arg(long = "hull-margin", value_name = "METRES", default_value_t = 0.001)]
    pub margin: f64,
}

impl HullArg {
    /// The hull's options at `resolution` voxels, the rest at their defaults.
    pub fn options(&self, resolution: usize) -> anyhow::Result<proximity3d_sim::hull::HullOptions> {
        anyhow::ensure!(
            self.zero.is_finite() && self.zero >= 0.0,
            "--hull-zero {}: a reading, finite and not negative",
            self.zero
        );
        // Whether it is below d_max is checked against the scans' d_max
        // (`hull_of_scans`, and the eval before its first object).
        anyhow::ensure!(
            self.margin.is_finite() && self.margin >= 0.0,
            "--hull-margin {}: a length in metres, finite and not negative",
            self.margin
        );
        let o = proximity3d_sim::hull::HullOptions::default();
        Ok(proximity3d_sim::hull::HullOptions {
            resolution,
            zero: self.zero,
            dead_channels: self.dead_channels,
            margin: self.margin,
            ..o
        })
    }
}

/// `--prior`: the frozen shape prior, shared by the commands that decode.
#[derive(clap::Args, Clone)]
pub struct PriorArg {
    /// The shape prior (a folder with model.toml and weights.safetensors);
    /// default: the bundled one.
    #[arg(long = "prior", value_name = "DIR")]
    pub dir: Option<std::path::PathBuf>,
}

impl PriorArg {
    /// The folder: the one given, or the bundled prior.
    pub fn folder(&self) -> anyhow::Result<std::path::PathBuf> {
        match &self.dir {
            Some(d) => Ok(d.clone()),
            None => bundled_model("prior"),
        }
    }

    /// The prior, loaded.
    pub fn load(&self) -> anyhow::Result<proximity3d_model::prior::Prior> {
        let dir = self.folder()?;
        Ok(proximity3d_model::prior::Prior::load(&dir)?)
    }
}

/// Parses a decoder extraction resolution (voxels per workspace side): 16 to 512.
pub fn extraction_resolution(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(r) if (16..=512).contains(&r) => Ok(r),
        Ok(r) => Err(format!("{r} is outside 16..=512 (128 default, 64 fast)")),
        Err(e) => Err(format!("{s:?}: {e}")),
    }
}

/// What an output file may be.
pub enum Output {
    /// A mesh (`.ply`, `.obj` or `.glb`).
    Mesh,
    /// A PNG picture.
    Png,
    /// One of these extensions (without the dot).
    Ext(&'static [&'static str]),
}

/// Checks, before any work is done, that `path` (the argument `flag`) can be
/// written: a file name with an extension the output takes, in a folder that
/// exists. An output refused only after minutes of work is lost work.
pub fn check_output(flag: &str, path: &std::path::Path, kind: Output) -> anyhow::Result<()> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default();
    let allowed: &[&str] = match kind {
        Output::Mesh => &["ply", "obj", "glb"],
        Output::Png => &["png"],
        Output::Ext(e) => e,
    };
    if !allowed.contains(&ext.as_str()) {
        anyhow::bail!(
            "{flag} {}: the file name must end in .{}",
            path.display(),
            allowed.join(", .")
        );
    }
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => std::path::Path::new("."),
    };
    if !dir.is_dir() {
        anyhow::bail!(
            "{flag} {}: the folder {} does not exist",
            path.display(),
            dir.display()
        );
    }
    if path.is_dir() {
        anyhow::bail!("{flag} {}: is a folder", path.display());
    }
    Ok(())
}

/// Prints one JSON object on stdout (the `--json` contract).
pub fn print_json(v: &impl serde::Serialize) -> anyhow::Result<()> {
    println!("{}", serde_json::to_string_pretty(v)?);
    Ok(())
}

/// Loads a sensor preset or manifold file, printing its warnings on stderr.
pub fn load_sensor(spec: &str) -> anyhow::Result<proximity3d_sensor::SensingManifold> {
    let (m, warnings) = proximity3d_sensor::SensingManifold::load(spec)?;
    for w in warnings {
        eprintln!("warning: {w}");
    }
    Ok(m)
}

/// The sensor a file recorded by name and hash (a renamed preset is found by its
/// hash, with a warning that says so).
pub fn recorded_sensor(
    name: &str,
    hash: &str,
) -> anyhow::Result<proximity3d_sensor::SensingManifold> {
    let (m, note) = proximity3d_sensor::SensingManifold::load_recorded(name, hash)?;
    if let Some(n) = note {
        eprintln!("warning: {n}");
    }
    Ok(m)
}

/// Settings from a TOML file (every field optional, the rest at their
/// defaults), or the defaults without one; `what` names them in errors.
pub fn settings_file<T: serde::de::DeserializeOwned + Default>(
    file: Option<&std::path::Path>,
    what: &str,
) -> anyhow::Result<T> {
    use anyhow::Context;
    let Some(f) = file else {
        return Ok(T::default());
    };
    let text = std::fs::read_to_string(f).with_context(|| format!("reading {}", f.display()))?;
    toml::from_str(&text).with_context(|| format!("{}: not {what}", f.display()))
}

/// The refinement settings of `--refine-config FILE` over the defaults.
pub fn refine_config(
    file: Option<&std::path::Path>,
) -> anyhow::Result<proximity3d_model::recon::RefineConfig> {
    settings_file(file, "a refinement config")
}

/// A progress bar on stderr (hidden when stderr is not a terminal).
pub fn progress(len: u64, what: &str) -> indicatif::ProgressBar {
    let pb = indicatif::ProgressBar::new(len);
    pb.set_style(
        indicatif::ProgressStyle::with_template(
            "{msg:>12} [{bar:40}] {pos}/{len} {per_sec} ETA {eta}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    pb.set_message(what.to_string());
    pb
}

/// The bundled model of `kind` (`prior`, ...): `models/KIND` in the working
/// folder, beside the executable (or its ancestors), or in the source tree.
pub fn bundled_model(kind: &str) -> anyhow::Result<std::path::PathBuf> {
    let rel = std::path::Path::new("models").join(kind);
    let mut tried = vec![rel.clone()];
    if rel.join("model.toml").exists() {
        return Ok(rel);
    }
    if let Ok(exe) = std::env::current_exe() {
        for dir in exe.ancestors().skip(1) {
            let p = dir.join(&rel);
            if p.join("model.toml").exists() {
                return Ok(p);
            }
            tried.push(p);
        }
    }
    let src = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(&rel);
    if src.join("model.toml").exists() {
        return Ok(src);
    }
    anyhow::bail!(
        "no bundled {kind} model found (looked for models/{kind}/model.toml); pass --model DIR"
    )
}

/// `--calibrate-on DIR`: the per-channel map g ≈ a·C + b of DIR's fields into
/// the prior's units, fitted on its train split, checked to share the sensor of
/// `data` (the `what` dataset: evaluated, training).
pub fn calibration(
    dir: &std::path::Path,
    data: &std::path::Path,
    what: &str,
) -> anyhow::Result<proximity3d_eval::field_eval::Calibration> {
    use anyhow::Context;
    use proximity3d_sim::dataset::DatasetManifest;
    let (c, d) = (DatasetManifest::read(dir)?, DatasetManifest::read(data)?);
    anyhow::ensure!(
        c.sensor_hash == d.sensor_hash,
        "--calibrate-on {}: its sensor ({}) is not the {what} dataset's ({})",
        dir.display(),
        c.sensor,
        d.sensor
    );
    let train = proximity3d_model::surrogate::data::load_pairs(dir, "train")
        .with_context(|| format!("--calibrate-on {}", dir.display()))?;
    anyhow::ensure!(
        !train.is_empty(),
        "--calibrate-on {}: its train split has no objects",
        dir.display()
    );
    Ok(proximity3d_eval::field_eval::Calibration::fit_to_prior(
        &train,
    ))
}

/// What a model file records of the training run that made it: this command
/// line, its data, the (train, val) objects, the steps and seed, the final
/// (train, val) losses, the time since `t0` and the threads.
pub fn provenance(
    data: Vec<String>,
    objects: (usize, usize),
    steps: usize,
    seed: u64,
    losses: (f32, f32),
    t0: std::time::Instant,
) -> proximity3d_model::prior::Provenance {
    proximity3d_model::prior::Provenance {
        command: std::env::args().collect::<Vec<_>>().join(" "),
        data,
        train_objects: objects.0,
        val_objects: objects.1,
        steps,
        seed,
        final_train_loss: losses.0,
        final_val_loss: losses.1,
        seconds: t0.elapsed().as_secs_f64(),
        machine: format!("{} threads", rayon::current_num_threads()),
    }
}

type Curve = (&'static str, Vec<(f64, f64)>);

/// A named loss curve from a history's records: `f` gives each record's
/// (step, loss).
pub fn curve<T>(name: &'static str, records: &[T], f: impl Fn(&T) -> (usize, f32)) -> Curve {
    let points = records
        .iter()
        .map(|r| {
            let (step, loss) = f(r);
            (step as f64, loss as f64)
        })
        .collect();
    (name, points)
}

/// The training and validation losses over the steps, as a PNG.
pub fn save_loss_curve(
    path: &std::path::Path,
    title: &str,
    train: Curve,
    val: Curve,
) -> anyhow::Result<()> {
    proximity3d_render::figures::loss_curve(&[train, val], title, 900, 500).save_png(path)?;
    Ok(())
}

/// What a training bar shows of a history: (the next step, the step to log
/// as, the losses), or `None` before the first step.
pub type Describe<H> = fn(&H) -> Option<(usize, usize, String)>;

/// The progress bar of a training run: position, ETA, the latest losses and the
/// samples per second; a line every `every` steps where there is no terminal.
pub struct TrainingBar<H> {
    pb: indicatif::ProgressBar,
    start: std::time::Instant,
    first: usize,
    batch: usize,
    every: usize,
    describe: Describe<H>,
}

impl<H> TrainingBar<H> {
    /// A bar for `steps` steps of `batch` samples, resuming at step `first`.
    pub fn new(
        steps: usize,
        first: usize,
        batch: usize,
        every: usize,
        describe: Describe<H>,
    ) -> Self {
        let pb = progress(steps as u64, "");
        pb.set_style(
            indicatif::ProgressStyle::with_template("[{bar:30}] {pos}/{len} ETA {eta} {msg}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
                .progress_chars("=> "),
        );
        pb.set_position(first as u64);
        TrainingBar {
            pb,
            start: std::time::Instant::now(),
            first,
            batch,
            every,
            describe,
        }
    }

    /// Removes the bar.
    pub fn finish(&self) {
        self.pb.finish_and_clear();
    }
}

impl<H> proximity3d_model::train::Monitor<H> for TrainingBar<H> {
    fn step(&mut self, h: &H) -> bool {
        if let Some((next, shown, msg)) = (self.describe)(h) {
            let done = next.saturating_sub(self.first) as f64;
            let rate = done * self.batch as f64 / self.start.elapsed().as_secs_f64().max(1e-9);
            report_step(
                &self.pb,
                shown,
                self.every,
                format!("{msg} {rate:.1} samples/s"),
            );
            self.pb.set_position(next as u64);
        }
        true
    }
    fn message(&mut self, m: &str) {
        self.pb.suspend(|| eprintln!("{m}"));
    }
}

/// Shows a training step's message; without a terminal (nohup, CI logs) the bar
/// is hidden, so every `every`-th step is logged as a line instead.
pub fn report_step(pb: &indicatif::ProgressBar, step: usize, every: usize, msg: String) {
    if pb.is_hidden() && step.is_multiple_of(every) {
        eprintln!("step {step}/{}: {msg}", pb.length().unwrap_or(0));
    }
    pb.set_message(msg);
}
