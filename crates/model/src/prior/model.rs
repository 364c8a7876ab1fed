//! A trained prior on disk (`model.toml` + `weights.safetensors`, docs/formats.md),
//! and what it does: encode a mesh to its latent, decode a latent to a mesh.

use std::path::{Path, PathBuf};

use burn::prelude::*;
use glam::DVec3;
use proximity3d_geometry::TriMesh;
use serde::{Deserialize, Serialize};

use super::batch::PriorBatch;
use super::infer::DecodedShape;
use super::net::{BatchTensors, PriorNetConfig, ShapePrior};
use crate::grid::{CellState, LatentGrid};
use crate::samples::{prior_samples, PriorSamples, SampleConfig};

/// The `kind` of a shape prior's `model.toml`.
pub const KIND: &str = "shape_prior";

/// `model.toml` of a prior.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct PriorModelFile {
    /// [`KIND`].
    pub kind: String,
    /// The format's version (1).
    pub version: u32,
    /// The network's sizes.
    pub net: PriorNetConfig,
    /// The latent grid over the workspace.
    pub grid: LatentGrid,
    /// The SDF samples it was trained on.
    pub samples: SampleConfig,
    /// Meshes are normalised to this longest side (m) before encoding.
    pub object_size: f64,
    /// SHA-256 of the weights file.
    pub weights_sha256: String,
    /// The `weights_sha256` of the prior whose encoder this one keeps, when it is
    /// a decoder fine-tune of it: its latents are that prior's, bit for bit, so a
    /// reconstructor trained against either works with both.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub latent_space: Option<String>,
    /// How it was trained.
    pub training: Provenance,
}

impl PriorModelFile {
    /// The record of a prior trained with `cfg` (the weights' hash is filled in
    /// when it is saved); `latent_space` as for [`PriorModelFile::latent_space`].
    pub fn new(
        cfg: &super::trainer::TrainPriorConfig,
        latent_space: Option<String>,
        training: Provenance,
    ) -> Self {
        PriorModelFile {
            kind: KIND.into(),
            version: 1,
            net: cfg.net.clone(),
            grid: cfg.grid,
            samples: cfg.samples,
            object_size: 0.10,
            weights_sha256: String::new(),
            latent_space,
            training,
        }
    }
}

/// How a model was made.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct Provenance {
    /// The command that trained it.
    pub command: String,
    /// The data it was trained on.
    pub data: Vec<String>,
    /// Training objects.
    pub train_objects: usize,
    /// Validation objects.
    pub val_objects: usize,
    /// Steps run.
    pub steps: usize,
    /// The run's seed.
    pub seed: u64,
    /// The mean training loss over the last steps.
    pub final_train_loss: f32,
    /// The last (or best) validation loss.
    pub final_val_loss: f32,
    /// Wall-clock seconds.
    pub seconds: f64,
    /// Where it ran (threads).
    pub machine: String,
}

/// A model that could not be loaded, saved or applied.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// A model file could not be read or written.
    #[error("{path}: {reason}")]
    File {
        /// The file or folder.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The input does not suit the model (a mesh without an inside, a latent of another grid, ...).
    #[error("{0}")]
    Input(String),
}

fn ferr(path: &Path, e: impl std::fmt::Display) -> ModelError {
    ModelError::File {
        path: path.into(),
        reason: e.to_string(),
    }
}

/// A structured latent: 32 features per active cell, and every cell's state.
#[derive(Debug, Clone, PartialEq)]
pub struct Latent {
    /// The grid the cells index.
    pub grid: LatentGrid,
    /// The active cells ℓ, in token order.
    pub cells: Vec<usize>,
    /// [cells.len() × width], row-major.
    pub features: Vec<f32>,
    /// Features per cell (32).
    pub width: usize,
    /// Every cell's state (active, outside, inside).
    pub state: Vec<CellState>,
}

/// A loaded prior, ready to encode and decode on the CPU.
pub struct Prior {
    /// Its `model.toml`.
    pub file: PriorModelFile,
    /// The network.
    pub model: ShapePrior,
    /// The device it runs on (the CPU).
    pub device: Device,
}

impl Prior {
    /// Loads a prior's folder (`model.toml` and `weights.safetensors`).
    pub fn load(dir: &Path) -> Result<Prior, ModelError> {
        let mt = dir.join("model.toml");
        let text = std::fs::read_to_string(&mt).map_err(|e| ferr(&mt, e))?;
        let file: PriorModelFile = toml::from_str(&text).map_err(|e| ferr(&mt, e))?;
        if file.kind != KIND {
            return Err(ferr(
                &mt,
                format!("kind is '{}', not a shape prior", file.kind),
            ));
        }
        let device = Device::flex();
        let model =
            crate::store::load_into(file.net.init(&device), &dir.join("weights.safetensors"))
                .map_err(|e| ferr(dir, e))?;
        Ok(Prior {
            file,
            model,
            device,
        })
    }

    /// The identity of this prior's latent space: the prior that trained its encoder.
    pub fn latent_space(&self) -> &str {
        self.file
            .latent_space
            .as_deref()
            .unwrap_or(&self.file.weights_sha256)
    }

    /// Writes `model.toml` and `weights.safetensors` into `dir`.
    pub fn save(
        model: &ShapePrior,
        mut file: PriorModelFile,
        dir: &Path,
    ) -> Result<(), ModelError> {
        std::fs::create_dir_all(dir).map_err(|e| ferr(dir, e))?;
        let w = dir.join("weights.safetensors");
        crate::store::save(model, &w).map_err(|e| ferr(&w, e))?;
        file.weights_sha256 = crate::store::sha256_file(&w).map_err(|e| ferr(&w, e))?;
        let text = toml::to_string(&file).map_err(|e| ferr(dir, e))?;
        proximity3d_geometry::io::atomic_write(&dir.join("model.toml"), text.as_bytes())
            .map_err(|e| ferr(dir, e))
    }

    /// The latent of a mesh already in the object frame (inside the workspace).
    pub fn encode(&self, mesh: &TriMesh) -> Result<Latent, ModelError> {
        let oriented = outward(mesh)?;
        self.encode_outward(oriented.as_ref().unwrap_or(mesh))
    }

    /// [`Prior::encode`] of a mesh known to face outward.
    pub(super) fn encode_outward(&self, mesh: &TriMesh) -> Result<Latent, ModelError> {
        let cfg = SampleConfig {
            near: 0,
            uniform: 0,
            ..self.file.samples
        };
        let s = prior_samples(mesh, &self.file.grid, &cfg, 0)
            .map_err(|e| ModelError::Input(e.to_string()))?;
        let b = PriorBatch::new(&self.file.grid, &[&with_dummy_query(s.clone())], 0.0, 1.0);
        let t = BatchTensors::new(&b, &self.device);
        let (mu, _) = self.model.encoder.forward(&t);
        let v: Vec<f32> = mu
            .into_data()
            .convert::<f32>()
            .try_into_vec::<f32>()
            .map_err(|e| ModelError::Input(format!("{e:?}")))?;
        let width = self.file.net.latent;
        let cells = b.active_cells[0].clone();
        Ok(Latent {
            grid: self.file.grid,
            features: v[..cells.len() * width].to_vec(),
            cells,
            width,
            state: s.state,
        })
    }

    /// The decoder's dense cell features for a latent, and its support.
    pub fn decoded<'a>(&'a self, z: &Latent) -> DecodedShape<'a> {
        let g = self.file.grid;
        // A batch carrying only the latent's layout (one placeholder point and query).
        let s = with_dummy_query(z.layout_samples(&g, Vec::new()));
        let active = s.active.clone();
        let b = PriorBatch::new(&g, &[&s], 0.0, 1.0);
        let t = BatchTensors::new(&b, &self.device);
        let a = b.tokens;
        let mut feats = vec![0.0f32; a * z.width];
        feats[..z.features.len()].copy_from_slice(&z.features);
        let zt = Tensor::<3>::from_data(TensorData::new(feats, [1, a, z.width]), &self.device);
        let dense = self.model.decoder.cell_features(zt, &t);
        DecodedShape::new(
            &self.model.decoder,
            dense,
            g,
            g.support(&active),
            self.device.clone(),
        )
    }

    /// The latent's mesh, extracted at `resolution` voxels per workspace side.
    pub fn decode(&self, z: &Latent, resolution: usize) -> TriMesh {
        self.decoded(z).mesh(resolution)
    }

    /// Encode (and refine, see [`Prior::refine`]) then decode a mesh in its own
    /// frame and units: normalised to the model's object size, round-tripped,
    /// and mapped back.
    pub fn roundtrip(
        &self,
        mesh: &TriMesh,
        resolution: usize,
        refine: &super::RefineOptions,
    ) -> Result<TriMesh, ModelError> {
        let mut m = mesh.clone();
        let t = m
            .normalize(self.file.object_size)
            .map_err(|e| ModelError::Input(e.to_string()))?;
        let z = self.encode_refined(&m, refine)?;
        let mut out = self.decode(&z, resolution);
        if out.faces.is_empty() {
            let r = mesh.report();
            return Err(ModelError::Input(format!(
                "the round-trip decoded no surface: the mesh encloses no volume to encode \
                 ({} boundary edges; the prior needs a closed surface)",
                r.boundary_edges
            )));
        }
        out.transform(&t.inverse());
        Ok(out)
    }
}

/// The mesh turned outward when it is wound inside out, so that its inside is
/// where the signed distance is negative; `None` when it already faces out.
/// Decided by the winding number beside the surface: a closed mesh wound
/// outward has +1 just behind its faces; one wound inside out has −1 just in
/// front of them (its normals point in); an open sheet has about ±½. A mesh without area, or one that
/// encloses no volume (an open sheet, a single triangle), has no inside to
/// encode: an error.
pub(super) fn outward(mesh: &TriMesh) -> Result<Option<TriMesh>, ModelError> {
    let area = mesh.area();
    if area.is_nan() || area <= 0.0 {
        return Err(ModelError::Input(
            "the mesh has no surface area (every face is degenerate)".into(),
        ));
    }
    const PROBES: usize = 256;
    let s = proximity3d_geometry::sample_surface(mesh, PROBES, 0x0E4C_105E);
    let depth = 1e-3 * mesh.bbox().max_extent();
    let bvh = proximity3d_geometry::MeshBvh::new(mesh.clone());
    // Behind each face (against its normal) and in front of it.
    let side = |sign: f64| -> Vec<f64> {
        s.points
            .iter()
            .zip(&s.normals)
            .map(|(p, n)| bvh.winding_number(*p + *n * (sign * depth)))
            .collect()
    };
    let most = |w: &[f64], f: &dyn Fn(f64) -> bool| {
        w.iter().filter(|&&x| f(x)).count() * 10 >= 6 * w.len()
    };
    if most(&side(-1.0), &|x| x > 0.5) {
        return Ok(None);
    }
    if most(&side(1.0), &|x| x < -0.5) {
        let mut m = mesh.clone();
        m.flip();
        return Ok(Some(m));
    }
    let r = mesh.report();
    Err(ModelError::Input(format!(
        "the mesh encloses no volume ({} boundary edges): the prior encodes closed surfaces",
        r.boundary_edges
    )))
}

fn with_dummy_query(mut s: PriorSamples) -> PriorSamples {
    if s.query_points.is_empty() {
        s.query_points.push(DVec3::ZERO);
        s.sdf.push(0.0);
    }
    s
}

impl Latent {
    /// The latent of active cells `cells` (in token order) with `features`
    /// ([cells × width]); every other cell's state by [`LatentGrid::classify`].
    pub fn from_cells(
        grid: LatentGrid,
        cells: Vec<usize>,
        features: Vec<f32>,
        width: usize,
    ) -> Latent {
        let mut active = vec![false; grid.cells()];
        for &c in &cells {
            active[c] = true;
        }
        Latent {
            state: grid.classify(&active),
            grid,
            cells,
            features,
            width,
        }
    }

    /// The latent of the tokens `keep` (indices into `cells`, ascending).
    pub fn subset(&self, keep: &[usize]) -> Latent {
        let w = self.width;
        Latent::from_cells(
            self.grid,
            keep.iter().map(|&t| self.cells[t]).collect(),
            keep.iter()
                .flat_map(|&t| self.features[t * w..(t + 1) * w].iter().copied())
                .collect(),
            w,
        )
    }

    /// Samples that carry only this latent's layout (its active cells and every
    /// cell's state) and the query points `queries`, with a placeholder surface
    /// point: what a decoder batch needs to decode the latent without a mesh.
    pub fn layout_samples(&self, grid: &LatentGrid, queries: Vec<DVec3>) -> PriorSamples {
        let mut active = vec![false; grid.cells()];
        for &c in &self.cells {
            active[c] = true;
        }
        PriorSamples {
            surface_points: vec![grid.centre(self.cells.first().copied().unwrap_or(0))],
            surface_normals: vec![DVec3::Z],
            sdf: vec![0.0; queries.len()],
            query_points: queries,
            active,
            state: self.state.clone(),
        }
    }

    /// Writes the latent as safetensors: `cells` \[A\], `features` [A, width],
    /// `state` \[cells\] (0 active, 1 outside, 2 inside), all F32.
    pub fn save(&self, path: &Path) -> Result<(), ModelError> {
        let cells: Vec<u8> = self
            .cells
            .iter()
            .flat_map(|&c| (c as f32).to_le_bytes())
            .collect();
        let feats: Vec<u8> = self.features.iter().flat_map(|x| x.to_le_bytes()).collect();
        let st: Vec<u8> = self
            .state
            .iter()
            .flat_map(|s| {
                (match s {
                    CellState::Active => 0.0f32,
                    CellState::Outside => 1.0,
                    CellState::Inside => 2.0,
                })
                .to_le_bytes()
            })
            .collect();
        let mut meta = std::collections::BTreeMap::new();
        meta.insert("format".to_string(), "proximity3d-latent".to_string());
        meta.insert(
            "grid".to_string(),
            serde_json::to_string(&self.grid).unwrap_or_default(),
        );
        let a = self.cells.len();
        let bytes = proximity3d_sim::scan_set::encode_safetensors(
            &[
                ("cells", vec![a], &cells),
                ("features", vec![a, self.width], &feats),
                ("state", vec![self.state.len()], &st),
            ],
            &meta,
        )
        .map_err(|e| ferr(path, e))?;
        proximity3d_geometry::io::atomic_write(path, &bytes).map_err(|e| ferr(path, e))
    }

    /// Reads a latent file written by [`Latent::save`].
    pub fn load(path: &Path) -> Result<Latent, ModelError> {
        let bytes = std::fs::read(path).map_err(|e| ferr(path, e))?;
        let st = safetensors::SafeTensors::deserialize(&bytes).map_err(|e| ferr(path, e))?;
        let (_, header) =
            safetensors::SafeTensors::read_metadata(&bytes).map_err(|e| ferr(path, e))?;
        let meta = header.metadata().clone().unwrap_or_default();
        if meta.get("format").map(String::as_str) != Some("proximity3d-latent") {
            return Err(ferr(path, "not a proximity3d latent file"));
        }
        let grid: LatentGrid =
            serde_json::from_str(meta.get("grid").map(String::as_str).unwrap_or(""))
                .map_err(|e| ferr(path, e))?;
        let get = |n: &str| -> Result<(Vec<f32>, Vec<usize>), ModelError> {
            let t = st
                .tensor(n)
                .map_err(|_| ferr(path, format!("tensor '{n}' is missing")))?;
            Ok((
                t.data()
                    .chunks_exact(4)
                    .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                    .collect(),
                t.shape().to_vec(),
            ))
        };
        let (cells, _) = get("cells")?;
        let (features, fshape) = get("features")?;
        let (state, _) = get("state")?;
        let width = fshape.get(1).copied().unwrap_or(0);
        let cells: Vec<usize> = cells.into_iter().map(|c| c as usize).collect();
        if cells.iter().any(|&c| c >= grid.cells())
            || state.len() != grid.cells()
            || features.len() != cells.len() * width
        {
            return Err(ferr(path, "inconsistent sizes"));
        }
        let state = state
            .into_iter()
            .map(|s| {
                if s == 0.0 {
                    CellState::Active
                } else if s == 1.0 {
                    CellState::Outside
                } else {
                    CellState::Inside
                }
            })
            .collect();
        Ok(Latent {
            grid,
            cells,
            features,
            width,
            state,
        })
    }
}
