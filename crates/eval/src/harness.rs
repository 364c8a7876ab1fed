//! The reconstruction harness: methods × view counts × objects of a dataset
//! split, cached per (method, V, object).

use std::path::Path;
use std::path::PathBuf;

use proximity3d_geometry::metrics::{evaluate, sampling_floor, MetricOptions, Metrics};
use proximity3d_geometry::{read_mesh, write_mesh, TriMesh};
use proximity3d_model::prior::Prior;
use proximity3d_model::recon::batch::pick_views;
use proximity3d_model::recon::{Reconstructor, RefineConfig};
use proximity3d_sim::dataset::DatasetManifest;
use proximity3d_sim::hull::{hull_of_scans, HullOptions};
use proximity3d_sim::perturb::Perturbation;
use proximity3d_sim::scan_set::ScanSet;
use rand::SeedableRng;
use serde::{Deserialize, Serialize};

use crate::field_eval::Calibration;
use crate::{ferr, EvalError};

/// A way to reconstruct.
pub enum Method {
    /// A trained reconstructor (its name: its aggregation, `msa`, `gat` or `full`).
    Model {
        /// The aggregation it was trained with (`msa`, `gat` or `full`), with
        /// `+refine` when refined.
        name: String,
        /// The loaded reconstructor (shared by its refined and unrefined rows).
        model: std::sync::Arc<Reconstructor>,
        /// The measurement-consistent refinement, when asked for.
        refine: Option<RefineConfig>,
    },
    /// The proximity hull.
    Hull,
}

impl Method {
    /// The method's name in tables and files.
    pub fn name(&self) -> &str {
        match self {
            Method::Model { name, .. } => name,
            Method::Hull => "hull",
        }
    }

    /// What identifies its results in the cache. A model decoded by another prior
    /// than the one it was trained with (a decoder fine-tune) names that prior too.
    fn key(&self, spec: &EvalSpec, prior: &Prior) -> String {
        match self {
            Method::Model { model, refine, .. } => {
                let mut k = format!(
                    "model {} prior-res {}",
                    model.file.weights_sha256, spec.resolution
                );
                if let Some(r) = refine.filter(|r| r.steps > 0) {
                    k += &format!(
                        " refine {} lr {} rays {} seed {} lattice {} anchor {} hinge {} huber {}",
                        r.steps, r.lr, r.rays, r.ray_seed, r.lattice, r.anchor, r.hinge, r.huber
                    );
                    if r.pull > 0.0 {
                        k += &format!(" pull {}", r.pull);
                    }
                    if r.gains {
                        k += &format!(" gains {}", r.gain_prior);
                    }
                    if r.refines_poses() {
                        k += &format!(
                            " poses {} {} {}",
                            r.pose_rotation, r.pose_translation, r.pose_prior
                        );
                    }
                    if r.grows() {
                        k += &format!(" grow {}", r.grow);
                    }
                    if r.ray_resample {
                        k += " rays resampled";
                    }
                    if r.band > 1 {
                        // "coarse outside" (2026-12-23): the march and the
                        // hinge step at the coarse spacing outside the band.
                        k += &format!(" band {} coarse outside", r.band);
                    }
                }
                if prior.file.weights_sha256 != model.file.prior_sha256 {
                    k += &format!(" prior {}", prior.file.weights_sha256);
                }
                k
            }
            // The key names what changed its meshes (2026-12-18): "bounded
            // carving" (before, each half-ball was cut off at its bounding box),
            // the scan's enclosure and the nearest-piece support rule.
            // Settings other than the defaults are named after it, so that
            // the default's key (and cache) stays as it was.
            Method::Hull => {
                let h = &spec.hull;
                let mut k = format!(
                    "hull (bounded carving, site enclosure, nearest support) res {}",
                    h.resolution
                );
                if h.zero != 0.0 {
                    k += &format!(" zero {}", h.zero);
                }
                if h.dead_channels {
                    k += " dead-channel rule (every neighbour felt)";
                }
                if h.margin != HullOptions::default().margin {
                    k += &format!(" margin {}", h.margin);
                }
                k
            }
        }
    }
}

/// What to evaluate.
pub struct EvalSpec {
    /// Fields and poses perturbed as a real sensor's (`--perturbed`), the same
    /// for every method.
    pub perturb: Option<Perturbation>,
    /// A per-channel map of the measured fields into the prior's units
    /// (`--calibrate-on`), applied after the perturbation, the same for every
    /// method: for fields from physics or a sensor, which the network never saw.
    pub calibration: Option<Calibration>,
    /// The dataset folder.
    pub data: PathBuf,
    /// The split to evaluate (`test` by default).
    pub split: String,
    /// The view counts V.
    pub views: Vec<usize>,
    /// Extraction resolution of the decoder (128 default).
    pub resolution: usize,
    /// The proximity hull's resolution and reading of the fields; its d_max and
    /// workspace are the scans' and the prior's.
    pub hull: HullOptions,
    /// Evaluate only the first `limit` objects of the split.
    pub limit: Option<usize>,
    /// Seed of the V-subsets of each object's views.
    pub seed: u64,
    /// Point counts and seed of the metrics.
    pub metrics: MetricOptions,
    /// Keep the reconstructed meshes (PLY) beside the results.
    pub keep_meshes: bool,
}

/// One reconstruction, measured.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ObjectResult {
    /// The method's name.
    pub method: String,
    /// V.
    pub views: usize,
    /// The object's id.
    pub object: String,
    /// None when the method produced no mesh (then `error` says why).
    pub metrics: Option<Metrics>,
    /// Why there is no mesh, when there is none.
    pub error: Option<String>,
    /// Faces of the mesh.
    pub faces: usize,
    /// Seconds the reconstruction took.
    pub seconds: f64,
}

#[derive(Serialize, Deserialize)]
struct Cached {
    key: String,
    result: ObjectResult,
}

/// Means over the objects of one (method, V).
#[derive(Debug, Clone, Default, Serialize)]
pub struct Row {
    /// The method's name.
    pub method: String,
    /// V (0 for the sampling floor).
    pub views: usize,
    /// Objects averaged over.
    pub objects: usize,
    /// Objects the method made no mesh for (left out of the means).
    pub failures: usize,
    /// Mean CD-L2².
    pub cd_l2: f64,
    /// Mean CD-L1.
    pub cd_l1: f64,
    /// Mean EMD.
    pub emd: f64,
    /// Mean average surface error.
    pub surface_error: f64,
    /// Mean F-score.
    pub fscore: f64,
    /// Mean seconds per reconstruction.
    pub seconds: f64,
    /// Mean number of connected components of the predictions.
    #[serde(default)]
    pub components: f64,
    /// Mean share of a prediction's area in its largest component.
    #[serde(default)]
    pub largest_component: f64,
}

/// Everything an evaluation produced.
#[derive(Debug, Clone, Default, Serialize)]
pub struct EvalReport {
    /// The dataset split evaluated.
    pub split: String,
    /// Its objects, in order.
    pub objects: Vec<String>,
    /// One row per (method, V), the mean over the objects.
    pub rows: Vec<Row>,
    /// The sampling floor: each ground truth against a resampling of itself.
    pub floor: Row,
    /// Every (method, V, object) result.
    pub results: Vec<ObjectResult>,
    /// Points sampled per surface for the metrics.
    pub points: usize,
    /// Points per cloud for the EMD.
    pub emd_points: usize,
    /// The same rows for each source of objects (procedural shapes, meshes).
    pub by_source: Vec<SourceRows>,
}

/// The rows over the objects of one source.
#[derive(Debug, Clone, Default, Serialize)]
pub struct SourceRows {
    /// `procedural` or the corpus collection (see [`source_of`]).
    pub source: String,
    /// Objects from it.
    pub objects: usize,
    /// Its rows, as in [`EvalReport::rows`].
    pub rows: Vec<Row>,
    /// Its sampling floor.
    pub floor: Row,
}

/// Where a dataset object came from: `procedural` (ids `proc_…`) or `meshes`.
pub fn source_of(object: &str) -> &'static str {
    if object.starts_with("proc_") {
        "procedural"
    } else {
        "meshes"
    }
}

/// Mean rows per (method, V) over the results `keep` accepts.
fn rows_of(
    methods: &[Method],
    views: &[usize],
    results: &[ObjectResult],
    keep: &dyn Fn(&ObjectResult) -> bool,
) -> Vec<Row> {
    let mut rows = Vec::new();
    for m in methods {
        for &v in views {
            let rs: Vec<&ObjectResult> = results
                .iter()
                .filter(|r| r.method == m.name() && r.views == v && keep(r))
                .collect();
            rows.push(mean_row(m.name(), v, &rs));
        }
    }
    rows
}

fn fnv(s: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in s.bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// What identifies the calibration in the cache: a hash of its coefficients.
fn calibration_key(spec: &EvalSpec) -> String {
    spec.calibration.as_ref().map_or(String::new(), |c| {
        let bits: String = c
            .gain
            .iter()
            .chain(&c.offset)
            .map(|x| format!("{:x}", x.to_bits()))
            .collect();
        format!(" calibrated {:016x}", fnv(&bits))
    })
}

/// The views every method sees for (object, V).
pub fn view_subset(seed: u64, object: &str, total: usize, v: usize) -> Vec<usize> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(
        seed ^ fnv(object) ^ (v as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
    );
    let mut idx = pick_views(total, v, &mut rng);
    idx.sort_unstable();
    idx
}

fn mean_row(method: &str, views: usize, rs: &[&ObjectResult]) -> Row {
    let ok: Vec<&Metrics> = rs.iter().filter_map(|r| r.metrics.as_ref()).collect();
    let n = ok.len().max(1) as f64;
    let m = |f: &dyn Fn(&Metrics) -> f64| ok.iter().map(|x| f(x)).sum::<f64>() / n;
    Row {
        method: method.into(),
        views,
        objects: rs.len(),
        failures: rs.len() - ok.len(),
        cd_l2: m(&|x| x.cd_l2),
        cd_l1: m(&|x| x.cd_l1),
        emd: m(&|x| x.emd),
        surface_error: m(&|x| x.surface_error),
        fscore: m(&|x| x.fscore),
        seconds: rs.iter().map(|r| r.seconds).sum::<f64>() / rs.len().max(1) as f64,
        components: m(&|x| x.components as f64),
        largest_component: m(&|x| x.largest_component),
    }
}

/// The scans every method sees for object `id`: the dataset's, perturbed as a
/// real sensor's when asked (`--perturbed`), then mapped into the prior's units
/// when a calibration is given. Also the scans file, for messages.
pub(crate) fn scans_of(spec: &EvalSpec, id: &str) -> Result<(ScanSet, PathBuf), EvalError> {
    let sp = DatasetManifest::scans_path(&spec.data, id);
    let mut scans = ScanSet::read(&sp).map_err(|e| ferr(&sp, e))?;
    if let Some(p) = &spec.perturb {
        scans = p.apply(&scans, spec.seed ^ fnv(id));
    }
    if let Some(c) = &spec.calibration {
        if let Some(j) = scans.fields.iter().position(|f| f.len() != c.gain.len()) {
            return Err(ferr(
                &sp,
                format!(
                    "view {j} has {} channels, the calibration {}",
                    scans.fields[j].len(),
                    c.gain.len()
                ),
            ));
        }
        scans.fields = c.apply(&scans.fields);
    }
    Ok((scans, sp))
}

/// One reconstruction by `method` from the views `views` of `scans`: what the
/// tables measure and the galleries draw.
pub(crate) fn reconstruct(
    method: &Method,
    spec: &EvalSpec,
    prior: &Prior,
    sensor: &proximity3d_sensor::SensingManifold,
    d_max: f64,
    scans: &ScanSet,
    views: &[usize],
) -> Result<TriMesh, String> {
    match method {
        Method::Model {
            model,
            refine: Some(r),
            ..
        } => model
            .reconstruct_refined(scans, views, prior, spec.resolution, r, &mut |_, _| {})
            .map(|(m, _, _)| m)
            .map_err(|e| e.to_string()),
        Method::Model { model, .. } => model
            .reconstruct(scans, views, prior, spec.resolution)
            .map(|(m, _)| m)
            .map_err(|e| e.to_string()),
        Method::Hull => hull_of_scans(
            sensor,
            scans,
            views,
            &HullOptions {
                d_max,
                workspace: prior.file.grid.workspace,
                ..spec.hull
            },
        ),
    }
}

/// A dataset's manifest and the sensor it records.
pub(crate) fn open_dataset(
    data: &Path,
) -> Result<(DatasetManifest, proximity3d_sensor::SensingManifold), EvalError> {
    let manifest = DatasetManifest::read(data).map_err(|e| ferr(data, e))?;
    let sensor = manifest.load_sensor(data).map_err(|e| ferr(data, e))?;
    Ok((manifest, sensor))
}

/// The first `limit` objects of `split`; an error when it has none.
pub(crate) fn split_objects<'a>(
    manifest: &'a DatasetManifest,
    data: &Path,
    split: &str,
    limit: Option<usize>,
) -> Result<Vec<&'a proximity3d_sim::dataset::ObjectPlan>, EvalError> {
    let mut plans = manifest.split(split);
    if plans.is_empty() {
        return Err(EvalError::Input(format!(
            "{}: the dataset has no '{split}' split",
            data.display()
        )));
    }
    plans.truncate(limit.unwrap_or(usize::MAX));
    Ok(plans)
}

/// Runs (or resumes) the evaluation into `out`; `tick` is called after each job.
pub fn run(
    spec: &EvalSpec,
    methods: &[Method],
    prior: &Prior,
    out: &Path,
    tick: &dyn Fn(&ObjectResult, bool),
) -> Result<EvalReport, EvalError> {
    let (manifest, sensor) = open_dataset(&spec.data)?;
    let plans = split_objects(&manifest, &spec.data, &spec.split, spec.limit)?;
    let d_max = manifest.prior.d_max;
    if methods.iter().any(|m| matches!(m, Method::Hull))
        && !(0.0..d_max).contains(&spec.hull.margin)
    {
        return Err(EvalError::Input(format!(
            "the hull's carving margin {} m must be at least 0 and below the dataset's d_max ({d_max} m) in {}",
            spec.hull.margin,
            spec.data.display()
        )));
    }
    std::fs::create_dir_all(out).map_err(|e| ferr(out, e))?;
    let mut results = Vec::new();
    let mut floors = Vec::new();
    for o in &plans {
        let (scans, sp) = scans_of(spec, &o.id)?;
        let mp = DatasetManifest::mesh_path(&spec.data, &o.id);
        let gt = read_mesh(&mp).map_err(|e| ferr(&mp, e))?;
        let floor = sampling_floor(&gt, &spec.metrics).map_err(|e| ferr(&mp, e))?;
        floors.push(ObjectResult {
            method: "floor".into(),
            views: 0,
            object: o.id.clone(),
            metrics: Some(floor),
            error: None,
            faces: gt.faces.len(),
            seconds: 0.0,
        });
        for &v in &spec.views {
            if v == 0 || v > scans.fields.len() {
                return Err(EvalError::Input(format!(
                    "V = {v}: {} has {} views",
                    sp.display(),
                    scans.fields.len()
                )));
            }
            let views = view_subset(spec.seed, &o.id, scans.fields.len(), v);
            for method in methods {
                let dir = out
                    .join("results")
                    .join(method.name())
                    .join(format!("v{v}"));
                let file = dir.join(format!("{}.json", o.id));
                // "metrics 2": results with the components figures.
                let key = format!(
                    "{}{}{} metrics 2 seed {} points {} emd {} views {:?}",
                    method.key(spec, prior),
                    spec.perturb
                        .map(|p| format!(" perturbed {p:?}"))
                        .unwrap_or_default(),
                    calibration_key(spec),
                    spec.seed,
                    spec.metrics.points,
                    spec.metrics.emd_points,
                    views
                );
                if let Ok(text) = std::fs::read_to_string(&file) {
                    if let Ok(c) = serde_json::from_str::<Cached>(&text) {
                        if c.key == key {
                            tick(&c.result, true);
                            results.push(c.result);
                            continue;
                        }
                    }
                }
                let t0 = std::time::Instant::now();
                let mesh = reconstruct(
                    method,
                    spec,
                    prior,
                    &sensor,
                    manifest.prior.d_max,
                    &scans,
                    &views,
                );
                let seconds = t0.elapsed().as_secs_f64();
                let (metrics, error, faces) = match mesh {
                    Ok(m) if !m.faces.is_empty() => {
                        if spec.keep_meshes {
                            std::fs::create_dir_all(&dir).map_err(|e| ferr(&dir, e))?;
                            let p = dir.join(format!("{}.ply", o.id));
                            write_mesh(&p, &m).map_err(|e| ferr(&p, e))?;
                        }
                        match evaluate(&m, &gt, &spec.metrics) {
                            Ok(x) => (Some(x), None, m.faces.len()),
                            Err(e) => (None, Some(e.to_string()), m.faces.len()),
                        }
                    }
                    Ok(_) => (None, Some("no surface: nothing was occupied".into()), 0),
                    Err(e) => (None, Some(e), 0),
                };
                let r = ObjectResult {
                    method: method.name().into(),
                    views: v,
                    object: o.id.clone(),
                    metrics,
                    error,
                    faces,
                    seconds,
                };
                std::fs::create_dir_all(&dir).map_err(|e| ferr(&dir, e))?;
                let text = serde_json::to_string_pretty(&Cached {
                    key,
                    result: r.clone(),
                })
                .map_err(|e| ferr(&file, e))?;
                proximity3d_geometry::io::atomic_write(&file, text.as_bytes())
                    .map_err(|e| ferr(&file, e))?;
                tick(&r, false);
                results.push(r);
            }
        }
    }
    let rows = rows_of(methods, &spec.views, &results, &|_| true);
    let fr: Vec<&ObjectResult> = floors.iter().collect();
    let by_source = ["procedural", "meshes"]
        .iter()
        .filter_map(|&src| {
            let fl: Vec<&ObjectResult> = floors
                .iter()
                .filter(|r| source_of(&r.object) == src)
                .collect();
            (!fl.is_empty()).then(|| SourceRows {
                source: src.into(),
                objects: fl.len(),
                rows: rows_of(methods, &spec.views, &results, &|r| {
                    source_of(&r.object) == src
                }),
                floor: mean_row("floor", 0, &fl),
            })
        })
        .collect();
    Ok(EvalReport {
        by_source,
        split: spec.split.clone(),
        objects: plans.iter().map(|o| o.id.clone()).collect(),
        rows,
        floor: mean_row("floor", 0, &fr),
        results,
        points: spec.metrics.points,
        emd_points: spec.metrics.emd_points,
    })
}
