pub mod dataset;
pub mod mesh;
pub mod metrics;
pub mod prior;
pub mod render;
pub mod sensor;
pub mod shapes;
pub mod simulate;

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
