//! `demo`: the whole pipeline on one object with the bundled models.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use proximity3d_geometry::metrics::{evaluate, MetricOptions, Metrics};
use proximity3d_geometry::procedural::{generate, generate_hand, Family, ProceduralOptions};
use proximity3d_geometry::{read_mesh, write_mesh, TriMesh};
use proximity3d_model::prior::Prior;
use proximity3d_model::recon::{Reconstructor, RefineConfig, RefineReport};
use proximity3d_render::figures;
use proximity3d_sim::hull::{hull_of_scans, HullOptions};
use proximity3d_sim::scanner::{object_key, ScanConfig, Scanner};
use proximity3d_sim::{GeometricPrior, GeometricPriorConfig, ScanSet, Scene};
use serde::Serialize;

/// The sensor the demo simulates by default: the hardware's dome, whose
/// reconstructor is bundled as `models/recon-hemisphere`.
const DEMO_SENSOR: &str = "hemisphere";

#[derive(clap::Args)]
pub struct Args {
    /// An object to scan (normalised to 0.10 m); default: a procedural shape.
    #[arg(long)]
    mesh: Option<PathBuf>,
    /// The procedural family when no --mesh is given (`shapes list`), or `hand`.
    #[arg(long, default_value = "branched")]
    family: String,
    /// Seed of the procedural shape and of the scan's poses.
    #[arg(long, default_value_t = 3)]
    seed: u64,
    /// Views to simulate and reconstruct from.
    #[arg(long, default_value_t = 64)]
    views: usize,
    /// The sensor that scans the object: a preset (hemisphere,
    /// hemisphere-gnomonic, palm, elbow) or a manifold file (with --model).
    /// Every preset has a bundled reconstructor; for a manifold file without
    /// one (and no --model) the demo shows the proximity hull alone and says
    /// so.
    #[arg(long, default_value = DEMO_SENSOR)]
    sensor: String,
    /// A reconstructor (default: the bundled one for the sensor, `models/recon-SENSOR`).
    #[arg(long)]
    model: Option<PathBuf>,
    #[command(flatten)]
    prior: super::PriorArg,
    #[command(flatten)]
    resolution: super::ResolutionArg,
    /// Refinement steps after the network (docs/recon.md, "Refinement"); 0
    /// shows the network alone.
    #[arg(long, default_value_t = RefineConfig::default().steps)]
    refine: usize,
    /// Output folder: the meshes, scans.safetensors, metrics.json and the pictures.
    #[arg(long, default_value = "out/demo")]
    out: PathBuf,
    /// Print the result as one JSON object on stdout.
    #[arg(long)]
    json: bool,
}

#[derive(Serialize)]
struct Summary {
    object: String,
    sensor: String,
    views: usize,
    out: PathBuf,
    files: Vec<PathBuf>,
    /// The reconstructor that made the reconstruction.
    model: Option<PathBuf>,
    /// The reconstruction shown: refined unless --refine 0.
    reconstruction: Option<Metrics>,
    /// The network alone, when the reconstruction is refined.
    network: Option<Metrics>,
    /// What the refinement did.
    refine: Option<RefineReport>,
    hull: Metrics,
    reconstruction_note: Option<String>,
    seconds: f64,
}

pub fn run(a: Args) -> Result<()> {
    let t0 = Instant::now();
    let sensor = super::load_sensor(&a.sensor)?;
    let (name, mut mesh) = match &a.mesh {
        Some(p) => (p.display().to_string(), read_mesh(p)?),
        None if a.family == "hand" => {
            let opts = ProceduralOptions {
                resolution: 96,
                size: 0.1,
                rotate: true,
            };
            (
                format!("procedural hand (seed {})", a.seed),
                generate_hand(a.seed, &opts),
            )
        }
        None => {
            let f = Family::ALL
                .iter()
                .copied()
                .find(|f| f.name() == a.family)
                .with_context(|| format!("--family {}: see `shapes list`", a.family))?;
            let m = generate(
                f,
                a.seed,
                &ProceduralOptions {
                    resolution: 96,
                    size: 0.1,
                    rotate: true,
                },
            );
            (format!("procedural {} (seed {})", f.name(), a.seed), m)
        }
    };
    mesh.normalize(0.10)
        .with_context(|| format!("normalising {name}"))?;
    // The folder only once the input is known to be good: a failed demo leaves
    // nothing behind.
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    // Simulate the views.
    let prior_cfg = GeometricPriorConfig::default();
    let gp = GeometricPrior::new(prior_cfg);
    let scanner = Scanner::new(&gp, &sensor, ScanConfig::default());
    let scene = Scene::new(mesh.clone());
    let views = scanner
        .scan(&scene, a.seed, object_key(&mesh), a.views.max(1))
        .with_context(|| format!("scanning {name}"))?;
    let metadata = std::collections::BTreeMap::from([
        ("prior".to_string(), serde_json::to_string(&prior_cfg)?),
        ("object".to_string(), name.clone()),
    ]);
    let scans = ScanSet::from_views(
        &sensor,
        "prior",
        views.iter().map(|v| v.pose).collect(),
        views.iter().map(|v| v.field.clone()).collect(),
        metadata,
    );
    let p = |f: &str| a.out.join(f);
    let mut files = Vec::new();
    scans.write_safetensors(&p("scans.safetensors"))?;
    write_mesh(p("object.ply"), &mesh)?;
    files.extend([p("scans.safetensors"), p("object.ply")]);
    let opts = MetricOptions::default();
    // The network, if a model is there.
    let prior_dir = a.prior.folder().ok();
    let model_dir = match &a.model {
        Some(d) => Some(d.clone()),
        None => super::bundled_model(&format!("recon-{}", sensor.name)).ok(),
    };
    let all: Vec<usize> = (0..scans.fields.len()).collect();
    let mut network = None;
    let mut refine_report = None;
    let model_used = model_dir.clone();
    let (recon, note): (Option<TriMesh>, Option<String>) = match (model_dir, prior_dir) {
        (Some(md), Some(pd)) => {
            let model = Reconstructor::load(&md)?;
            let prior = Prior::load(&pd)?;
            let (m, pred) = model.reconstruct(&scans, &all, &prior, a.resolution.voxels)?;
            if m.faces.is_empty() {
                (None, Some("the model found no occupied cell".into()))
            } else if a.refine > 0 {
                let cfg = RefineConfig {
                    steps: a.refine,
                    ..RefineConfig::default()
                };
                let pb = super::progress(a.refine as u64, "refining");
                let (r, _, report) = model.refine_prediction(
                    &scans,
                    &all,
                    &prior,
                    &pred,
                    a.resolution.voxels,
                    &cfg,
                    &mut |step, _| pb.set_position(step as u64 + 1),
                )?;
                pb.finish_and_clear();
                network = Some(m);
                refine_report = Some(report);
                (Some(r), None)
            } else {
                (Some(m), None)
            }
        }
        _ => (
            None,
            Some(format!(
                "no bundled reconstructor for sensor '{}' or no prior found: showing the proximity hull only",
                sensor.name
            )),
        ),
    };
    let network_metrics = match &network {
        Some(m) => {
            write_mesh(p("network.ply"), m)?;
            files.push(p("network.ply"));
            Some(evaluate(m, &mesh, &opts)?)
        }
        None => None,
    };
    let recon_metrics = match &recon {
        Some(m) => {
            write_mesh(p("reconstruction.ply"), m)?;
            write_mesh(p("reconstruction.glb"), m)?;
            files.extend([p("reconstruction.ply"), p("reconstruction.glb")]);
            Some(evaluate(m, &mesh, &opts)?)
        }
        None => None,
    };
    // The classical baseline from the same views.
    let hull = hull_of_scans(
        &sensor,
        &scans,
        &all,
        &HullOptions {
            resolution: 80,
            ..Default::default()
        },
    )
    .map_err(anyhow::Error::msg)?;
    write_mesh(p("hull.ply"), &hull)?;
    files.push(p("hull.ply"));
    let hull_metrics = evaluate(&hull, &mesh, &opts)?;
    // Pictures.
    figures::mesh(&mesh, [0.7, 0.7, 0.72], &name, 700, 700).save_png(&p("object.png"))?;
    figures::scan_set(&mesh, &sensor, &scans.poses, &scans.fields, 900, 900)
        .save_png(&p("views.png"))?;
    let strongest: Vec<usize> = {
        let mut idx: Vec<usize> = (0..scans.fields.len()).collect();
        idx.sort_by(|&x, &y| {
            let m = |k: usize| scans.fields[k].iter().copied().fold(0.0f32, f32::max);
            m(y).total_cmp(&m(x))
        });
        idx.into_iter()
            .step_by((scans.fields.len() / 4).max(1))
            .take(4)
            .collect()
    };
    // One colour scale for the four panels: the strongest response shown.
    let vmax = strongest
        .iter()
        .flat_map(|&k| scans.fields[k].iter().copied())
        .fold(0.05f32, f32::max) as f64;
    let panels: Vec<_> = strongest
        .iter()
        .map(|&k| {
            figures::field(
                &sensor,
                &scans.fields[k],
                vmax,
                &format!("view {k}"),
                420,
                360,
            )
        })
        .collect();
    figures::grid(&panels, 4).save_png(&p("fields.png"))?;
    let caption = |m: &Metrics| {
        format!(
            "CD {:.4} EMD {:.3} SE {:.4}",
            m.cd_l2, m.emd, m.surface_error
        )
    };
    let mut pairs = Vec::new();
    if let (Some(r), Some(m)) = (&recon, &recon_metrics) {
        pairs.push(figures::GalleryPair {
            truth: &mesh,
            result: r,
            truth_caption: "ground truth".into(),
            result_caption: if network.is_some() {
                format!("refined: {}", caption(m))
            } else {
                format!("network: {}", caption(m))
            },
        });
    }
    if let (Some(r), Some(m)) = (&network, &network_metrics) {
        pairs.push(figures::GalleryPair {
            truth: &mesh,
            result: r,
            truth_caption: "ground truth".into(),
            result_caption: format!("network alone: {}", caption(m)),
        });
    }
    pairs.push(figures::GalleryPair {
        truth: &mesh,
        result: &hull,
        truth_caption: "ground truth".into(),
        result_caption: format!("hull: {}", caption(&hull_metrics)),
    });
    figures::gallery(&pairs, 2, 450, [0.35, 0.55, 0.85]).save_png(&p("compare.png"))?;
    files.extend([
        p("object.png"),
        p("views.png"),
        p("fields.png"),
        p("compare.png"),
    ]);
    let s = Summary {
        object: name,
        sensor: sensor.name.clone(),
        views: scans.fields.len(),
        out: a.out.clone(),
        files,
        model: model_used.filter(|_| recon_metrics.is_some()),
        reconstruction: recon_metrics,
        network: network_metrics,
        refine: refine_report,
        hull: hull_metrics,
        reconstruction_note: note,
        seconds: t0.elapsed().as_secs_f64(),
    };
    proximity3d_geometry::io::atomic_write(
        &p("metrics.json"),
        serde_json::to_string_pretty(&s)?.as_bytes(),
    )?;
    if a.json {
        return super::print_json(&s);
    }
    println!(
        "{} seen in {} simulated views by the {} sensor:",
        s.object, s.views, s.sensor
    );
    let row = |label: &str, m: &Metrics| {
        println!(
            "  {label:<23} CD-L2² {:.4}  EMD {:.4}  surface error {:.4}",
            m.cd_l2, m.emd, m.surface_error
        )
    };
    if let Some(m) = &s.reconstruction {
        let label = if s.network.is_some() {
            "refined reconstruction"
        } else {
            "network reconstruction"
        };
        row(label, m);
    }
    if let Some(m) = &s.network {
        row("network alone", m);
    }
    if let Some(n) = &s.reconstruction_note {
        println!("  ({n})");
    }
    row("proximity hull", &s.hull);
    println!("  (TouchSDF [-1, 1] units; docs/metrics.md)");
    for f in &s.files {
        println!("  {}", f.display());
    }
    println!("  {}", a.out.join("metrics.json").display());
    println!("done in {:.1} s", s.seconds);
    Ok(())
}
