//! Datasets (docs/formats.md): a folder with `dataset.toml` (the plan: sensor, response
//! model, prior and scan settings, augmentation, every object with its source and
//! the source's hash, and the splits), and per object a scans file and the
//! normalised ground-truth mesh. Every object is deterministic in (seed, id), so
//! a build can stop anywhere and resume, in shards on many machines, and give
//! the same bytes.

use std::path::{Path, PathBuf};

use glam::DVec3;
use proximity3d_geometry::procedural::{generate, random_rotation, Family, ProceduralOptions};
use proximity3d_geometry::{read_mesh, write_mesh, TriMesh};
use proximity3d_sensor::SensingManifold;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::physics::{PhysicsConfig, PhysicsModel, SOLVER};
use crate::response::{GeometricPrior, GeometricPriorConfig, ResponseModel, Scene};
use crate::scan_set::ScanSet;
use crate::scanner::{ScanConfig, Scanner};

/// The `format` of every `dataset.toml`.
pub const FORMAT: &str = "proximity3d-dataset";
/// The version of the dataset format this build writes and reads.
pub const VERSION: u32 = 1;

/// Size and rotation augmentation (ARCHITECTURE.md §2).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Augment {
    /// Longest side, drawn uniformly from [size_min, size_max] metres.
    pub size_min: f64,
    /// Largest longest side (m).
    pub size_max: f64,
    /// A uniformly random rotation per object.
    pub rotate: bool,
}

impl Default for Augment {
    fn default() -> Self {
        Augment {
            size_min: 0.07,
            size_max: 0.12,
            rotate: true,
        }
    }
}

/// One object of the plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectPlan {
    /// File stem of the object's files.
    pub id: String,
    /// `train`, `val` or `test`.
    pub split: String,
    /// A mesh path, or `procedural:FAMILY:SEED`.
    pub source: String,
    /// SHA-256 of the source file's bytes, or of the procedural spec.
    pub source_hash: String,
    /// Longest side after normalisation (m).
    pub size: f64,
    /// Rows of the rotation applied before normalisation.
    pub rotation: [[f64; 3]; 3],
}

/// `dataset.toml`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DatasetManifest {
    /// [`FORMAT`].
    pub format: String,
    /// [`VERSION`].
    pub version: u32,
    /// The sensor: a preset's name or a manifold file.
    pub sensor: String,
    /// Its content hash.
    pub sensor_hash: String,
    /// Its channel count.
    pub channels: usize,
    /// The response model that made the fields.
    pub response_model: String,
    /// The seed every object's draws derive from.
    pub seed: u64,
    /// Valid views per object.
    pub views_per_object: usize,
    /// Marching-cubes resolution of the procedural shapes.
    pub procedural_resolution: usize,
    /// The geometric prior's settings.
    pub prior: GeometricPriorConfig,
    /// The scanner's settings.
    pub scan: ScanConfig,
    /// Size and rotation augmentation.
    pub augment: Augment,
    /// The mesh folders and procedural counts the objects came from.
    pub sources: Vec<String>,
    /// The physics settings when the fields are electrostatic (`response_model`
    /// `physics`); the prior then only chooses the views.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub physics: Option<PhysicsConfig>,
    /// The solver and its version, with `physics`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub physics_solver: Option<String>,
    /// The learned model that drew the fields from the prior's (`response_model`
    /// `surrogate`); the prior chose the views and its fields are kept.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub learned: Option<LearnedRecord>,
    /// How the fields were imported, for a dataset of measured captures
    /// (`dataset import`): its views are the captures' poses, not the scanner's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub imported: Option<ImportRecord>,
    /// Every object, in build order.
    pub objects: Vec<ObjectPlan>,
}

/// What `dataset.toml` records of an import (docs/formats.md, "Measured captures").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImportRecord {
    /// How the captures' values became fields: `relative` (|C̃ − C₀| / C₀),
    /// `scale` (|C̃ − C₀| / the capture's scale), `fields` (given normalised) or
    /// `standardised` (the reference sensor config's normalisation).
    pub normalisation: String,
    /// The sensor config the readouts were standardised with, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sensor_config: Option<String>,
}

/// A dataset that could not be planned, built or read.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// A file or folder could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The operating system's reason.
        #[source]
        source: std::io::Error,
    },
    /// The manifest is missing, unreadable or planned otherwise.
    #[error("{path}: {reason}")]
    Manifest {
        /// The file or folder.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// One object failed.
    #[error("object {id} ({source_path}): {reason}")]
    Object {
        /// Its id.
        id: String,
        /// Its source (a mesh file or `procedural:…`).
        source_path: String,
        /// What went wrong.
        reason: String,
    },
}

/// What a build is asked for.
#[derive(Debug, Clone)]
pub struct BuildSpec {
    /// Mesh folders with the split each goes to.
    pub mesh_dirs: Vec<(PathBuf, String)>,
    /// Procedural shapes to add (cycling through the families).
    pub procedural: usize,
    /// More procedural shapes of chosen families, all in the train split,
    /// numbered after the `procedural` ones (which they leave as they are): to
    /// weight training toward a kind of shape without changing val or test.
    pub procedural_train: Vec<(Family, usize)>,
    /// Fractions of the procedural shapes for val and test (the rest is train).
    pub procedural_val: f64,
    /// Share of the procedural shapes in the test split.
    pub procedural_test: f64,
    /// Marching-cubes resolution of the procedural shapes.
    pub procedural_resolution: usize,
    /// The seed.
    pub seed: u64,
    /// Valid views per object.
    pub views: usize,
    /// The geometric prior's settings.
    pub prior: GeometricPriorConfig,
    /// The scanner's settings.
    pub scan: ScanConfig,
    /// Size and rotation augmentation.
    pub augment: Augment,
    /// Electrostatic fields at the prior's valid views, instead of the prior's.
    pub physics: Option<PhysicsConfig>,
    /// Fields a learned model draws from the prior's at the same views, instead
    /// of the prior's (the surrogate).
    pub learned: Option<LearnedFields>,
}

/// Fields drawn from the geometric prior's fields at the same views: what a
/// learned forward model (the surrogate p(C | g), in `proximity3d-model`)
/// gives the dataset builder, which cannot depend on it.
pub trait FieldsFromPrior: Send + Sync {
    /// C \[V\]\[N\] for g \[V\]\[N\], with any randomness drawn from `key` (the
    /// object's seed) so the same object gets the same fields.
    fn fields(&self, prior: &[Vec<f32>], key: u64) -> Result<Vec<Vec<f32>>, String>;
}

/// What `dataset.toml` records of a learned model: enough to refuse resuming
/// with another one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LearnedRecord {
    /// The response model's name (`surrogate`).
    pub response_model: String,
    /// SHA-256 of its weights.
    pub weights_sha256: String,
    /// How its fields are drawn (sampler, steps, draws averaged).
    pub sampler: String,
}

/// A learned model and its record.
#[derive(Clone)]
pub struct LearnedFields {
    /// What the manifest records.
    pub record: LearnedRecord,
    /// The model.
    pub model: std::sync::Arc<dyn FieldsFromPrior>,
}

impl std::fmt::Debug for LearnedFields {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LearnedFields")
            .field("record", &self.record)
            .finish_non_exhaustive()
    }
}

pub(crate) fn sha256(bytes: &[u8]) -> String {
    format!("{:x}", Sha256::digest(bytes))
}

pub(crate) fn object_seed(seed: u64, id: &str) -> u64 {
    let d = Sha256::digest(format!("{seed}:{id}").as_bytes());
    u64::from_le_bytes([d[0], d[1], d[2], d[3], d[4], d[5], d[6], d[7]])
}

/// Mesh files under `dir` (recursively), sorted, by extension.
pub fn mesh_files(dir: &Path) -> Result<Vec<PathBuf>, DatasetError> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let rd = std::fs::read_dir(&d).map_err(|source| DatasetError::Io {
            path: d.clone(),
            source,
        })?;
        for e in rd {
            let e = e.map_err(|source| DatasetError::Io {
                path: d.clone(),
                source,
            })?;
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else if proximity3d_geometry::io::MeshFormat::from_path(&p)
                .is_some_and(|f| f != proximity3d_geometry::io::MeshFormat::Glb)
            {
                out.push(p);
            }
        }
    }
    out.sort();
    Ok(out)
}

pub(crate) fn sanitize(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// The `i`-th procedural object of a build: its id, split, source and the
/// hash of its spec. Its shape's seed derives from the build's seed and `i`.
fn procedural_object(
    spec: &BuildSpec,
    i: usize,
    family: Family,
    split: &str,
) -> (String, String, String, String) {
    let s = spec.seed.wrapping_mul(1_000_003).wrapping_add(i as u64);
    let src = format!("procedural:{}:{s}", family.name());
    let spec_str = format!("{src}:{}", spec.procedural_resolution);
    (
        format!("proc_{i:05}_{}", family.name()),
        split.into(),
        src,
        sha256(spec_str.as_bytes()),
    )
}

impl DatasetManifest {
    /// The plan for a build: every object, its split, source hash and augmentation.
    pub fn plan(
        spec: &BuildSpec,
        sensor: &SensingManifold,
    ) -> Result<DatasetManifest, DatasetError> {
        let mut objects = Vec::new();
        let mut sources = Vec::new();
        for (dir, split) in &spec.mesh_dirs {
            sources.push(format!("{}:{split}", dir.display()));
            for f in mesh_files(dir)? {
                let bytes = std::fs::read(&f).map_err(|source| DatasetError::Io {
                    path: f.clone(),
                    source,
                })?;
                let rel = f.strip_prefix(dir).unwrap_or(&f).with_extension("");
                let base = dir
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default();
                let id = sanitize(&format!("{base}__{}", rel.display()).replace('/', "__"));
                objects.push((id, split.clone(), f.display().to_string(), sha256(&bytes)));
            }
        }
        if spec.procedural > 0 {
            sources.push(format!("procedural:{}", spec.procedural));
        }
        for i in 0..spec.procedural {
            let family = Family::for_index(i as u64);
            // Deterministic split by a hash of the index.
            let u =
                (object_seed(spec.seed, &format!("split{i}")) >> 11) as f64 / (1u64 << 53) as f64;
            let split = if u < spec.procedural_test {
                "test"
            } else if u < spec.procedural_test + spec.procedural_val {
                "val"
            } else {
                "train"
            };
            objects.push(procedural_object(spec, i, family, split));
        }
        let mut i = spec.procedural;
        for &(family, count) in &spec.procedural_train {
            sources.push(format!("procedural-train:{}:{count}", family.name()));
            for _ in 0..count {
                objects.push(procedural_object(spec, i, family, "train"));
                i += 1;
            }
        }
        let mut seen = std::collections::HashSet::new();
        let mut plans = Vec::with_capacity(objects.len());
        for (id, split, source, source_hash) in objects {
            if !seen.insert(id.clone()) {
                return Err(DatasetError::Object {
                    id,
                    source_path: source,
                    reason: "two sources give the same object id".into(),
                });
            }
            let mut r = ChaCha8Rng::seed_from_u64(object_seed(spec.seed, &id));
            let size = r.random_range(spec.augment.size_min..=spec.augment.size_max);
            let rot = if spec.augment.rotate {
                random_rotation(&mut r)
            } else {
                glam::DMat3::IDENTITY
            };
            let t = rot.transpose();
            plans.push(ObjectPlan {
                id,
                split,
                source,
                source_hash,
                size,
                rotation: [
                    t.x_axis.to_array(),
                    t.y_axis.to_array(),
                    t.z_axis.to_array(),
                ],
            });
        }
        Ok(DatasetManifest {
            format: FORMAT.into(),
            version: VERSION,
            sensor: sensor.name.clone(),
            sensor_hash: sensor.content_hash(),
            channels: sensor.len(),
            response_model: match (&spec.physics, &spec.learned) {
                (Some(p), _) => p.response_name().to_string(),
                (None, Some(l)) => l.record.response_model.clone(),
                (None, None) => "geometric_prior".to_string(),
            },
            seed: spec.seed,
            views_per_object: spec.views,
            procedural_resolution: spec.procedural_resolution,
            prior: spec.prior,
            scan: spec.scan,
            augment: spec.augment,
            sources,
            physics: spec.physics,
            physics_solver: spec.physics.map(|_| SOLVER.to_string()),
            learned: spec.learned.as_ref().map(|l| l.record.clone()),
            imported: None,
            objects: plans,
        })
    }

    /// Reads `dataset.toml` from a dataset folder.
    pub fn read(dir: &Path) -> Result<DatasetManifest, DatasetError> {
        let path = dir.join("dataset.toml");
        let text = std::fs::read_to_string(&path).map_err(|source| DatasetError::Io {
            path: path.clone(),
            source,
        })?;
        let m: DatasetManifest = toml::from_str(&text).map_err(|e| DatasetError::Manifest {
            path: path.clone(),
            reason: e.to_string(),
        })?;
        if m.format != FORMAT {
            return Err(DatasetError::Manifest {
                path,
                reason: format!("'format' is '{}', expected '{FORMAT}'", m.format),
            });
        }
        Ok(m)
    }

    /// Writes `dataset.toml` into `dir`, atomically.
    pub fn write(&self, dir: &Path) -> Result<(), DatasetError> {
        let path = dir.join("dataset.toml");
        let text = toml::to_string(self).map_err(|e| DatasetError::Manifest {
            path: path.clone(),
            reason: e.to_string(),
        })?;
        proximity3d_geometry::io::atomic_write(&path, text.as_bytes())
            .map_err(|source| DatasetError::Io { path, source })
    }

    /// Starts or resumes this plan in `out`: creates the folder, writes the plan
    /// and the sensor, or checks that the plan already there is this one
    /// (`other` says what differs and what to do instead, e.g. "planned with
    /// other settings; build").
    pub(crate) fn open(
        &self,
        out: &Path,
        sensor: &SensingManifold,
        other: &str,
    ) -> Result<(), DatasetError> {
        let objects = out.join("objects");
        std::fs::create_dir_all(&objects).map_err(|source| DatasetError::Io {
            path: objects,
            source,
        })?;
        if out.join("dataset.toml").exists() {
            if DatasetManifest::read(out)? != *self {
                return Err(DatasetError::Manifest {
                    path: out.join("dataset.toml"),
                    reason: format!("holds a dataset {other} into a new folder (or delete it)"),
                });
            }
        } else {
            self.write(out)?;
        }
        DatasetManifest::write_sensor(out, sensor)
    }

    /// The sensor's manifold, kept in the folder beside `dataset.toml` (so a
    /// sensor from a file or the reference's files is found again).
    pub fn sensor_path(dir: &Path) -> PathBuf {
        dir.join("sensor.json")
    }

    /// Writes the sensor's manifold into `dir` (atomically), unless it is there.
    pub fn write_sensor(dir: &Path, sensor: &SensingManifold) -> Result<(), DatasetError> {
        let path = Self::sensor_path(dir);
        if path.exists() {
            return Ok(());
        }
        sensor.write(&path).map_err(|e| DatasetError::Manifest {
            path,
            reason: e.to_string(),
        })
    }

    /// The dataset's sensor: its `sensor.json`, checked against the recorded
    /// hash, or (for datasets made before they kept one) the preset or file the
    /// manifest names.
    pub fn load_sensor(&self, dir: &Path) -> Result<SensingManifold, DatasetError> {
        let path = Self::sensor_path(dir);
        let err = |path: &Path, reason: String| DatasetError::Manifest {
            path: path.into(),
            reason,
        };
        if path.exists() {
            let (m, _) = SensingManifold::read(&path).map_err(|e| err(&path, e.to_string()))?;
            if m.content_hash() != self.sensor_hash {
                return Err(err(
                    &path,
                    "the sensor file does not match the hash in dataset.toml".into(),
                ));
            }
            return Ok(m);
        }
        SensingManifold::load_recorded(&self.sensor, &self.sensor_hash)
            .map(|(m, _)| m)
            .map_err(|e| err(dir, e.to_string()))
    }

    /// The scans file of object `id`.
    pub fn scans_path(dir: &Path, id: &str) -> PathBuf {
        dir.join("objects").join(format!("{id}.safetensors"))
    }

    /// The ground-truth mesh of object `id`.
    pub fn mesh_path(dir: &Path, id: &str) -> PathBuf {
        dir.join("objects").join(format!("{id}.ply"))
    }

    /// Object ids of a split.
    pub fn split(&self, name: &str) -> Vec<&ObjectPlan> {
        self.objects.iter().filter(|o| o.split == name).collect()
    }

    /// The split names with their sizes, in order of first appearance.
    pub fn split_counts(&self) -> Vec<(String, usize)> {
        let mut out: Vec<(String, usize)> = Vec::new();
        for o in &self.objects {
            match out.iter_mut().find(|(s, _)| *s == o.split) {
                Some(e) => e.1 += 1,
                None => out.push((o.split.clone(), 1)),
            }
        }
        out
    }

    /// The object's ground truth: the source, rotated and normalised.
    pub fn object_mesh(&self, o: &ObjectPlan) -> Result<TriMesh, DatasetError> {
        let err = |reason: String| DatasetError::Object {
            id: o.id.clone(),
            source_path: o.source.clone(),
            reason,
        };
        let mut m = if let Some(rest) = o.source.strip_prefix("procedural:") {
            let mut it = rest.split(':');
            let family: Family = it.next().unwrap_or("").parse().map_err(err)?;
            let seed: u64 = it
                .next()
                .and_then(|s| s.parse().ok())
                .ok_or_else(|| err("bad procedural seed".into()))?;
            generate(
                family,
                seed,
                &ProceduralOptions {
                    resolution: self.procedural_resolution,
                    size: 0.1,
                    rotate: false,
                },
            )
        } else {
            let bytes = std::fs::read(&o.source).map_err(|e| err(e.to_string()))?;
            if sha256(&bytes) != o.source_hash {
                return Err(err(
                    "the source file changed since the dataset was planned (hash differs)".into(),
                ));
            }
            read_mesh(&o.source).map_err(|e| err(e.to_string()))?
        };
        let rows = o.rotation.map(DVec3::from);
        let r = glam::DMat3::from_cols(rows[0], rows[1], rows[2]).transpose();
        m.transform_affine(r, DVec3::ZERO);
        m.normalize(o.size).map_err(|e| err(e.to_string()))?;
        check_closed(o, &m).map_err(err)?;
        Ok(m)
    }

    /// The file recording the content hashes of an object's files.
    pub fn record_path(dir: &Path, id: &str) -> PathBuf {
        dir.join("objects").join(format!("{id}.sha256"))
    }

    /// Whether an object is built: its record is there and both files match it.
    pub fn is_built(dir: &Path, id: &str) -> bool {
        check_record(dir, id).is_ok()
    }
}

/// Corpus meshes must be closed (procedural ones are by construction): `build`
/// and `verify` apply the same rule.
pub(crate) fn check_closed(o: &ObjectPlan, mesh: &TriMesh) -> Result<(), String> {
    let r = mesh.report();
    if !r.watertight && !o.source.starts_with("procedural:") {
        return Err(format!(
            "the mesh is not watertight ({} boundary, {} non-manifold, {} inconsistently wound edges): a dataset object must be closed",
            r.boundary_edges, r.non_manifold_edges, r.inconsistent_edges
        ));
    }
    Ok(())
}

/// The record of an object: `sha256sum` lines for its scans file and its mesh,
/// so `sha256sum -c ID.sha256` in `objects/` checks it too.
fn record_text(dir: &Path, id: &str) -> Result<String, String> {
    let mut text = String::new();
    for p in [
        DatasetManifest::scans_path(dir, id),
        DatasetManifest::mesh_path(dir, id),
    ] {
        let bytes = std::fs::read(&p).map_err(|e| format!("{}: {e}", p.display()))?;
        let name = p
            .file_name()
            .map(|n| n.to_string_lossy())
            .unwrap_or_default();
        text += &format!("{}  {name}\n", sha256(&bytes));
    }
    Ok(text)
}

/// Checks an object's files against its record.
fn check_record(dir: &Path, id: &str) -> Result<(), String> {
    let rp = DatasetManifest::record_path(dir, id);
    let want =
        std::fs::read_to_string(&rp).map_err(|_| {
            if DatasetManifest::scans_path(dir, id).exists() {
                "no content record: built before datasets recorded them, or cut off before its record was written (running the same `dataset build` again checks the files and records them)".to_string()
            } else {
                "not built (no content record)".to_string()
            }
        })?;
    let have = record_text(dir, id)?;
    for (w, h) in want.lines().zip(have.lines()) {
        if w != h {
            let file = w.split_whitespace().nth(1).unwrap_or("a file");
            return Err(format!(
                "{file} does not match its recorded content hash (changed or truncated since it was built)"
            ));
        }
    }
    if want.lines().count() != have.lines().count() {
        return Err(format!("{}: malformed record", rp.display()));
    }
    Ok(())
}

/// Builds one object: the mesh and `views_per_object` valid views, written
/// atomically. With `physics` (the manifest's, built once for the sensor) the fields
/// are electrostatic, and the scans keep the prior's fields and the raw
/// capacitances beside them.
pub fn build_object(
    m: &DatasetManifest,
    dir: &Path,
    o: &ObjectPlan,
    sensor: &SensingManifold,
    physics: Option<&PhysicsModel>,
    learned: Option<&dyn FieldsFromPrior>,
) -> Result<(), DatasetError> {
    let err = |reason: String| DatasetError::Object {
        id: o.id.clone(),
        source_path: o.source.clone(),
        reason,
    };
    let mesh = m.object_mesh(o)?;
    let key = object_seed(m.seed, &o.id);
    let scene = Scene::new(mesh);
    let prior = GeometricPrior::new(m.prior);
    let scanner = Scanner::new(&prior, sensor, m.scan);
    let views = scanner
        .scan(&scene, m.seed, key, m.views_per_object)
        .map_err(|e| err(e.to_string()))?;
    let mut metadata = std::collections::BTreeMap::new();
    metadata.insert("object".to_string(), o.id.clone());
    metadata.insert("source".to_string(), o.source.clone());
    metadata.insert("split".to_string(), o.split.clone());
    metadata.insert(
        "prior".to_string(),
        serde_json::to_string(&m.prior).unwrap_or_default(),
    );
    metadata.insert(
        "scan".to_string(),
        serde_json::to_string(&m.scan).unwrap_or_default(),
    );
    metadata.insert("seed".to_string(), m.seed.to_string());
    let poses: Vec<_> = views.iter().map(|v| v.pose).collect();
    let prior_fields: Vec<Vec<f32>> = views.into_iter().map(|v| v.field).collect();
    let set = match (physics, learned, &m.learned) {
        (None, Some(model), Some(record)) => {
            let fields = model.fields(&prior_fields, key).map_err(err)?;
            metadata.insert(
                "learned_weights_sha256".to_string(),
                record.weights_sha256.clone(),
            );
            metadata.insert("learned_sampler".to_string(), record.sampler.clone());
            let name = &record.response_model;
            let mut set = ScanSet::from_views(sensor, name, poses, fields, metadata);
            set.prior_fields = Some(prior_fields);
            set
        }
        (None, _, _) => ScanSet::from_views(sensor, prior.name(), poses, prior_fields, metadata),
        (Some(model), _, _) => {
            let pf = model
                .fields(scene.mesh(), &poses, key, &|| {})
                .map_err(|e| err(e.to_string()))?;
            metadata.insert(
                "physics".to_string(),
                serde_json::to_string(&model.config).unwrap_or_default(),
            );
            metadata.insert("physics_solver".to_string(), SOLVER.to_string());
            metadata.insert(
                "physics_object_panels".to_string(),
                pf.object_panels.to_string(),
            );
            let name = model.config.response_name();
            let mut set = ScanSet::from_views(sensor, name, poses, pf.fields, metadata);
            set.raw = Some(pf.raw);
            set.prior_fields = Some(prior_fields);
            set
        }
    };
    std::fs::create_dir_all(dir.join("objects")).map_err(|source| DatasetError::Io {
        path: dir.join("objects"),
        source,
    })?;
    write_object_files(dir, o, scene.mesh(), &set)
}

/// An object's files, atomically: the mesh, the scans, then the record of both,
/// so an object is done when its record is there and matches the files.
pub(crate) fn write_object_files(
    dir: &Path,
    o: &ObjectPlan,
    mesh: &TriMesh,
    set: &ScanSet,
) -> Result<(), DatasetError> {
    let err = |reason: String| DatasetError::Object {
        id: o.id.clone(),
        source_path: o.source.clone(),
        reason,
    };
    write_mesh(DatasetManifest::mesh_path(dir, &o.id), mesh).map_err(|e| err(e.to_string()))?;
    set.write_safetensors(&DatasetManifest::scans_path(dir, &o.id))
        .map_err(|e| err(e.to_string()))?;
    let rp = DatasetManifest::record_path(dir, &o.id);
    let record = record_text(dir, &o.id).map_err(err)?;
    proximity3d_geometry::io::atomic_write(&rp, record.as_bytes())
        .map_err(|source| DatasetError::Io { path: rp, source })
}

/// An object built before datasets recorded content hashes: kept, and its
/// record written, when both files are there and read back whole.
fn adopt_unrecorded(dir: &Path, o: &ObjectPlan) -> bool {
    let (sp, mp) = (
        DatasetManifest::scans_path(dir, &o.id),
        DatasetManifest::mesh_path(dir, &o.id),
    );
    let rp = DatasetManifest::record_path(dir, &o.id);
    if rp.exists() || !sp.exists() || read_mesh(&mp).is_err() {
        return false;
    }
    match ScanSet::read(&sp) {
        Ok(s) if s.metadata.get("object") == Some(&o.id) => {}
        _ => return false,
    }
    match record_text(dir, &o.id) {
        Ok(text) => proximity3d_geometry::io::atomic_write(&rp, text.as_bytes()).is_ok(),
        Err(_) => false,
    }
}

/// [`build`]'s progress callback: (object, objects to build, `None` before it or
/// `Some` of its result after it).
pub type BuildTick<'a> = dyn Fn(&ObjectPlan, usize, Option<Result<(), &DatasetError>>) + 'a;

/// How a [`build`] went.
#[derive(Debug, Clone, Serialize)]
pub struct BuildReport {
    /// Objects in the plan.
    pub objects: usize,
    /// Objects in this shard.
    pub in_shard: usize,
    /// Objects built now.
    pub built: usize,
    /// Objects of this shard already built (their records match their files).
    pub skipped_existing: usize,
    /// Objects that failed, with the reason.
    pub failed: Vec<Problem>,
}

/// Plans the dataset of `spec` into `out` (or checks that the plan already
/// there is the same) and builds the objects of shard `shard` = (i, n) that are
/// not built yet: every n-th object from the i-th. An object whose files do not
/// match their record (a kill mid-write, a truncated copy) is built again.
/// `tick` is called before each object with its plan, the number of objects to
/// build and `None`, and after it with `Some` of its result.
pub fn build(
    spec: &BuildSpec,
    sensor: &SensingManifold,
    out: &Path,
    shard: (usize, usize),
    tick: &BuildTick<'_>,
) -> Result<BuildReport, DatasetError> {
    build_splits(spec, sensor, out, shard, None, tick)
}

/// [`build`], of only the objects in `splits` (all when `None`): the plan is the
/// whole dataset's, so the rest can be built into the same folder later, and
/// each object is the same as in a whole build. Evaluating a new sensor needs
/// only its test split.
pub fn build_splits(
    spec: &BuildSpec,
    sensor: &SensingManifold,
    out: &Path,
    shard: (usize, usize),
    splits: Option<&[String]>,
    tick: &BuildTick<'_>,
) -> Result<BuildReport, DatasetError> {
    let (i, n) = shard;
    if n == 0 || i >= n {
        return Err(DatasetError::Manifest {
            path: out.into(),
            reason: format!("shard {i}/{n}: need 0 ≤ i < n"),
        });
    }
    let plan = DatasetManifest::plan(spec, sensor)?;
    plan.open(out, sensor, "planned with other settings or sources; build")?;
    if let Some(k) = splits
        .into_iter()
        .flatten()
        .find(|k| !plan.objects.iter().any(|o| &o.split == *k))
    {
        return Err(DatasetError::Manifest {
            path: out.into(),
            reason: format!("the plan has no object in split '{k}'"),
        });
    }
    let mine: Vec<&ObjectPlan> = plan
        .objects
        .iter()
        .skip(i)
        .step_by(n)
        .filter(|o| splits.is_none_or(|s| s.contains(&o.split)))
        .collect();
    let todo: Vec<&ObjectPlan> = mine
        .iter()
        .copied()
        .filter(|o| !DatasetManifest::is_built(out, &o.id) && !adopt_unrecorded(out, o))
        .collect();
    let mut failed = Vec::new();
    // The sensor's electrodes are factored once for the whole build.
    let physics = match (&plan.physics, todo.is_empty()) {
        (Some(cfg), false) => {
            Some(
                PhysicsModel::new(sensor, *cfg).map_err(|e| DatasetError::Manifest {
                    path: out.into(),
                    reason: format!("physics: {e}"),
                })?,
            )
        }
        _ => None,
    };
    let learned = spec.learned.as_ref().map(|l| l.model.as_ref());
    if learned.is_some() && spec.physics.is_some() {
        return Err(DatasetError::Manifest {
            path: out.into(),
            reason: "fields come from physics or from a learned model, not both".into(),
        });
    }
    // Objects one after another, each object's views in parallel.
    for o in &todo {
        tick(o, todo.len(), None);
        let r = build_object(&plan, out, o, sensor, physics.as_ref(), learned);
        tick(o, todo.len(), Some(r.as_ref().map(|_| ())));
        if let Err(e) = r {
            failed.push(Problem {
                id: o.id.clone(),
                reason: e.to_string(),
            });
        }
    }
    Ok(BuildReport {
        objects: plan.objects.len(),
        in_shard: mine.len(),
        built: todo.len() - failed.len(),
        skipped_existing: mine.len() - todo.len(),
        failed,
    })
}

/// One problem `verify` found.
#[derive(Debug, Clone, Serialize)]
pub struct Problem {
    /// The object's id.
    pub id: String,
    /// What is wrong with it.
    pub reason: String,
}

/// Checks an object's files: present and matching their recorded content hashes,
/// readable, the scans this object's (their `object` metadata), the right
/// sensor, view count and shape, finite fields with every view in the band, a
/// closed mesh of the planned size.
pub fn verify_object(m: &DatasetManifest, dir: &Path, o: &ObjectPlan) -> Result<(), String> {
    let sp = DatasetManifest::scans_path(dir, &o.id);
    let mp = DatasetManifest::mesh_path(dir, &o.id);
    if !sp.exists() {
        return Err("not built (no scans file)".into());
    }
    check_record(dir, &o.id)?;
    let s = ScanSet::read(&sp).map_err(|e| e.to_string())?;
    if let Some(id) = s.metadata.get("object").filter(|id| **id != o.id) {
        return Err(format!("the scans file is object {id}'s, not this one's"));
    }
    if s.sensor_hash != m.sensor_hash || s.channels != m.channels {
        return Err(format!(
            "made with sensor {} ({} channels), not the dataset's",
            s.sensor_name, s.channels
        ));
    }
    if s.views() != m.views_per_object {
        return Err(format!(
            "{} views, expected {}",
            s.views(),
            m.views_per_object
        ));
    }
    if m.learned.is_some() && s.prior_fields.is_none() {
        return Err(
            "a learned model's scans must keep the prior's fields they were drawn from".into(),
        );
    }
    if m.physics.is_some() && (s.raw.is_none() || s.prior_fields.is_none()) {
        return Err(
            "a physics dataset's scans must keep the raw capacitances and the prior's fields"
                .into(),
        );
    }
    if m.imported.is_some() && s.prior_fields.is_none() {
        return Err("an imported capture's scans must keep the prior's fields at its poses".into());
    }
    // The band is the prior's: physics fields are checked by their prior fields.
    // Imported views are where the sensor was, not where the scanner chose.
    let [lo, hi] = m.scan.band;
    let band_views = if m.imported.is_some() { 0 } else { s.views() };
    for (i, f) in s
        .prior_fields
        .as_ref()
        .unwrap_or(&s.fields)
        .iter()
        .take(band_views)
        .enumerate()
    {
        let g = f.iter().cloned().fold(0.0f32, f32::max) as f64;
        if g < lo - 1e-6 || g > hi + 1e-6 {
            return Err(format!(
                "view {i}: largest response {g:.4} outside the band [{lo}, {hi}]"
            ));
        }
    }
    let mesh = read_mesh(&mp).map_err(|e| e.to_string())?;
    check_closed(o, &mesh)?;
    let ext = mesh.bbox().max_extent();
    if (ext - o.size).abs() > 1e-5 * o.size.max(1e-9) + 1e-6 {
        return Err(format!(
            "the mesh's longest side is {ext:.5} m, planned {:.5} m",
            o.size
        ));
    }
    Ok(())
}
