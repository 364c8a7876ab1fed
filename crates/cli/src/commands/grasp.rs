use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use proximity3d_geometry::{read_mesh, Similarity, Taubin};
use proximity3d_grasp::{plan, Grasp, GraspObject, Gripper, PlanOptions, PlanReport};
use serde::Serialize;

#[derive(clap::Subcommand)]
pub enum GraspCommand {
    /// Plan parallel-jaw grasps on a closed mesh: antipodal pairs, approaches,
    /// collision of the open gripper, jaws closed on the surface, force closure and
    /// the Ferrari–Canny ε, best first (docs/grasp.md). "No grasp" is a result,
    /// not an error.
    Plan(PlanArgs),
    /// The paper's application table: for each object of a dataset split, proxies
    /// from V of its scans (the reconstruction, the convex hull of the felt points,
    /// their minimum-volume box and axis-aligned box, and the truth), the same
    /// planner on each, and every planned grasp executed on the true mesh.
    /// Writes table.md, summary.json, grasps.csv and pictures; reruns reuse
    /// results/ (docs/grasp.md).
    Eval(EvalArgs),
}

#[derive(clap::Args)]
pub struct EvalArgs {
    /// The dataset (`dataset build`).
    #[arg(long)]
    data: PathBuf,
    /// The split whose objects are grasped.
    #[arg(long, default_value = "test")]
    split: String,
    /// Views per object V.
    #[arg(long, default_value_t = 64)]
    views: usize,
    /// The reconstructor. Default: the bundled model for the dataset's sensor.
    #[arg(long)]
    model: Option<PathBuf>,
    #[command(flatten)]
    prior: super::PriorArg,
    #[command(flatten)]
    resolution: super::ResolutionArg,
    /// Refinement steps of the reconstruction (0: the network alone).
    #[arg(long, default_value_t = proximity3d_model::recon::RefineConfig::default().steps)]
    refine: usize,
    /// Grasps executed per proxy and object (the plan's top K).
    #[arg(long, default_value_t = 5)]
    top: usize,
    /// Candidate grasps judged per proxy.
    #[arg(long, default_value_t = 100)]
    candidates: usize,
    #[command(flatten)]
    ranking: RankingArgs,
    /// Gripper settings (TOML; docs/grasp.md).
    #[arg(long, value_name = "FILE")]
    gripper: Option<PathBuf>,
    /// Also the shake test of every grasp that succeeds on the truth: the jaws
    /// close on it with a bounded grip force in a rigid-body simulation, then
    /// tugs of 1 g pull it six ways (docs/grasp.md). Adds the "held in the shake"
    /// column.
    #[arg(long)]
    shake: bool,
    /// The shake test's settings (TOML: grip_force, density, tug_g, ...;
    /// docs/grasp.md); implies --shake.
    #[arg(long, value_name = "FILE")]
    shake_config: Option<PathBuf>,
    /// Only the first N objects of the split.
    #[arg(long)]
    limit: Option<usize>,
    /// Seed of the view subsets and of the planner.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Taubin smoothing passes (λ 0.5, μ −0.53) on the reconstruction before it
    /// is planned on, so that the planner does not read the refinement's
    /// millimetre bumps as surface (docs/grasp.md); 0 plans on it as it is.
    #[arg(long, default_value_t = Taubin::default().iterations)]
    smooth: usize,
    /// Objects in the picture (spread from the reconstruction's best to worst).
    #[arg(long, default_value_t = 6)]
    gallery: usize,
    /// The report folder.
    #[arg(long)]
    out: PathBuf,
    /// Print the summary as one JSON object on stdout.
    #[arg(long)]
    json: bool,
}

/// How the planner ranks its successes (`grasp plan` and `grasp eval` alike).
#[derive(clap::Args)]
pub struct RankingArgs {
    /// Perturbed copies of each of the 16 best successful grasps judged to
    /// rank them by robust ε, the mean ε around the frame (centre σ 2 mm,
    /// rotation σ 5°; docs/grasp.md); 0, the default, ranks by ε alone.
    #[arg(long, default_value_t = PlanOptions::default().robust)]
    robust: usize,
    /// Smoothly deformed copies of the proxy on which each of the 16 best
    /// successful grasps is judged again, ranked then by its mean ε over them
    /// (with --robust's frame copies, if any): a grasp that holds only on the
    /// proxy's exact surface ranks lower (docs/grasp.md, "Robust ranking").
    /// 0, the default: none.
    #[arg(long, default_value_t = PlanOptions::default().shape_copies)]
    shape_copies: usize,
    /// The deformed copies' displacement along the normals, σ in metres.
    #[arg(long, default_value_t = PlanOptions::default().shape_sigma)]
    shape_sigma: f64,
}

impl RankingArgs {
    /// The planner's settings with this ranking.
    fn options(&self, candidates: usize, top: usize, seed: u64) -> PlanOptions {
        PlanOptions {
            candidates,
            top,
            seed,
            robust: self.robust,
            shape_copies: self.shape_copies,
            shape_sigma: self.shape_sigma,
            ..PlanOptions::default()
        }
    }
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
    #[command(flatten)]
    ranking: RankingArgs,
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
    /// Taubin smoothing passes (λ 0.5, μ −0.53) before planning: for a
    /// reconstruction, whose small bumps the planner would read as surface
    /// (`grasp eval` smooths its reconstructions by 10). 0 plans on the mesh as
    /// it is.
    #[arg(long, default_value_t = 0)]
    smooth: usize,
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
    let g: Gripper = super::settings_file(path, "gripper settings")?;
    if let Some(path) = path {
        g.validate().with_context(|| path.display().to_string())?;
    }
    Ok(g)
}

/// The shake test's settings from a TOML file (every field optional), or the defaults.
fn load_shake(path: Option<&Path>) -> Result<proximity3d_grasp::ShakeConfig> {
    let c: proximity3d_grasp::ShakeConfig = super::settings_file(path, "shake settings")?;
    if let Some(path) = path {
        c.validate().with_context(|| path.display().to_string())?;
    }
    Ok(c)
}

pub fn run(c: GraspCommand) -> Result<()> {
    match c {
        GraspCommand::Plan(a) => plan_command(a),
        GraspCommand::Eval(a) => eval_command(a),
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
            let t = Similarity {
                scale: s,
                translation: [0.0; 3],
            };
            mesh.transform(&t);
            t
        }
    };
    mesh.taubin_smooth(&Taubin::passes(a.smooth));
    let name = a.mesh.display().to_string();
    let object = GraspObject::new(&name, mesh)?;
    let opts = a.ranking.options(a.candidates, a.top, a.seed);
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
    proximity3d_render::figures::scene(&parts, dir, None, title, size)
}

fn file_name(p: &Path) -> String {
    p.file_name()
        .map(|f| f.to_string_lossy().into_owned())
        .unwrap_or_else(|| p.display().to_string())
}

fn eval_command(a: EvalArgs) -> Result<()> {
    use proximity3d_eval::grasp_eval::{self, GraspEvalSpec, Reconstruction, PROXIES};
    let gripper = load_gripper(a.gripper.as_deref())?;
    let manifest = proximity3d_sim::dataset::DatasetManifest::read(&a.data)?;
    let model_dir = match &a.model {
        Some(m) => m.clone(),
        None => {
            let sensor = manifest.load_sensor(&a.data)?;
            super::bundled_model(&format!("recon-{}", sensor.name))?
        }
    };
    let model = proximity3d_model::recon::Reconstructor::load(&model_dir)
        .with_context(|| format!("loading the model in {}", model_dir.display()))?;
    let prior = a.prior.load()?;
    let recon = Reconstruction {
        model: &model,
        prior: &prior,
        refine: (a.refine > 0).then(|| proximity3d_model::recon::RefineConfig {
            steps: a.refine,
            ..Default::default()
        }),
    };
    let spec = GraspEvalSpec {
        data: a.data.clone(),
        split: a.split.clone(),
        views: a.views,
        limit: a.limit,
        seed: a.seed,
        resolution: a.resolution.voxels,
        gripper,
        plan: a.ranking.options(a.candidates, a.top, a.seed),
        felt_threshold: proximity3d_model::recon::evidence::EvidenceOptions::default().threshold,
        shake: (a.shake || a.shake_config.is_some())
            .then(|| load_shake(a.shake_config.as_deref()))
            .transpose()?,
        smooth: Taubin::passes(a.smooth),
    };
    let total = manifest
        .split(&a.split)
        .len()
        .min(a.limit.unwrap_or(usize::MAX));
    let pb = super::progress(total as u64, "grasp eval");
    let report = grasp_eval::run(&spec, Some(&recon), &a.out, &|o, cached| {
        let rates: Vec<String> = o
            .proxies
            .iter()
            .map(|p| format!("{} {:.0}%", p.proxy, 100.0 * p.rate))
            .collect();
        pb.set_message(format!(
            "{}{}: {}",
            proximity3d_eval::short_name(&o.object, 24),
            if cached { " (cached)" } else { "" },
            rates.join(", ")
        ));
        pb.inc(1);
    })?;
    pb.finish_and_clear();
    let table = grasp_eval::table_markdown(&report);
    let write = |name: &str, text: &str| -> Result<()> {
        let p = a.out.join(name);
        proximity3d_geometry::io::atomic_write(&p, text.as_bytes())
            .with_context(|| format!("writing {}", p.display()))
    };
    write("table.md", &table)?;
    let summary = serde_json::json!({"all": report.rows, "graspable": report.graspable});
    write("summary.json", &serde_json::to_string_pretty(&summary)?)?;
    write("grasps.csv", &grasp_eval::grasps_csv(&report)?)?;
    let pic = a.out.join("grasps.png");
    gallery_picture(&a, &report, &spec.gripper, &PROXIES)?
        .save_png(&pic)
        .with_context(|| format!("writing {}", pic.display()))?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        print!("{table}");
        println!(
            "\nwrote {}: table.md, summary.json, grasps.csv, grasps.png",
            a.out.display()
        );
    }
    Ok(())
}

/// For objects spread from the reconstruction's best rate to its worst: per
/// proxy, its best grasp on the proxy (top) above the same gripper pose on the
/// truth (bottom), the fingers green where it held and red where it did not.
fn gallery_picture(
    a: &EvalArgs,
    report: &proximity3d_eval::grasp_eval::GraspReport,
    gripper: &Gripper,
    proxies: &[&str],
) -> Result<proximity3d_render::Canvas> {
    let mut order: Vec<&proximity3d_eval::grasp_eval::ObjectGrasps> =
        report.objects.iter().collect();
    order.sort_by(|x, y| {
        let r = |o: &proximity3d_eval::grasp_eval::ObjectGrasps| {
            o.proxies.first().map_or(0.0, |p| p.rate)
        };
        r(y).total_cmp(&r(x)).then(x.object.cmp(&y.object))
    });
    let chosen = proximity3d_eval::spread(&order, a.gallery);
    let size = 220;
    let mut panels = Vec::new();
    for o in &chosen {
        let truth_path = proximity3d_sim::dataset::DatasetManifest::mesh_path(&a.data, &o.object);
        let truth =
            read_mesh(&truth_path).with_context(|| format!("reading {}", truth_path.display()))?;
        // One camera per object, on the truth with room for the fingers, so that
        // a proxy sits where it does relative to the truth.
        let (c, r) = proximity3d_render::figures::bounds_ball(truth.vertices.iter().copied());
        let ball = Some((c, r + gripper.finger_depth));
        let mut tops = Vec::new();
        let mut bottoms = Vec::new();
        for (k, name) in proxies.iter().enumerate() {
            let p = &o.proxies[k];
            let mesh = if *name == "truth" {
                Some(truth.clone())
            } else {
                read_mesh(
                    a.out
                        .join("proxies")
                        .join(&o.object)
                        .join(format!("{name}.ply")),
                )
                .ok()
            };
            let short = proximity3d_eval::short_name(&o.object, 16);
            let caption = format!("{short} {name} {:.0}%", 100.0 * p.rate);
            let best = p.grasps.first();
            let (body, held) = match best {
                Some(g) => {
                    let f = proximity3d_grasp::GraspFrame {
                        center: g.center.into(),
                        axis: g.axis.into(),
                        approach: g.approach.into(),
                    };
                    (
                        Some(gripper.body(&f, g.width, false)),
                        g.outcome == "success",
                    )
                }
                None => (None, false),
            };
            let colour = if held {
                [0.2, 0.7, 0.3]
            } else {
                [0.85, 0.25, 0.2]
            };
            let grey = [0.72, 0.72, 0.74];
            let mut top_parts: Vec<(&proximity3d_geometry::TriMesh, [f32; 3])> = Vec::new();
            if let Some(m) = &mesh {
                top_parts.push((m, [0.55, 0.65, 0.85]));
            }
            let mut bottom_parts = vec![(&truth, grey)];
            if let Some(b) = &body {
                top_parts.push((b, [0.3, 0.3, 0.35]));
                bottom_parts.push((b, colour));
            }
            let caption = if p.error.is_some() {
                format!("{short} {name}: failed")
            } else {
                caption
            };
            tops.push(if top_parts.is_empty() {
                proximity3d_render::Canvas::new(size, size, [1.0; 3])
            } else {
                proximity3d_render::figures::scene(&top_parts, None, ball, &caption, size)
            });
            bottoms.push(proximity3d_render::figures::scene(
                &bottom_parts,
                None,
                ball,
                if held {
                    "on the truth: held"
                } else {
                    "on the truth: failed"
                },
                size,
            ));
        }
        panels.extend(tops);
        panels.extend(bottoms);
    }
    Ok(proximity3d_render::figures::grid(&panels, proxies.len()))
}
