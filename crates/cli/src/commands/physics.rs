use std::path::PathBuf;

use anyhow::{Context, Result};
use proximity3d_geometry::read_mesh;
use proximity3d_physics::conductor::{check_apart, Conductor};
use proximity3d_physics::{check, maxwell, panelize};
use serde::Serialize;

#[derive(clap::Subcommand)]
pub enum PhysicsCommand {
    /// The Maxwell capacitance matrix (farads) of meshes as perfect conductors, in a
    /// homogeneous medium. Meshes are in metres. C_ii > 0 is conductor i's
    /// capacitance with the others grounded; C_ij < 0 the coupling (docs/physics.md).
    Capacitance(CapacitanceArgs),
    /// The solver against analytic capacitances (sphere, cube, plate, two spheres,
    /// matrix properties); exits non-zero if a row fails.
    Check(CheckArgs),
}

#[derive(clap::Args)]
pub struct CapacitanceArgs {
    /// A conductor's mesh (closed, in metres); repeat for each conductor, in order.
    #[arg(long = "mesh", value_name = "FILE", required = true)]
    meshes: Vec<PathBuf>,
    /// Treat conductor I (0-based, in --mesh order) as a zero-thickness sheet
    /// (a plate or a strip; it may be open). Repeatable.
    #[arg(long = "sheet", value_name = "I")]
    sheets: Vec<usize>,
    /// Conductor I floats: no net charge, unknown potential. The matrix printed is
    /// then the other conductors'. Repeatable.
    #[arg(long = "floating", value_name = "I")]
    floating: Vec<usize>,
    /// Panel budget per conductor: a mesh with more triangles is decimated to it.
    #[arg(long, value_name = "N", default_value_t = 2000)]
    panels: usize,
    /// Relative permittivity of the medium.
    #[arg(long, default_value_t = 1.0)]
    eps_r: f64,
    /// Print one JSON object on stdout.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
pub struct CheckArgs {
    /// Print one JSON object on stdout.
    #[arg(long)]
    json: bool,
}

#[derive(Serialize)]
struct CapacitanceOutput {
    /// Row-major, farads.
    capacitance: Vec<Vec<f64>>,
    /// Conductor indices (in --mesh order) of the matrix's rows and columns.
    conductors: Vec<usize>,
    /// Panels of each conductor, in --mesh order.
    panels: Vec<usize>,
    meshes: Vec<PathBuf>,
    floating: Vec<usize>,
    eps_r: f64,
    asymmetry: f64,
    residual: f64,
    seconds: f64,
}

/// The physics settings from a TOML file (every field optional), or the defaults.
pub fn load_config(
    path: Option<&std::path::Path>,
) -> Result<proximity3d_sim::physics::PhysicsConfig> {
    let cfg: proximity3d_sim::physics::PhysicsConfig =
        super::settings_file(path, "physics settings")?;
    if let Some(path) = path {
        cfg.validate().with_context(|| path.display().to_string())?;
    }
    Ok(cfg)
}

/// The physics settings of `--response R [--physics FILE]`: none for a model
/// that is not physics'; for `physics` the file over the defaults; for
/// `bench-stand-in` the stand-in's settings, or a file that has a readout.
pub fn for_response(
    response: &str,
    file: Option<&std::path::Path>,
) -> Result<Option<proximity3d_sim::physics::PhysicsConfig>> {
    use proximity3d_sim::physics::{PhysicsConfig, STAND_IN};
    match (response, file) {
        ("physics", file) => {
            let cfg = load_config(file)?;
            if let (Some(f), STAND_IN) = (file, cfg.response_name()) {
                anyhow::bail!(
                    "--physics {}: it describes the bench-sensor stand-in (a readout or a \
                     fabrication spread); use --response {STAND_IN}",
                    f.display()
                );
            }
            Ok(Some(cfg))
        }
        (STAND_IN, None) => Ok(Some(PhysicsConfig::bench_stand_in())),
        (STAND_IN, Some(f)) => {
            let cfg = load_config(Some(f))?;
            anyhow::ensure!(
                cfg.readout.is_some(),
                "--physics {}: the bench-sensor stand-in needs a [readout] section",
                f.display()
            );
            Ok(Some(cfg))
        }
        (_, Some(_)) => anyhow::bail!("--physics needs --response physics or {STAND_IN}"),
        _ => Ok(None),
    }
}

pub fn run(c: PhysicsCommand) -> Result<()> {
    match c {
        PhysicsCommand::Capacitance(a) => capacitance(a),
        PhysicsCommand::Check(a) => check_table(a),
    }
}

fn capacitance(a: CapacitanceArgs) -> Result<()> {
    let n = a.meshes.len();
    if let Some(&i) = a.sheets.iter().chain(&a.floating).find(|&&i| i >= n) {
        anyhow::bail!("conductor {i} does not exist: {n} meshes were given, numbered from 0");
    }
    if a.floating.len() >= n {
        anyhow::bail!("at least one conductor must not float");
    }
    let mut conductors = Vec::with_capacity(n);
    let mut scale: f64 = 0.0;
    for (i, path) in a.meshes.iter().enumerate() {
        let mesh = read_mesh(path).with_context(|| format!("reading conductor {i}"))?;
        scale = scale.max(mesh.bbox().extent().length());
        let mesh = panelize::to_budget(&mesh, a.panels)
            .with_context(|| format!("{}: conductor {i}", path.display()))?;
        let name = path.display().to_string();
        let c = if a.sheets.contains(&i) {
            Conductor::sheet(&name, mesh, i)?
        } else {
            Conductor::closed(&name, mesh, i)?
        };
        conductors.push(c);
    }
    check_apart(&conductors, 1e-6 * scale)?;
    let t = std::time::Instant::now();
    let mut c = maxwell(&conductors, a.eps_r)?;
    let panels = c.panels.clone();
    if !a.floating.is_empty() {
        c = c.with_floating(&a.floating)?;
    }
    let out = CapacitanceOutput {
        conductors: (0..n).filter(|i| !a.floating.contains(i)).collect(),
        capacitance: c.matrix,
        panels,
        meshes: a.meshes,
        floating: a.floating,
        eps_r: a.eps_r,
        asymmetry: c.asymmetry,
        residual: c.residual,
        seconds: t.elapsed().as_secs_f64(),
    };
    if a.json {
        return super::print_json(&out);
    }
    println!(
        "Maxwell capacitance matrix (pF), {} panels, ε_r = {}, solved in {:.2} s",
        out.panels.iter().sum::<usize>(),
        out.eps_r,
        out.seconds
    );
    for (r, &i) in out.capacitance.iter().zip(&out.conductors) {
        let cells: Vec<String> = r.iter().map(|x| format!("{:>12.5}", x * 1e12)).collect();
        println!("{:>3} {}  {}", i, cells.join(" "), out.meshes[i].display());
    }
    if !out.floating.is_empty() {
        println!("floating (no net charge): {:?}", out.floating);
    }
    println!("collocation asymmetry {:.2e} (symmetrised)", out.asymmetry);
    Ok(())
}

#[derive(Serialize)]
struct CheckOutput {
    rows: Vec<check::CheckRow>,
    passed: bool,
}

fn check_table(a: CheckArgs) -> Result<()> {
    let rows = check::run()?;
    let passed = rows.iter().all(|r| r.passed);
    let failed = rows.iter().filter(|r| !r.passed).count();
    let total = rows.len();
    if a.json {
        super::print_json(&CheckOutput { rows, passed })?;
    } else {
        println!(
            "{:<34} {:>6} {:>11} {:>11} {:>8} {:>7} {:>7}",
            "case", "panels", "computed", "reference", "error", "limit", "time"
        );
        for r in &rows {
            let limit = r
                .tolerance
                .map_or("-".to_string(), |t| format!("{:.1}%", 100.0 * t));
            println!(
                "{:<34} {:>6} {:>11.6} {:>11.6} {:>7.3}% {:>7} {:>6.2}s {}",
                r.case,
                r.panels,
                r.value,
                r.reference,
                100.0 * r.error,
                limit,
                r.seconds,
                if r.passed { "ok" } else { "FAIL" }
            );
        }
        println!("capacitances in units of 4π ε₀ a (a = 1 m: 111.265 pF)");
    }
    if !passed {
        anyhow::bail!("physics check failed: {failed} of {total} rows");
    }
    Ok(())
}
