use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use proximity3d_geometry::{read_mesh, write_mesh, Similarity};
use proximity3d_sensor::pose::read_poses_json;
use proximity3d_sim::scanner::object_key;
use proximity3d_sim::{
    GeometricPrior, GeometricPriorConfig, ResponseModel, ScanConfig, ScanSet, Scanner, Scene,
};
use rayon::prelude::*;
use serde::Serialize;

use super::Output;

/// Simulates the proximity fields of a mesh seen by a sensor: either `--views V`
/// valid views found by the scanning loop (docs/sensing.md), or the poses of
/// `--poses POSES.json`. Writes a scans file (safetensors, or JSON by extension;
/// docs/formats.md).
#[derive(clap::Args)]
pub struct Args {
    /// The object mesh (.obj, .stl, .ply, .off).
    #[arg(long)]
    mesh: PathBuf,
    /// hemisphere, palm, elbow, or a manifold file (.json or .toml).
    #[arg(long, default_value = "hemisphere")]
    sensor: String,
    /// Sample this many valid views.
    #[arg(long, conflicts_with = "poses", required_unless_present = "poses")]
    views: Option<usize>,
    /// Seed of the view sampling.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Use these poses (sensor frame → object frame, metres; docs/formats.md).
    #[arg(long)]
    poses: Option<PathBuf>,
    /// Longest side of the object after normalisation, in metres (ARCHITECTURE.md §2).
    #[arg(long, default_value_t = 0.10, conflicts_with = "no_normalize")]
    object_size: f64,
    /// Keep the mesh exactly as given (its coordinates must be metres).
    #[arg(long)]
    no_normalize: bool,
    /// The response model: `prior`, the geometric prior, or `physics`, the
    /// electrostatic solver at the same poses (valid views are still found by the
    /// prior; docs/physics.md). Physics fields are |C̃ − C0| / C0 per site, and the
    /// scans file keeps C̃ and C0.
    /// `bench-stand-in` is physics with a floating object, the electrodes'
    /// fabrication spread and a readout's gain, offset, crosstalk and noise: a
    /// stand-in for a bench sensor's measured fields, never measured itself.
    /// `surrogate` draws the fields from a trained surrogate p(C | g) given the
    /// prior's fields at the same poses (docs/surrogate.md); the scans file keeps g.
    #[arg(long, default_value = "prior", value_parser = ["prior", "physics", "bench-stand-in", "surrogate"])]
    response: String,
    #[command(flatten)]
    draw: super::surrogate::DrawArgs,
    /// The physics settings (TOML: [electrodes] width, separation, lead, along,
    /// across; object_panels, object = "grounded" | "floating", eps_r); defaults
    /// in docs/physics.md.
    #[arg(long, value_name = "FILE.toml")]
    physics: Option<PathBuf>,
    /// Rays per site (K).
    #[arg(long, default_value_t = 512)]
    k: usize,
    /// d_max in metres.
    #[arg(long, default_value_t = 0.03)]
    d_max: f64,
    /// Seed of the ray direction set.
    #[arg(long, default_value_t = 0)]
    direction_seed: u64,
    /// The proximity band's lower edge (largest response of a valid view).
    #[arg(long, default_value_t = 0.05)]
    band_lo: f64,
    /// The proximity band's upper edge.
    #[arg(long, default_value_t = 0.8)]
    band_hi: f64,
    /// Smallest sensor-to-object clearance, in metres.
    #[arg(long, default_value_t = 0.002)]
    clearance: f64,
    /// Output scans file (.safetensors, or .json).
    #[arg(long)]
    out: PathBuf,
    /// Also write the object mesh in the frame the poses refer to.
    #[arg(long)]
    save_mesh: Option<PathBuf>,
    /// Also draw the scan set and three fields to a PNG.
    #[arg(long)]
    png: Option<PathBuf>,
    /// Print the result as one JSON object on stdout.
    #[arg(long)]
    json: bool,
}

#[derive(Serialize)]
struct Summary {
    out: PathBuf,
    mesh: PathBuf,
    sensor: String,
    sensor_hash: String,
    channels: usize,
    views: usize,
    response_model: String,
    normalization: Option<Similarity>,
    mean_active_channels: f64,
    max_response: f32,
    seconds: f64,
    save_mesh: Option<PathBuf>,
    png: Option<PathBuf>,
}

pub fn run(a: Args) -> Result<()> {
    let physics = super::physics::for_response(&a.response, a.physics.as_deref())?;
    if a.draw.surrogate.is_some() && a.response != "surrogate" {
        bail!("--surrogate needs --response surrogate");
    }
    anyhow::ensure!(
        a.k > 0 && a.d_max > 0.0 && a.d_max.is_finite(),
        "--k and --d-max must be positive"
    );
    let scan_cfg = ScanConfig {
        band: [a.band_lo, a.band_hi],
        clearance: a.clearance,
        ..Default::default()
    };
    if a.poses.is_none() {
        scan_cfg.check(a.d_max)?;
    }
    super::check_output("--out", &a.out, Output::Ext(&["safetensors", "json"]))?;
    if let Some(p) = &a.save_mesh {
        super::check_output("--save-mesh", p, Output::Mesh)?;
    }
    if let Some(p) = &a.png {
        super::check_output("--png", p, Output::Png)?;
    }
    let t0 = Instant::now();
    let sensor = super::load_sensor(&a.sensor)?;
    let mut mesh = read_mesh(&a.mesh)?;
    let normalization = if a.no_normalize {
        None
    } else {
        anyhow::ensure!(
            a.object_size > 0.0 && a.object_size.is_finite(),
            "--object-size must be a positive length in metres"
        );
        Some(
            mesh.normalize(a.object_size)
                .with_context(|| format!("normalising {}", a.mesh.display()))?,
        )
    };
    let key = object_key(&mesh);
    let scene = Scene::new(mesh);
    let prior = GeometricPrior::new(GeometricPriorConfig {
        k: a.k,
        d_max: a.d_max,
        direction_seed: a.direction_seed,
    });
    let surrogate = if a.response == "surrogate" {
        Some(a.draw.load(&sensor, &prior.config)?)
    } else {
        None
    };
    let (poses, fields) = match (&a.poses, a.views) {
        (Some(p), _) => {
            let poses = read_poses_json(p)?;
            let inside: Vec<(usize, usize)> = poses
                .par_iter()
                .enumerate()
                .map(|(i, q)| (i, scene.sites_inside(&sensor, q)))
                .filter(|&(_, n)| n > 0)
                .collect();
            for (i, n) in inside.iter().take(5) {
                eprintln!(
                    "warning: {}: pose {i} puts {n} of {} sites inside the object (their fields saturate)",
                    p.display(),
                    sensor.len()
                );
            }
            if inside.len() > 5 {
                eprintln!("warning: ... and {} more poses like that", inside.len() - 5);
            }
            let pb = super::progress(poses.len() as u64, "fields");
            let fields: Vec<Vec<f32>> = poses
                .par_iter()
                .map(|p| {
                    let f = prior.respond_serial(&scene, &sensor, p);
                    pb.inc(1);
                    f
                })
                .collect();
            pb.finish_and_clear();
            (poses, fields)
        }
        (None, Some(v)) => {
            anyhow::ensure!(v > 0, "--views must be at least 1");
            let scanner = Scanner::new(&prior, &sensor, scan_cfg);
            let pb = super::progress(v as u64, "views");
            let views = scanner
                .scan_with(&scene, a.seed, key, v, &|| pb.inc(1))
                .with_context(|| format!("scanning {}", a.mesh.display()))?;
            pb.finish_and_clear();
            views.into_iter().map(|r| (r.pose, r.field)).unzip()
        }
        (None, None) => bail!("give --views V or --poses POSES.json"),
    };
    let mut metadata = BTreeMap::new();
    metadata.insert("prior".into(), serde_json::to_string(&prior.config)?);
    metadata.insert("object".into(), a.mesh.display().to_string());
    metadata.insert("object_key".into(), format!("{key:016x}"));
    metadata.insert(
        "normalization".into(),
        serde_json::to_string(&normalization)?,
    );
    match &a.poses {
        Some(p) => {
            metadata.insert("poses_from".into(), p.display().to_string());
        }
        None => {
            metadata.insert("scan".into(), serde_json::to_string(&scan_cfg)?);
            metadata.insert("seed".into(), a.seed.to_string());
        }
    }
    let mut response_model = prior.name().to_string();
    let mut fields = fields;
    let mut raw = None;
    let mut prior_fields = None;
    if let Some(cfg) = physics {
        let model = proximity3d_sim::physics::PhysicsModel::new(&sensor, cfg)
            .with_context(|| format!("the {} sensor's electrodes", sensor.name))?;
        let pb = super::progress(poses.len() as u64, "physics views");
        let pf = model
            .fields(scene.mesh(), &poses, a.seed, &|| pb.inc(1))
            .with_context(|| format!("physics fields of {}", a.mesh.display()))?;
        pb.finish_and_clear();
        prior_fields = Some(std::mem::replace(&mut fields, pf.fields));
        raw = Some(pf.raw);
        response_model = cfg.response_name().into();
        metadata.insert("physics".into(), serde_json::to_string(&cfg)?);
        metadata.insert(
            "physics_solver".into(),
            proximity3d_sim::physics::SOLVER.into(),
        );
        metadata.insert("physics_object_panels".into(), pf.object_panels.to_string());
        let normalisation = match cfg.readout {
            None => "|C - C0| / C0 per site, at most 1",
            Some(_) => "|r - b| / C0 of the designed sensor per site, at most 1 (r: reading, b: baseline capture)",
        };
        metadata.insert("normalisation".into(), normalisation.into());
    }
    if let Some(l) = &surrogate {
        let (model, dir) = (&l.surrogate, &l.dir);
        let sampler = &l.sampler;
        let drawn = model
            .generate(&fields, sampler, a.draw.samples, a.seed)
            .with_context(|| format!("--surrogate {}", dir.display()))?;
        prior_fields = Some(std::mem::replace(&mut fields, drawn));
        response_model = "surrogate".into();
        metadata.insert("surrogate".into(), dir.display().to_string());
        metadata.insert(
            "surrogate_weights_sha256".into(),
            model.file.weights_sha256.clone(),
        );
        metadata.insert("surrogate_sampler".into(), l.describe(a.draw.samples));
    }
    let mut set = ScanSet::from_views(&sensor, &response_model, poses, fields, metadata);
    set.raw = raw;
    set.prior_fields = prior_fields;
    set.write(&a.out)?;
    if let Some(p) = &a.save_mesh {
        write_mesh(p, scene.mesh())?;
    }
    if let Some(p) = &a.png {
        picture(&set, &sensor, scene.mesh()).save_png(p)?;
    }
    let active = set
        .fields
        .iter()
        .map(|f| f.iter().filter(|&&g| g > 0.0).count())
        .sum::<usize>() as f64
        / set.views() as f64;
    let summary = Summary {
        out: a.out.clone(),
        mesh: a.mesh.clone(),
        sensor: sensor.name.clone(),
        sensor_hash: set.sensor_hash.clone(),
        channels: set.channels,
        views: set.views(),
        response_model: set.response_model.clone(),
        normalization,
        mean_active_channels: active,
        max_response: set.fields.iter().flatten().fold(0.0f32, |x, &y| x.max(y)),
        seconds: t0.elapsed().as_secs_f64(),
        save_mesh: a.save_mesh.clone(),
        png: a.png.clone(),
    };
    if a.json {
        return super::print_json(&summary);
    }
    println!(
        "wrote {} ({} views × {} channels of the {} sensor; {:.1} channels active per view) in {:.2} s",
        a.out.display(),
        summary.views,
        summary.channels,
        summary.sensor,
        active,
        summary.seconds
    );
    for p in [&a.save_mesh, &a.png].into_iter().flatten() {
        println!("wrote {}", p.display());
    }
    Ok(())
}

/// The scan set beside the three strongest views' fields.
pub fn picture(
    set: &ScanSet,
    sensor: &proximity3d_sensor::SensingManifold,
    mesh: &proximity3d_geometry::TriMesh,
) -> proximity3d_render::Canvas {
    use proximity3d_render::figures;
    let mut order: Vec<usize> = (0..set.views()).collect();
    let peak = |i: usize| set.fields[i].iter().fold(0.0f32, |a, &b| a.max(b));
    order.sort_by(|&a, &b| peak(b).total_cmp(&peak(a)).then(a.cmp(&b)));
    let vmax = peak(order[0]) as f64;
    if let Some(prior) = &set.prior_fields {
        // Physics beside the geometric prior, view by view.
        let gmax = order
            .iter()
            .take(3)
            .map(|&i| prior[i].iter().fold(0.0f32, |a, &b| a.max(b)))
            .fold(0.0f32, f32::max);
        let mut panels = Vec::new();
        for &i in order.iter().take(3) {
            panels.push(figures::field_labelled(
                sensor,
                &set.fields[i],
                vmax,
                &format!("view {i}, physics: max C = {:.3}", peak(i)),
                "C",
                640,
                520,
            ));
            panels.push(figures::field(
                sensor,
                &prior[i],
                gmax as f64,
                &format!(
                    "view {i}, geometric prior: max g = {:.3}",
                    prior[i].iter().fold(0.0f32, |a, &b| a.max(b))
                ),
                640,
                520,
            ));
        }
        return figures::grid(&panels, 2);
    }
    let mut panels = vec![figures::scan_set(
        mesh,
        sensor,
        &set.poses,
        &set.fields,
        640,
        520,
    )];
    for &i in order.iter().take(3) {
        panels.push(figures::field(
            sensor,
            &set.fields[i],
            vmax,
            &format!("view {i}: max g = {:.3}", peak(i)),
            640,
            520,
        ));
    }
    figures::grid(&panels, 2)
}
