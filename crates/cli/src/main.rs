//! `proximity3d`: shape from capacitive proximity on a sensing manifold.
//!
//! A thin layer over the library crates: argument parsing, progress and output.

mod commands;

use clap::{Parser, Subcommand};

/// Recover the 3D shape of a nearby conductive object from a curved capacitive
/// sensor, and simulate, train, evaluate and draw everything on the way.
///
/// Units are SI throughout (metres, radians). Every command has --help; with
/// --json a command prints exactly one JSON object on stdout.
#[derive(Parser)]
#[command(name = "proximity3d", version, about, long_about)]
struct Cli {
    /// Worker threads (default: all cores; at most 8 per core). Results are the
    /// same at any count.
    #[arg(long, global = true, value_name = "N", value_parser = thread_count)]
    threads: Option<usize>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Compare a predicted mesh with a ground truth (docs/metrics.md).
    Metrics(commands::metrics::Args),
    /// Inspect and convert mesh files (OBJ, STL, PLY, OFF in; PLY, OBJ, GLB out).
    #[command(subcommand)]
    Mesh(commands::mesh::MeshCommand),
    /// Seeded procedural shapes: the built-in data source that needs no files.
    #[command(subcommand)]
    Shapes(commands::shapes::ShapesCommand),
    /// Sensing manifolds: describe, export or draw a preset or a manifold file.
    #[command(subcommand)]
    Sensor(commands::sensor::SensorCommand),
    /// Electrostatics: capacitance matrices of meshes, and the solver's validation.
    #[command(subcommand)]
    Physics(commands::physics::PhysicsCommand),
    /// Parallel-jaw grasps: plan on a mesh, and the application table over a
    /// dataset (docs/grasp.md).
    #[command(subcommand)]
    Grasp(commands::grasp::GraspCommand),
    /// Simulate posed proximity fields of a mesh (valid views or given poses).
    Simulate(commands::simulate::Args),
    /// Import hardware scans in the reference's units; inspect scans files.
    #[command(subcommand)]
    Scans(commands::scans::ScansCommand),
    /// Build, summarise and check training datasets.
    #[command(subcommand)]
    Dataset(commands::dataset::DatasetCommand),
    /// Draw pictures of meshes and scans files.
    #[command(subcommand)]
    Render(commands::render::RenderCommand),
    /// The shape prior: round-trip, encode and decode meshes; the extraction oracle.
    #[command(subcommand)]
    Prior(commands::prior::PriorCommand),
    /// Train the networks.
    #[command(subcommand)]
    Train(commands::train::TrainCommand),
    /// Reconstruct a mesh from posed proximity fields with a trained reconstructor.
    Reconstruct(commands::recon::ReconstructArgs),
    /// Evaluate reconstructors (and the proximity hull) on a dataset split: the
    /// paper's table, per-object metrics, galleries and a report.
    Eval(commands::eval::Args),
    /// Score predicted fields (calibrated g, physics, surrogates) against a
    /// reference dataset's fields at the same poses: the paper's Table 2.
    CompareFields(commands::fields::Args),
    /// The whole pipeline on one object: simulate 64 views, reconstruct with the
    /// bundled models, compare with the ground truth and the proximity hull, and
    /// draw it (out/demo by default).
    Demo(commands::demo::Args),
}

/// Parses `--threads`: 1 up to 8 per core (more only adds switching, and a huge
/// count would spend minutes creating threads).
fn thread_count(s: &str) -> Result<usize, String> {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let max = 8 * cores;
    match s.parse::<usize>() {
        Ok(n) if (1..=max).contains(&n) => Ok(n),
        Ok(n) => Err(format!(
            "{n} is outside 1..={max} (8 per core, {cores} cores here)"
        )),
        Err(e) => Err(format!("{s:?}: {e}")),
    }
}

/// The error and its causes, each said once: many errors already include their
/// source's message, which `{:#}` would print a second time.
fn error_chain(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in e.chain() {
        let s = cause.to_string();
        if out.contains(&s) {
            continue;
        }
        if !out.is_empty() {
            out += ": ";
        }
        out += &s;
    }
    out
}

/// Output piped into a reader that stops early (`| head`) ends the program
/// quietly, as other command-line tools do, instead of `println!` panicking on
/// the broken pipe: Rust starts programs with SIGPIPE ignored.
fn default_sigpipe() {
    #[cfg(unix)]
    // SAFETY: restores the default disposition of one signal before any thread
    // starts; nothing else in the program handles SIGPIPE.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

fn main() {
    default_sigpipe();
    proximity3d_model::alloc::reuse_freed_memory();
    let cli = Cli::parse();
    if let Some(n) = cli.threads {
        if let Err(e) = rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build_global()
        {
            eprintln!("error: --threads {n}: {e}");
            std::process::exit(2);
        }
    }
    let result = match cli.command {
        Command::Metrics(a) => commands::metrics::run(a),
        Command::Mesh(c) => commands::mesh::run(c),
        Command::Shapes(c) => commands::shapes::run(c),
        Command::Sensor(c) => commands::sensor::run(c),
        Command::Simulate(a) => commands::simulate::run(a),
        Command::Scans(c) => commands::scans::run(c),
        Command::Dataset(c) => commands::dataset::run(c),
        Command::Render(c) => commands::render::run(c),
        Command::Prior(c) => commands::prior::run(c),
        Command::Train(c) => commands::train::run(c),
        Command::Reconstruct(a) => commands::recon::reconstruct(a),
        Command::Eval(a) => commands::eval::run(a),
        Command::CompareFields(a) => commands::fields::run(a),
        Command::Demo(a) => commands::demo::run(a),
        Command::Physics(c) => commands::physics::run(c),
        Command::Grasp(c) => commands::grasp::run(c),
    };
    if let Err(e) = result {
        eprintln!("error: {}", error_chain(&e));
        std::process::exit(1);
    }
}

#[cfg(test)]
mod tests {
    use super::Cli;
    use clap::CommandFactory;

    /// Every flag and positional of every command explains itself in `--help`.
    #[test]
    fn every_argument_has_help() {
        fn walk(cmd: &clap::Command, path: &str, missing: &mut Vec<String>) {
            for a in cmd.get_arguments() {
                if a.get_help().is_none() && a.get_long_help().is_none() {
                    missing.push(format!("{path} {}", a.get_id()));
                }
            }
            for s in cmd.get_subcommands() {
                walk(s, &format!("{path} {}", s.get_name()), missing);
            }
        }
        let cmd = Cli::command();
        cmd.clone().debug_assert();
        let mut missing = Vec::new();
        walk(&cmd, "proximity3d", &mut missing);
        assert!(missing.is_empty(), "arguments without help: {missing:#?}");
    }
}
