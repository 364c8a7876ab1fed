//! `dataset import` (docs/formats.md, "Measured captures"): a sensor's captures of
//! real objects into a dataset. A capture is one object's scans in the JSON form
//! (poses with raw capacitances and their no-object baseline, or readouts with the
//! reference's sensor config, or fields already normalised), with the object's
//! mesh beside it under the same name, in the frame the poses use. The geometric
//! prior's fields at the captured poses are computed and kept beside the measured
//! ones: the pairs (C, g) a surrogate is fine-tuned on.
//!
//! Every capture is read and checked before anything is written, so a bad file
//! is named and no half-imported dataset is left; objects are then written as
//! `dataset build` writes them (mesh, scans, record), and a run that was cut off
//! resumes.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use proximity3d_geometry::read_mesh;
use proximity3d_sensor::{FieldUnits, SensingManifold};
use rayon::prelude::*;

use crate::dataset::{
    check_closed, sanitize, sha256, write_object_files, Augment, BuildReport, BuildTick,
    DatasetError, DatasetManifest, ImportRecord, ObjectPlan, Problem, FORMAT, VERSION,
};
use crate::response::{GeometricPrior, GeometricPriorConfig, ResponseModel, Scene};
use crate::scan_set::{CaptureUnits, ReferenceSensor, ScanSet};
use crate::scanner::ScanConfig;

/// The mesh formats a capture's mesh may be in, in the order they are looked for.
pub const MESH_EXTENSIONS: [&str; 4] = ["ply", "obj", "stl", "off"];

/// What an import is asked for.
#[derive(Debug, Clone)]
pub struct ImportSpec {
    /// Folders of captures (`*.json`, searched recursively) with the split each
    /// goes to.
    pub capture_dirs: Vec<(PathBuf, String)>,
    /// The geometric prior whose fields are computed at the captured poses.
    pub prior: GeometricPriorConfig,
    /// Views kept per object (each capture's first ones); `None`: all, which
    /// must then be the same number in every capture.
    pub views: Option<usize>,
    /// The sensor config readouts are standardised with (recorded), if any.
    pub sensor_config: Option<String>,
}

/// One capture, read and checked.
struct Capture {
    plan: ObjectPlan,
    mesh: PathBuf,
    scans: ScanSet,
}

/// Capture files under `dir` (recursively, sorted), each with the mesh beside it.
pub fn capture_files(dir: &Path) -> Result<Vec<(PathBuf, PathBuf)>, DatasetError> {
    let io = |path: &Path, source| DatasetError::Io {
        path: path.into(),
        source,
    };
    let mut files = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).map_err(|e| io(&d, e))? {
            let p = e.map_err(|e| io(&d, e))?.path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().and_then(|e| e.to_str()) == Some("json") {
                files.push(p);
            }
        }
    }
    files.sort();
    files
        .into_iter()
        .map(|f| {
            let beside: Vec<PathBuf> = MESH_EXTENSIONS
                .iter()
                .map(|e| f.with_extension(e))
                .filter(|m| m.is_file())
                .collect();
            match beside.as_slice() {
                [m] => Ok((f.clone(), m.clone())),
                [] => Err(DatasetError::Manifest {
                    path: f.clone(),
                    reason: format!(
                        "no mesh of the object beside the capture (the same name with .{})",
                        MESH_EXTENSIONS.join(", .")
                    ),
                }),
                _ => Err(DatasetError::Manifest {
                    path: f.clone(),
                    reason: format!("{} meshes beside the capture; keep one", beside.len()),
                }),
            }
        })
        .collect()
}

/// Reads and checks every capture of `spec`, and plans the dataset.
fn plan(
    spec: &ImportSpec,
    sensor: &SensingManifold,
    reference: Option<ReferenceSensor>,
) -> Result<(DatasetManifest, Vec<Capture>), DatasetError> {
    let mut found = Vec::new();
    let mut sources = Vec::new();
    for (dir, split) in &spec.capture_dirs {
        sources.push(format!("{}:{split}", dir.display()));
        let base = dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        for (json, mesh) in capture_files(dir)? {
            let rel = json.strip_prefix(dir).unwrap_or(&json).with_extension("");
            let id = sanitize(&format!("{base}__{}", rel.display()).replace('/', "__"));
            found.push((id, split.clone(), json, mesh));
        }
    }
    if found.is_empty() {
        return Err(DatasetError::Manifest {
            path: spec
                .capture_dirs
                .first()
                .map(|d| d.0.clone())
                .unwrap_or_default(),
            reason: "no captures (*.json) found".into(),
        });
    }
    let read: Vec<Result<(Capture, CaptureUnits), DatasetError>> = found
        .into_par_iter()
        .map(|(id, split, json, mesh)| read_one(id, split, json, mesh, sensor, reference))
        .collect();
    let mut captures = Vec::with_capacity(read.len());
    let mut units: Option<(CaptureUnits, FieldUnits, String)> = None;
    let mut seen = std::collections::HashSet::new();
    for r in read {
        let (c, u) = r?;
        let err = |reason: String| DatasetError::Object {
            id: c.plan.id.clone(),
            source_path: c.plan.source.clone(),
            reason,
        };
        if !seen.insert(c.plan.id.clone()) {
            return Err(err("two captures give the same object id".into()));
        }
        match &units {
            None => {
                units = Some((
                    u,
                    c.scans.field_units.clone(),
                    c.scans.response_model.clone(),
                ))
            }
            Some((u0, f0, m0)) => {
                if *u0 != u || f0.id() != c.scans.field_units.id() {
                    return Err(err(format!(
                        "its values are {} ({}), the first capture's {} ({}): a dataset's fields are in one unit",
                        u.name(),
                        c.scans.field_units.describe(),
                        u0.name(),
                        f0.describe()
                    )));
                }
                if *m0 != c.scans.response_model {
                    return Err(err(format!(
                        "response_model '{}', the first capture's '{m0}': a dataset's fields come from one model",
                        c.scans.response_model
                    )));
                }
            }
        }
        captures.push(c);
    }
    let (units, _, response_model) = units.expect("at least one capture");
    let views = match spec.views {
        Some(v) => v,
        None => {
            let v = captures[0].scans.views();
            if let Some(c) = captures.iter().find(|c| c.scans.views() != v) {
                return Err(DatasetError::Object {
                    id: c.plan.id.clone(),
                    source_path: c.plan.source.clone(),
                    reason: format!(
                        "{} views, the first capture {v}: give --views N to keep each capture's first N",
                        c.scans.views()
                    ),
                });
            }
            v
        }
    };
    if views == 0 {
        return Err(DatasetError::Manifest {
            path: spec.capture_dirs[0].0.clone(),
            reason: "--views must be at least 1".into(),
        });
    }
    for c in &mut captures {
        if c.scans.views() < views {
            return Err(DatasetError::Object {
                id: c.plan.id.clone(),
                source_path: c.plan.source.clone(),
                reason: format!(
                    "{} views, fewer than the {views} kept per object",
                    c.scans.views()
                ),
            });
        }
        keep_views(&mut c.scans, views);
    }
    let sizes = captures.iter().map(|c| c.plan.size);
    let augment = Augment {
        size_min: sizes.clone().fold(f64::INFINITY, f64::min),
        size_max: sizes.fold(0.0, f64::max),
        rotate: false,
    };
    let manifest = DatasetManifest {
        format: FORMAT.into(),
        version: VERSION,
        sensor: sensor.name.clone(),
        sensor_hash: sensor.content_hash(),
        channels: sensor.len(),
        response_model,
        seed: 0,
        views_per_object: views,
        procedural_resolution: 0,
        prior: spec.prior,
        scan: ScanConfig::default(),
        augment,
        sources,
        physics: None,
        physics_solver: None,
        learned: None,
        imported: Some(ImportRecord {
            normalisation: units.name().into(),
            sensor_config: spec.sensor_config.clone(),
        }),
        objects: captures.iter().map(|c| c.plan.clone()).collect(),
    };
    Ok((manifest, captures))
}

fn read_one(
    id: String,
    split: String,
    json: PathBuf,
    mesh: PathBuf,
    sensor: &SensingManifold,
    reference: Option<ReferenceSensor>,
) -> Result<(Capture, CaptureUnits), DatasetError> {
    let err = |reason: String| DatasetError::Object {
        id: id.clone(),
        source_path: json.display().to_string(),
        reason,
    };
    // The scans' errors name the file already, which the object's error names too.
    let prefix = format!("{}: ", json.display());
    let scans_err = |e: crate::ScansError| {
        let t = e.to_string();
        err(t.strip_prefix(&prefix).unwrap_or(&t).to_string())
    };
    let (scans, units) = ScanSet::read_capture(&json, reference).map_err(scans_err)?;
    scans.check_sensor(sensor).map_err(scans_err)?;
    let mut bytes = std::fs::read(&json).map_err(|e| err(format!("{}: {e}", json.display())))?;
    bytes.extend(std::fs::read(&mesh).map_err(|e| err(format!("{}: {e}", mesh.display())))?);
    let m = read_mesh(&mesh).map_err(|e| err(e.to_string()))?;
    let plan = ObjectPlan {
        id: id.clone(),
        split,
        source: json.display().to_string(),
        source_hash: sha256(&bytes),
        size: m.bbox().max_extent(),
        rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
    };
    check_closed(&plan, &m).map_err(|r| err(format!("{}: {r}", mesh.display())))?;
    Ok((Capture { plan, mesh, scans }, units))
}

/// Keeps a scan set's first `n` views.
fn keep_views(s: &mut ScanSet, n: usize) {
    s.poses.truncate(n);
    s.fields.truncate(n);
    if let Some(r) = &mut s.raw {
        r.capacitance.truncate(n);
    }
    if let Some(p) = &mut s.prior_fields {
        p.truncate(n);
    }
}

/// Imports the captures of `spec` into `out` (or checks that the plan already
/// there is the same, and writes only the objects not built yet). `tick` is
/// called as in [`crate::dataset::build`].
pub fn import(
    spec: &ImportSpec,
    sensor: &SensingManifold,
    reference: Option<ReferenceSensor>,
    out: &Path,
    tick: &BuildTick<'_>,
) -> Result<BuildReport, DatasetError> {
    let (manifest, captures) = plan(spec, sensor, reference)?;
    manifest.open(
        out,
        sensor,
        "planned from other captures or settings; import",
    )?;
    let todo: Vec<&Capture> = captures
        .iter()
        .filter(|c| !DatasetManifest::is_built(out, &c.plan.id))
        .collect();
    let prior = GeometricPrior::new(spec.prior);
    let mut failed = Vec::new();
    for c in &todo {
        tick(&c.plan, todo.len(), None);
        let r = write_object(&manifest, out, c, sensor, &prior);
        tick(&c.plan, todo.len(), Some(r.as_ref().map(|_| ())));
        if let Err(e) = r {
            failed.push(Problem {
                id: c.plan.id.clone(),
                reason: e.to_string(),
            });
        }
    }
    Ok(BuildReport {
        objects: captures.len(),
        in_shard: captures.len(),
        built: todo.len() - failed.len(),
        skipped_existing: captures.len() - todo.len(),
        failed,
    })
}

/// One object's files: its mesh as given, the capture's views with the prior's
/// fields at their poses, and the record of both.
fn write_object(
    m: &DatasetManifest,
    dir: &Path,
    c: &Capture,
    sensor: &SensingManifold,
    prior: &GeometricPrior,
) -> Result<(), DatasetError> {
    let o = &c.plan;
    let err = |reason: String| DatasetError::Object {
        id: o.id.clone(),
        source_path: o.source.clone(),
        reason,
    };
    let mesh = read_mesh(&c.mesh).map_err(|e| err(e.to_string()))?;
    let scene = Scene::new(mesh);
    let g: Vec<Vec<f32>> = c
        .scans
        .poses
        .iter()
        .map(|p| prior.respond(&scene, sensor, p))
        .collect();
    let mut scans = c.scans.clone();
    let mut metadata: BTreeMap<String, String> = scans.metadata.clone();
    for (k, v) in [
        ("object", o.id.clone()),
        ("source", o.source.clone()),
        ("mesh", c.mesh.display().to_string()),
        ("split", o.split.clone()),
        ("prior", serde_json::to_string(&m.prior).unwrap_or_default()),
        (
            "imported",
            m.imported
                .as_ref()
                .map_or(String::new(), |i| i.normalisation.clone()),
        ),
    ] {
        metadata.insert(k.to_string(), v);
    }
    scans.metadata = metadata;
    scans.prior_fields = Some(g);
    write_object_files(dir, o, scene.mesh(), &scans)
}
