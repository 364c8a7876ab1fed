//! The grasp evaluation (docs/grasp.md, the paper's application table): for each
//! object of a split, proxies from V of its scans (the reconstruction, the convex
//! hull of the felt points, their minimum box and axis-aligned box, and the truth
//! as the ceiling); the same planner on each; every planned grasp executed on the
//! true mesh. Results are cached per object, so a rerun resumes.

use std::path::{Path, PathBuf};

use glam::DVec3;
use proximity3d_geometry::{read_mesh, write_mesh, Taubin, TriMesh};
use proximity3d_grasp::proxy::{aabb, convex_hull, min_volume_box_on};
use proximity3d_grasp::{
    judge, plan, shake, GraspObject, Gripper, PlanOptions, ShakeBody, ShakeConfig,
};
use proximity3d_model::prior::Prior;
use proximity3d_model::recon::{Reconstructor, RefineConfig};
use proximity3d_sim::dataset::DatasetManifest;
use proximity3d_sim::scan_set::ScanSet;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use crate::harness::{open_dataset, split_objects, view_subset};
use crate::{ferr, EvalError};

/// The proxies, in table order.
pub const PROXIES: [&str; 5] = ["reconstruction", "hull", "obb", "aabb", "truth"];

/// What to evaluate.
#[derive(Debug, Clone)]
pub struct GraspEvalSpec {
    /// The dataset.
    pub data: PathBuf,
    /// Its split.
    pub split: String,
    /// Views per object V (the same subsets as the reconstruction harness's).
    pub views: usize,
    /// Only the first objects of the split.
    pub limit: Option<usize>,
    /// Seed of the view subsets (the planner has its own in `plan`).
    pub seed: u64,
    /// Marching-cubes resolution of the reconstruction.
    pub resolution: usize,
    /// The gripper.
    pub gripper: Gripper,
    /// The planner; `plan.top` grasps per proxy are executed.
    pub plan: PlanOptions,
    /// A channel at or above this reading felt the surface (the felt points).
    pub felt_threshold: f64,
    /// The shake test of every grasp that succeeds on the truth, if asked for.
    pub shake: Option<ShakeConfig>,
    /// Taubin smoothing of the reconstruction before it is planned on (0
    /// passes: none). The refinement leaves millimetre bumps that the planner's
    /// friction cones and collision checks would read as surface.
    pub smooth: Taubin,
}

/// The reconstruction proxy's model.
pub struct Reconstruction<'a> {
    /// The reconstructor.
    pub model: &'a Reconstructor,
    /// The shape prior it decodes with.
    pub prior: &'a Prior,
    /// The measurement-consistent refinement, if any.
    pub refine: Option<RefineConfig>,
}

/// One planned grasp and its execution on the truth.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct GraspRecord {
    /// The object.
    pub object: String,
    /// The proxy it was planned on.
    pub proxy: String,
    /// Rank in the plan, from 1.
    pub rank: usize,
    /// ε on the proxy.
    pub planned_epsilon: f64,
    /// The outcome on the truth (`success`, `collision`, ...).
    pub outcome: String,
    /// ε on the truth (0 without closure or contact).
    pub truth_epsilon: f64,
    /// The jaw opening on the proxy (m).
    pub width: f64,
    /// The gripper frame (object frame, m).
    pub center: [f64; 3],
    /// Closing axis.
    pub axis: [f64; 3],
    /// Approach.
    pub approach: [f64; 3],
    /// With the shake test: whether it succeeded on the truth and then held
    /// through the tugs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub held: Option<bool>,
}

/// One proxy of one object.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ProxyResult {
    /// The object.
    pub object: String,
    /// The proxy.
    pub proxy: String,
    /// Why the proxy could not be built or planned on, if so.
    pub error: Option<String>,
    /// Its grasps, best first.
    pub grasps: Vec<GraspRecord>,
    /// Of them, those that held on the truth.
    pub successes: usize,
    /// successes / grasps; 0 when there is no grasp (one failed attempt).
    pub rate: f64,
    /// With the shake test: the share of its grasps that also held (0 without
    /// a grasp).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub held_rate: Option<f64>,
    /// Seconds to plan on it.
    pub plan_seconds: f64,
}

/// One object's results.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ObjectGrasps {
    /// The object.
    pub object: String,
    /// Felt points in its V views.
    pub felt_points: usize,
    /// Per proxy, in [`PROXIES`] order.
    pub proxies: Vec<ProxyResult>,
}

#[derive(Serialize, Deserialize)]
struct Cached {
    key: String,
    result: ObjectGrasps,
}

/// A proxy's row of the table.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ProxyRow {
    /// The proxy.
    pub proxy: String,
    /// Objects.
    pub objects: usize,
    /// Grasps executed.
    pub grasps: usize,
    /// Objects it planned no grasp on (or could not be built for).
    pub no_grasp: usize,
    /// Mean over objects of the per-object success rate.
    pub success: f64,
    /// Its 95 % interval over objects (percentile bootstrap, 2,000 resamples).
    pub ci95: [f64; 2],
    /// With the shake test: the mean over objects of the share that also held.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub held: Option<f64>,
    /// Its 95 % interval.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub held_ci95: Option<[f64; 2]>,
    /// Mean seconds to plan on one object.
    pub plan_seconds: f64,
}

/// The evaluation's results.
#[derive(Debug, Clone, Serialize)]
pub struct GraspReport {
    /// The dataset, split and V.
    pub data: PathBuf,
    /// Split.
    pub split: String,
    /// V.
    pub views: usize,
    /// Grasps executed per proxy and object (at most).
    pub top: usize,
    /// The rows over every object, in [`PROXIES`] order.
    pub rows: Vec<ProxyRow>,
    /// The rows over the graspable objects alone: those the planner finds a grasp
    /// on when it plans on the truth. An object wider than the opening everywhere
    /// fails on every proxy, and says nothing about the proxies.
    pub graspable: Vec<ProxyRow>,
    /// Every object.
    pub objects: Vec<ObjectGrasps>,
}

/// The proxies' meshes of one object, in [`PROXIES`] order (errors as strings).
fn proxies(
    spec: &GraspEvalSpec,
    recon: Option<&Reconstruction>,
    scans: &ScanSet,
    views: &[usize],
    felt: &[DVec3],
    truth: &TriMesh,
    kept: Option<TriMesh>,
) -> Vec<Result<TriMesh, String>> {
    let reconstruction = match (recon, kept) {
        (_, Some(m)) => Ok(m),
        (None, None) => Err("no reconstructor given".to_string()),
        (Some(r), None) => match &r.refine {
            Some(cfg) => r
                .model
                .reconstruct_refined(scans, views, r.prior, spec.resolution, cfg, &mut |_, _| {})
                .map(|(m, _, _)| m),
            None => r
                .model
                .reconstruct(scans, views, r.prior, spec.resolution)
                .map(|(m, _)| m),
        }
        .map(|mut m| {
            // Small detached blobs are noise of the reconstruction, not parts a
            // planner should grasp or avoid.
            proximity3d_geometry::procedural::keep_largest_component(&mut m);
            // As the PLY keeps it (f32), so that a reused reconstruction plans
            // the same grasps as a fresh one.
            for v in &mut m.vertices {
                *v = v.as_vec3().as_dvec3();
            }
            m
        })
        .map_err(|e| e.to_string()),
    };
    let e = |x: proximity3d_grasp::GraspError| x.to_string();
    let hull = convex_hull(felt).map_err(e);
    let obb = match &hull {
        Ok(h) => min_volume_box_on(felt, h).map(|b| b.mesh()).map_err(e),
        Err(x) => Err(x.clone()),
    };
    vec![
        reconstruction,
        hull,
        obb,
        aabb(felt).map(|b| b.mesh()).map_err(e),
        Ok(truth.clone()),
    ]
}

/// Runs (or resumes) the evaluation into `out`; `tick` is called after each object
/// with whether it came from the cache.
pub fn run(
    spec: &GraspEvalSpec,
    recon: Option<&Reconstruction>,
    out: &Path,
    tick: &dyn Fn(&ObjectGrasps, bool),
) -> Result<GraspReport, EvalError> {
    spec.gripper
        .validate()
        .map_err(|e| EvalError::Input(format!("gripper: {e}")))?;
    let (manifest, sensor) = open_dataset(&spec.data)?;
    let plans = split_objects(&manifest, &spec.data, &spec.split, spec.limit)?;
    let cache = out.join("results");
    std::fs::create_dir_all(&cache).map_err(|e| ferr(&cache, e))?;
    let recon_key = recon.map_or("none".to_string(), |r| {
        format!(
            "{} refine {:?} res {}",
            r.model.file.net.aggregation.name(),
            r.refine.as_ref().map(|c| format!("{c:?}")),
            spec.resolution
        )
    });
    let mut objects = Vec::new();
    for o in &plans {
        let sp = DatasetManifest::scans_path(&spec.data, &o.id);
        let scans = ScanSet::read(&sp).map_err(|e| ferr(&sp, e))?;
        if spec.views == 0 || spec.views > scans.fields.len() {
            return Err(EvalError::Input(format!(
                "V = {}: {} has {} views",
                spec.views,
                sp.display(),
                scans.fields.len()
            )));
        }
        let views = view_subset(spec.seed, &o.id, scans.fields.len(), spec.views);
        let key = format!(
            "grasp 2 {recon_key} views {views:?} gripper {:?} plan {:?} felt {} shake {:?} smooth {:?}",
            spec.gripper, spec.plan, spec.felt_threshold, spec.shake, spec.smooth
        );
        let file = cache.join(format!("{}.json", o.id));
        if let Ok(text) = std::fs::read_to_string(&file) {
            if let Ok(c) = serde_json::from_str::<Cached>(&text) {
                if c.key == key {
                    tick(&c.result, true);
                    objects.push(c.result);
                    continue;
                }
            }
        }
        let mp = DatasetManifest::mesh_path(&spec.data, &o.id);
        let truth_mesh = read_mesh(&mp).map_err(|e| ferr(&mp, e))?;
        let truth = GraspObject::new(&mp.display().to_string(), truth_mesh.clone())
            .map_err(|e| ferr(&mp, e))?;
        let poses: Vec<_> = views.iter().map(|&k| scans.poses[k]).collect();
        let fields: Vec<Vec<f32>> = views.iter().map(|&k| scans.fields[k].clone()).collect();
        let felt = proximity3d_sim::felt::felt_points(
            &sensor,
            &poses,
            &fields,
            spec.felt_threshold,
            manifest.prior.d_max,
        );
        let dir = out.join("proxies").join(&o.id);
        std::fs::create_dir_all(&dir).map_err(|e| ferr(&dir, e))?;
        // The reconstruction of an earlier run with the same model, settings and
        // views is reused (it is the slow proxy): a planner, gripper or smoothing
        // change replans without reconstructing again. It is kept unsmoothed in
        // `reconstruction.raw.ply`; `reconstruction.key` is removed before that
        // mesh is written and written after it, so a mesh cut off mid-write is
        // never taken for done.
        let (recon_ply, recon_stamp) = (
            dir.join("reconstruction.raw.ply"),
            dir.join("reconstruction.key"),
        );
        let stamp = format!("{recon_key} views {views:?}");
        let kept = (recon.is_some()
            && std::fs::read_to_string(&recon_stamp).is_ok_and(|k| k == stamp))
        .then(|| read_mesh(&recon_ply).ok())
        .flatten();
        let meshes = proxies(spec, recon, &scans, &views, &felt, &truth_mesh, kept);
        let mut results = Vec::new();
        // The truth as the shake test holds it, built at the first grasp shaken.
        let mut shake_body: Option<ShakeBody> = None;
        for (name, mut mesh) in PROXIES.iter().zip(meshes) {
            if let (Ok(m), true) = (&mut mesh, *name == "reconstruction") {
                // An older run's key must not vouch for a mesh being replaced.
                let _ = std::fs::remove_file(&recon_stamp);
                write_mesh(&recon_ply, m).map_err(|e| ferr(&recon_ply, e))?;
                std::fs::write(&recon_stamp, &stamp).map_err(|e| ferr(&recon_stamp, e))?;
                m.taubin_smooth(&spec.smooth);
            }
            if let (Ok(m), false) = (&mesh, *name == "truth") {
                let p = dir.join(format!("{name}.ply"));
                write_mesh(&p, m).map_err(|e| ferr(&p, e))?;
            }
            let clock = std::time::Instant::now();
            let planned = mesh.and_then(|m| {
                let object = GraspObject::new(name, m).map_err(|e| e.to_string())?;
                plan(&object, &spec.gripper, &spec.plan)
                    .map(|(g, _)| g)
                    .map_err(|e| e.to_string())
            });
            let plan_seconds = clock.elapsed().as_secs_f64();
            let (grasps, error) = match planned {
                Ok(g) => (g, None),
                Err(e) => (Vec::new(), Some(e)),
            };
            let mut records = Vec::new();
            for (i, g) in grasps.iter().enumerate() {
                let j = judge(&truth, &g.frame(), &spec.gripper).map_err(|e| ferr(&mp, e))?;
                let outcome = j.outcome.name().to_string();
                let held = match (&spec.shake, j.closure) {
                    (None, _) => None,
                    (Some(cfg), Some(c)) if j.outcome == proximity3d_grasp::Outcome::Success => {
                        if shake_body.is_none() {
                            shake_body = Some(
                                ShakeBody::new(&truth, cfg.density).map_err(|e| ferr(&mp, e))?,
                            );
                        }
                        let body = shake_body.as_ref().expect("built above");
                        let r = shake(body, &g.frame(), &c, &spec.gripper, cfg)
                            .map_err(|e| ferr(&mp, e))?;
                        Some(r.held)
                    }
                    (Some(_), _) => Some(false),
                };
                records.push(GraspRecord {
                    object: o.id.clone(),
                    proxy: name.to_string(),
                    rank: i + 1,
                    planned_epsilon: g.epsilon,
                    outcome,
                    truth_epsilon: j.epsilon.unwrap_or(0.0),
                    width: g.width,
                    center: g.center,
                    axis: g.axis,
                    approach: g.approach,
                    held,
                });
            }
            let successes = records.iter().filter(|r| r.outcome == "success").count();
            let held_rate = spec.shake.map(|_| {
                let n = records.iter().filter(|r| r.held == Some(true)).count();
                n as f64 / records.len().max(1) as f64
            });
            results.push(ProxyResult {
                object: o.id.clone(),
                proxy: name.to_string(),
                error,
                rate: if records.is_empty() {
                    0.0
                } else {
                    successes as f64 / records.len() as f64
                },
                successes,
                held_rate,
                grasps: records,
                plan_seconds,
            });
        }
        let r = ObjectGrasps {
            object: o.id.clone(),
            felt_points: felt.len(),
            proxies: results,
        };
        let text = serde_json::to_string_pretty(&Cached {
            key,
            result: r.clone(),
        })
        .map_err(|e| ferr(&file, e))?;
        proximity3d_geometry::io::atomic_write(&file, text.as_bytes())
            .map_err(|e| ferr(&file, e))?;
        tick(&r, false);
        objects.push(r);
    }
    let rows = PROXIES
        .iter()
        .enumerate()
        .map(|(k, name)| row(name, &objects, k, spec.seed))
        .collect();
    let truth = PROXIES.len() - 1;
    let graspable_objects: Vec<ObjectGrasps> = objects
        .iter()
        .filter(|o| o.proxies.get(truth).is_some_and(|p| !p.grasps.is_empty()))
        .cloned()
        .collect();
    let graspable = PROXIES
        .iter()
        .enumerate()
        .map(|(k, name)| row(name, &graspable_objects, k, spec.seed))
        .collect();
    Ok(GraspReport {
        data: spec.data.clone(),
        split: spec.split.clone(),
        views: spec.views,
        top: spec.plan.top,
        rows,
        graspable,
        objects,
    })
}

fn row(name: &str, objects: &[ObjectGrasps], k: usize, seed: u64) -> ProxyRow {
    let results: Vec<&ProxyResult> = objects.iter().filter_map(|o| o.proxies.get(k)).collect();
    let rates: Vec<f64> = results.iter().map(|r| r.rate).collect();
    let n = rates.len().max(1) as f64;
    let held: Option<Vec<f64>> = results.iter().map(|r| r.held_rate).collect();
    let held = held.filter(|h| !h.is_empty());
    ProxyRow {
        proxy: name.to_string(),
        objects: results.len(),
        grasps: results.iter().map(|r| r.grasps.len()).sum(),
        no_grasp: results.iter().filter(|r| r.grasps.is_empty()).count(),
        success: rates.iter().sum::<f64>() / n,
        ci95: bootstrap_ci(&rates, 2000, seed),
        held: held.as_ref().map(|h| h.iter().sum::<f64>() / n),
        held_ci95: held.as_ref().map(|h| bootstrap_ci(h, 2000, seed)),
        plan_seconds: results.iter().map(|r| r.plan_seconds).sum::<f64>() / n,
    }
}

/// The percentile bootstrap's 95 % interval of the mean of `x`.
pub fn bootstrap_ci(x: &[f64], resamples: usize, seed: u64) -> [f64; 2] {
    if x.is_empty() {
        return [0.0, 0.0];
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0xb007);
    let mut means: Vec<f64> = (0..resamples)
        .map(|_| {
            (0..x.len())
                .map(|_| x[rng.random_range(0..x.len())])
                .sum::<f64>()
                / x.len() as f64
        })
        .collect();
    means.sort_by(f64::total_cmp);
    let at = |q: f64| means[((q * (resamples - 1) as f64).round() as usize).min(resamples - 1)];
    [at(0.025), at(0.975)]
}

/// The tables in markdown (every object, then the graspable ones), with the
/// paper's figures beside ours.
pub fn table_markdown(r: &GraspReport) -> String {
    let paper = |p: &str| match p {
        "reconstruction" => "90 %",
        "hull" => "78 %",
        "obb" => "68 %",
        "aabb" => "65 %",
        _ => "–",
    };
    let shaken = r.rows.iter().any(|x| x.held.is_some());
    let table = |rows: &[ProxyRow]| {
        let mut s = String::from(if shaken {
            "| proxy | success | 95 % interval | held in the shake | 95 % interval | grasps | no grasp | plan s | paper |\n|---|---|---|---|---|---|---|---|---|\n"
        } else {
            "| proxy | success | 95 % interval | grasps | no grasp | plan s | paper |\n|---|---|---|---|---|---|---|\n"
        });
        for row in rows {
            let held = match (row.held, row.held_ci95) {
                (Some(h), Some(ci)) if shaken => format!(
                    " {:.1} % | {:.1}–{:.1} % |",
                    100.0 * h,
                    100.0 * ci[0],
                    100.0 * ci[1]
                ),
                _ if shaken => " – | – |".into(),
                _ => String::new(),
            };
            s += &format!(
                "| {} | {:.1} % | {:.1}–{:.1} % |{held} {} | {} | {:.2} | {} |\n",
                row.proxy,
                100.0 * row.success,
                100.0 * row.ci95[0],
                100.0 * row.ci95[1],
                row.grasps,
                row.no_grasp,
                row.plan_seconds,
                paper(&row.proxy)
            );
        }
        s
    };
    let objects = |rows: &[ProxyRow]| rows.first().map_or(0, |x| x.objects);
    format!(
        "Grasp success on the truth, {} split, V = {}, top {} grasps per proxy and object.\n\n\
         Every object ({}):\n\n{}\nThe graspable objects ({}: those with a grasp planned on the truth):\n\n{}",
        r.split,
        r.views,
        r.top,
        objects(&r.rows),
        table(&r.rows),
        objects(&r.graspable),
        table(&r.graspable)
    )
}

/// Every grasp as CSV rows.
pub fn grasps_csv(r: &GraspReport) -> Result<String, EvalError> {
    let mut w = csv::Writer::from_writer(Vec::new());
    w.write_record([
        "object",
        "proxy",
        "rank",
        "planned_epsilon",
        "outcome",
        "truth_epsilon",
        "width",
        "cx",
        "cy",
        "cz",
        "ax",
        "ay",
        "az",
        "dx",
        "dy",
        "dz",
        "held",
    ])
    .map_err(|e| EvalError::Input(e.to_string()))?;
    for o in &r.objects {
        for p in &o.proxies {
            if p.grasps.is_empty() {
                let reason = p.error.clone().unwrap_or_else(|| "no grasp".into());
                let mut row = vec![
                    o.object.clone(),
                    p.proxy.clone(),
                    "0".into(),
                    "".into(),
                    reason,
                ];
                row.extend(std::iter::repeat_n(String::new(), 12));
                w.write_record(&row)
                    .map_err(|e| EvalError::Input(e.to_string()))?;
            }
            for g in &p.grasps {
                let mut row = vec![
                    g.object.clone(),
                    g.proxy.clone(),
                    g.rank.to_string(),
                    format!("{:.6}", g.planned_epsilon),
                    g.outcome.clone(),
                    format!("{:.6}", g.truth_epsilon),
                    format!("{:.6}", g.width),
                ];
                for v in [g.center, g.axis, g.approach] {
                    row.extend(v.iter().map(|x| format!("{x:.6}")));
                }
                row.push(g.held.map_or(String::new(), |h| h.to_string()));
                w.write_record(&row)
                    .map_err(|e| EvalError::Input(e.to_string()))?;
            }
        }
    }
    let bytes = w
        .into_inner()
        .map_err(|e| EvalError::Input(e.to_string()))?;
    String::from_utf8(bytes).map_err(|e| EvalError::Input(e.to_string()))
}
