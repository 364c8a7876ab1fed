use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use proximity3d_geometry::{read_mesh, Similarity};
use proximity3d_grasp::{plan, Grasp, GraspObject, Gripper, PlanOptions, PlanReport};
use serde::Serialize;

#[derive(clap::Subcommand)]
pub enum GraspCommand {
    /// Plan parallel-jaw grasps on a closed mesh: antipodal pairs, approaches,
    /// collision of the open gripper, jaws closed on the surface, force closure and
    /// the Ferrari–Canny ε, best first (docs/grasp.md). "No grasp" is a result,
    /// not an error.
    Plan(PlanArgs),
}

#[derive(clap::Args)]
pub struct PlanArgs {
    /// The object's mesh (closed).
    #[arg(long)]
    mesh: PathBuf,
    /// Grasps to return, best first.
    #[arg(long, default_value_t = 10)]
    top: usize,
    /// Candidate grasps to judge (antipodal pairs × approaches).
    #[arg(long, default_value_t = 100)]
    candidates: usize,
    /// The mesh's length unit: m, cm or mm. The output is in it too.
    #[arg(long, default_value = "m", conflicts_with = "size")]
    units: String,
    /// Instead of --units: scale the object so that its longest side is this
    /// many metres (the datasets' objects are 0.07–0.12). The output is still in
    /// the mesh's own units.
    #[arg(long, value_name = "METRES")]
    size: Option<f64>,
    /// Gripper settings (TOML, every field optional; docs/grasp.md). Default: a
    /// Robotiq 2F-85 with μ = 0.5.
    #[arg(long, value_name = "FILE")]
    gripper: Option<PathBuf>,
    /// Seed of the sampler.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Also draw the best grasps on the object (PNG).
    #[arg(long, value_name = "FILE")]
    png: Option<PathBuf>,
    /// Print one JSON object on stdout.
    #[arg(long)]
    json: bool,
}

#[derive(Serialize)]
struct PlanOutput {
    grasps: Vec<Grasp>,
    mesh: PathBuf,
    /// Metres per mesh unit.
    metres_per_unit: f64,
    report: PlanReport,
    gripper: Gripper,
    seconds: f64,
}

/// The gripper settings from a TOML file (every field optional), or the defaults.
pub fn load_gripper(path: Option<&Path>) -> Result<Gripper> {
    let Some(path) = path else {
        return Ok(Gripper::default());
    };
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let g: Gripper = toml::from_str(&text)
        .with_context(|| format!("{}: not gripper settings", path.display()))?;
    g.validate().with_context(|| path.display().to_string())?;
    Ok(g)
}

pub fn run(c: GraspCommand) -> Result<()> {
    match c {
        GraspCommand::Plan(a) => plan_command(a),
    }
}

fn plan_command(a: PlanArgs) -> Result<()> {
    let gripper = load_gripper(a.gripper.as_deref())?;
    let mut mesh = read_mesh(&a.mesh).with_context(|| format!("reading {}", a.mesh.display()))?;
    // To metres: by the stated unit or by the requested size.
    let to_metres = match a.size {
        Some(size) => {
            if !(size.is_finite() && size > 0.0) {
                anyhow::bail!("--size {size}: must be a positive length in metres");
            }
            mesh.normalize(size)
                .with_context(|| format!("scaling {}", a.mesh.display()))?
        }
        None => {
            let s = match a.units.as_str() {
                "m" => 1.0,
                "cm" => 0.01,
                "mm" => 0.001,
                u => anyhow::bail!("--units {u}: expected m, cm or mm"),
            };
            mesh.transform(&Similarity {
                scale: s,
                translation: [0.0; 3],
            });
            Similarity {
                scale: s,
                translation: [0.0; 3],
            }
        }
    };
    let name = a.mesh.display().to_string();
    let object = GraspObject::new(&name, mesh)?;
    let opts = PlanOptions {
        candidates: a.candidates,
        top: a.top,
        seed: a.seed,
        ..PlanOptions::default()
    };
    let clock = std::time::Instant::now();
    let (grasps, report) = plan(&object, &gripper, &opts)?;
    let seconds = clock.elapsed().as_secs_f64();
    if let Some(png) = &a.png {
        let title = format!("{}: {} grasps", file_name(&a.mesh), grasps.len());
        grasp_picture(object.mesh(), &grasps, &gripper, &title, 640)
            .save_png(png)
            .with_context(|| format!("writing {}", png.display()))?;
    }
    // Back to the mesh's units.
    let back = to_metres.inverse();
    let shown: Vec<Grasp> = grasps
        .iter()
        .map(|g| g.scaled(back.scale, back.translation.into()))
        .collect();
    if a.json {
        let out = PlanOutput {
            grasps: shown,
            mesh: a.mesh.clone(),
            metres_per_unit: to_metres.scale,
            report,
            gripper,
            seconds,
        };
        println!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(());
    }
    println!(
        "{}: {} pairs, {} candidates judged in {:.3} s",
        a.mesh.display(),
        report.pairs,
        report.candidates,
        seconds
    );
    let outcomes: Vec<String> = report
        .outcomes
        .iter()
        .map(|(k, v)| format!("{k} {v}"))
        .collect();
    println!("  outcomes: {}", outcomes.join(", "));
    if shown.is_empty() {
        println!(
            "no grasp: no candidate was collision-free, on the pads and above ε {}",
            gripper.min_epsilon
        );
        return Ok(());
    }
    println!("  rank  epsilon  width      centre (mesh units)");
    for (i, g) in shown.iter().enumerate() {
        println!(
            "  {:>4}  {:.4}   {:<9.4}  [{:.4}, {:.4}, {:.4}]",
            i + 1,
            g.epsilon,
            g.width,
            g.center[0],
            g.center[1],
            g.center[2]
        );
    }
    Ok(())
}

/// The object grey; the best grasp's fingers and palm in the first category
/// colour, the next two grasps' fingers alone in the next colours (a palm would
/// hide the object).
pub fn grasp_picture(
    mesh: &proximity3d_geometry::TriMesh,
    grasps: &[Grasp],
    gripper: &Gripper,
    title: &str,
    size: usize,
) -> proximity3d_render::Canvas {
    let bodies: Vec<_> = grasps
        .iter()
        .take(3)
        .enumerate()
        .map(|(i, g)| gripper.body(&g.frame(), g.width, i == 0))
        .collect();
    let mut parts = vec![(mesh, [0.72, 0.72, 0.74])];
    for (i, b) in bodies.iter().enumerate() {
        parts.push((b, proximity3d_render::category_colour(i)));
    }
    // From in front of the best grasp's fingertips, a little to the side: the
    // object shows between the jaws.
    let dir = grasps.first().map(|g| {
        let f = g.frame();
        f.approach + 0.5 * f.binormal() + 0.25 * f.axis
    });
    proximity3d_render::figures::scene(&parts, dir, title, size)
}

fn file_name(p: &Path) -> String {
    p.file_name()
        .map(|f| f.to_string_lossy().into_owned())
        .unwrap_or_else(|| p.display().to_string())
}
