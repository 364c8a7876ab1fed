//! Scans files (docs/formats.md): a set of posed fields for one object.
//!
//! safetensors with `fields` [V, N] f32 and `poses` [V, 3, 4] f32 (rows of
//! [R̄ | b], metres), and string metadata (see `docs/formats.md`); or the same in
//! JSON, which may carry raw capacitances with a per-channel baseline instead.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use proximity3d_sensor::pose::PoseJson;
use proximity3d_sensor::reference::{ReferenceManifold, ReferenceSensorConfig};
use proximity3d_sensor::{FieldUnits, Pose, SensingManifold};
use safetensors::tensor::Dtype;

use crate::response::GeometricPriorConfig;
use serde::{Deserialize, Serialize};

/// The `format` every scans file records.
pub const FORMAT: &str = "proximity3d-scans";
/// The version of the scans format this build writes and reads.
pub const VERSION: u32 = 1;
/// The farthest a sensor may be posed from the object frame's origin (m): past
/// it a pose is a unit or file error, not a view of the object.
pub const MAX_POSE_DISTANCE: f64 = 10.0;

/// Posed proximity fields of one object, with what produced them.
#[derive(Debug, Clone, PartialEq)]
pub struct ScanSet {
    /// The sensor's name.
    pub sensor_name: String,
    /// The sensor's content hash.
    pub sensor_hash: String,
    /// Channels N per field.
    pub channels: usize,
    /// `geometric_prior`, or `measured` for hardware scans.
    pub response_model: String,
    /// The units of the fields: proximity in \[0, 1\] unless recorded otherwise.
    pub field_units: FieldUnits,
    /// poses\[i\]: view i's (R̄, b), sensor frame → object frame.
    pub poses: Vec<Pose>,
    /// fields\[i\]\[j\]: view i, channel j, in the sensor's channel order.
    pub fields: Vec<Vec<f32>>,
    /// Everything else worth recording (prior and scan configs, seed, source
    /// mesh, normalisation), as JSON strings; sorted, so files are the same
    /// byte for byte from run to run.
    pub metadata: BTreeMap<String, String>,
    /// The raw capacitances the fields were normalised from, when the scans have
    /// them (physics simulation, or hardware scans imported from `raw`).
    pub raw: Option<RawCapacitance>,
    /// The geometric prior's field g at the same poses, when the fields are another
    /// model's (physics): the condition a surrogate learns p(C | g) from.
    pub prior_fields: Option<Vec<Vec<f32>>>,
}

/// Raw capacitances: C̃ per view and channel, and the no-object baseline C₀ per
/// channel, in farads. The fields are |C̃ − C₀| / scale.
#[derive(Debug, Clone, PartialEq)]
pub struct RawCapacitance {
    /// C̃ \[V\]\[N\] (F).
    pub capacitance: Vec<Vec<f64>>,
    /// C₀ \[N\] (F).
    pub baseline: Vec<f64>,
}

/// A scans file that could not be read or written, or scans for another sensor.
#[derive(Debug, thiserror::Error)]
pub enum ScansError {
    /// The file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's reason.
        #[source]
        source: std::io::Error,
    },
    /// The file is not a scans file of this format, or a field is wrong.
    #[error("{path}: {reason}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// One view is wrong.
    #[error("{path}: view {view}: {reason}")]
    View {
        /// The file.
        path: PathBuf,
        /// The view's index.
        view: usize,
        /// What is wrong.
        reason: String,
    },
    /// The scans were made with another sensor.
    #[error("the scans were made with sensor '{found}' ({found_hash}, {found_channels} channels), but this needs '{want}' ({want_hash}, {want_channels} channels){}", renamed_hint(.renamed))]
    SensorMismatch {
        /// The scans' sensor.
        found: String,
        /// Its hash (short).
        found_hash: String,
        /// Its channels.
        found_channels: usize,
        /// The sensor asked for.
        want: String,
        /// Its hash (short).
        want_hash: String,
        /// Its channels.
        want_channels: usize,
        /// The preset the scans' sensor is, when it goes by another name now.
        renamed: Option<proximity3d_sensor::Preset>,
    },
}

/// The JSON form, for people and hardware.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScansJson {
    /// [`FORMAT`].
    pub format: String,
    /// [`VERSION`].
    pub version: u32,
    /// The sensor the fields were made with (may be left out with `readout`:
    /// the importing sensor is then recorded).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sensor: Option<SensorRef>,
    /// `geometric_prior`, or `measured` for hardware.
    pub response_model: String,
    /// `m`: poses are in metres.
    pub units: String,
    /// One pose per view, as in POSES.json.
    pub poses: Vec<PoseJson>,
    /// Normalised responses, \[V\]\[N\].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fields: Option<Vec<Vec<f32>>>,
    /// Or raw capacitances \[V\]\[N\] with the per-channel baseline C₀ \[N\]:
    /// C = |C̃ − C₀| / scale.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub raw: Option<Vec<Vec<f64>>>,
    /// C₀ \[N\], the per-channel baseline of `raw`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub baseline: Option<Vec<f64>>,
    /// The normalising scale: one number, one per channel, or (absent) the largest
    /// |C̃ − C₀| of the whole scan.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale: Option<serde_json::Value>,
    /// Or raw readouts in the reference code's grid, \[V\]\[rows · cols\]
    /// row-major, to be standardised by its sensor config on import
    /// (`proximity3d scans import FILE --sensor CONFIG.toml`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub readout: Option<Vec<Vec<f64>>>,
    /// The units of `fields` (absent: proximity fields in \[0, 1\]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub field_units: Option<FieldUnits>,
    /// The geometric prior's fields at the same poses, \[V\]\[N\], when `fields`
    /// are another model's (physics).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prior_fields: Option<Vec<Vec<f32>>>,
    /// Everything else worth recording, as strings.
    #[serde(default)]
    pub metadata: BTreeMap<String, String>,
}

/// The reference sensor a raw readout is imported with: its manifold file and
/// its config (which holds the normalisation).
#[derive(Debug, Clone, Copy)]
pub struct ReferenceSensor<'a> {
    /// The sensor, converted (its hash is recorded in the scans).
    pub sensor: &'a SensingManifold,
    /// The manifold file (its channel order).
    pub manifold: &'a ReferenceManifold,
    /// The config (the readout grid, the active channels, the normalisation).
    pub config: &'a ReferenceSensorConfig,
}

/// How a capture's values became fields ([`ScanSet::read_capture`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CaptureUnits {
    /// `raw` with `baseline`: |C̃ − C₀| / C₀, clipped at 1.
    Relative,
    /// `raw` with `baseline` and `scale`: |C̃ − C₀| / scale.
    Scale,
    /// `fields`, given normalised.
    Fields,
    /// `readout`, standardised by the reference's sensor config.
    Standardised,
}

impl CaptureUnits {
    /// The name `dataset.toml` records.
    pub fn name(self) -> &'static str {
        match self {
            CaptureUnits::Relative => "relative",
            CaptureUnits::Scale => "scale",
            CaptureUnits::Fields => "fields",
            CaptureUnits::Standardised => "standardised",
        }
    }
}

/// Which sensor a JSON scans file was made with.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorRef {
    /// Its name.
    pub name: String,
    /// Its content hash.
    pub hash: String,
    /// Its channels.
    pub channels: usize,
}

impl ScanSet {
    /// Views V.
    pub fn views(&self) -> usize {
        self.poses.len()
    }

    /// Refuses scans made with another sensor.
    pub fn check_sensor(&self, sensor: &SensingManifold) -> Result<(), ScansError> {
        let hash = sensor.content_hash();
        if self.channels != sensor.len() || self.sensor_hash != hash {
            return Err(ScansError::SensorMismatch {
                found: self.sensor_name.clone(),
                found_hash: short(&self.sensor_hash),
                found_channels: self.channels,
                want: sensor.name.clone(),
                want_hash: short(&hash),
                want_channels: sensor.len(),
                renamed: proximity3d_sensor::Preset::with_hash(&self.sensor_hash)
                    .filter(|p| p.name() != self.sensor_name),
            });
        }
        Ok(())
    }

    fn check(&self, path: &Path) -> Result<(), ScansError> {
        let fmt = |reason: String| ScansError::Format {
            path: path.into(),
            reason,
        };
        if self.poses.len() != self.fields.len() {
            return Err(fmt(format!(
                "{} poses but {} fields",
                self.poses.len(),
                self.fields.len()
            )));
        }
        if self.poses.is_empty() {
            return Err(fmt("no views".into()));
        }
        if let Some(r) = &self.raw {
            if r.capacitance.len() != self.fields.len()
                || r.baseline.len() != self.channels
                || r.capacitance.iter().any(|c| c.len() != self.channels)
            {
                return Err(fmt(format!(
                    "raw capacitances are not {} views × {} channels with a baseline per channel",
                    self.fields.len(),
                    self.channels
                )));
            }
            if r.capacitance
                .iter()
                .flatten()
                .chain(&r.baseline)
                .any(|c| !c.is_finite())
            {
                return Err(fmt("a raw capacitance is not finite".into()));
            }
        }
        self.field_units.validate(self.channels).map_err(fmt)?;
        let range = self.field_units.range();
        for (i, (p, f)) in self.poses.iter().zip(&self.fields).enumerate() {
            let view = |reason: String| ScansError::View {
                path: path.into(),
                view: i,
                reason,
            };
            p.validate(i).map_err(|e| view(e.to_string()))?;
            if f.len() != self.channels {
                return Err(view(format!(
                    "{} values for {} channels",
                    f.len(),
                    self.channels
                )));
            }
            if let Some(j) = f.iter().position(|v| !v.is_finite()) {
                return Err(view(format!("channel {j} is not finite")));
            }
            if let Some((lo, hi)) = range {
                if let Some(j) = f.iter().position(|v| !(lo..=hi).contains(v)) {
                    return Err(view(format!(
                        "channel {j} reads {}, outside the range [{lo}, {hi}] of {}",
                        f[j],
                        self.field_units.describe()
                    )));
                }
            }
            if p.translation.length() > MAX_POSE_DISTANCE {
                return Err(view(format!(
                    "the sensor is {:.3e} m from the object frame's origin, more than {MAX_POSE_DISTANCE} m (wrong units?)",
                    p.translation.length()
                )));
            }
        }
        Ok(())
    }

    /// What is legal but suspect in the fields: no view that senses anything,
    /// and views that read 1 on every channel (the sensor touching the object,
    /// or a saturated readout).
    pub fn field_warnings(&self) -> Vec<String> {
        let mut w = Vec::new();
        if self.fields.iter().flatten().all(|&v| v == 0.0) {
            w.push(format!(
                "all {} views read zero on every channel: nothing was sensed",
                self.views()
            ));
        }
        let saturated: Vec<usize> = (0..self.views())
            .filter(|&i| self.fields[i].iter().all(|&v| v >= 1.0))
            .collect();
        if !saturated.is_empty() {
            w.push(format!(
                "{} of {} views read 1 on every channel (contact or a saturated readout), e.g. view {}",
                saturated.len(),
                self.views(),
                saturated[0]
            ));
        }
        w
    }

    /// A scan set from its views, made with `sensor` by `response_model`, in
    /// proximity units (set `field_units` for others).
    pub fn from_views(
        sensor: &SensingManifold,
        response_model: &str,
        poses: Vec<Pose>,
        fields: Vec<Vec<f32>>,
        metadata: BTreeMap<String, String>,
    ) -> ScanSet {
        ScanSet {
            sensor_name: sensor.name.clone(),
            sensor_hash: sensor.content_hash(),
            channels: sensor.len(),
            response_model: response_model.into(),
            field_units: FieldUnits::Proximity,
            poses,
            fields,
            metadata,
            raw: None,
            prior_fields: None,
        }
    }

    /// The geometric prior's settings these scans were simulated with (from the
    /// `prior` metadata); `None` for scans that do not record them (measured
    /// ones), an error when the record is there but unreadable.
    pub fn prior_config(&self) -> Result<Option<GeometricPriorConfig>, String> {
        match self.metadata.get("prior") {
            None => Ok(None),
            Some(s) => serde_json::from_str(s)
                .map(Some)
                .map_err(|e| format!("metadata 'prior' is not a geometric prior's settings: {e}")),
        }
    }

    /// Writes the file, atomically: JSON by the `.json` extension, safetensors
    /// otherwise.
    pub fn write(&self, path: &Path) -> Result<(), ScansError> {
        if path.extension().and_then(|e| e.to_str()) == Some("json") {
            self.write_json(path)
        } else {
            self.write_safetensors(path)
        }
    }

    /// Writes the safetensors form, atomically.
    pub fn write_safetensors(&self, path: &Path) -> Result<(), ScansError> {
        let fmt = |reason: String| ScansError::Format {
            path: path.into(),
            reason,
        };
        self.check(path)?;
        let v = self.views();
        let fields: Vec<u8> = self
            .fields
            .iter()
            .flatten()
            .flat_map(|x| x.to_le_bytes())
            .collect();
        let poses: Vec<u8> = self
            .poses
            .iter()
            .flat_map(|p| p.to_rows())
            .flat_map(|x| (x as f32).to_le_bytes())
            .collect();
        let mut meta = self.metadata.clone();
        meta.insert("format".into(), FORMAT.into());
        meta.insert("version".into(), VERSION.to_string());
        meta.insert("sensor_name".into(), self.sensor_name.clone());
        meta.insert("sensor_hash".into(), self.sensor_hash.clone());
        meta.insert("channels".into(), self.channels.to_string());
        meta.insert("response_model".into(), self.response_model.clone());
        meta.insert("units".into(), "m".into());
        if self.field_units != FieldUnits::Proximity {
            meta.insert(
                "field_units".into(),
                serde_json::to_string(&self.field_units).map_err(|e| fmt(e.to_string()))?,
            );
        }
        let f32_bytes = |x: &mut dyn Iterator<Item = f64>| -> Vec<u8> {
            x.flat_map(|c| (c as f32).to_le_bytes()).collect()
        };
        let (capacitance, baseline) = match &self.raw {
            Some(r) => {
                meta.insert("capacitance_units".into(), "F".into());
                (
                    f32_bytes(&mut r.capacitance.iter().flatten().copied()),
                    f32_bytes(&mut r.baseline.iter().copied()),
                )
            }
            None => (Vec::new(), Vec::new()),
        };
        let mut tensors = vec![
            ("fields", vec![v, self.channels], &fields[..]),
            ("poses", vec![v, 3, 4], &poses[..]),
        ];
        if self.raw.is_some() {
            tensors.push(("capacitance", vec![v, self.channels], &capacitance[..]));
            tensors.push(("baseline", vec![self.channels], &baseline[..]));
        }
        let prior: Vec<u8> = self
            .prior_fields
            .iter()
            .flatten()
            .flatten()
            .flat_map(|x| x.to_le_bytes())
            .collect();
        if self.prior_fields.is_some() {
            tensors.push(("prior_fields", vec![v, self.channels], &prior[..]));
        }
        let bytes = encode_safetensors(&tensors, &meta).map_err(fmt)?;
        proximity3d_geometry::io::atomic_write(path, &bytes).map_err(|source| ScansError::Io {
            path: path.into(),
            source,
        })
    }

    /// Reads a scans file: safetensors, or JSON by the `.json` extension.
    pub fn read(path: &Path) -> Result<ScanSet, ScansError> {
        if path.extension().and_then(|e| e.to_str()) == Some("json") {
            return Self::read_json(path);
        }
        let bytes = std::fs::read(path).map_err(|source| ScansError::Io {
            path: path.into(),
            source,
        })?;
        Self::from_safetensors(path, &bytes)
    }

    /// Parses the safetensors form from `bytes`; `path` names it in errors.
    pub fn from_safetensors(path: &Path, bytes: &[u8]) -> Result<ScanSet, ScansError> {
        let fmt = |reason: String| ScansError::Format {
            path: path.into(),
            reason,
        };
        let st = safetensors::SafeTensors::deserialize(bytes)
            .map_err(|e| fmt(format!("not a safetensors file: {e}")))?;
        let (_, header) =
            safetensors::SafeTensors::read_metadata(bytes).map_err(|e| fmt(e.to_string()))?;
        let mut meta: BTreeMap<String, String> = header
            .metadata()
            .clone()
            .unwrap_or_default()
            .into_iter()
            .collect();
        match meta.get("format") {
            None => {
                return Err(fmt(
                    "not a proximity3d scans file (metadata 'format' is missing)".into(),
                ))
            }
            Some(f) if f != FORMAT => {
                return Err(fmt(format!(
                    "not a proximity3d scans file (metadata 'format' is '{f}', expected '{FORMAT}')"
                )))
            }
            Some(_) => {}
        }
        let version = meta
            .get("version")
            .ok_or_else(|| fmt("metadata 'version' is missing".into()))?;
        check_version(version.parse().ok(), version).map_err(fmt)?;
        let units = meta
            .get("units")
            .ok_or_else(|| fmt("metadata 'units' is missing".into()))?;
        check_units(units).map_err(fmt)?;
        let take = |m: &mut BTreeMap<String, String>, k: &str| {
            m.remove(k)
                .ok_or_else(|| fmt(format!("metadata '{k}' is missing")))
        };
        let sensor_name = take(&mut meta, "sensor_name")?;
        let sensor_hash = take(&mut meta, "sensor_hash")?;
        let channels: usize = take(&mut meta, "channels")?
            .parse()
            .map_err(|_| fmt("metadata 'channels' is not a number".into()))?;
        let response_model = take(&mut meta, "response_model")?;
        let field_units = match meta.remove("field_units") {
            None => FieldUnits::Proximity,
            Some(t) => serde_json::from_str(&t)
                .map_err(|e| fmt(format!("metadata 'field_units' is not readable: {e}")))?,
        };
        for k in ["format", "version", "units", "capacitance_units"] {
            meta.remove(k);
        }
        let read_f32 = |name: &str, shape: &[usize]| -> Result<Vec<f32>, ScansError> {
            let t = st
                .tensor(name)
                .map_err(|_| fmt(format!("tensor '{name}' is missing")))?;
            if t.dtype() != Dtype::F32 {
                return Err(fmt(format!(
                    "tensor '{name}' is {:?}, expected F32",
                    t.dtype()
                )));
            }
            if t.shape() != shape {
                return Err(fmt(format!(
                    "tensor '{name}' has shape {:?}, expected {shape:?}",
                    t.shape()
                )));
            }
            Ok(t.data()
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect())
        };
        let v = st
            .tensor("fields")
            .map_err(|_| fmt("tensor 'fields' is missing".into()))?
            .shape()
            .first()
            .copied()
            .unwrap_or(0);
        let fields = read_f32("fields", &[v, channels])?;
        let poses = read_f32("poses", &[v, 3, 4])?;
        let raw = match st.tensor("capacitance") {
            Err(_) => None,
            Ok(_) => {
                let c = read_f32("capacitance", &[v, channels])?;
                let b = read_f32("baseline", &[channels])?;
                Some(RawCapacitance {
                    capacitance: c
                        .chunks_exact(channels.max(1))
                        .map(|r| r.iter().map(|&x| x as f64).collect())
                        .collect(),
                    baseline: b.iter().map(|&x| x as f64).collect(),
                })
            }
        };
        let prior_fields = match st.tensor("prior_fields") {
            Err(_) => None,
            Ok(_) => Some(
                read_f32("prior_fields", &[v, channels])?
                    .chunks_exact(channels.max(1))
                    .map(|c| c.to_vec())
                    .collect(),
            ),
        };
        let s = ScanSet {
            sensor_name,
            sensor_hash,
            channels,
            response_model,
            field_units,
            poses: poses
                .chunks_exact(12)
                .map(|c| {
                    let mut m = [0.0f64; 12];
                    for (a, b) in m.iter_mut().zip(c) {
                        *a = *b as f64;
                    }
                    Pose::from_rows(&m)
                })
                .collect(),
            fields: fields
                .chunks_exact(channels.max(1))
                .map(|c| c.to_vec())
                .collect(),
            metadata: meta,
            raw,
            prior_fields,
        };
        s.check(path)?;
        Ok(s.orthonormalized())
    }

    /// f32 storage and printed files round a rotation by ~1e-7; Gram–Schmidt
    /// restores it.
    fn orthonormalized(mut self) -> ScanSet {
        self.poses = self.poses.iter().map(|p| p.orthonormalized()).collect();
        self
    }

    /// The JSON form (with normalised `fields`).
    pub fn to_json(&self) -> ScansJson {
        ScansJson {
            format: FORMAT.into(),
            version: VERSION,
            sensor: Some(SensorRef {
                name: self.sensor_name.clone(),
                hash: self.sensor_hash.clone(),
                channels: self.channels,
            }),
            response_model: self.response_model.clone(),
            units: "m".into(),
            poses: self.poses.iter().map(|p| p.to_json()).collect(),
            fields: Some(self.fields.clone()),
            raw: self.raw.as_ref().map(|r| r.capacitance.clone()),
            baseline: self.raw.as_ref().map(|r| r.baseline.clone()),
            scale: None,
            readout: None,
            prior_fields: self.prior_fields.clone(),
            field_units: (self.field_units != FieldUnits::Proximity)
                .then(|| self.field_units.clone()),
            metadata: self.metadata.clone(),
        }
    }

    /// Writes the JSON form, atomically.
    pub fn write_json(&self, path: &Path) -> Result<(), ScansError> {
        self.check(path)?;
        let text =
            serde_json::to_string_pretty(&self.to_json()).map_err(|e| ScansError::Format {
                path: path.into(),
                reason: e.to_string(),
            })?;
        proximity3d_geometry::io::atomic_write(path, text.as_bytes()).map_err(|source| {
            ScansError::Io {
                path: path.into(),
                source,
            }
        })
    }

    /// Reads the JSON form, normalising raw capacitances if it carries them.
    /// Raw readouts (`readout`) need their sensor's config: see [`ScanSet::import`].
    pub fn read_json(path: &Path) -> Result<ScanSet, ScansError> {
        Self::from_json(path, Self::parse_json(path)?, None)
    }

    /// Imports a JSON scans file with a reference sensor: raw readouts are
    /// standardised by its config and put in its channel order, and the
    /// field units are recorded; fields already normalised are taken as they
    /// are. The scans are recorded as made with `reference.sensor`.
    pub fn import(path: &Path, reference: ReferenceSensor) -> Result<ScanSet, ScansError> {
        let s = Self::from_json(path, Self::parse_json(path)?, Some(reference))?;
        s.check_sensor(reference.sensor)?;
        Ok(s)
    }

    /// Reads one hardware capture for `dataset import` (docs/formats.md,
    /// "Measured captures"): as [`ScanSet::read_json`], or [`ScanSet::import`]
    /// with a reference sensor, except that `raw` with its `baseline` and no
    /// `scale` becomes the relative change |C̃ − C₀| / C₀ per channel, clipped at
    /// 1: the physics model's units, so every object of a dataset is in the
    /// same units (a scan's largest change, `read_json`'s default scale, would
    /// differ from object to object).
    pub fn read_capture(
        path: &Path,
        reference: Option<ReferenceSensor>,
    ) -> Result<(ScanSet, CaptureUnits), ScansError> {
        let mut j = Self::parse_json(path)?;
        let units = match (&j.fields, &j.raw, &j.scale, &j.readout) {
            (Some(_), _, _, _) => CaptureUnits::Fields,
            (None, _, _, Some(_)) => CaptureUnits::Standardised,
            (None, _, Some(_), None) => CaptureUnits::Scale,
            (None, _, None, None) => CaptureUnits::Relative,
        };
        if let (CaptureUnits::Relative, Some(raw), Some(base)) = (units, &j.raw, &j.baseline) {
            let n = match (&j.sensor, reference) {
                (Some(s), _) => s.channels,
                (None, Some(r)) => r.sensor.len(),
                (None, None) => base.len(),
            };
            j.fields = Some(relative_change(raw, base, n, path)?);
        }
        let s = Self::from_json(path, j, reference)?;
        if let Some(r) = reference {
            s.check_sensor(r.sensor)?;
        }
        Ok((s, units))
    }

    fn parse_json(path: &Path) -> Result<ScansJson, ScansError> {
        let fmt = |reason: String| ScansError::Format {
            path: path.into(),
            reason,
        };
        let text = std::fs::read_to_string(path).map_err(|source| ScansError::Io {
            path: path.into(),
            source,
        })?;
        let j: ScansJson = serde_json::from_str(&text).map_err(|e| {
            let hint = if e.to_string().starts_with("number out of range") {
                " (a value too large for a 64-bit float: every value must be finite)"
            } else {
                ""
            };
            fmt(format!("{e}{hint}"))
        })?;
        if j.format != FORMAT {
            return Err(fmt(format!(
                "'format' is '{}', expected '{FORMAT}'",
                j.format
            )));
        }
        check_version(Some(j.version), &j.version.to_string()).map_err(fmt)?;
        check_units(&j.units).map_err(fmt)?;
        Ok(j)
    }

    fn from_json(
        path: &Path,
        j: ScansJson,
        reference: Option<ReferenceSensor>,
    ) -> Result<ScanSet, ScansError> {
        let fmt = |reason: String| ScansError::Format {
            path: path.into(),
            reason,
        };
        let view = |view: usize, reason: String| ScansError::View {
            path: path.into(),
            view,
            reason,
        };
        if j.readout.is_some() && reference.is_none() {
            return Err(fmt(READOUT_NEEDS_CONFIG.into()));
        }
        let sensor = match (&j.sensor, reference) {
            (Some(s), _) => s.clone(),
            (None, Some(r)) => SensorRef {
                name: r.sensor.name.clone(),
                hash: r.sensor.content_hash(),
                channels: r.sensor.len(),
            },
            (None, None) => return Err(fmt("'sensor' is missing".into())),
        };
        let n = sensor.channels;
        let recorded = j.field_units.is_some();
        let mut field_units = j.field_units.unwrap_or_default();
        let mut kept_raw = None;
        let fields = match (j.fields, j.raw, j.baseline, j.readout) {
            (Some(f), None, None, None) => f,
            // Fields with the raw capacitances they were normalised from (as this
            // writes physics scans): both kept.
            (Some(f), Some(raw), Some(base), None) => {
                kept_raw = Some(RawCapacitance {
                    capacitance: raw,
                    baseline: base,
                });
                f
            }
            (None, Some(raw), Some(base), None) => {
                if field_units != FieldUnits::Proximity {
                    return Err(fmt(
                        "'raw' with 'baseline' makes proximity fields; leave 'field_units' out"
                            .into(),
                    ));
                }
                let f = proximity_fields(&raw, &base, j.scale.as_ref(), n, path)?;
                kept_raw = Some(RawCapacitance {
                    capacitance: raw,
                    baseline: base,
                });
                f
            }
            (None, None, None, Some(readout)) => {
                let r = reference.ok_or_else(|| fmt(READOUT_NEEDS_CONFIG.into()))?;
                if recorded {
                    return Err(fmt(
                        "'readout' is standardised by the sensor config on import; leave 'field_units' out".into(),
                    ));
                }
                field_units = r.config.field_units(r.manifold);
                let mut fields = Vec::with_capacity(readout.len());
                for (i, raw) in readout.iter().enumerate() {
                    if let Some(k) = raw.iter().position(|x| !x.is_finite()) {
                        return Err(view(i, format!("readout channel {k} is not finite")));
                    }
                    let f = r
                        .config
                        .site_fields(r.manifold, raw)
                        .map_err(|e| view(i, e))?;
                    fields.push(f.into_iter().map(|x| x as f32).collect());
                }
                fields
            }
            (None, Some(_), None, None) => return Err(fmt(MISSING_BASELINE.into())),
            _ => {
                return Err(fmt(
                    "give one of 'fields', 'raw' with 'baseline', or 'readout'".into(),
                ))
            }
        };
        let s = ScanSet {
            sensor_name: sensor.name,
            sensor_hash: sensor.hash,
            channels: n,
            response_model: j.response_model,
            field_units,
            poses: j.poses.iter().map(Pose::from_json).collect(),
            fields,
            metadata: j.metadata,
            raw: kept_raw,
            prior_fields: j.prior_fields,
        };
        s.check(path)?;
        Ok(s.orthonormalized())
    }

    /// Refuses scans in other units than `want` (a model's), saying which.
    pub fn check_field_units(&self, want: &FieldUnits) -> Result<(), String> {
        if self.field_units.id() == want.id() {
            return Ok(());
        }
        Err(format!(
            "the scans' fields are in {}, but this needs {}",
            self.field_units.describe(),
            want.describe()
        ))
    }
}

const READOUT_NEEDS_CONFIG: &str = "'readout' holds raw readouts, which need their sensor's config: import the file with `proximity3d scans import FILE --sensor CONFIG.toml`";

const MISSING_BASELINE: &str = "'raw' needs 'baseline': C₀ per channel, a capture with no object near the sensor, which the fields are the change from";

/// The raw values' shape and finiteness against `n` channels.
fn check_raw(raw: &[Vec<f64>], base: &[f64], n: usize, path: &Path) -> Result<(), ScansError> {
    let fmt = |reason: String| ScansError::Format {
        path: path.into(),
        reason,
    };
    if base.len() != n {
        return Err(fmt(format!(
            "'baseline' has {} values for {n} channels",
            base.len()
        )));
    }
    if let Some(k) = base.iter().position(|c| !c.is_finite()) {
        return Err(fmt(format!("'baseline' channel {k} is not finite")));
    }
    for (i, r) in raw.iter().enumerate() {
        let view = |reason: String| ScansError::View {
            path: path.into(),
            view: i,
            reason,
        };
        if r.len() != n {
            return Err(view(format!("{} raw values for {n} channels", r.len())));
        }
        if let Some(k) = r.iter().position(|c| !c.is_finite()) {
            return Err(view(format!("raw channel {k} is not finite")));
        }
    }
    Ok(())
}

/// Fields |C̃ − C₀| / C₀, clipped at 1, from raw capacitances and their baseline.
fn relative_change(
    raw: &[Vec<f64>],
    base: &[f64],
    n: usize,
    path: &Path,
) -> Result<Vec<Vec<f32>>, ScansError> {
    check_raw(raw, base, n, path)?;
    if let Some(k) = base.iter().position(|c| *c == 0.0) {
        return Err(ScansError::Format {
            path: path.into(),
            reason: format!(
                "'baseline' channel {k} is 0: the relative change |C̃ − C₀| / C₀ needs a non-zero baseline (or give 'scale')"
            ),
        });
    }
    Ok(raw
        .iter()
        .map(|r| {
            r.iter()
                .zip(base)
                .map(|(c, c0)| ((c - c0).abs() / c0.abs()).min(1.0) as f32)
                .collect()
        })
        .collect())
}

/// Proximity fields |C̃ − C₀| / scale from raw capacitances and their baseline.
fn proximity_fields(
    raw: &[Vec<f64>],
    base: &[f64],
    scale: Option<&serde_json::Value>,
    n: usize,
    path: &Path,
) -> Result<Vec<Vec<f32>>, ScansError> {
    let fmt = |reason: String| ScansError::Format {
        path: path.into(),
        reason,
    };
    check_raw(raw, base, n, path)?;
    let diff: Vec<Vec<f64>> = raw
        .iter()
        .map(|r| r.iter().zip(base).map(|(c, c0)| (c - c0).abs()).collect())
        .collect();
    let scale: Vec<f64> = match scale {
        None => {
            let m = diff.iter().flatten().fold(0.0f64, |a, &b| a.max(b));
            vec![if m > 0.0 { m } else { 1.0 }; n]
        }
        Some(serde_json::Value::Number(x)) => vec![x.as_f64().unwrap_or(1.0); n],
        Some(serde_json::Value::Array(a)) if a.len() == n => {
            a.iter().map(|x| x.as_f64().unwrap_or(f64::NAN)).collect()
        }
        Some(_) => return Err(fmt(format!("'scale' must be a number or {n} numbers"))),
    };
    if let Some(k) = scale.iter().position(|s| !(s.is_finite() && *s > 0.0)) {
        return Err(fmt(format!("'scale' for channel {k} must be positive")));
    }
    Ok(diff
        .iter()
        .map(|d| d.iter().zip(&scale).map(|(x, s)| (x / s) as f32).collect())
        .collect())
}

/// Accepts the versions this build reads (`parsed` is `text` as a number).
fn check_version(parsed: Option<u32>, text: &str) -> Result<(), String> {
    match parsed {
        Some(VERSION) => Ok(()),
        Some(v) => Err(format!(
            "'version' is {v}; this build reads scans files of version {VERSION}"
        )),
        None => Err(format!("'version' is '{text}', not a version number")),
    }
}

fn check_units(units: &str) -> Result<(), String> {
    if units == "m" {
        Ok(())
    } else {
        Err(format!(
            "'units' is '{units}'; poses must be in metres ('m')"
        ))
    }
}

fn renamed_hint(p: &Option<proximity3d_sensor::Preset>) -> String {
    p.map_or(String::new(), |p| {
        format!(
            "; that sensor is the preset now called '{}' (--sensor {0})",
            p.name()
        )
    })
}

fn short(h: &str) -> String {
    h.chars().take(12).collect()
}

/// Encodes f32 tensors as safetensors with the header's keys in sorted order.
/// Written here because `safetensors::serialize` takes the metadata as a
/// `HashMap`, whose order changes from run to run, and datasets need
/// byte-identical files for the same seed. The result is checked by parsing it
/// back with the crate.
pub fn encode_safetensors(
    tensors: &[(&str, Vec<usize>, &[u8])],
    metadata: &std::collections::BTreeMap<String, String>,
) -> Result<Vec<u8>, String> {
    let mut header = serde_json::Map::new();
    header.insert(
        "__metadata__".into(),
        serde_json::to_value(metadata).map_err(|e| e.to_string())?,
    );
    let mut sorted: Vec<&(&str, Vec<usize>, &[u8])> = tensors.iter().collect();
    sorted.sort_by(|a, b| a.0.cmp(b.0));
    let mut offset = 0usize;
    for (name, shape, data) in &sorted {
        if shape.iter().product::<usize>() * 4 != data.len() {
            return Err(format!(
                "tensor '{name}': {} bytes for shape {shape:?}",
                data.len()
            ));
        }
        header.insert(
            name.to_string(),
            serde_json::json!({"dtype": "F32", "shape": shape, "data_offsets": [offset, offset + data.len()]}),
        );
        offset += data.len();
    }
    // serde_json's Map keeps keys sorted (no preserve_order feature).
    let mut h = serde_json::to_vec(&header).map_err(|e| e.to_string())?;
    while h.len() % 8 != 0 {
        h.push(b' ');
    }
    let mut out = Vec::with_capacity(8 + h.len() + offset);
    out.extend_from_slice(&(h.len() as u64).to_le_bytes());
    out.extend_from_slice(&h);
    for (_, _, data) in &sorted {
        out.extend_from_slice(data);
    }
    safetensors::SafeTensors::deserialize(&out)
        .map_err(|e| format!("encoded an invalid safetensors file: {e}"))?;
    Ok(out)
}
