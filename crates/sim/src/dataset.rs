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

use crate::response::{GeometricPrior, GeometricPriorConfig, ResponseModel, Scene};
use crate::scan_set::ScanSet;
use crate::scanner::{ScanConfig, Scanner};

pub const FORMAT: &str = "proximity3d-dataset";
pub const VERSION: u32 = 1;

/// Size and rotation augmentation (ARCHITECTURE.md §2).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Augment {
    /// Longest side, drawn uniformly from [size_min, size_max] metres.
    pub size_min: f64,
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
    pub format: String,
    pub version: u32,
    pub sensor: String,
    pub sensor_hash: String,
    pub channels: usize,
    pub response_model: String,
    pub seed: u64,
    pub views_per_object: usize,
    /// Marching-cubes resolution of the procedural shapes.
    pub procedural_resolution: usize,
    pub prior: GeometricPriorConfig,
    pub scan: ScanConfig,
    pub augment: Augment,
    /// The mesh folders and procedural counts the objects came from.
    pub sources: Vec<String>,
    pub objects: Vec<ObjectPlan>,
}

#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: {reason}")]
    Manifest { path: PathBuf, reason: String },
    #[error("object {id} ({source_path}): {reason}")]
    Object {
        id: String,
        source_path: String,
        reason: String,
    },
}

/// What a build is asked for.
#[derive(Debug, Clone)]
pub struct BuildSpec {
    /// Mesh folders with the split each goes to.
    pub mesh_dirs: Vec<(PathBuf, String)>,
    pub procedural: usize,
    /// Fractions of the procedural shapes for val and test (the rest is train).
    pub procedural_val: f64,
    pub procedural_test: f64,
    pub procedural_resolution: usize,
    pub seed: u64,
    pub views: usize,
    pub prior: GeometricPriorConfig,
    pub scan: ScanConfig,
    pub augment: Augment,
}

fn hex(d: &[u8]) -> String {
    d.iter().map(|b| format!("{b:02x}")).collect()
}

fn sha256(bytes: &[u8]) -> String {
    hex(&Sha256::digest(bytes))
}

fn object_seed(seed: u64, id: &str) -> u64 {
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

fn sanitize(s: &str) -> String {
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
            let s = spec.seed.wrapping_mul(1_000_003).wrapping_add(i as u64);
            let src = format!("procedural:{}:{s}", family.name());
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
            let spec_str = format!("{src}:{}", spec.procedural_resolution);
            objects.push((
                format!("proc_{i:05}_{}", family.name()),
                split.into(),
                src,
                sha256(spec_str.as_bytes()),
            ));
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
            response_model: "geometric_prior".into(),
            seed: spec.seed,
            views_per_object: spec.views,
            procedural_resolution: spec.procedural_resolution,
            prior: spec.prior,
            scan: spec.scan,
            augment: spec.augment,
            sources,
            objects: plans,
        })
    }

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

    pub fn write(&self, dir: &Path) -> Result<(), DatasetError> {
        let path = dir.join("dataset.toml");
        let text = toml::to_string(self).map_err(|e| DatasetError::Manifest {
            path: path.clone(),
            reason: e.to_string(),
        })?;
        proximity3d_geometry::io::atomic_write(&path, text.as_bytes())
            .map_err(|source| DatasetError::Io { path, source })
    }

    pub fn scans_path(dir: &Path, id: &str) -> PathBuf {
        dir.join("objects").join(format!("{id}.safetensors"))
    }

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
        Ok(m)
    }
}

/// Builds one object: the mesh and `views_per_object` valid views, written atomically.
pub fn build_object(
    m: &DatasetManifest,
    dir: &Path,
    o: &ObjectPlan,
    sensor: &SensingManifold,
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
    let mut metadata = std::collections::HashMap::new();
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
    let set = ScanSet {
        sensor_name: sensor.name.clone(),
        sensor_hash: sensor.content_hash(),
        channels: sensor.len(),
        response_model: prior.name().into(),
        poses: views.iter().map(|v| v.pose).collect(),
        fields: views.into_iter().map(|v| v.field).collect(),
        metadata,
    };
    std::fs::create_dir_all(dir.join("objects")).map_err(|source| DatasetError::Io {
        path: dir.join("objects"),
        source,
    })?;
    // The mesh first, the scans last: a scans file present means the object is done.
    write_mesh(DatasetManifest::mesh_path(dir, &o.id), scene.mesh())
        .map_err(|e| err(e.to_string()))?;
    set.write_safetensors(&DatasetManifest::scans_path(dir, &o.id))
        .map_err(|e| err(e.to_string()))?;
    Ok(())
}

/// One problem `verify` found.
#[derive(Debug, Clone, Serialize)]
pub struct Problem {
    pub id: String,
    pub reason: String,
}

/// Checks an object's files: present, readable, the right sensor, view count and
/// shape, finite fields with every view in the band, a closed mesh.
pub fn verify_object(m: &DatasetManifest, dir: &Path, o: &ObjectPlan) -> Result<(), String> {
    let sp = DatasetManifest::scans_path(dir, &o.id);
    let mp = DatasetManifest::mesh_path(dir, &o.id);
    if !sp.exists() {
        return Err("not built (no scans file)".into());
    }
    let s = ScanSet::read(&sp).map_err(|e| e.to_string())?;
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
    let [lo, hi] = m.scan.band;
    for (i, f) in s.fields.iter().enumerate() {
        let g = f.iter().cloned().fold(0.0f32, f32::max) as f64;
        if g < lo - 1e-6 || g > hi + 1e-6 {
            return Err(format!(
                "view {i}: largest response {g:.4} outside the band [{lo}, {hi}]"
            ));
        }
    }
    let mesh = read_mesh(&mp).map_err(|e| e.to_string())?;
    let r = mesh.report();
    if !r.watertight && !o.source.starts_with("procedural:") {
        // Corpus meshes are closed; a broken one is worth knowing about.
        return Err(format!(
            "the mesh is not watertight ({} boundary edges)",
            r.boundary_edges
        ));
    }
    let ext = mesh.bbox().max_extent();
    if (ext - o.size).abs() > 1e-5 * o.size.max(1e-9) + 1e-6 {
        return Err(format!(
            "the mesh's longest side is {ext:.5} m, planned {:.5} m",
            o.size
        ));
    }
    Ok(())
}
