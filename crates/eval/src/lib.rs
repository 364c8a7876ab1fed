//! The evaluation harness (docs/metrics.md): every object of a dataset split is
//! reconstructed by each method (trained reconstructors, the proximity hull) from
//! random V-subsets of its views, the same subsets for every method, and compared
//! with its ground truth. Results are cached per (method, V, object), so a rerun
//! reuses what it has; the summary follows the layout of the paper's Table 1.

use std::path::{Path, PathBuf};

use proximity3d_geometry::metrics::{evaluate, sampling_floor, MetricOptions, Metrics};
use proximity3d_geometry::{read_mesh, write_mesh, TriMesh};
use proximity3d_model::prior::Prior;
use proximity3d_model::recon::batch::pick_views;
use proximity3d_model::recon::Reconstructor;
use proximity3d_sim::dataset::DatasetManifest;
use proximity3d_sim::hull::{proximity_hull, HullOptions};
use proximity3d_sim::scans::ScanSet;
use rand::SeedableRng;
use serde::{Deserialize, Serialize};

#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error("{path}: {reason}")]
    File { path: PathBuf, reason: String },
    #[error("{0}")]
    Input(String),
}

fn ferr(path: &Path, e: impl std::fmt::Display) -> EvalError {
    EvalError::File {
        path: path.into(),
        reason: e.to_string(),
    }
}

/// A way to reconstruct.
pub enum Method {
    /// A trained reconstructor (its name: its aggregation, `msa`, `gat` or `full`).
    Model {
        name: String,
        model: Box<Reconstructor>,
    },
    /// The proximity hull.
    Hull,
}

impl Method {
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
            Method::Model { model, .. } => {
                let mut k = format!(
                    "model {} prior-res {}",
                    model.file.weights_sha256, spec.resolution
                );
                if prior.file.weights_sha256 != model.file.prior_sha256 {
                    k += &format!(" prior {}", prior.file.weights_sha256);
                }
                k
            }
            Method::Hull => format!("hull (supported components) res {}", spec.hull_resolution),
        }
    }
}

/// What to evaluate.
pub struct EvalSpec {
    pub data: PathBuf,
    pub split: String,
    pub views: Vec<usize>,
    /// Extraction resolution of the decoder (128 default).
    pub resolution: usize,
    pub hull_resolution: usize,
    /// Evaluate only the first `limit` objects of the split.
    pub limit: Option<usize>,
    pub seed: u64,
    pub metrics: MetricOptions,
    /// Keep the reconstructed meshes (PLY) beside the results.
    pub keep_meshes: bool,
}

/// One reconstruction, measured.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ObjectResult {
    pub method: String,
    pub views: usize,
    pub object: String,
    /// None when the method produced no mesh (then `error` says why).
    pub metrics: Option<Metrics>,
    pub error: Option<String>,
    pub faces: usize,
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
    pub method: String,
    pub views: usize,
    pub objects: usize,
    pub failures: usize,
    pub cd_l2: f64,
    pub cd_l1: f64,
    pub emd: f64,
    pub surface_error: f64,
    pub fscore: f64,
    pub seconds: f64,
}

/// Everything an evaluation produced.
#[derive(Debug, Clone, Default, Serialize)]
pub struct EvalReport {
    pub split: String,
    pub objects: Vec<String>,
    pub rows: Vec<Row>,
    /// The sampling floor: each ground truth against a resampling of itself.
    pub floor: Row,
    pub results: Vec<ObjectResult>,
    pub points: usize,
    pub emd_points: usize,
    /// The same rows for each source of objects (procedural shapes, meshes).
    pub by_source: Vec<SourceRows>,
}

/// The rows over the objects of one source.
#[derive(Debug, Clone, Default, Serialize)]
pub struct SourceRows {
    pub source: String,
    pub objects: usize,
    pub rows: Vec<Row>,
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
    }
}

/// Runs (or resumes) the evaluation into `out`; `tick` is called after each job.
pub fn run(
    spec: &EvalSpec,
    methods: &[Method],
    prior: &Prior,
    out: &Path,
    tick: &dyn Fn(&ObjectResult, bool),
) -> Result<EvalReport, EvalError> {
    let manifest = DatasetManifest::read(&spec.data).map_err(|e| ferr(&spec.data, e))?;
    let mut plans = manifest.split(&spec.split);
    if plans.is_empty() {
        return Err(EvalError::Input(format!(
            "{}: the dataset has no '{}' split",
            spec.data.display(),
            spec.split
        )));
    }
    if let Some(l) = spec.limit {
        plans.truncate(l);
    }
    let (sensor, _) = proximity3d_sensor::SensingManifold::load(&manifest.sensor)
        .map_err(|e| ferr(&spec.data, e))?;
    std::fs::create_dir_all(out).map_err(|e| ferr(out, e))?;
    let mut results = Vec::new();
    let mut floors = Vec::new();
    for o in &plans {
        let sp = DatasetManifest::scans_path(&spec.data, &o.id);
        let scans = ScanSet::read(&sp).map_err(|e| ferr(&sp, e))?;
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
                let key = format!(
                    "{} seed {} points {} emd {} views {:?}",
                    method.key(spec, prior),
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
                let mesh: Result<TriMesh, String> = match method {
                    Method::Model { model, .. } => model
                        .reconstruct(&scans, &views, prior, spec.resolution)
                        .map(|(m, _)| m)
                        .map_err(|e| e.to_string()),
                    Method::Hull => {
                        let poses: Vec<_> = views.iter().map(|&k| scans.poses[k]).collect();
                        let fields: Vec<_> =
                            views.iter().map(|&k| scans.fields[k].clone()).collect();
                        Ok(proximity_hull(
                            &sensor,
                            &poses,
                            &fields,
                            &HullOptions {
                                resolution: spec.hull_resolution,
                                d_max: manifest.prior.d_max,
                                workspace: prior.file.grid.workspace,
                                ..Default::default()
                            },
                        ))
                    }
                };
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

fn label(method: &str) -> String {
    match method {
        "msa" => "MSA".into(),
        "gat" => "GAT".into(),
        "full" => "w/o MSA (full attention)".into(),
        "hull" => "proximity hull (no learning)".into(),
        m => m.into(),
    }
}

/// The paper's Table 1 (docs/metrics.md): rows per setting, CD / EMD / Av. surf. err.
const PAPER: &[(&str, usize, f64, f64, f64)] = &[
    ("full", 64, 0.0820, 0.0985, 0.0217),
    ("gat", 64, 0.0185, 0.0693, 0.0158),
    ("msa", 64, 0.0078, 0.0495, 0.0071),
    ("msa", 8, 0.0286, 0.1932, 0.0458),
    ("msa", 16, 0.0169, 0.1536, 0.0301),
    ("msa", 32, 0.0098, 0.0506, 0.0103),
    ("msa", 96, 0.0077, 0.0466, 0.0073),
    ("msa", 128, 0.0079, 0.0493, 0.0074),
];

/// The summary table as Markdown: ours in TouchSDF's [-1, 1] units, the same in
/// unit-cube units (squared distances ÷ 4, distances ÷ 2), and the paper's figures
/// (which read sensibly only in unit-cube units, docs/metrics.md).
pub fn table_markdown(r: &EvalReport) -> String {
    let mut s = String::new();
    s += "| setting | objects (failed) | CD-L2² | EMD | Av. surf. err. | unit cube: CD / EMD / surf. | paper: CD / EMD / surf. |\n";
    s += "|---|---|---|---|---|---|---|\n";
    let mut rows: Vec<&Row> = r.rows.iter().collect();
    // Ablation at V = 64 first, then the view sweep, then the rest.
    let order = |x: &Row| -> (usize, usize, usize) {
        let m = match x.method.as_str() {
            "hull" => 0,
            "full" => 1,
            "gat" => 2,
            "msa" => 3,
            _ => 4,
        };
        (usize::from(x.views != 64), m, x.views)
    };
    rows.sort_by_key(|x| order(x));
    for x in rows {
        let paper = PAPER
            .iter()
            .find(|p| p.0 == x.method && p.1 == x.views)
            .map_or("–".to_string(), |p| {
                format!("{:.4} / {:.4} / {:.4}", p.2, p.3, p.4)
            });
        s += &format!(
            "| {}, V = {} | {} ({}) | {:.4} | {:.4} | {:.4} | {:.4} / {:.4} / {:.4} | {} |\n",
            label(&x.method),
            x.views,
            x.objects,
            x.failures,
            x.cd_l2,
            x.emd,
            x.surface_error,
            x.cd_l2 / 4.0,
            x.emd / 2.0,
            x.surface_error / 2.0,
            paper
        );
    }
    let f = &r.floor;
    s += &format!(
        "| sampling floor (truth vs a resampling of itself) | {} | {:.4} | {:.4} | {:.4} | {:.4} / {:.4} / {:.4} | – |\n",
        f.objects,
        f.cd_l2,
        f.emd,
        f.surface_error,
        f.cd_l2 / 4.0,
        f.emd / 2.0,
        f.surface_error / 2.0
    );
    s
}

/// CD-L2² by method (rows) and V (columns), for all objects and for each source.
pub fn sweep_markdown(r: &EvalReport) -> String {
    let mut views: Vec<usize> = r.rows.iter().map(|x| x.views).collect();
    views.sort_unstable();
    views.dedup();
    let mut methods: Vec<&str> = Vec::new();
    for x in &r.rows {
        if !methods.contains(&x.method.as_str()) {
            methods.push(&x.method);
        }
    }
    let mut s = String::new();
    let groups = std::iter::once(("all", r.objects.len(), &r.rows, &r.floor)).chain(
        r.by_source
            .iter()
            .map(|g| (g.source.as_str(), g.objects, &g.rows, &g.floor)),
    );
    for (source, objects, rows, floor) in groups {
        s += &format!("\nCD-L2² by V, {source} ({objects} objects):\n\n| method |");
        for v in &views {
            s += &format!(" V = {v} |");
        }
        s += "\n|---|";
        s += &"---|".repeat(views.len());
        s += "\n";
        for m in &methods {
            s += &format!("| {} |", label(m));
            for v in &views {
                match rows.iter().find(|x| x.method == *m && x.views == *v) {
                    Some(x) if x.failures < x.objects => s += &format!(" {:.4} |", x.cd_l2),
                    _ => s += " – |",
                }
            }
            s += "\n";
        }
        s += &format!(
            "| sampling floor | {:.4} |{}\n",
            floor.cd_l2,
            " |".repeat(views.len().saturating_sub(1))
        );
    }
    s
}

/// Per-object results as CSV.
pub fn results_csv(r: &EvalReport) -> String {
    let mut w = csv::Writer::from_writer(Vec::new());
    let header = [
        "method",
        "views",
        "object",
        "cd_l2",
        "cd_l1",
        "emd",
        "surface_error",
        "fscore",
        "hausdorff",
        "area_error",
        "faces",
        "seconds",
        "error",
    ];
    // Writing into memory cannot fail; the quoting of odd names is csv's.
    let _ = w.write_record(header);
    for x in &r.results {
        let m = x.metrics.as_ref();
        let f =
            |v: Option<f64>, digits: usize| v.map_or(String::new(), |v| format!("{v:.digits$}"));
        let _ = w.write_record([
            x.method.clone(),
            x.views.to_string(),
            x.object.clone(),
            f(m.map(|m| m.cd_l2), 6),
            f(m.map(|m| m.cd_l1), 6),
            f(m.map(|m| m.emd), 6),
            f(m.map(|m| m.surface_error), 6),
            f(m.map(|m| m.fscore), 4),
            f(m.map(|m| m.hausdorff), 5),
            f(m.map(|m| m.area_error), 3),
            x.faces.to_string(),
            format!("{:.3}", x.seconds),
            x.error.clone().unwrap_or_default(),
        ]);
    }
    String::from_utf8(w.into_inner().unwrap_or_default()).unwrap_or_default()
}

/// An object's name for a caption: the part after its last `__` (dataset names
/// are `split__collection__object`), at most `max` characters (its end kept).
pub fn short_name(name: &str, max: usize) -> String {
    let tail = name.rsplit("__").next().unwrap_or(name);
    let n = tail.chars().count();
    tail.chars().skip(n.saturating_sub(max)).collect()
}

/// The gallery: up to `count` objects spread from the best to the worst CD-L2² of
/// `method` at `views`, each ground truth above its reconstruction with its three
/// numbers underneath.
#[allow(clippy::too_many_arguments)]
pub fn gallery(
    r: &EvalReport,
    spec: &EvalSpec,
    methods: &[Method],
    prior: &Prior,
    method: &str,
    views: usize,
    count: usize,
    path: &Path,
) -> Result<(), EvalError> {
    let mut ok: Vec<&ObjectResult> = r
        .results
        .iter()
        .filter(|x| x.method == method && x.views == views && x.metrics.is_some())
        .collect();
    ok.sort_by(|a, b| {
        let (x, y) = (a.metrics.as_ref(), b.metrics.as_ref());
        x.map(|m| m.cd_l2)
            .unwrap_or(0.0)
            .total_cmp(&y.map(|m| m.cd_l2).unwrap_or(0.0))
    });
    let k = count.min(ok.len());
    if k == 0 {
        return Ok(());
    }
    let pick: Vec<&ObjectResult> = (0..k)
        .map(|i| {
            ok[if k > 1 {
                i * (ok.len() - 1) / (k - 1)
            } else {
                0
            }]
        })
        .collect();
    let m = methods
        .iter()
        .find(|m| m.name() == method)
        .ok_or_else(|| EvalError::Input(format!("no method {method}")))?;
    let sensor_spec = DatasetManifest::read(&spec.data)
        .map_err(|e| ferr(&spec.data, e))?
        .sensor;
    let (sensor, _) =
        proximity3d_sensor::SensingManifold::load(&sensor_spec).map_err(|e| ferr(&spec.data, e))?;
    let mut meshes = Vec::new();
    for x in &pick {
        let sp = DatasetManifest::scans_path(&spec.data, &x.object);
        let scans = ScanSet::read(&sp).map_err(|e| ferr(&sp, e))?;
        let mp = DatasetManifest::mesh_path(&spec.data, &x.object);
        let gt = read_mesh(&mp).map_err(|e| ferr(&mp, e))?;
        let idx = view_subset(spec.seed, &x.object, scans.fields.len(), views);
        let rec = match m {
            Method::Model { model, .. } => model
                .reconstruct(&scans, &idx, prior, spec.resolution)
                .map(|(m, _)| m)
                .map_err(|e| EvalError::Input(e.to_string()))?,
            Method::Hull => proximity_hull(
                &sensor,
                &idx.iter().map(|&k| scans.poses[k]).collect::<Vec<_>>(),
                &idx.iter()
                    .map(|&k| scans.fields[k].clone())
                    .collect::<Vec<_>>(),
                &HullOptions {
                    resolution: spec.hull_resolution,
                    workspace: prior.file.grid.workspace,
                    ..Default::default()
                },
            ),
        };
        meshes.push((gt, rec));
    }
    let pairs: Vec<proximity3d_render::figures::GalleryPair> = pick
        .iter()
        .zip(&meshes)
        .map(|(x, (gt, rec))| {
            let mt = x.metrics.as_ref();
            proximity3d_render::figures::GalleryPair {
                truth: gt,
                result: rec,
                truth_caption: short_name(&x.object, 26),
                result_caption: mt.map_or(String::new(), |m| {
                    format!("{:.4} {:.3} {:.4}", m.cd_l2, m.emd, m.surface_error)
                }),
            }
        })
        .collect();
    proximity3d_render::figures::gallery(&pairs, 6, 240, [0.35, 0.55, 0.85])
        .save_png(path)
        .map_err(|e| ferr(path, e))
}

/// Writes table.md, results.csv, summary.json and report.md into `out`.
pub fn write_report(
    r: &EvalReport,
    spec: &EvalSpec,
    galleries: &[String],
    out: &Path,
) -> Result<(), EvalError> {
    let w = |name: &str, text: &str| {
        let p = out.join(name);
        proximity3d_geometry::io::atomic_write(&p, text.as_bytes()).map_err(|e| ferr(&p, e))
    };
    let table = table_markdown(r) + &sweep_markdown(r);
    w("table.md", &table)?;
    w("results.csv", &results_csv(r))?;
    w(
        "summary.json",
        &serde_json::to_string_pretty(&serde_json::json!({
            "split": r.split,
            "objects": r.objects.len(),
            "views": spec.views,
            "points": r.points,
            "emd_points": r.emd_points,
            "resolution": spec.resolution,
            "seed": spec.seed,
            "rows": r.rows,
            "floor": r.floor,
            "by_source": r.by_source,
        }))
        .map_err(|e| ferr(out, e))?,
    )?;
    let mut md = format!(
        "# Evaluation: {} split of {}\n\n{} objects; V-subsets of each object's views drawn with seed {} \
         (the same for every method); metrics in TouchSDF's [-1, 1] normalisation of the ground truth \
         with {} points ({} for the exact EMD), decoder extraction at {}³ (docs/metrics.md).\n\n",
        r.split,
        spec.data.display(),
        r.objects.len(),
        spec.seed,
        r.points,
        r.emd_points,
        spec.resolution
    );
    md += &table;
    md += &format!(
        "\nThe sampling floor (each ground truth against an independent {}-point resampling of \
         itself) is what a perfect reconstruction would score. The paper's figures read sensibly \
         only in unit-cube units (docs/metrics.md), hence the unit-cube column.\n\n",
        r.points
    );
    md += "Files: [per-object results](results.csv), [summary](summary.json), [table](table.md)";
    for g in galleries {
        md += &format!(", [{g}]({g})");
    }
    md += ".\n";
    for g in galleries {
        md += &format!("\n![{g}]({g})\n");
    }
    w("report.md", &md)
}

#[cfg(test)]
mod tests {
    use super::short_name;

    #[test]
    fn captions_keep_the_object_part_of_a_name() {
        assert_eq!(
            short_name("val__ocrtoc_urdf_models__black_marker", 26),
            "black_marker"
        );
        assert_eq!(short_name("sphere_03", 26), "sphere_03");
        assert_eq!(short_name("a__abcdefghij", 4), "ghij");
    }

    #[test]
    fn the_sweep_has_one_row_per_method_and_a_column_per_view_count() {
        let row = |method: &str, views: usize, cd: f64, failures: usize| super::Row {
            method: method.into(),
            views,
            objects: 2,
            failures,
            cd_l2: cd,
            ..Default::default()
        };
        let rows = vec![
            row("hull", 8, 0.1, 0),
            row("hull", 16, 0.2, 0),
            row("msa", 8, 0.05, 2),
            row("msa", 16, 0.03, 0),
        ];
        let r = super::EvalReport {
            objects: vec!["proc_0".into(), "val__a__b".into()],
            by_source: vec![super::SourceRows {
                source: "procedural".into(),
                objects: 1,
                rows: rows.clone(),
                floor: row("floor", 0, 0.001, 0),
            }],
            rows,
            floor: row("floor", 0, 0.001, 0),
            ..Default::default()
        };
        let s = super::sweep_markdown(&r);
        assert!(s.contains("| method | V = 8 | V = 16 |"), "{s}");
        assert!(
            s.contains("| proximity hull (no learning) | 0.1000 | 0.2000 |"),
            "{s}"
        );
        // Every object failed at V = 8: no mean to show.
        assert!(s.contains("| MSA | – | 0.0300 |"), "{s}");
        assert!(s.contains("procedural (1 objects)"), "{s}");
    }

    #[test]
    fn the_csv_quotes_names_and_leaves_failed_metrics_empty() {
        let r = super::EvalReport {
            results: vec![super::ObjectResult {
                method: "hull".into(),
                views: 8,
                object: "a,b".into(),
                metrics: None,
                error: Some("no surface, \"empty\"".into()),
                faces: 0,
                seconds: 0.5,
            }],
            ..Default::default()
        };
        let text = super::results_csv(&r);
        let mut rd = csv::Reader::from_reader(text.as_bytes());
        let row = rd.records().next().unwrap().unwrap();
        assert_eq!(&row[2], "a,b");
        assert_eq!(&row[3], "");
        assert_eq!(&row[12], "no surface, \"empty\"");
    }
}
