use std::path::PathBuf;

use anyhow::{Context, Result};
use proximity3d_sim::{ReferenceSensor, ScanSet};
use serde::Serialize;

#[derive(clap::Subcommand)]
pub enum ScansCommand {
    /// Import hardware scans (JSON, docs/formats.md) with the reference code's
    /// sensor config: raw readouts (`readout`, V × rows·cols) are standardised
    /// as (raw · multiplier + bias − mean) / std, the active channels are put in
    /// the manifold's order, and the field units are recorded in the scans
    /// file. A model reads only scans in the units it was trained on.
    Import {
        /// The scans (.json) with `readout`, or with `fields` already normalised.
        file: PathBuf,
        /// The sensor config (.toml) in the reference's format; the manifold
        /// JSON it names is read from beside it.
        #[arg(long)]
        sensor: PathBuf,
        /// The manifold's positions are unitless: they are scaled by this radius
        /// (m), as in `sensor import`. Use the same radius for scans and models.
        #[arg(long, default_value_t = proximity3d_sensor::reference::DEFAULT_RADIUS)]
        radius: f64,
        /// Output scans file (.safetensors or .json).
        #[arg(long)]
        out: PathBuf,
        /// Print the result as one JSON object on stdout.
        #[arg(long)]
        json: bool,
    },
    /// What a scans file holds: sensor, views, field units and range, warnings.
    Info {
        /// A scans file (.safetensors or .json).
        file: PathBuf,
        /// Print the result as one JSON object on stdout.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Serialize)]
struct Info {
    file: PathBuf,
    sensor: String,
    sensor_hash: String,
    channels: usize,
    views: usize,
    response_model: String,
    field_units: String,
    field_min: f32,
    field_max: f32,
    field_mean: f64,
    warnings: Vec<String>,
}

fn info(file: PathBuf, s: &ScanSet) -> Info {
    let all = || s.fields.iter().flatten().copied();
    let count = (s.views() * s.channels).max(1);
    Info {
        file,
        sensor: s.sensor_name.clone(),
        sensor_hash: s.sensor_hash.clone(),
        channels: s.channels,
        views: s.views(),
        response_model: s.response_model.clone(),
        field_units: s.field_units.id(),
        field_min: all().fold(f32::INFINITY, f32::min),
        field_max: all().fold(f32::NEG_INFINITY, f32::max),
        field_mean: all().map(f64::from).sum::<f64>() / count as f64,
        warnings: s.field_warnings(),
    }
}

fn print(i: &Info, what: &str) {
    println!(
        "{what} {} ({} views × {} channels of sensor '{}', {}; fields {} in [{:.4}, {:.4}], mean {:.4})",
        i.file.display(),
        i.views,
        i.channels,
        i.sensor,
        i.response_model,
        i.field_units,
        i.field_min,
        i.field_max,
        i.field_mean
    );
    for w in &i.warnings {
        eprintln!("warning: {w}");
    }
}

pub fn run(c: ScansCommand) -> Result<()> {
    match c {
        ScansCommand::Import {
            file,
            sensor,
            radius,
            out,
            json,
        } => {
            super::check_output("--out", &out, super::Output::Ext(&["safetensors", "json"]))?;
            anyhow::ensure!(
                sensor.extension().and_then(|e| e.to_str()) == Some("toml"),
                "--sensor {}: give the reference's sensor config (.toml), which holds the normalisation",
                sensor.display()
            );
            let (m, manifold, config) = proximity3d_sensor::reference::load(&sensor, radius)?;
            let config = config.context("a sensor config names its manifold")?;
            let set = ScanSet::import(
                &file,
                ReferenceSensor {
                    sensor: &m,
                    manifold: &manifold,
                    config: &config,
                },
            )?;
            set.write(&out)?;
            let i = info(out, &set);
            if json {
                return super::print_json(&i);
            }
            print(&i, "wrote");
            Ok(())
        }
        ScansCommand::Info { file, json } => {
            let set = ScanSet::read(&file)?;
            let i = info(file, &set);
            if json {
                return super::print_json(&i);
            }
            print(&i, "scans");
            Ok(())
        }
    }
}
