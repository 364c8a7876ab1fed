//! The file formats of the paper's released reconstruction code: its manifold
//! JSON (`schema_version` 1: `name`, unitless `positions`, `frames`, adjacency
//! lists `neighbors`, `response_channel_indices`) and its sensor TOML (the
//! manifold file, the raw response grid, the active channels and the response
//! normalisation). Users bring those files; they are read, checked as the
//! reference's own loader checks them (with the element named), converted to a
//! [`SensingManifold`], and written back.
//!
//! Positions in these files carry no unit (the dome has radius 1); a radius R in
//! metres scales them (50 mm for the hemisphere, as the presets).

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use glam::{DMat3, DVec3};
use serde::{Deserialize, Serialize};

use crate::field_units::FieldUnits;
use crate::manifold::{mat_rows, rows_mat, write_text, ManifoldError, SensingManifold};

/// The only manifold schema version the reference defines.
pub const SCHEMA_VERSION: u32 = 1;

/// The radius (m) that scales the unitless positions by default: the presets'.
pub const DEFAULT_RADIUS: f64 = 0.05;

/// Tolerance of the frame checks, the reference loader's.
const FRAME_TOLERANCE: f64 = 1e-5;

/// A manifold file in the reference's schema.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReferenceManifold {
    /// Must be [`SCHEMA_VERSION`].
    pub schema_version: u32,
    /// The sensor's name.
    pub name: String,
    /// N unitless site positions.
    pub positions: Vec<[f64; 3]>,
    /// N frames, row by row; column 2 is the outward normal.
    pub frames: Vec<[[f64; 3]; 3]>,
    /// Each site's neighbours in the woven graph (symmetric, no self-loops).
    pub neighbors: Vec<Vec<usize>>,
    /// A permutation of 0..N: site j reads response channel
    /// `response_channel_indices[j]` of the active responses.
    pub response_channel_indices: Vec<usize>,
}

/// A sensor config in the reference's TOML: how raw responses become fields.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReferenceSensorConfig {
    /// The manifold file, relative to the config.
    pub manifold: String,
    /// The raw readout's grid: rows × columns.
    pub raw_response_shape: [usize; 2],
    /// The raw channels (row-major in that grid) that are live, in order.
    pub active_response_indices: Vec<usize>,
    /// raw · multiplier + bias, before the mean is taken off.
    pub response_multiplier: f64,
    /// (see `response_multiplier`)
    pub response_bias: f64,
    /// The mean per raw channel (or one for all).
    pub response_mean: OneOrMany,
    /// The standard deviation per raw channel (or one for all).
    pub response_std: OneOrMany,
}

/// One number for every channel, or one per channel.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum OneOrMany {
    /// The same value for every channel.
    One(f64),
    /// A value per channel.
    Many(Vec<f64>),
}

impl OneOrMany {
    fn values(&self) -> &[f64] {
        match self {
            OneOrMany::One(v) => std::slice::from_ref(v),
            OneOrMany::Many(v) => v,
        }
    }
}

fn invalid(origin: &str, element: impl Into<String>, reason: impl Into<String>) -> ManifoldError {
    ManifoldError::Invalid {
        origin: origin.to_string(),
        element: element.into(),
        reason: reason.into(),
    }
}

fn read_text(path: &Path) -> Result<String, ManifoldError> {
    std::fs::read_to_string(path).map_err(|source| ManifoldError::Io {
        path: path.into(),
        source,
    })
}

/// Whether a JSON file is in the reference's manifold schema (it has a
/// `schema_version`), rather than in proximity3d's own.
pub fn is_reference_manifold(text: &str) -> bool {
    serde_json::from_str::<serde_json::Value>(text).is_ok_and(|v| v.get("schema_version").is_some())
}

/// Whether a TOML file is a reference sensor config (it names a `manifold`).
pub fn is_reference_config(text: &str) -> bool {
    toml::from_str::<toml::Value>(text).is_ok_and(|v| v.get("manifold").is_some())
}

impl ReferenceManifold {
    /// Parses and checks a manifold file's text; `origin` names it in errors.
    pub fn parse(text: &str, origin: &Path) -> Result<Self, ManifoldError> {
        let parse = |reason: String| ManifoldError::Parse {
            path: origin.into(),
            reason,
        };
        let value: serde_json::Value =
            serde_json::from_str(text).map_err(|e| parse(e.to_string()))?;
        let m: ReferenceManifold =
            serde_path_to_error::deserialize(value).map_err(|e| parse(e.to_string()))?;
        m.validate(&origin.display().to_string())?;
        Ok(m)
    }

    /// Reads and checks a manifold file.
    pub fn read(path: &Path) -> Result<Self, ManifoldError> {
        Self::parse(&read_text(path)?, path)
    }

    /// Writes the file (pretty JSON), atomically.
    pub fn write(&self, path: &Path) -> Result<(), ManifoldError> {
        write_text(path, serde_json::to_string_pretty(self))
    }

    /// The reference loader's checks: the schema version, a name, at least two
    /// sites, N frames, finite values, unique positions, orthonormal
    /// right-handed frames, a permutation of channel indices, and a symmetric,
    /// connected adjacency without self-loops or empty rows.
    pub fn validate(&self, origin: &str) -> Result<(), ManifoldError> {
        let bad = |element: String, reason: String| Err(invalid(origin, element, reason));
        if self.schema_version != SCHEMA_VERSION {
            return bad(
                "schema_version".into(),
                format!(
                    "{}: this build reads version {SCHEMA_VERSION}",
                    self.schema_version
                ),
            );
        }
        if self.name.is_empty() {
            return bad("name".into(), "the name is empty".into());
        }
        let n = self.positions.len();
        if n < 2 {
            return bad(
                "positions".into(),
                format!("{n} sites; a manifold needs at least two"),
            );
        }
        for (what, len) in [
            ("frames", self.frames.len()),
            ("neighbors", self.neighbors.len()),
            (
                "response_channel_indices",
                self.response_channel_indices.len(),
            ),
        ] {
            if len != n {
                return bad(what.into(), format!("{len} entries for {n} sites"));
            }
        }
        let mut seen = std::collections::HashMap::new();
        for (j, p) in self.positions.iter().enumerate() {
            if p.iter().any(|c| !c.is_finite()) {
                return bad(format!("positions[{j}]"), "not finite".into());
            }
            if let Some(i) = seen.insert(p.map(f64::to_bits), j) {
                return bad(
                    format!("positions[{j}]"),
                    format!("duplicates positions[{i}]"),
                );
            }
        }
        for (j, f) in self.frames.iter().enumerate() {
            let r = rows_mat(f);
            if !r.is_finite() {
                return bad(format!("frames[{j}]"), "not finite".into());
            }
            let gram = r.transpose() * r;
            let off = (gram - DMat3::IDENTITY)
                .to_cols_array()
                .iter()
                .fold(0.0f64, |a, b| a.max(b.abs()));
            if off > FRAME_TOLERANCE {
                return bad(
                    format!("frames[{j}]"),
                    format!("not orthonormal (|RᵀR − I| = {off:.2e})"),
                );
            }
            if (r.determinant() - 1.0).abs() > FRAME_TOLERANCE {
                return bad(
                    format!("frames[{j}]"),
                    "left-handed (determinant −1)".into(),
                );
            }
        }
        let idx: BTreeSet<usize> = self.response_channel_indices.iter().copied().collect();
        if idx.len() != n || idx.iter().next_back() != Some(&(n - 1)) {
            return bad(
                "response_channel_indices".into(),
                format!("not a permutation of 0..{n}"),
            );
        }
        for (j, row) in self.neighbors.iter().enumerate() {
            let at = format!("neighbors[{j}]");
            if row.is_empty() {
                return bad(at, "no neighbours".into());
            }
            let set: BTreeSet<usize> = row.iter().copied().collect();
            if set.len() != row.len() {
                return bad(at, "a neighbour listed twice".into());
            }
            if set.contains(&j) {
                return bad(at, "a self-loop".into());
            }
            if let Some(&k) = set.iter().find(|&&k| k >= n) {
                return bad(at, format!("site {k} out of range ({n} sites)"));
            }
        }
        for (j, row) in self.neighbors.iter().enumerate() {
            if let Some(&k) = row.iter().find(|&&k| !self.neighbors[k].contains(&j)) {
                return bad(
                    format!("neighbors[{j}]"),
                    format!("{j} → {k} has no reverse edge (the graph must be symmetric)"),
                );
            }
        }
        let mut reached = vec![false; n];
        let mut stack = vec![0];
        reached[0] = true;
        while let Some(j) = stack.pop() {
            for &k in &self.neighbors[j] {
                if !reached[k] {
                    reached[k] = true;
                    stack.push(k);
                }
            }
        }
        if let Some(j) = reached.iter().position(|r| !r) {
            return bad(
                "neighbors".into(),
                format!("the graph is not connected (site {j} is not reached from site 0)"),
            );
        }
        Ok(())
    }

    /// The manifold, with the positions scaled by `radius` metres and the frames
    /// re-orthonormalised (the files store them to about 10⁻⁶). It has no body
    /// mesh: the files carry none.
    pub fn to_manifold(&self, radius: f64) -> Result<SensingManifold, ManifoldError> {
        let origin = self.name.clone();
        if !(radius.is_finite() && radius > 0.0) {
            return Err(invalid(
                &origin,
                "radius",
                format!("{radius} m is not a positive length"),
            ));
        }
        let mut edges: Vec<[u32; 2]> = Vec::new();
        for (j, row) in self.neighbors.iter().enumerate() {
            for &k in row {
                if j < k {
                    edges.push([j as u32, k as u32]);
                }
            }
        }
        let m = SensingManifold {
            name: self.name.clone(),
            sites: self
                .positions
                .iter()
                .map(|p| DVec3::from(*p) * radius)
                .collect(),
            frames: self
                .frames
                .iter()
                .map(|f| orthonormalized(rows_mat(f)))
                .collect(),
            edges,
            grid: None,
            surface: None,
            electrodes: None,
        };
        m.validate(&origin)?;
        Ok(m)
    }

    /// The reference file of a manifold: positions divided by `radius`, frames
    /// row by row, adjacency lists from the edges, and the given channel order
    /// (the site order when `None`).
    pub fn from_manifold(
        m: &SensingManifold,
        radius: f64,
        response_channel_indices: Option<Vec<usize>>,
    ) -> Self {
        let n = m.len();
        let mut neighbors = vec![Vec::new(); n];
        for &[a, b] in &m.edges {
            neighbors[a as usize].push(b as usize);
            neighbors[b as usize].push(a as usize);
        }
        for row in &mut neighbors {
            row.sort_unstable();
        }
        ReferenceManifold {
            schema_version: SCHEMA_VERSION,
            name: m.name.clone(),
            positions: m.sites.iter().map(|x| (*x / radius).to_array()).collect(),
            frames: m.frames.iter().map(mat_rows).collect(),
            neighbors,
            response_channel_indices: response_channel_indices.unwrap_or_else(|| (0..n).collect()),
        }
    }
}

/// The nearest rotation to a nearly orthonormal frame, keeping its normal
/// (column 2) and the direction of column 0 (Gram–Schmidt from the normal).
fn orthonormalized(r: DMat3) -> DMat3 {
    let n = r.z_axis.normalize();
    let t1 = (r.x_axis - n * r.x_axis.dot(n)).normalize();
    DMat3::from_cols(t1, n.cross(t1), n)
}

impl ReferenceSensorConfig {
    /// Parses and checks a sensor config's text; `origin` names it in errors.
    pub fn parse(text: &str, origin: &Path) -> Result<Self, ManifoldError> {
        let parse = |reason: String| ManifoldError::Parse {
            path: origin.into(),
            reason,
        };
        let value: toml::Value = toml::from_str(text).map_err(|e| parse(e.to_string()))?;
        let c: ReferenceSensorConfig =
            serde_path_to_error::deserialize(value).map_err(|e| parse(e.to_string()))?;
        c.validate(&origin.display().to_string(), None)?;
        Ok(c)
    }

    /// Reads and checks a sensor config.
    pub fn read(path: &Path) -> Result<Self, ManifoldError> {
        Self::parse(&read_text(path)?, path)
    }

    /// Writes the config (TOML), atomically.
    pub fn write(&self, path: &Path) -> Result<(), ManifoldError> {
        write_text(path, toml::to_string(self))
    }

    /// The manifold file it names, resolved against the config's folder.
    pub fn manifold_path(&self, config: &Path) -> PathBuf {
        config
            .parent()
            .map_or_else(|| PathBuf::from(&self.manifold), |d| d.join(&self.manifold))
    }

    /// Checks the config, and that it has as many active channels as the
    /// manifold (`channels`) has sites when that is given: a positive raw grid,
    /// unique active indices inside it, finite numbers, a mean and a positive
    /// standard deviation that are one value or one per raw channel.
    pub fn validate(&self, origin: &str, channels: Option<usize>) -> Result<(), ManifoldError> {
        let bad = |element: &str, reason: String| Err(invalid(origin, element, reason));
        let [rows, cols] = self.raw_response_shape;
        if rows == 0 || cols == 0 {
            return bad(
                "raw_response_shape",
                format!("[{rows}, {cols}] has no channels"),
            );
        }
        let raw = rows * cols;
        let a = &self.active_response_indices;
        if a.is_empty() {
            return bad("active_response_indices", "no active channel".into());
        }
        if let Some(k) = a.iter().position(|&i| i >= raw) {
            return bad(
                &format!("active_response_indices[{k}]"),
                format!("{} is outside the {rows} × {cols} raw grid", a[k]),
            );
        }
        if a.iter().collect::<BTreeSet<_>>().len() != a.len() {
            return bad("active_response_indices", "an index listed twice".into());
        }
        if let Some(n) = channels {
            if a.len() != n {
                return bad(
                    "active_response_indices",
                    format!("{} active channels for a manifold of {n} sites", a.len()),
                );
            }
        }
        for (what, v) in [
            ("response_multiplier", self.response_multiplier),
            ("response_bias", self.response_bias),
        ] {
            if !v.is_finite() {
                return bad(what, format!("{v} is not finite"));
            }
        }
        for (what, v, positive) in [
            ("response_mean", &self.response_mean, false),
            ("response_std", &self.response_std, true),
        ] {
            let vals = v.values();
            if vals.len() != 1 && vals.len() != raw {
                return bad(
                    what,
                    format!(
                        "{} values: give one, or one per raw channel ({raw})",
                        vals.len()
                    ),
                );
            }
            if let Some(k) = vals
                .iter()
                .position(|x| !x.is_finite() || (positive && *x <= 0.0))
            {
                return bad(
                    &format!("{what}[{k}]"),
                    format!(
                        "{} must be {}",
                        vals[k],
                        if positive { "positive" } else { "finite" }
                    ),
                );
            }
        }
        Ok(())
    }

    /// The normalised fields of one raw readout (`raw`: the rows × cols grid,
    /// row-major): (raw · multiplier + bias − mean) / std over the raw channels,
    /// then the active channels in order.
    pub fn normalize(&self, raw: &[f64]) -> Result<Vec<f64>, String> {
        let n = self.raw_response_shape[0] * self.raw_response_shape[1];
        if raw.len() != n {
            return Err(format!(
                "{} raw values for a {n}-channel readout",
                raw.len()
            ));
        }
        let pick = |v: &OneOrMany, i: usize| {
            let vals = v.values();
            if vals.len() == 1 {
                vals[0]
            } else {
                vals[i]
            }
        };
        Ok(self
            .active_response_indices
            .iter()
            .map(|&i| {
                (raw[i] * self.response_multiplier + self.response_bias
                    - pick(&self.response_mean, i))
                    / pick(&self.response_std, i)
            })
            .collect())
    }
}

impl ReferenceSensorConfig {
    /// The raw channel (row-major in the readout grid) that each site of
    /// `manifold` reads: site j reads active response `response_channel_indices[j]`,
    /// which is raw channel `active_response_indices` of that.
    pub fn site_channels(&self, manifold: &ReferenceManifold) -> Vec<usize> {
        manifold
            .response_channel_indices
            .iter()
            .map(|&k| self.active_response_indices[k])
            .collect()
    }

    /// The field units this config's normalisation makes, per site of
    /// `manifold` (the config checked against it).
    pub fn field_units(&self, manifold: &ReferenceManifold) -> FieldUnits {
        let pick = |v: &OneOrMany, i: usize| {
            let vals = v.values();
            vals[if vals.len() == 1 { 0 } else { i }]
        };
        let ch = self.site_channels(manifold);
        FieldUnits::Standardised {
            multiplier: self.response_multiplier,
            bias: self.response_bias,
            mean: ch.iter().map(|&c| pick(&self.response_mean, c)).collect(),
            std: ch.iter().map(|&c| pick(&self.response_std, c)).collect(),
        }
    }

    /// One raw readout (the rows × cols grid, row-major) as the fields of
    /// `manifold`'s sites, in site order: normalised, the active channels
    /// taken, and those put in the order `response_channel_indices` gives.
    pub fn site_fields(
        &self,
        manifold: &ReferenceManifold,
        raw: &[f64],
    ) -> Result<Vec<f64>, String> {
        let active = self.normalize(raw)?;
        Ok(manifold
            .response_channel_indices
            .iter()
            .map(|&k| active[k])
            .collect())
    }
}

/// Loads a sensor given in the reference's formats: a manifold JSON, or a
/// sensor TOML that names one (its config is then checked against the
/// manifold). The positions are scaled by `radius` metres.
pub fn load(
    path: &Path,
    radius: f64,
) -> Result<
    (
        SensingManifold,
        ReferenceManifold,
        Option<ReferenceSensorConfig>,
    ),
    ManifoldError,
> {
    let text = read_text(path)?;
    let (manifold, config) = if path.extension().and_then(|e| e.to_str()) == Some("toml") {
        let config = ReferenceSensorConfig::parse(&text, path)?;
        let mp = config.manifold_path(path);
        (ReferenceManifold::read(&mp)?, Some(config))
    } else {
        (ReferenceManifold::parse(&text, path)?, None)
    };
    if let Some(c) = &config {
        c.validate(&path.display().to_string(), Some(manifold.positions.len()))?;
    }
    let m = manifold.to_manifold(radius)?;
    Ok((m, manifold, config))
}
