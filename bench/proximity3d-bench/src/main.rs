//! Benchmarks of the geometry core against their peers. Run through the Python
//! scripts in `bench/` (which time Embree and SciPy in the same run), or alone:
//!
//!   proximity3d-bench rays --mesh M.obj --rays 1000000 --threads 2 --out DIR
//!   proximity3d-bench emd  --mesh M.obj --points 4096 --out DIR
//!   proximity3d-bench scan --mesh M.obj --points 512 (views) --threads 2
//!   proximity3d-bench prior --mesh M.obj --points 64 (views) --out DIR   (for bench/prior_vs_open3d.py)
//!   proximity3d-bench metrics --mesh PRED --gt GT --out DIR   (samples for bench/metrics_crosscheck.py)
//!
//!   proximity3d-bench recon-step --mesh cpu|paper --points 8064 (B·1000 + V) --repeats 5
//!   proximity3d-bench recon-latency --mesh M.obj --points 64 (views) --repeats 3
//!   proximity3d-bench decode --mesh M.obj --points 128 (resolution) --repeats 5 [--model DIR] [--refine 100]
//!   proximity3d-bench encode --mesh M.obj --refine 100 --repeats 3 [--model DIR]
//!   proximity3d-bench refine --mesh M.obj --points 64 (views) --repeats 3 [--refine-steps 60] [--band 2] [--refine-rays 48] [--ray-resample true] (the defaults)
//!   proximity3d-bench surrogate --mesh M.obj --points 512 (views) --model models/surrogate --physics-views 16 [--student DIR]
//!
//! Each prints one JSON object on stdout.

use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use glam::Vec3;
use proximity3d_geometry::metrics::emd::{solve_assignment, CostMatrix};
use proximity3d_geometry::{read_mesh, sample_surface, MeshBvh, TriMesh};
use rand::{Rng, SeedableRng};
use rayon::prelude::*;

struct Args {
    cmd: String,
    mesh: PathBuf,
    gt: PathBuf,
    rays: usize,
    points: usize,
    threads: usize,
    tmax: f32,
    seed: u64,
    out: PathBuf,
    repeats: usize,
    model: PathBuf,
    /// Latent refinement steps for `decode` and `encode` (the CLI's default).
    refine: usize,
    /// Views physics is timed on in `surrogate` (the rest extrapolated).
    physics_views: usize,
    /// A distilled surrogate timed beside `--model` at its own steps.
    student: Option<PathBuf>,
    /// The reconstructor `refine` runs (its sensor scans the mesh).
    recon: PathBuf,
    /// `refine`'s settings other than the defaults: steps, band, rays per
    /// site, rays resampled.
    refine_steps: Option<usize>,
    band: Option<usize>,
    refine_rays: Option<usize>,
    ray_resample: Option<bool>,
}

fn parse_args() -> Result<Args> {
    let mut it = std::env::args().skip(1);
    let cmd = it
        .next()
        .context("usage: proximity3d-bench rays|emd --mesh M [--out DIR]")?;
    let mut a = Args {
        cmd,
        mesh: PathBuf::new(),
        gt: PathBuf::new(),
        rays: 1_000_000,
        points: 4096,
        threads: 2,
        tmax: 0.03,
        seed: 0,
        out: PathBuf::from("bench/out"),
        repeats: 5,
        model: PathBuf::from("models/prior"),
        refine: proximity3d_model::prior::RefineOptions::default().steps,
        physics_views: 16,
        student: None,
        recon: PathBuf::from("models/recon-hemisphere"),
        refine_steps: None,
        band: None,
        refine_rays: None,
        ray_resample: None,
    };
    while let Some(k) = it.next() {
        let v = it.next().with_context(|| format!("{k} needs a value"))?;
        match k.as_str() {
            "--mesh" => a.mesh = v.into(),
            "--gt" => a.gt = v.into(),
            "--rays" => a.rays = v.parse()?,
            "--points" => a.points = v.parse()?,
            "--threads" => a.threads = v.parse()?,
            "--tmax" => a.tmax = v.parse()?,
            "--seed" => a.seed = v.parse()?,
            "--out" => a.out = v.into(),
            "--repeats" => a.repeats = v.parse()?,
            "--model" => a.model = v.into(),
            "--refine" => a.refine = v.parse()?,
            "--physics-views" => a.physics_views = v.parse()?,
            "--student" => a.student = Some(v.into()),
            "--recon" => a.recon = v.into(),
            "--refine-steps" => a.refine_steps = Some(v.parse()?),
            "--band" => a.band = Some(v.parse()?),
            "--refine-rays" => a.refine_rays = Some(v.parse()?),
            "--ray-resample" => a.ray_resample = Some(v.parse()?),
            _ => bail!("unknown option {k}"),
        }
    }
    Ok(a)
}

fn main() -> Result<()> {
    proximity3d_model::alloc::reuse_freed_memory();
    let a = parse_args()?;
    rayon::ThreadPoolBuilder::new()
        .num_threads(a.threads)
        .build_global()?;
    std::fs::create_dir_all(&a.out)?;
    if a.cmd == "metrics" {
        return metrics(&a);
    }
    if a.cmd == "recon-step" {
        return recon_step(&a);
    }
    let mut mesh = read_mesh(&a.mesh)?;
    // The object at the pipeline's scale: longest side 0.10 m (ARCHITECTURE.md §2).
    mesh.normalize(0.10)?;
    match a.cmd.as_str() {
        "rays" => rays(&a, mesh),
        "emd" => emd(&a, mesh),
        "scan" => scan(&a, mesh),
        "prior" => prior(&a, mesh),
        "decode" => decode(&a, mesh),
        "encode" => encode(&a, mesh),
        "recon-latency" => recon_latency(&a, mesh),
        "refine" => refine_latency(&a, mesh),
        "surrogate" => surrogate_speed(&a, mesh),
        c => bail!("unknown benchmark {c}"),
    }
}

fn write_f32(path: &std::path::Path, v: &[f32]) -> Result<()> {
    let mut f = std::io::BufWriter::new(std::fs::File::create(path)?);
    for x in v {
        f.write_all(&x.to_le_bytes())?;
    }
    Ok(())
}

/// Best of `repeats` wall times of `f`, in seconds.
fn best_of<T>(repeats: usize, mut f: impl FnMut() -> T) -> (f64, T) {
    let mut best = f64::INFINITY;
    let mut out = None;
    for _ in 0..repeats.max(1) {
        let t = Instant::now();
        let r = f();
        best = best.min(t.elapsed().as_secs_f64());
        out = Some(r);
    }
    (best, out.expect("at least one repeat"))
}

/// Short incoherent rays: origins 0.5–10 mm off the surface along its normal,
/// directions uniform on the sphere, at most `tmax` long.
fn rays(a: &Args, mesh: TriMesh) -> Result<()> {
    let s = sample_surface(&mesh, a.rays, a.seed);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(a.seed + 1);
    let mut origins = Vec::with_capacity(a.rays);
    let mut dirs = Vec::with_capacity(a.rays);
    for (p, n) in s.points.iter().zip(&s.normals) {
        let off = rng.random_range(0.0005..0.010);
        origins.push((*p + *n * off).as_vec3());
        let d = loop {
            let v = Vec3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            );
            let l = v.length_squared();
            if l > 1e-4 && l <= 1.0 {
                break v / l.sqrt();
            }
        };
        dirs.push(d);
    }
    let faces = mesh.faces.len();
    let t = Instant::now();
    let bvh = MeshBvh::new(mesh.clone());
    let build_ours = t.elapsed().as_secs_f64();
    let (t_ours, dist) = best_of(a.repeats, || bvh.ray_distances(&origins, &dirs, a.tmax));

    // obvhs: CWBVH (8-wide, SIMD traversal).
    let tris: Vec<obvhs::triangle::Triangle> = mesh
        .faces
        .iter()
        .map(|f| {
            let v = |i: u32| {
                let p = mesh.vertices[i as usize].as_vec3();
                obvhs_vec(p)
            };
            obvhs::triangle::Triangle {
                v0: v(f[0]),
                v1: v(f[1]),
                v2: v(f[2]),
            }
        })
        .collect();
    let t = Instant::now();
    let cw = obvhs::cwbvh::builder::build_cwbvh_from_tris(
        &tris,
        obvhs::BvhBuildParams::medium_build(),
        &mut std::time::Duration::default(),
    );
    let build_obvhs = t.elapsed().as_secs_f64();
    let (t_obvhs, d_obvhs) = best_of(a.repeats, || {
        origins
            .par_iter()
            .zip(dirs.par_iter())
            .with_min_len(256)
            .map(|(o, d)| {
                let ray = obvhs::ray::Ray::new(obvhs_vec(*o), obvhs_vec(*d), 0.0, a.tmax);
                let mut hit = obvhs::ray::RayHit::none();
                if cw.ray_traverse(ray, &mut hit, |r, id| {
                    tris[cw.primitive_indices[id] as usize].intersect(r)
                }) {
                    hit.t.min(a.tmax)
                } else {
                    a.tmax
                }
            })
            .collect::<Vec<f32>>()
    });

    // parry3d: TriMesh with its own BVH.
    use parry3d::query::RayCast;
    let pv = mesh
        .vertices
        .iter()
        .map(|v| parry3d::math::Point::new(v.x as f32, v.y as f32, v.z as f32))
        .collect();
    let t = Instant::now();
    let pm = parry3d::shape::TriMesh::new(pv, mesh.faces.clone())?;
    let build_parry = t.elapsed().as_secs_f64();
    let (t_parry, d_parry) = best_of(a.repeats, || {
        origins
            .par_iter()
            .zip(dirs.par_iter())
            .with_min_len(256)
            .map(|(o, d)| {
                let ray = parry3d::query::Ray::new(
                    parry3d::math::Point::new(o.x, o.y, o.z),
                    parry3d::math::Vector::new(d.x, d.y, d.z),
                );
                pm.cast_local_ray(&ray, a.tmax, false)
                    .unwrap_or(a.tmax)
                    .min(a.tmax)
            })
            .collect::<Vec<f32>>()
    });
    let maxdiff = |x: &[f32]| {
        x.iter()
            .zip(&dist)
            .map(|(p, q)| (p - q).abs())
            .fold(0.0f32, f32::max)
    };
    let hits = dist.iter().filter(|&&d| d < a.tmax).count();
    let mut o = Vec::with_capacity(origins.len() * 3);
    let mut dd = Vec::with_capacity(origins.len() * 3);
    for (p, d) in origins.iter().zip(&dirs) {
        o.extend_from_slice(&p.to_array());
        dd.extend_from_slice(&d.to_array());
    }
    write_f32(&a.out.join("ray_origins.f32"), &o)?;
    write_f32(&a.out.join("ray_dirs.f32"), &dd)?;
    write_f32(&a.out.join("ray_dist_ours.f32"), &dist)?;
    write_mesh_arrays(&a.out, &mesh)?;
    let n = a.rays as f64;
    let j = serde_json::json!({
        "faces": faces, "rays": a.rays, "threads": a.threads, "tmax": a.tmax, "hits": hits,
        "ours": {"build_s": build_ours, "trace_s": t_ours, "mrays_per_s": n / t_ours / 1e6},
        "obvhs_cwbvh": {"build_s": build_obvhs, "trace_s": t_obvhs, "mrays_per_s": n / t_obvhs / 1e6, "max_abs_diff_vs_ours": maxdiff(&d_obvhs)},
        "parry3d": {"build_s": build_parry, "trace_s": t_parry, "mrays_per_s": n / t_parry / 1e6, "max_abs_diff_vs_ours": maxdiff(&d_parry)},
    });
    println!("{j}");
    Ok(())
}

fn obvhs_vec(p: Vec3) -> glam::Vec3A {
    glam::Vec3A::new(p.x, p.y, p.z)
}

/// Exact EMD on `points` samples of the mesh (TouchSDF normalisation), timed;
/// the two clouds are written for the SciPy side.
fn emd(a: &Args, mut mesh: TriMesh) -> Result<()> {
    mesh.normalize(2.0)?;
    let pa = sample_surface(&mesh, a.points, a.seed).points;
    let pb = sample_surface(&mesh, a.points, a.seed + 1).points;
    let aa: Vec<[f64; 3]> = pa.iter().map(|p| p.to_array()).collect();
    let bb: Vec<[f64; 3]> = pb.iter().map(|p| p.to_array()).collect();
    let t = Instant::now();
    let c = CostMatrix::euclidean(&aa, &bb);
    let t_cost = t.elapsed().as_secs_f64();
    let (t_solve, sol) = best_of(a.repeats, || solve_assignment(&c));
    let mut buf = Vec::new();
    for p in aa.iter().chain(&bb) {
        for x in p {
            buf.extend_from_slice(&x.to_le_bytes());
        }
    }
    std::fs::write(a.out.join("emd_points.f64"), buf)?;
    let j = serde_json::json!({
        "points": a.points, "threads": a.threads,
        "cost_matrix_s": t_cost, "solve_s": t_solve, "total_cost": sol.cost, "emd": sol.cost / a.points as f64,
    });
    println!("{j}");
    Ok(())
}

/// Our metrics of `--mesh` against `--gt`, with the normalised meshes and the
/// samples they came from, for an independent recomputation in Python.
fn metrics(a: &Args) -> Result<()> {
    use proximity3d_geometry::metrics::{evaluate_detailed, MetricOptions};
    let pred = read_mesh(&a.mesh)?;
    let gt = read_mesh(&a.gt)?;
    let opts = MetricOptions {
        seed: a.seed,
        ..Default::default()
    };
    let (m, s) = evaluate_detailed(&pred, &gt, &opts)?;
    proximity3d_geometry::write_mesh(a.out.join("pred_norm.ply"), &s.pred_mesh)?;
    proximity3d_geometry::write_mesh(a.out.join("gt_norm.ply"), &s.gt_mesh)?;
    for (name, pts) in [
        ("pred_points", &s.pred_points),
        ("gt_points", &s.gt_points),
        ("pred_emd", &s.pred_emd_points),
        ("gt_emd", &s.gt_emd_points),
    ] {
        let buf: Vec<u8> = pts
            .iter()
            .flat_map(|p| p.to_array())
            .flat_map(|x| x.to_le_bytes())
            .collect();
        std::fs::write(a.out.join(format!("{name}.f64")), buf)?;
    }
    println!("{}", serde_json::to_string(&m)?);
    Ok(())
}

/// Valid-view scanning throughput: `--points` valid views (512 by default in the
/// issue) of one object with the hemisphere sensor, band search included.
fn scan(a: &Args, mesh: TriMesh) -> Result<()> {
    use proximity3d_sim::{GeometricPrior, GeometricPriorConfig, ScanConfig, Scanner, Scene};
    // The dome layout BENCHMARKS.md's figures were measured on.
    let sensor = proximity3d_sensor::Preset::HemisphereGnomonic.build();
    let prior = GeometricPrior::new(GeometricPriorConfig::default());
    let faces = mesh.faces.len();
    let t = Instant::now();
    let scene = Scene::new(mesh);
    let build = t.elapsed().as_secs_f64();
    let scanner = Scanner::new(&prior, &sensor, ScanConfig::default());
    let key = proximity3d_sim::scanner::object_key(scene.mesh());
    let (secs, views) = best_of(a.repeats, || scanner.scan(&scene, a.seed, key, a.points));
    let views = views?;
    let n = views.len() as f64;
    let attempts = views.iter().map(|v| v.attempts as f64).sum::<f64>() / n;
    let steps = views.iter().map(|v| v.steps as f64).sum::<f64>() / n;
    let active = views
        .iter()
        .map(|v| v.field.iter().filter(|&&g| g > 0.0).count() as f64)
        .sum::<f64>()
        / n;
    println!(
        "{}",
        serde_json::json!({
            "faces": faces, "views": views.len(), "threads": a.threads, "bvh_build_s": build,
            "scan_s": secs, "views_per_s": n / secs, "mean_attempts": attempts, "mean_steps": steps,
            "mean_active_sites": active,
            "projected_1624x512_hours": secs / n * 1624.0 * 512.0 / 3600.0,
        })
    );
    Ok(())
}

/// The surrogate's fields for `--points` valid views of the object (512) beside
/// physics' on the same views: the surrogate's DDIM draw at 20, 10 and 5 steps
/// over all of them; physics on 1 and on `--physics-views` views, which gives
/// its per-object set-up and its cost per view, extrapolated to all views.
fn surrogate_speed(a: &Args, mesh: TriMesh) -> Result<()> {
    use proximity3d_model::surrogate::{Sampler, Surrogate};
    use proximity3d_sim::physics::{PhysicsConfig, PhysicsModel};
    use proximity3d_sim::{GeometricPrior, ScanConfig, Scanner, Scene};
    let model = Surrogate::load(&a.model).with_context(|| a.model.display().to_string())?;
    let sensor = model.sensor.clone();
    let prior = GeometricPrior::new(model.file.prior);
    let scene = Scene::new(mesh);
    let scanner = Scanner::new(&prior, &sensor, ScanConfig::default());
    let key = proximity3d_sim::scanner::object_key(scene.mesh());
    let t = Instant::now();
    let views = scanner.scan(&scene, a.seed, key, a.points)?;
    let scan_s = t.elapsed().as_secs_f64();
    let g: Vec<Vec<f32>> = views.iter().map(|v| v.field.clone()).collect();
    let poses: Vec<_> = views.iter().map(|v| v.pose).collect();
    let mut surrogate = serde_json::Map::new();
    for steps in [20, 10, 5] {
        let (secs, out) = best_of(a.repeats, || {
            model.generate(&g, &Sampler::Ddim { steps }, 1, a.seed)
        });
        out?;
        surrogate.insert(format!("ddim_{steps}_s"), secs.into());
    }
    let mut student = serde_json::Map::new();
    if let Some(dir) = &a.student {
        let m = Surrogate::load(dir).with_context(|| dir.display().to_string())?;
        m.check_for(&sensor.name, &sensor.content_hash(), &model.file.prior)
            .with_context(|| format!("--student {} beside --model", dir.display()))?;
        let steps = m.file.sampler_steps.unwrap_or(20);
        let (secs, out) = best_of(a.repeats, || {
            m.generate(&g, &Sampler::Ddim { steps }, 1, a.seed)
        });
        out?;
        student.insert("steps".into(), steps.into());
        student.insert("seconds".into(), secs.into());
    }
    let t = Instant::now();
    let physics = PhysicsModel::new(&sensor, PhysicsConfig::default())?;
    let sensor_setup_s = t.elapsed().as_secs_f64();
    let k = a.physics_views.clamp(2, poses.len());
    let (one, r) = best_of(1, || physics.fields(scene.mesh(), &poses[..1], 0, &|| {}));
    r?;
    let (many, r) = best_of(1, || physics.fields(scene.mesh(), &poses[..k], 0, &|| {}));
    r?;
    let per_view = (many - one) / (k - 1) as f64;
    let physics_all = one + per_view * (poses.len() - 1) as f64;
    let ddim20 = surrogate["ddim_20_s"].as_f64().unwrap_or(f64::NAN);
    println!(
        "{}",
        serde_json::json!({
            "views": poses.len(), "threads": a.threads, "scan_s": scan_s,
            "surrogate": surrogate, "physics_sensor_setup_s": sensor_setup_s,
            "physics_one_view_s": one, "physics_per_view_s": per_view,
            "physics_timed_views": k, "physics_all_views_s_extrapolated": physics_all,
            "speedup_ddim20": physics_all / ddim20, "student": student,
            "speedup_student": student.get("seconds").and_then(|x| x.as_f64()).map(|x| physics_all / x),
        })
    );
    Ok(())
}

fn write_f64(path: &std::path::Path, v: impl IntoIterator<Item = f64>) -> Result<()> {
    let b: Vec<u8> = v.into_iter().flat_map(|x| x.to_le_bytes()).collect();
    std::fs::write(path, b)?;
    Ok(())
}

/// The geometric prior per view at `--points` valid poses of the object, timed;
/// writes the directions, sensor, poses and fields for the Open3D peer.
fn prior(a: &Args, mesh: TriMesh) -> Result<()> {
    use proximity3d_sim::{
        GeometricPrior, GeometricPriorConfig, ResponseModel, ScanConfig, Scanner, Scene,
    };
    // The dome layout BENCHMARKS.md's figures were measured on.
    let sensor = proximity3d_sensor::Preset::HemisphereGnomonic.build();
    let prior = GeometricPrior::new(GeometricPriorConfig::default());
    let scene = Scene::new(mesh.clone());
    let scanner = Scanner::new(&prior, &sensor, ScanConfig::default());
    let key = proximity3d_sim::scanner::object_key(scene.mesh());
    let views = scanner.scan(&scene, a.seed, key, a.points)?;
    let poses: Vec<_> = views.iter().map(|v| v.pose).collect();
    let (secs, fields) = best_of(a.repeats, || {
        poses
            .iter()
            .map(|p| prior.respond(&scene, &sensor, p))
            .collect::<Vec<_>>()
    });
    write_f64(
        &a.out.join("prior_directions.f64"),
        prior.directions.iter().flat_map(|d| d.to_array()),
    )?;
    write_f64(
        &a.out.join("prior_sites.f64"),
        sensor.sites.iter().flat_map(|d| d.to_array()),
    )?;
    write_f64(
        &a.out.join("prior_frames.f64"),
        sensor
            .frames
            .iter()
            .flat_map(|r| r.transpose().to_cols_array()),
    )?;
    write_f64(
        &a.out.join("prior_poses.f64"),
        poses.iter().flat_map(|p| p.to_rows()),
    )?;
    write_f32(&a.out.join("prior_fields.f32"), &fields.concat())?;
    write_mesh_arrays(&a.out, &mesh)?;
    let active = fields
        .iter()
        .map(|f| f.iter().filter(|&&g| g > 0.0).count())
        .sum::<usize>() as f64
        / fields.len() as f64;
    println!(
        "{}",
        serde_json::json!({
            "faces": mesh.faces.len(), "views": poses.len(), "threads": a.threads, "k": prior.config.k, "d_max": prior.config.d_max,
            "total_s": secs, "per_view_ms": secs / poses.len() as f64 * 1e3, "mean_active_sites": active,
        })
    );
    Ok(())
}

/// The mesh as raw f32 vertices and u32 faces, for the Python peers.
fn write_mesh_arrays(out: &std::path::Path, mesh: &TriMesh) -> Result<()> {
    let mut mf = Vec::with_capacity(mesh.vertices.len() * 3);
    for v in &mesh.vertices {
        mf.extend_from_slice(&v.as_vec3().to_array());
    }
    write_f32(&out.join("mesh_vertices.f32"), &mf)?;
    let idx: Vec<u8> = mesh
        .faces
        .iter()
        .flatten()
        .flat_map(|i| i.to_le_bytes())
        .collect();
    std::fs::write(out.join("mesh_faces.u32"), idx)?;
    Ok(())
}

/// The median of timings (the upper one of an even count).
fn median(v: &[f64]) -> f64 {
    let mut w = v.to_vec();
    w.sort_by(f64::total_cmp);
    w[w.len() / 2]
}

/// Latency of decoding one latent to a mesh with the shape prior (issue 4's
/// target: 0.5 s at 128³, 0.2 s at 64³ on 2 cores), split into the decoder's
/// transformer (latent → cell features) and the extraction (queries + marching).
fn decode(a: &Args, mesh: TriMesh) -> Result<()> {
    use proximity3d_model::prior::Prior;
    let prior = Prior::load(&a.model)?;
    // The latent the CLI decodes: the encoder's, refined for `--refine` steps.
    let z = prior.encode_refined(
        &mesh,
        &proximity3d_model::prior::RefineOptions {
            steps: a.refine,
            ..Default::default()
        },
    )?;
    let res = if a.points == 4096 { 128 } else { a.points };
    let mut cells = Vec::new();
    let mut extract = Vec::new();
    let mut total = Vec::new();
    let mut evals = 0;
    let mut faces = 0;
    for _ in 0..a.repeats.max(1) {
        let t0 = Instant::now();
        let d = prior.decoded(&z);
        let t1 = Instant::now();
        let (m, n) = d.mesh_counted(res);
        let t2 = Instant::now();
        cells.push((t1 - t0).as_secs_f64());
        extract.push((t2 - t1).as_secs_f64());
        total.push((t2 - t0).as_secs_f64());
        evals = n;
        faces = m.faces.len();
    }
    println!(
        "{}",
        serde_json::json!({
            "bench": "decode",
            "mesh": a.mesh,
            "resolution": res,
            "refine_steps": a.refine,
            "threads": a.threads,
            "active_cells": z.cells.len(),
            "queries": evals,
            "faces": faces,
            "cell_features_s": median(&cells),
            "extraction_s": median(&extract),
            "total_s": median(&total),
        })
    );
    Ok(())
}

/// The encoder alone, then the encoder plus `--refine` steps of latent
/// refinement (its own queries sampled from the mesh included), median of
/// `--repeats`.
fn encode(a: &Args, mesh: TriMesh) -> Result<()> {
    use proximity3d_model::prior::{Prior, RefineOptions};
    let prior = Prior::load(&a.model)?;
    let opts = RefineOptions {
        steps: a.refine,
        ..RefineOptions::default()
    };
    let (mut enc, mut refined) = (Vec::new(), Vec::new());
    let mut cells = 0;
    for _ in 0..a.repeats.max(1) {
        let t0 = Instant::now();
        let z = prior.encode(&mesh)?;
        let t1 = Instant::now();
        prior.encode_refined(&mesh, &opts)?;
        let t2 = Instant::now();
        enc.push((t1 - t0).as_secs_f64());
        refined.push((t2 - t1).as_secs_f64());
        cells = z.cells.len();
    }
    println!(
        "{}",
        serde_json::json!({
            "bench": "encode",
            "mesh": a.mesh,
            "threads": a.threads,
            "active_cells": cells,
            "refine_steps": opts.steps,
            "refine_batch": opts.batch,
            "encoder_s": median(&enc),
            "encoder_and_refinement_s": median(&refined),
        })
    );
    Ok(())
}

/// One training step of the reconstructor (forward, backward, global clipping,
/// AdamW) on random inputs, split into phases; `bench/recon_step_torch.py` runs
/// the same architecture, batch and loss in PyTorch. The loss is SoftIoU on the
/// occupancy plus L2 on the active cells' features (the decoder term belongs to
/// the prior and is left out of both).
/// Args: --mesh cpu|paper (the config), --points B·1000 + V (e.g. 8064), --repeats.
/// The felt pattern of bench/recon_step_torch.py: every even channel row felt, in
/// cell (row · 7919) mod cells of its object.
fn synthetic_evidence(
    b: usize,
    v: usize,
    n: usize,
    cells: usize,
) -> proximity3d_model::recon::EvidenceHost {
    let rows: Vec<usize> = (0..b * v * n).step_by(2).collect();
    let dst: Vec<usize> = rows
        .iter()
        .map(|r| (r / (v * n)) * cells + (r * 7919) % cells)
        .collect();
    let mut felt = vec![0u32; b * cells];
    for &d in &dst {
        felt[d] += 1;
    }
    let squash = |c: u32| (c as f32).ln_1p() / 4.0;
    proximity3d_model::recon::EvidenceHost {
        src: rows.iter().map(|&r| r as i64).collect(),
        dst: dst.iter().map(|&d| d as i64).collect(),
        inv: felt.iter().map(|&c| 1.0 / c.max(1) as f32).collect(),
        counts: felt.iter().flat_map(|&c| [squash(c), squash(c)]).collect(),
    }
}

fn recon_step(a: &Args) -> Result<()> {
    use burn::optim::{AdamWConfig, GradientsParams};
    use burn::prelude::*;
    use burn::tensor::activation::sigmoid;
    use proximity3d_model::recon::loss::soft_iou;
    use proximity3d_model::recon::{CellEvidence, ReconNetConfig, SensorInputs};
    use proximity3d_model::train::clip_global_norm;
    let config = a.mesh.to_string_lossy().to_string();
    let cfg = match config.as_str() {
        "paper" => ReconNetConfig::paper(),
        _ => ReconNetConfig::cpu(),
    };
    let (b, v) = (a.points / 1000, a.points % 1000);
    let device = Device::flex().autodiff();
    device.seed(a.seed);
    // The dome layout BENCHMARKS.md's figures were measured on.
    let sensor = proximity3d_sensor::SensingManifold::load("hemisphere-gnomonic")?.0;
    let n = sensor.len();
    let inputs = SensorInputs::new(&sensor, cfg.position_scale, &device);
    let mut net = cfg.init(&device);
    let mut opt = AdamWConfig::new().with_weight_decay(0.05).init();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(a.seed);
    let mut uni = |k: usize, lo: f32, hi: f32| -> Vec<f32> {
        (0..k).map(|_| rng.random_range(lo..hi)).collect()
    };
    let fields = uni(b * v * n, 0.0, 0.8);
    let xi = uni(b * v * 9, -1.0, 1.0);
    let occ: Vec<f32> = uni(b * 512, 0.0, 1.0)
        .into_iter()
        .map(|x| if x < 0.15 { 1.0 } else { 0.0 })
        .collect();
    let feat = uni(b * 512 * 32, -1.0, 1.0);
    let t3 =
        |x: &[f32], s: [usize; 3]| Tensor::<3>::from_data(TensorData::new(x.to_vec(), s), &device);
    let f = t3(&fields, [b, v, n]);
    let x = t3(&xi, [b, v, 9]);
    let target_f = t3(&feat, [b, 512, 32]);
    let target_o = Tensor::<2>::from_data(TensorData::new(occ, [b, 512]), &device);
    let evidence = cfg
        .evidence
        .then(|| CellEvidence::new(&synthetic_evidence(b, v, n, 512), b, 512, &device));
    let (mut fw, mut bw, mut st, mut tot) = (vec![], vec![], vec![], vec![]);
    for _ in 0..a.repeats.max(1) + 2 {
        let t0 = Instant::now();
        let terms = net.sensor_terms(&inputs);
        let out = net.forward(f.clone(), x.clone(), &inputs, &terms, evidence.as_ref());
        let iou = soft_iou(sigmoid(out.occupancy), target_o.clone());
        let d = (out.features - target_f.clone())
            .powf_scalar(2.0)
            .sum_dim(2)
            .reshape([b, 512]);
        let fl = (d * target_o.clone()).sum().div(target_o.clone().sum());
        let loss = iou + fl;
        let _ = loss.clone().into_scalar::<f32>();
        let t1 = Instant::now();
        let mut grads = GradientsParams::from_grads(loss.backward(), &net);
        let t2 = Instant::now();
        clip_global_norm(&net, &mut grads, 1.0);
        net = opt.step(1e-4, net, grads);
        let t3 = Instant::now();
        fw.push((t1 - t0).as_secs_f64());
        bw.push((t2 - t1).as_secs_f64());
        st.push((t3 - t2).as_secs_f64());
        tot.push((t3 - t0).as_secs_f64());
    }
    // The first two steps are warm-up.
    let warm = |v: &[f64]| median(&v[2..]);
    println!(
        "{}",
        serde_json::json!({
            "bench": "recon_step",
            "framework": "burn 0.22.1 flex",
            "config": config,
            "batch": b,
            "views": v,
            "channels": n,
            "parameters": net.num_params(),
            "threads": a.threads,
            "forward_s": warm(&fw),
            "backward_s": warm(&bw),
            "clip_and_step_s": warm(&st),
            "step_s": warm(&tot),
        })
    );
    Ok(())
}

/// Reconstruction latency, V scans → mesh, with the `paper` network (d = 384) on
/// the CPU: the network's forward pass (its time does not depend on the weights)
/// plus decoding the object's latent through the frozen prior at 128³ and 64³
/// (the prior's own encoding of the mesh stands in for ẑ, so the decode works on
/// a realistic surface). Args: --mesh M, --points V, --repeats, --model PRIOR.
fn recon_latency(a: &Args, mesh: TriMesh) -> Result<()> {
    use burn::prelude::*;
    use proximity3d_model::prior::Prior;
    use proximity3d_model::recon::{ReconNetConfig, SensorInputs};
    let prior = Prior::load(&a.model)?;
    let z = prior.encode(&mesh)?;
    // The dome layout BENCHMARKS.md's figures were measured on.
    let sensor = proximity3d_sensor::SensingManifold::load("hemisphere-gnomonic")?.0;
    let scene = proximity3d_sim::response::Scene::new(mesh.clone());
    let gp = proximity3d_sim::response::GeometricPrior::new(Default::default());
    let scanner = proximity3d_sim::scanner::Scanner::new(&gp, &sensor, Default::default());
    let v = a.points.clamp(1, 512);
    let views = scanner.scan(&scene, 0, 1, v)?;
    let device = Device::flex();
    device.seed(0);
    let cfg = ReconNetConfig::paper();
    let net = cfg.init(&device);
    let inputs = SensorInputs::new(&sensor, cfg.position_scale, &device);
    let n = sensor.len();
    let fields: Vec<f32> = views.iter().flat_map(|x| x.field.clone()).collect();
    let xi: Vec<f32> = views
        .iter()
        .flat_map(|x| proximity3d_model::recon::batch::pose_input(&x.pose, cfg.position_scale))
        .collect();
    let mut net_s = Vec::new();
    let mut d128 = Vec::new();
    let mut d64 = Vec::new();
    for _ in 0..a.repeats.max(1) + 1 {
        let t0 = Instant::now();
        let f = Tensor::<3>::from_data(TensorData::new(fields.clone(), [1, v, n]), &device);
        let x = Tensor::<3>::from_data(TensorData::new(xi.clone(), [1, v, 9]), &device);
        let terms = net.sensor_terms(&inputs);
        let out = net.forward(f, x, &inputs, &terms, None);
        let _ = out.features.into_data();
        let t1 = Instant::now();
        let _ = prior.decode(&z, 128);
        let t2 = Instant::now();
        let _ = prior.decode(&z, 64);
        let t3 = Instant::now();
        net_s.push((t1 - t0).as_secs_f64());
        d128.push((t2 - t1).as_secs_f64());
        d64.push((t3 - t2).as_secs_f64());
    }
    // The first run is warm-up.
    let warm = |v: &[f64]| median(&v[1..]);
    let (ns, a128, a64) = (warm(&net_s), warm(&d128), warm(&d64));
    println!(
        "{}",
        serde_json::json!({
            "bench": "recon_latency",
            "mesh": a.mesh,
            "views": v,
            "threads": a.threads,
            "config": "paper",
            "parameters": net.num_params(),
            "network_s": ns,
            "decode_128_s": a128,
            "decode_64_s": a64,
            "total_128_s": ns + a128,
            "total_64_s": ns + a64,
        })
    );
    Ok(())
}

/// The measurement-consistent refinement at V = `--points` views (64 in
/// BENCHMARKS.md) with `--recon` (the bundled hemisphere reconstructor): seconds per object
/// and the per-step breakdown (lattice decode, rays, decoder backward,
/// optimiser), the median of `--repeats` runs after a warm-up, with the CD-L2²
/// before and after.
fn refine_latency(a: &Args, mesh: TriMesh) -> Result<()> {
    use proximity3d_geometry::metrics::{evaluate, MetricOptions};
    use proximity3d_model::prior::Prior;
    use proximity3d_model::recon::{Reconstructor, RefineConfig};
    let prior = Prior::load(&a.model)?;
    let recon = Reconstructor::load(&a.recon)?;
    let sensor = recon.sensor.clone();
    let scene = proximity3d_sim::response::Scene::new(mesh.clone());
    let gp = proximity3d_sim::response::GeometricPrior::new(Default::default());
    let scanner = proximity3d_sim::scanner::Scanner::new(&gp, &sensor, Default::default());
    let v = a.points.clamp(1, 512);
    let views = scanner.scan(&scene, 0, 1, v)?;
    let meta = std::collections::BTreeMap::from([(
        "prior".to_string(),
        serde_json::to_string(&gp.config)?,
    )]);
    let scans = proximity3d_sim::scan_set::ScanSet::from_views(
        &sensor,
        "prior",
        views.iter().map(|x| x.pose).collect(),
        views.iter().map(|x| x.field.clone()).collect(),
        meta,
    );
    let idx: Vec<usize> = (0..v).collect();
    let d = RefineConfig::default();
    let cfg = RefineConfig {
        steps: a.refine_steps.unwrap_or(d.steps),
        band: a.band.unwrap_or(d.band),
        rays: a.refine_rays.unwrap_or(d.rays),
        ray_resample: a.ray_resample.unwrap_or(d.ray_resample),
        ..d
    };
    let mut runs = Vec::new();
    let mut out = None;
    for _ in 0..a.repeats.max(1) + 1 {
        let t0 = Instant::now();
        let (m, _, r) =
            recon.reconstruct_refined(&scans, &idx, &prior, 128, &cfg, &mut |_, _| {})?;
        runs.push((t0.elapsed().as_secs_f64(), r.clone()));
        out = Some((m, r));
    }
    let (refined, _) = out.context("no run")?;
    let (network, _) = recon.reconstruct(&scans, &idx, &prior, 128)?;
    let opts = MetricOptions::default();
    let warm = &runs[1..];
    let med = |f: &dyn Fn(&(f64, proximity3d_model::recon::RefineReport)) -> f64| {
        median(&warm.iter().map(f).collect::<Vec<_>>())
    };
    let steps = cfg.steps as f64;
    println!(
        "{}",
        serde_json::json!({
            "bench": "refine",
            "mesh": a.mesh,
            "recon": a.recon,
            "views": v,
            "threads": a.threads,
            "steps": cfg.steps,
            "band": cfg.band,
            "rays": cfg.rays,
            "ray_resample": cfg.ray_resample,
            "vertices_lattice": warm.last().map_or(0, |r| r.1.vertices[0]),
            "vertices_band": warm.last().map_or(0, |r| r.1.vertices[1]),
            "total_s": med(&|r| r.0),
            "per_step_decode_s": med(&|r| r.1.decode_s) / steps,
            "per_step_rays_s": med(&|r| r.1.rays_s) / steps,
            "per_step_backward_s": med(&|r| r.1.backward_s) / steps,
            "per_step_optimiser_s": med(&|r| r.1.optimiser_s) / steps,
            "cd_l2_network": evaluate(&network, &mesh, &opts)?.cd_l2,
            "cd_l2_refined": evaluate(&refined, &mesh, &opts)?.cd_l2,
        })
    );
    Ok(())
}
