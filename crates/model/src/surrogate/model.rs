//! A trained surrogate on disk (`model.toml`, `weights.safetensors`, and the
//! sensor it was trained for, `sensor.json`), and drawing fields with it.

use std::path::{Path, PathBuf};

use burn::prelude::*;
use proximity3d_sensor::SensingManifold;
use proximity3d_sim::response::GeometricPriorConfig;
use serde::{Deserialize, Serialize};

use super::net::{SurrogateNet, SurrogateNetConfig};
use super::sample::sample_standardised;
use super::schedule::Sampler;
use super::trainer::SurrogateScales;
use crate::prior::Provenance;
use crate::recon::model::SensorRecord;
use crate::recon::net::SensorInputs;

/// The `kind` of a surrogate's `model.toml`.
pub const KIND: &str = "surrogate";

/// `model.toml` of a surrogate.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct SurrogateModelFile {
    /// [`KIND`].
    pub kind: String,
    /// The format's version (1).
    pub version: u32,
    /// The network's sizes and switches.
    pub net: SurrogateNetConfig,
    /// The sensor it was trained for.
    pub sensor: SensorRecord,
    /// The geometric prior whose fields g it is conditioned on: g must be made
    /// with the same settings.
    pub prior: GeometricPriorConfig,
    /// The standardisations of C and g.
    pub scales: SurrogateScales,
    /// The response model of the fields it learned from (`physics`, or the
    /// measured / stand-in set it was fine-tuned on).
    pub trained_on: String,
    /// The weights' SHA-256 of the surrogate it was fine-tuned from.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub finetuned_from: Option<String>,
    /// The weights' SHA-256 of the surrogate it was distilled from
    /// (`train surrogate --distill-from`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub distilled_from: Option<String>,
    /// The sampler steps it is meant to be drawn with when none are asked for:
    /// 1 for a distilled student (files without it: 20).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sampler_steps: Option<usize>,
    /// SHA-256 of the weights file.
    pub weights_sha256: String,
    /// How it was trained.
    pub training: Provenance,
}

/// A surrogate that could not be loaded or applied.
#[derive(Debug, thiserror::Error)]
pub enum SurrogateError {
    /// A model file could not be read or written.
    #[error("{path}: {reason}")]
    File {
        /// The file or folder.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The input does not suit the model.
    #[error("{0}")]
    Mismatch(String),
}

fn ferr(path: &Path, e: impl std::fmt::Display) -> SurrogateError {
    SurrogateError::File {
        path: path.into(),
        reason: e.to_string(),
    }
}

/// A loaded surrogate.
pub struct Surrogate {
    /// Its `model.toml`.
    pub file: SurrogateModelFile,
    /// The network.
    pub net: SurrogateNet,
    /// The sensor it was trained for.
    pub sensor: SensingManifold,
    inputs: SensorInputs,
}

impl Surrogate {
    /// Refuses a sensor or geometric-prior settings it was not trained for: it
    /// draws the channels of the sensor named `sensor` (content hash
    /// `sensor_hash`), conditioned on g made with `prior`.
    pub fn check_for(
        &self,
        sensor: &str,
        sensor_hash: &str,
        prior: &GeometricPriorConfig,
    ) -> Result<(), SurrogateError> {
        if self.sensor.content_hash() != sensor_hash {
            return Err(SurrogateError::Mismatch(format!(
                "trained for sensor {}, not {sensor}",
                self.sensor.name
            )));
        }
        let want = &self.file.prior;
        if want != prior {
            return Err(SurrogateError::Mismatch(format!(
                "conditioned on prior fields with K = {}, d_max = {} m, direction seed {}; these are K = {}, d_max = {} m, direction seed {}",
                want.k, want.d_max, want.direction_seed, prior.k, prior.d_max, prior.direction_seed
            )));
        }
        Ok(())
    }

    /// Loads a surrogate's folder.
    pub fn load(dir: &Path) -> Result<Surrogate, SurrogateError> {
        let mt = dir.join("model.toml");
        let text = std::fs::read_to_string(&mt).map_err(|e| ferr(&mt, e))?;
        let mut value: toml::Table = toml::from_str(&text).map_err(|e| ferr(&mt, e))?;
        // Files written before v-prediction existed predict ε; burn's Config
        // does not fill a missing field from its default, so it is filled here.
        if let Some(toml::Value::Table(net)) = value.get_mut("net") {
            net.entry("v_prediction")
                .or_insert(toml::Value::Boolean(false));
        }
        let file: SurrogateModelFile = value.try_into().map_err(|e| ferr(&mt, e))?;
        if file.kind != KIND {
            return Err(ferr(
                &mt,
                format!("kind is '{}', not a surrogate", file.kind),
            ));
        }
        let n = file.sensor.channels;
        for (name, s) in [("field", &file.scales.field), ("prior", &file.scales.prior)] {
            if !s.is_valid(n) {
                return Err(ferr(
                    &mt,
                    format!(
                        "scales.{name} needs {n} finite means and a positive standard deviation"
                    ),
                ));
            }
        }
        let p = file.scales.field_power;
        if !(p > 0.0 && p <= 1.0) {
            return Err(ferr(
                &mt,
                format!("scales.field_power is {p}; it must be in (0, 1]"),
            ));
        }
        let range = &file.scales.field_range;
        if range.len() != n
            || range
                .iter()
                .any(|&[lo, hi]| !(0.0..=1.0).contains(&lo) || !(lo..=1.0).contains(&hi))
        {
            return Err(ferr(
                &mt,
                format!("scales.field_range needs {n} ranges [lo, hi] with 0 ≤ lo ≤ hi ≤ 1"),
            ));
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
        let w = dir.join("weights.safetensors");
        let net = crate::store::load_into(file.net.init(&device), &w).map_err(|e| ferr(&w, e))?;
        let inputs = SensorInputs::new(&sensor, file.net.position_scale, &device);
        Ok(Surrogate {
            file,
            net,
            sensor,
            inputs,
        })
    }

    /// Writes `model.toml`, `weights.safetensors` and `sensor.json` into `dir`
    /// (the weights' hash is filled in).
    pub fn save(
        net: &SurrogateNet,
        mut file: SurrogateModelFile,
        sensor: &SensingManifold,
        dir: &Path,
    ) -> Result<(), SurrogateError> {
        std::fs::create_dir_all(dir).map_err(|e| ferr(dir, e))?;
        let w = dir.join("weights.safetensors");
        crate::store::save(net, &w).map_err(|e| ferr(&w, e))?;
        file.weights_sha256 = crate::store::sha256_file(&w).map_err(|e| ferr(&w, e))?;
        sensor
            .write(&dir.join("sensor.json"))
            .map_err(|e| ferr(dir, e))?;
        let text = toml::to_string(&file).map_err(|e| ferr(dir, e))?;
        proximity3d_geometry::io::atomic_write(&dir.join("model.toml"), text.as_bytes())
            .map_err(|e| ferr(dir, e))
    }

    /// Fields C [V][N] (proximity units, in [0, 1]) drawn for the prior's fields
    /// `prior` [V][N]: the mean of `samples` draws of `sampler`, view i of draw s
    /// seeded by (seed + s, i).
    pub fn generate(
        &self,
        prior: &[Vec<f32>],
        sampler: &Sampler,
        samples: usize,
        seed: u64,
    ) -> Result<Vec<Vec<f32>>, SurrogateError> {
        let n = self.sensor.len();
        if let Some((i, g)) = prior.iter().enumerate().find(|(_, g)| g.len() != n) {
            return Err(SurrogateError::Mismatch(format!(
                "view {i} has {} prior values, the surrogate's sensor {} has {n} channels",
                g.len(),
                self.sensor.name
            )));
        }
        if let Some(i) = prior.iter().position(|g| g.iter().any(|x| !x.is_finite())) {
            return Err(SurrogateError::Mismatch(format!(
                "view {i}: a prior value is not finite"
            )));
        }
        let mut g: Vec<f32> = prior.iter().flatten().copied().collect();
        self.file.scales.prior.apply(&mut g);
        let k = samples.max(1);
        let (lo, hi) = self.file.scales.field_bounds();
        let mut mean = vec![0f32; g.len()];
        for s in 0..k {
            let mut x = sample_standardised(
                &self.net,
                &g,
                n,
                sampler,
                seed.wrapping_add(s as u64),
                0,
                Some((&lo, &hi)),
                &self.inputs,
            );
            self.file.scales.decode_fields(&mut x);
            for (m, v) in mean.iter_mut().zip(x) {
                *m += v / k as f32;
            }
        }
        Ok(mean.chunks(n).map(<[f32]>::to_vec).collect())
    }
}

/// A surrogate with its sampler, as the dataset builder's learned field model:
/// each object's draws are seeded by the object's seed.
pub struct SurrogateDraw {
    /// The model.
    pub surrogate: Surrogate,
    /// Its sampler.
    pub sampler: Sampler,
    /// Draws averaged per view.
    pub samples: usize,
}

impl SurrogateDraw {
    /// What a dataset records of it.
    pub fn record(&self) -> proximity3d_sim::dataset::LearnedRecord {
        proximity3d_sim::dataset::LearnedRecord {
            response_model: "surrogate".into(),
            weights_sha256: self.surrogate.file.weights_sha256.clone(),
            sampler: format!("{:?}, mean of {}", self.sampler, self.samples.max(1)),
        }
    }
}

impl proximity3d_sim::dataset::FieldsFromPrior for SurrogateDraw {
    fn fields(&self, prior: &[Vec<f32>], key: u64) -> Result<Vec<Vec<f32>>, String> {
        self.surrogate
            .generate(prior, &self.sampler, self.samples, key)
            .map_err(|e| e.to_string())
    }
}
