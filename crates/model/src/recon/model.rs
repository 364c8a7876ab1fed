//! A trained reconstructor on disk (`model.toml`, `weights.safetensors` and the
//! sensor it was trained for, `sensor.json`), and reconstruction: scans → ẑ →
//! the frozen prior's decoder → a mesh.

use std::path::{Path, PathBuf};

use burn::prelude::*;
use burn::tensor::activation::sigmoid;
use proximity3d_geometry::TriMesh;
use proximity3d_sensor::{FieldUnits, SensingManifold};
use proximity3d_sim::scan_set::ScanSet;
use serde::{Deserialize, Serialize};

use super::batch::{pose_input, FeatureScale, InputScale};
use super::evidence::{cell_evidence, CellEvidence};
use super::net::{ReconNet, ReconNetConfig, SensorInputs};
use super::refine::{refine, Measured, RefineConfig, RefineReport};
use super::trainer::TrainReconConfig;
use crate::grid::{CellState, LatentGrid};
use crate::prior::{Latent, Prior, Provenance};

/// The `kind` of a reconstructor's `model.toml`.
pub const KIND: &str = "reconstructor";

/// The sensor a model was trained for.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct SensorRecord {
    /// The sensor's name.
    pub name: String,
    /// Its content hash.
    pub hash: String,
    /// Its channels.
    pub channels: usize,
}

/// `model.toml` of a reconstructor.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ReconModelFile {
    /// [`KIND`].
    pub kind: String,
    /// The format's version (1).
    pub version: u32,
    /// The network's sizes and switches.
    #[serde(deserialize_with = "super::net::net_config_with_defaults")]
    pub net: ReconNetConfig,
    /// The latent grid it predicts on.
    pub grid: LatentGrid,
    /// The sensor it was trained for.
    pub sensor: SensorRecord,
    /// SHA-256 of the weights of the shape prior whose latent it predicts.
    pub prior_sha256: String,
    /// That prior's latent space ([`Prior::latent_space`]): any decoder fine-tune
    /// of it decodes this model's latents too. Absent in older files.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prior_latent_space: Option<String>,
    /// The network predicts (f − mean) / std per latent channel.
    pub feature_scale: FeatureScale,
    /// The fields' standardisation, when the network reads standardised
    /// fields (`net.standardise_inputs`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub input_scale: Option<InputScale>,
    /// SHA-256 of the weights file.
    pub weights_sha256: String,
    /// The range of view counts V it was trained on. Absent in older files.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trained_views: Option<[usize; 2]>,
    /// The units of the fields it reads (docs/sensing.md): proximity fields in
    /// \[0, 1\], the units of every simulated dataset. Absent in older files,
    /// which were trained on those.
    #[serde(default)]
    pub field_units: FieldUnits,
    /// How it was trained.
    pub training: Provenance,
    /// SHA-256 of the weights of the reconstructor its training started from
    /// (`train recon --init-from`); absent: trained from scratch.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub initialised_from: Option<String>,
    /// The calibration into g's units its training fields went through
    /// (`train recon --calibrate-on`); absent: the fields as stored.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub calibrated_on: Option<super::trainer::CalibrateOn>,
    /// The models whose weights were averaged into this one (`train
    /// average`); absent: trained. `training` then describes the first.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub averaged_from: Option<Vec<super::average::AveragedMember>>,
}

impl ReconModelFile {
    /// The record of a network trained with `cfg` on `sensor` against `prior`,
    /// its latent features scaled by `feature_scale` (the weights' hash is
    /// filled in when it is saved), reading fields standardised by
    /// `input_scale` when the config asks for it.
    pub fn new(
        cfg: &TrainReconConfig,
        sensor: &SensingManifold,
        prior: &Prior,
        feature_scale: FeatureScale,
        input_scale: Option<InputScale>,
        training: Provenance,
    ) -> Self {
        ReconModelFile {
            kind: KIND.into(),
            version: 1,
            net: cfg.net.clone(),
            grid: prior.file.grid,
            sensor: SensorRecord {
                name: sensor.name.clone(),
                hash: sensor.content_hash(),
                channels: sensor.len(),
            },
            prior_sha256: prior.file.weights_sha256.clone(),
            prior_latent_space: Some(prior.latent_space().to_string()),
            feature_scale,
            input_scale,
            weights_sha256: String::new(),
            trained_views: Some(cfg.train.pass_views()),
            // The trainer takes proximity fields only (`load_objects` checks).
            field_units: FieldUnits::Proximity,
            training,
            initialised_from: cfg.init_from.as_ref().map(|i| i.weights_sha256.clone()),
            calibrated_on: cfg.calibrate_on.clone(),
            averaged_from: None,
        }
    }

    /// Whether `prior` decodes this model's latents: the prior it was trained
    /// against, or any prior sharing its latent space (the one whose encoder
    /// made them, or a decoder fine-tune of it).
    pub fn accepts(&self, prior: &Prior) -> bool {
        let known = [prior.file.weights_sha256.as_str(), prior.latent_space()];
        known.contains(&self.prior_sha256.as_str())
            || self.prior_latent_space.as_deref() == Some(prior.latent_space())
    }
}

/// A reconstructor that could not be loaded or applied.
#[derive(Debug, thiserror::Error)]
pub enum ReconError {
    /// A model file could not be read or written.
    #[error("{path}: {reason}")]
    File {
        /// The file or folder.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The input does not suit the model (another sensor or prior, too many views).
    #[error("{0}")]
    Mismatch(String),
}

pub(super) fn ferr(path: &Path, e: impl std::fmt::Display) -> ReconError {
    ReconError::File {
        path: path.into(),
        reason: e.to_string(),
    }
}

/// The most views one reconstruction takes: the fusion transformer's attention
/// grows with the square of the view count (V = 10,000 took 3.2 GB).
pub const MAX_VIEWS: usize = 1024;

/// A loaded reconstructor.
pub struct Reconstructor {
    /// Its `model.toml`.
    pub file: ReconModelFile,
    /// The network.
    pub net: ReconNet,
    /// The sensor it was trained for.
    pub sensor: SensingManifold,
    inputs: SensorInputs,
    device: Device,
}

/// The per-cell prediction of one scan set.
pub struct Prediction {
    /// ŝ_ℓ per cell.
    pub occupancy: Vec<f32>,
    /// ẑ: the cells with ŝ > 0.5 and their features.
    pub latent: Latent,
    /// The features the network predicted for every cell, active or not
    /// ([cells × width], in the prior's units): what a grown cell starts from.
    pub pool: Vec<f32>,
}

impl Prediction {
    /// ẑ with the empty cells at its boundary (26-neighbourhood) whose ŝ
    /// exceeds `threshold` made active, with their predicted features.
    pub fn grown(&self, threshold: f64) -> Latent {
        let z = &self.latent;
        let (grid, w) = (z.grid, z.width);
        let active: Vec<bool> = z.state.iter().map(|s| *s == CellState::Active).collect();
        let near = grid.support(&active);
        let cells: Vec<usize> = (0..grid.cells())
            .filter(|&l| active[l] || (near[l] && f64::from(self.occupancy[l]) > threshold))
            .collect();
        if cells.len() == z.cells.len() || self.pool.len() != grid.cells() * w {
            return z.clone();
        }
        let features = cells
            .iter()
            .flat_map(|&l| self.pool[l * w..(l + 1) * w].iter().copied())
            .collect();
        Latent::from_cells(grid, cells, features, w)
    }
}

impl Reconstructor {
    /// Loads a reconstructor's folder (`model.toml`, `sensor.json`, `weights.safetensors`).
    pub fn load(dir: &Path) -> Result<Reconstructor, ReconError> {
        let mt = dir.join("model.toml");
        let text = std::fs::read_to_string(&mt).map_err(|e| ferr(&mt, e))?;
        let file: ReconModelFile = toml::from_str(&text).map_err(|e| ferr(&mt, e))?;
        if file.kind != KIND {
            return Err(ferr(
                &mt,
                format!("kind is '{}', not a reconstructor", file.kind),
            ));
        }
        let fs = &file.feature_scale;
        if fs.mean.len() != file.net.latent
            || fs.std.len() != file.net.latent
            || fs.std.iter().any(|s| !(s.is_finite() && *s > 0.0))
            || fs.mean.iter().any(|m| !m.is_finite())
        {
            return Err(ferr(
                &mt,
                format!(
                    "feature_scale needs {} finite means and positive standard deviations",
                    file.net.latent
                ),
            ));
        }
        match (&file.input_scale, file.net.standardise_inputs) {
            (None, true) => {
                return Err(ferr(
                    &mt,
                    "net.standardise_inputs is set but input_scale is missing",
                ))
            }
            (Some(s), _)
                if s.mean.len() != file.sensor.channels
                    || s.mean.iter().any(|m| !m.is_finite())
                    || !(s.std.is_finite() && s.std > 0.0) =>
            {
                return Err(ferr(
                    &mt,
                    format!(
                        "input_scale needs {} finite means and a positive standard deviation",
                        file.sensor.channels
                    ),
                ))
            }
            _ => {}
        }
        let sp = dir.join("sensor.json");
        let (sensor, _) = SensingManifold::read(&sp).map_err(|e| ferr(&sp, e))?;
        if sensor.content_hash() != file.sensor.hash {
            return Err(ferr(
                &sp,
                "the sensor file does not match the hash in model.toml",
            ));
        }
        let device = Device::flex();
        let net = crate::store::load_into(file.net.init(&device), &dir.join("weights.safetensors"))
            .map_err(|e| ferr(dir, e))?;
        let inputs = SensorInputs::new(&sensor, file.net.position_scale, &device);
        Ok(Reconstructor {
            file,
            net,
            sensor,
            inputs,
            device,
        })
    }

    /// Writes `model.toml`, `weights.safetensors` and `sensor.json` into `dir`.
    pub fn save(
        net: &ReconNet,
        mut file: ReconModelFile,
        sensor: &SensingManifold,
        dir: &Path,
    ) -> Result<(), ReconError> {
        std::fs::create_dir_all(dir).map_err(|e| ferr(dir, e))?;
        let w = dir.join("weights.safetensors");
        crate::store::save(net, &w).map_err(|e| ferr(&w, e))?;
        file.weights_sha256 = sha256_file(&w)?;
        sensor
            .write(&dir.join("sensor.json"))
            .map_err(|e| ferr(dir, e))?;
        let text = toml::to_string(&file).map_err(|e| ferr(dir, e))?;
        proximity3d_geometry::io::atomic_write(&dir.join("model.toml"), text.as_bytes())
            .map_err(|e| ferr(dir, e))
    }

    /// Refuses scans from another sensor or in other units, and a prior this model was not trained for
    /// (one with the same latent space, a decoder fine-tune, is accepted).
    pub fn check(&self, scans: &ScanSet, prior: &Prior) -> Result<(), ReconError> {
        scans
            .check_sensor(&self.sensor)
            .map_err(|e| ReconError::Mismatch(format!("the model's sensor: {e}")))?;
        scans
            .check_field_units(&self.file.field_units)
            .map_err(|e| ReconError::Mismatch(format!("the model's field units: {e}")))?;
        if !self.file.accepts(prior) {
            let short = |h: &str| h.chars().take(12).collect::<String>();
            let space = self
                .file
                .prior_latent_space
                .as_deref()
                .unwrap_or(&self.file.prior_sha256);
            return Err(ReconError::Mismatch(format!(
                "the model predicts latents of the prior with weights {}… (latent space {}…; any prior of that latent space would do), not of the prior with weights {}… (latent space {}…)",
                short(&self.file.prior_sha256),
                short(space),
                short(&prior.file.weights_sha256),
                short(prior.latent_space())
            )));
        }
        Ok(())
    }

    /// A warning when `views` lies outside the range of view counts the model
    /// was trained on, where its results are not known to hold.
    pub fn views_warning(&self, views: usize) -> Option<String> {
        let [lo, hi] = self.file.trained_views?;
        (views < lo || views > hi).then(|| {
            format!("the model was trained on {lo} to {hi} views; {views} is outside that range, and the result may be worse")
        })
    }

    /// ẑ from the given views of a scan set (already checked).
    pub fn predict(&self, scans: &ScanSet, views: &[usize]) -> Prediction {
        let (v, n) = (views.len(), scans.channels);
        let mut fields = Vec::with_capacity(v * n);
        let mut xi = Vec::with_capacity(v * 9);
        let mut poses = Vec::with_capacity(v);
        for &k in views {
            fields.extend_from_slice(&scans.fields[k]);
            xi.extend_from_slice(&pose_input(&scans.poses[k], self.file.net.position_scale));
            poses.push(scans.poses[k]);
        }
        let g = self.file.grid;
        let evidence = self.file.net.evidence.then(|| {
            let opts = self.file.net.evidence_options();
            let host = cell_evidence(&self.sensor, &g, &fields, &poses, 1, &opts);
            CellEvidence::new(&host, 1, g.cells(), &self.device)
        });
        if let Some(s) = self
            .file
            .input_scale
            .as_ref()
            .filter(|_| self.file.net.standardise_inputs)
        {
            s.apply(&mut fields);
        }
        let f = Tensor::<3>::from_data(TensorData::new(fields, [1, v, n]), &self.device);
        let x = Tensor::<3>::from_data(TensorData::new(xi, [1, v, 9]), &self.device);
        let terms = self.net.sensor_terms(&self.inputs);
        let out = self
            .net
            .forward(f, x, &self.inputs, &terms, evidence.as_ref());
        let host = |t: Tensor<3>| crate::host::host_f32(t.into_data());
        let occ = host(sigmoid(out.occupancy).unsqueeze_dim::<3>(2));
        let feats = host(out.features);
        let width = self.file.net.latent;
        let cells: Vec<usize> = (0..occ.len()).filter(|&l| occ[l] > 0.5).collect();
        let fs = &self.file.feature_scale;
        let pool: Vec<f32> = feats
            .chunks(width)
            .flat_map(|f| {
                f.iter()
                    .enumerate()
                    .map(|(c, x)| x * fs.std[c] + fs.mean[c])
            })
            .collect();
        let features = cells
            .iter()
            .flat_map(|&l| pool[l * width..(l + 1) * width].iter().copied())
            .collect();
        Prediction {
            occupancy: occ,
            latent: Latent::from_cells(g, cells, features, width),
            pool,
        }
    }

    /// The mesh from the given views, in the scans' object frame (metres).
    pub fn reconstruct(
        &self,
        scans: &ScanSet,
        views: &[usize],
        prior: &Prior,
        resolution: usize,
    ) -> Result<(TriMesh, Prediction), ReconError> {
        self.check(scans, prior)?;
        if views.len() > MAX_VIEWS {
            return Err(ReconError::Mismatch(format!(
                "{} views: a reconstruction takes at most {MAX_VIEWS} (memory grows with the square of the view count; pick a subset)",
                views.len()
            )));
        }
        if let Some(&k) = views.iter().find(|&&k| k >= scans.views()) {
            return Err(ReconError::Mismatch(format!(
                "view {k} is past the scans' {} views",
                scans.views()
            )));
        }
        if views
            .iter()
            .all(|&k| scans.fields[k].iter().all(|&g| g == 0.0))
        {
            return Err(ReconError::Mismatch(format!(
                "every reading of the {} views is zero: the sensor felt nothing within reach, so there is no shape to reconstruct",
                views.len()
            )));
        }
        let p = self.predict(scans, views);
        let mesh = if p.latent.cells.is_empty() {
            TriMesh::default()
        } else {
            prior.decode(&p.latent, resolution)
        };
        Ok((mesh, p))
    }

    /// [`Self::reconstruct`], then the latent refined against the measured
    /// fields (`recon::refine`; `cfg.steps` = 0 is the network alone). The ray
    /// reach is the scans' recorded d_max when they record one. `progress` is
    /// told each step and the misfit.
    pub fn reconstruct_refined(
        &self,
        scans: &ScanSet,
        views: &[usize],
        prior: &Prior,
        resolution: usize,
        cfg: &RefineConfig,
        progress: &mut dyn FnMut(usize, f64),
    ) -> Result<(TriMesh, Prediction, RefineReport), ReconError> {
        let (mesh, p) = self.reconstruct(scans, views, prior, resolution)?;
        if cfg.steps == 0 || p.latent.cells.is_empty() {
            return Ok((mesh, p, RefineReport::default()));
        }
        self.refine_prediction(scans, views, prior, &p, resolution, cfg, progress)
    }

    /// The refinement of a prediction `p` already made from these scans and
    /// views (so a caller that shows the network alone too runs it once).
    #[allow(clippy::too_many_arguments)]
    pub fn refine_prediction(
        &self,
        scans: &ScanSet,
        views: &[usize],
        prior: &Prior,
        p: &Prediction,
        resolution: usize,
        cfg: &RefineConfig,
        progress: &mut dyn FnMut(usize, f64),
    ) -> Result<(TriMesh, Prediction, RefineReport), ReconError> {
        let d_max = scans
            .prior_config()
            .map_err(ReconError::Mismatch)?
            .map_or(cfg.d_max, |c| c.d_max);
        let poses: Vec<_> = views.iter().map(|&k| scans.poses[k]).collect();
        let fields: Vec<_> = views.iter().map(|&k| scans.fields[k].clone()).collect();
        // The misfit in the network's input units.
        let scale = match (&self.file.input_scale, self.file.net.standardise_inputs) {
            (Some(s), true) => s.std as f64,
            _ => 1.0,
        };
        let measured = Measured {
            sensor: &self.sensor,
            poses: &poses,
            fields: &fields,
            scale,
        };
        let cfg = RefineConfig { d_max, ..*cfg };
        let start = if cfg.grows() {
            p.grown(cfg.grow)
        } else {
            p.latent.clone()
        };
        let (latent, mut report) = refine(
            prior,
            &start,
            &self.file.feature_scale.std,
            &measured,
            &cfg,
            progress,
        )
        .map_err(|e| ReconError::Mismatch(e.to_string()))?;
        report.cells[0] = p.latent.cells.len();
        let mesh = prior.decode(&latent, resolution);
        Ok((
            mesh,
            Prediction {
                latent,
                occupancy: p.occupancy.clone(),
                pool: p.pool.clone(),
            },
            report,
        ))
    }
}

/// The SHA-256 of a file, as hex.
pub fn sha256_file(path: &Path) -> Result<String, ReconError> {
    crate::store::sha256_file(path).map_err(|e| ferr(path, e))
}
