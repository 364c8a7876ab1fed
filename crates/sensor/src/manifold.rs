//! The `SensingManifold` type: validation, content hash and files.

use std::collections::{BTreeSet, HashMap};
use std::path::{Path, PathBuf};

use glam::{DMat3, DVec3};
use proximity3d_geometry::TriMesh;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::pose::orthonormality_error;

/// N channel sites with their frames, the textile graph and the sensor's surface
/// (docs/sensing.md). Everything is in the sensor frame, in metres.
#[derive(Debug, Clone, PartialEq)]
pub struct SensingManifold {
    /// A name for files and messages (`hemisphere`, or a file's `name`).
    pub name: String,
    /// x_j: the channel sites.
    pub sites: Vec<DVec3>,
    /// R_j = [t¹_j, t²_j, n_j] as columns: warp, weft and the outward sensing normal.
    pub frames: Vec<DMat3>,
    /// Undirected edges (i < j), sorted.
    pub edges: Vec<[u32; 2]>,
    /// Warp × weft layout when the sites form a grid (site index = a · weft + b).
    pub grid: Option<[usize; 2]>,
    /// The sensor's own surface, for clearance checks and pictures.
    pub surface: Option<TriMesh>,
    /// Which weft and warp electrode cross at each site, when the file says so (a
    /// grid's are implied by it). Not part of the content hash: it is the physics
    /// model's input, and the ray-cast fields do not depend on it.
    pub electrodes: Option<ElectrodeLayout>,
}

/// The woven electrodes of a manifold file (docs/physics.md, "Electrodes"): site j
/// is the crossing of weft `weft[j]` and warp `warp[j]`, and each line runs through
/// its sites in increasing site index.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ElectrodeLayout {
    /// Each site's weft line, numbered from 0 without gaps.
    pub weft: Vec<u32>,
    /// Each site's warp line, numbered from 0 without gaps.
    pub warp: Vec<u32>,
    /// Strip width (in the file's units; metres once read). Default 1.5 mm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub width: Option<f64>,
    /// Layer separation of the warps beneath the wefts (file units). Default 0.5 mm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub separation: Option<f64>,
    /// How far the strips run past their outer sites, in site pitches. Default 0.5.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lead: Option<f64>,
}

impl ElectrodeLayout {
    /// Each weft's sites, then each warp's, in increasing site index.
    pub fn lines(&self) -> (Vec<Vec<usize>>, Vec<Vec<usize>>) {
        let group = |ids: &[u32]| {
            let n = ids.iter().map(|&i| i as usize + 1).max().unwrap_or(0);
            let mut lines = vec![Vec::new(); n];
            for (j, &i) in ids.iter().enumerate() {
                lines[i as usize].push(j);
            }
            lines
        };
        (group(&self.weft), group(&self.warp))
    }

    /// Checks the layout against `n` sites and `edges`; `bad` makes the errors.
    /// Returns warnings: consecutive sites of a line that the graph does not join.
    fn check(
        &self,
        n: usize,
        edges: &[[u32; 2]],
        bad: &dyn Fn(&str, String) -> ManifoldError,
    ) -> Result<Vec<String>, ManifoldError> {
        for (name, ids) in [
            ("electrodes.weft", &self.weft),
            ("electrodes.warp", &self.warp),
        ] {
            if ids.len() != n {
                return Err(bad(name, format!("{} entries for {n} sites", ids.len())));
            }
        }
        let mut seen = std::collections::HashMap::new();
        for (j, (&w, &s)) in self.weft.iter().zip(&self.warp).enumerate() {
            if let Some(k) = seen.insert((w, s), j) {
                return Err(bad(
                    &format!("electrodes.weft[{j}]"),
                    format!("sites {k} and {j} are both the crossing of weft {w} and warp {s}"),
                ));
            }
        }
        let (wefts, warps) = self.lines();
        for (name, lines) in [("electrodes.weft", &wefts), ("electrodes.warp", &warps)] {
            if let Some(i) = lines.iter().position(|l| l.len() < 2) {
                let why = if lines[i].is_empty() {
                    format!("line {i} has no site (lines are numbered from 0 without gaps)")
                } else {
                    format!(
                        "line {i} has a single site (site {}); a strip needs two",
                        lines[i][0]
                    )
                };
                return Err(bad(name, why));
            }
        }
        for (name, value) in [
            ("electrodes.width", self.width),
            ("electrodes.separation", self.separation),
        ] {
            if let Some(v) = value.filter(|v| !(v.is_finite() && *v > 0.0)) {
                return Err(bad(name, format!("{v} is not a positive length")));
            }
        }
        if let Some(v) = self
            .lead
            .filter(|v| !(v.is_finite() && (0.0..=10.0).contains(v)))
        {
            return Err(bad(
                "electrodes.lead",
                format!("{v} is not 0 to 10 site pitches"),
            ));
        }
        let mut warnings = Vec::new();
        if !edges.is_empty() {
            let joined: std::collections::HashSet<[u32; 2]> = edges
                .iter()
                .map(|e| [e[0].min(e[1]), e[0].max(e[1])])
                .collect();
            for (kind, lines) in [("weft", &wefts), ("warp", &warps)] {
                for (i, l) in lines.iter().enumerate() {
                    if let Some(w) = l.windows(2).find(|w| {
                        let (a, b) = (w[0] as u32, w[1] as u32);
                        !joined.contains(&[a.min(b), a.max(b)])
                    }) {
                        warnings.push(format!(
                            "electrodes: {kind} {i} runs from site {} to site {}, which the graph does not join",
                            w[0], w[1]
                        ));
                    }
                }
            }
        }
        Ok(warnings)
    }
}

/// A manifold that could not be read, written or accepted.
#[derive(Debug, thiserror::Error)]
pub enum ManifoldError {
    /// The file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's reason.
        #[source]
        source: std::io::Error,
    },
    /// The file is not valid JSON or TOML, or an element has the wrong shape.
    #[error("{path}: {reason}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// What the parser said, with the element.
        reason: String,
    },
    /// An element is wrong.
    #[error("{origin}: {element}: {reason}")]
    Invalid {
        /// The file or preset.
        origin: String,
        /// The element (`sites[3]`, `edges[7]`, ...).
        element: String,
        /// What is wrong with it.
        reason: String,
    },
    #[error(
        "unknown sensor '{0}': expected hemisphere, palm, elbow or a .json/.toml manifold file"
    )]
    /// Not a preset's name nor a manifold file.
    Unknown(String),
}

/// Tolerance of the frame checks.
pub const FRAME_TOLERANCE: f64 = 1e-6;

/// Where in a TOML value a float is NaN or infinite (`sites[3][1]`), if anywhere.
fn non_finite(v: &toml::Value, at: String) -> Option<String> {
    match v {
        toml::Value::Float(x) if !x.is_finite() => {
            Some(if at.is_empty() { "value".into() } else { at })
        }
        toml::Value::Array(a) => a
            .iter()
            .enumerate()
            .find_map(|(i, x)| non_finite(x, format!("{at}[{i}]"))),
        toml::Value::Table(t) => t.iter().find_map(|(k, x)| {
            non_finite(
                x,
                if at.is_empty() {
                    k.clone()
                } else {
                    format!("{at}.{k}")
                },
            )
        }),
        _ => None,
    }
}

/// The largest site coordinate accepted (m): a sensor is a hand-held or
/// robot-worn patch, and a coordinate past this is a unit or file error that
/// would otherwise make every distance query and pose search run away.
pub const MAX_EXTENT: f64 = 10.0;

impl SensingManifold {
    /// Channels N.
    pub fn len(&self) -> usize {
        self.sites.len()
    }

    /// Whether there are no sites.
    pub fn is_empty(&self) -> bool {
        self.sites.is_empty()
    }

    /// n_j, the sensing normal of site j.
    pub fn normal(&self, j: usize) -> DVec3 {
        self.frames[j].z_axis
    }

    /// χ_j = [x_j, ρ(R_j)].
    pub fn chi(&self, j: usize) -> [f64; 9] {
        let x = self.sites[j];
        let r = crate::rho(&self.frames[j]);
        [x.x, x.y, x.z, r[0], r[1], r[2], r[3], r[4], r[5]]
    }

    /// N(j): the neighbours of every site.
    pub fn neighbours(&self) -> Vec<Vec<u32>> {
        let mut nb = vec![Vec::new(); self.sites.len()];
        for &[a, b] in &self.edges {
            nb[a as usize].push(b);
            nb[b as usize].push(a);
        }
        for l in &mut nb {
            l.sort_unstable();
        }
        nb
    }

    /// The readings of one field that certify free space: zero ones
    /// (`is_zero`), except those at least `distrust` (a share, 0 to 1) of whose
    /// graph neighbours felt something. Such a zero is more likely a dead
    /// channel than a gap in the object. Channels past the end of a short field
    /// read zero. For many fields, build the neighbours once and call
    /// [`certified_free_among`].
    pub fn certified_free(
        &self,
        field: &[f32],
        is_zero: impl Fn(f32) -> bool,
        distrust: f64,
    ) -> Vec<bool> {
        certified_free_among(&self.neighbours(), field, is_zero, distrust)
    }

    /// Checks every element; `origin` names the source in errors. Returns warnings
    /// (a disconnected graph) that are not errors.
    pub fn validate(&self, origin: &str) -> Result<Vec<String>, ManifoldError> {
        let bad = |element: String, reason: String| ManifoldError::Invalid {
            origin: origin.to_string(),
            element,
            reason,
        };
        if self.sites.is_empty() {
            return Err(bad("sites".into(), "there are no sites".into()));
        }
        if self.frames.len() != self.sites.len() {
            return Err(bad(
                "frames".into(),
                format!(
                    "{} frames for {} sites",
                    self.frames.len(),
                    self.sites.len()
                ),
            ));
        }
        let mut seen: HashMap<[u64; 3], usize> = HashMap::new();
        for (j, x) in self.sites.iter().enumerate() {
            if !x.is_finite() {
                return Err(bad(
                    format!("sites[{j}]"),
                    format!("non-finite coordinate {x}"),
                ));
            }
            if x.abs().max_element() > MAX_EXTENT {
                return Err(bad(
                    format!("sites[{j}]"),
                    format!(
                        "{x} m is more than {MAX_EXTENT} m from the sensor's origin (wrong units?)"
                    ),
                ));
            }
            // Duplicates to 1 µm.
            let key = (*x * 1e6).round().to_array().map(|c| c as i64 as u64);
            if let Some(&i) = seen.get(&key) {
                return Err(bad(
                    format!("sites[{j}]"),
                    format!("duplicates sites[{i}] at {x}"),
                ));
            }
            seen.insert(key, j);
        }
        for (j, r) in self.frames.iter().enumerate() {
            if !r.is_finite() {
                return Err(bad(format!("frames[{j}]"), "non-finite entry".into()));
            }
            let e = orthonormality_error(r);
            if e > FRAME_TOLERANCE {
                return Err(bad(
                    format!("frames[{j}]"),
                    format!("not orthonormal (max |RᵀR − I| = {e:.2e})"),
                ));
            }
            if r.determinant() < 0.0 {
                return Err(bad(
                    format!("frames[{j}]"),
                    "left-handed (t¹ × t² = −n)".into(),
                ));
            }
        }
        let n = self.sites.len() as u32;
        let mut set = BTreeSet::new();
        for (k, &[a, b]) in self.edges.iter().enumerate() {
            if a >= n || b >= n {
                return Err(bad(
                    format!("edges[{k}]"),
                    format!("site {} out of range ({n} sites)", a.max(b)),
                ));
            }
            if a == b {
                return Err(bad(format!("edges[{k}]"), format!("self-loop on site {a}")));
            }
            if !set.insert((a.min(b), a.max(b))) {
                return Err(bad(
                    format!("edges[{k}]"),
                    format!("duplicate edge {a}–{b}"),
                ));
            }
        }
        if let Some([w, f]) = self.grid {
            if w * f != self.sites.len() {
                return Err(bad(
                    "grid".into(),
                    format!("{w} × {f} ≠ {} sites", self.sites.len()),
                ));
            }
        }
        if let Some(s) = &self.surface {
            s.validate()
                .map_err(|e| bad("surface".into(), e.to_string()))?;
            if let Some(k) = s
                .vertices
                .iter()
                .position(|v| v.abs().max_element() > MAX_EXTENT)
            {
                return Err(bad(
                    format!("surface vertex {k}"),
                    format!(
                        "{} m is more than {MAX_EXTENT} m from the sensor's origin (wrong units?)",
                        s.vertices[k]
                    ),
                ));
            }
        }
        let mut warnings = Vec::new();
        let comps = self.graph_components();
        if comps > 1 {
            warnings.push(format!(
                "{origin}: the adjacency graph has {comps} components (disconnected)"
            ));
        }
        Ok(warnings)
    }

    fn graph_components(&self) -> usize {
        let nb = self.neighbours();
        let mut seen = vec![false; self.sites.len()];
        let mut count = 0;
        for s in 0..self.sites.len() {
            if seen[s] {
                continue;
            }
            count += 1;
            let mut stack = vec![s];
            seen[s] = true;
            while let Some(v) = stack.pop() {
                for &w in &nb[v] {
                    if !std::mem::replace(&mut seen[w as usize], true) {
                        stack.push(w as usize);
                    }
                }
            }
        }
        count
    }

    /// A stable content hash (SHA-256 over sites, frames, edges and the surface,
    /// as little-endian f64/u32), which models and datasets record.
    pub fn content_hash(&self) -> String {
        let mut h = Sha256::new();
        h.update(b"proximity3d-manifold-v1");
        h.update((self.sites.len() as u64).to_le_bytes());
        for x in &self.sites {
            for c in x.to_array() {
                h.update(c.to_le_bytes());
            }
        }
        for r in &self.frames {
            for c in r.to_cols_array() {
                h.update(c.to_le_bytes());
            }
        }
        h.update((self.edges.len() as u64).to_le_bytes());
        for e in &self.edges {
            h.update(e[0].to_le_bytes());
            h.update(e[1].to_le_bytes());
        }
        if let Some(s) = &self.surface {
            h.update((s.vertices.len() as u64).to_le_bytes());
            for v in &s.vertices {
                for c in v.to_array() {
                    h.update(c.to_le_bytes());
                }
            }
            for f in &s.faces {
                for i in f {
                    h.update(i.to_le_bytes());
                }
            }
        }
        format!("{:x}", h.finalize())
    }

    /// A short form of the hash for file names and messages.
    pub fn short_hash(&self) -> String {
        self.content_hash()[..12].to_string()
    }

    /// Reads a manifold file; see [`ManifoldFile`] for the fields.
    pub fn read(path: &Path) -> Result<(SensingManifold, Vec<String>), ManifoldError> {
        let text = std::fs::read_to_string(path).map_err(|source| ManifoldError::Io {
            path: path.into(),
            source,
        })?;
        let parse = |reason: String| ManifoldError::Parse {
            path: path.into(),
            reason,
        };
        // Both formats are parsed to a JSON value (syntax errors keep their line)
        // and read from it by serde_json, which, unlike toml's deserializer,
        // rejects a site or frame with the wrong number of values, through
        // serde_path_to_error, so the message names the element (`sites[3]`).
        let value: serde_json::Value = match path.extension().and_then(|e| e.to_str()) {
            Some("toml") => {
                let value: toml::Value = toml::from_str(&text).map_err(|e| parse(e.to_string()))?;
                // JSON has no NaN or infinity: they would arrive as null.
                if let Some(at) = non_finite(&value, String::new()) {
                    return Err(parse(format!("{at}: not a finite number")));
                }
                serde_json::to_value(value).map_err(|e| parse(e.to_string()))?
            }
            _ => serde_json::from_str(&text).map_err(|e| parse(e.to_string()))?,
        };
        let file: ManifoldFile =
            serde_path_to_error::deserialize(value).map_err(|e| parse(e.to_string()))?;
        file.into_manifold(&path.display().to_string(), path.parent())
    }

    /// Writes a manifold file (JSON or TOML by extension), atomically.
    pub fn write(&self, path: &Path) -> Result<(), ManifoldError> {
        let f = ManifoldFile::from_manifold(self);
        match path.extension().and_then(|e| e.to_str()) {
            Some("toml") => write_text(path, toml::to_string(&f)),
            _ => write_text(path, serde_json::to_string_pretty(&f)),
        }
    }
}

/// Writes a serialised file atomically, or says why it could not be serialised.
pub(crate) fn write_text<E: std::fmt::Display>(
    path: &Path,
    text: Result<String, E>,
) -> Result<(), ManifoldError> {
    let text = text.map_err(|e| ManifoldError::Parse {
        path: path.into(),
        reason: e.to_string(),
    })?;
    proximity3d_geometry::io::atomic_write(path, text.as_bytes()).map_err(|source| {
        ManifoldError::Io {
            path: path.into(),
            source,
        }
    })
}

/// A matrix as its rows (the files' layout).
pub(crate) fn mat_rows(r: &DMat3) -> [[f64; 3]; 3] {
    let t = r.transpose();
    [
        t.x_axis.to_array(),
        t.y_axis.to_array(),
        t.z_axis.to_array(),
    ]
}

/// A matrix from its rows.
pub(crate) fn rows_mat(rows: &[[f64; 3]; 3]) -> DMat3 {
    DMat3::from_cols(
        DVec3::from(rows[0]),
        DVec3::from(rows[1]),
        DVec3::from(rows[2]),
    )
    .transpose()
}

/// The manifold file format (JSON or TOML). Lengths are in `units` ("m" or "mm").
/// Each site needs a frame: either `frames` (rows of R_j = [t¹ t² n]) or `normals`
/// plus `warp` directions, which are orthonormalised (t² = n × t¹).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ManifoldFile {
    /// A label.
    pub name: String,
    /// `m` (the default) or `mm`: the unit of every length in the file.
    #[serde(default = "default_units")]
    pub units: String,
    /// N × 3 site positions x_j, in the sensor frame.
    pub sites: Vec<[f64; 3]>,
    /// N × 3 × 3: the rows of R_j = [t¹ t² n].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frames: Option<Vec<[[f64; 3]; 3]>>,
    /// Instead of `frames`: N outward normals ...
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub normals: Option<Vec<[f64; 3]>>,
    /// ... and N warp directions (orthonormalised against the normal).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub warp: Option<Vec<[f64; 3]>>,
    /// Undirected site pairs of the textile graph.
    #[serde(default)]
    pub edges: Vec<[u32; 2]>,
    /// Optional [warp, weft] grid layout (site = a · weft + b).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub grid: Option<[usize; 2]>,
    /// The surface inline.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub surface: Option<SurfaceFile>,
    /// Or a mesh file, relative to the manifold file.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub surface_mesh: Option<String>,
    /// The woven electrodes, for the physics model (optional; a grid implies them).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub electrodes: Option<ElectrodeLayout>,
}

/// An inline surface mesh in a manifold file.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SurfaceFile {
    /// Vertices, in the file's units.
    pub vertices: Vec<[f64; 3]>,
    /// Triangles (0-based vertex indices).
    pub faces: Vec<[u32; 3]>,
}

fn default_units() -> String {
    "m".into()
}

impl ManifoldFile {
    /// The file form of a manifold (metres, frames given, the surface inline).
    pub fn from_manifold(m: &SensingManifold) -> Self {
        ManifoldFile {
            name: m.name.clone(),
            units: "m".into(),
            sites: m.sites.iter().map(|x| x.to_array()).collect(),
            frames: Some(m.frames.iter().map(mat_rows).collect()),
            normals: None,
            warp: None,
            edges: m.edges.clone(),
            grid: m.grid,
            surface: m.surface.as_ref().map(|s| SurfaceFile {
                vertices: s.vertices.iter().map(|v| v.to_array()).collect(),
                faces: s.faces.clone(),
            }),
            surface_mesh: None,
            electrodes: m.electrodes.clone(),
        }
    }

    /// The manifold this file describes, checked; `origin` names it in errors and `dir` is where a `surface_mesh` path is relative to. Returns the manifold and its warnings.
    pub fn into_manifold(
        self,
        origin: &str,
        dir: Option<&Path>,
    ) -> Result<(SensingManifold, Vec<String>), ManifoldError> {
        let bad = |element: &str, reason: String| ManifoldError::Invalid {
            origin: origin.to_string(),
            element: element.to_string(),
            reason,
        };
        let scale = match self.units.as_str() {
            "m" => 1.0,
            "mm" => 1e-3,
            u => return Err(bad("units", format!("'{u}' is not 'm' or 'mm'"))),
        };
        let sites: Vec<DVec3> = self.sites.iter().map(|x| DVec3::from(*x) * scale).collect();
        let frames: Vec<DMat3> = match (self.frames, self.normals, self.warp) {
            (Some(f), None, None) => f.iter().map(rows_mat).collect(),
            (None, Some(n), Some(w)) => {
                if n.len() != sites.len() || w.len() != sites.len() {
                    return Err(bad(
                        "normals",
                        format!(
                            "{} normals and {} warp directions for {} sites",
                            n.len(),
                            w.len(),
                            sites.len()
                        ),
                    ));
                }
                let mut out = Vec::with_capacity(n.len());
                for (j, (n, w)) in n.iter().zip(&w).enumerate() {
                    let nn = DVec3::from(*n).try_normalize().ok_or_else(|| {
                        bad(&format!("normals[{j}]"), "zero or non-finite normal".into())
                    })?;
                    let t1 = (DVec3::from(*w) - nn * nn.dot(DVec3::from(*w)))
                        .try_normalize()
                        .ok_or_else(|| {
                            bad(
                                &format!("warp[{j}]"),
                                "parallel to the normal, zero or non-finite".into(),
                            )
                        })?;
                    out.push(DMat3::from_cols(t1, nn.cross(t1), nn));
                }
                out
            }
            _ => {
                return Err(bad(
                    "frames",
                    "give either 'frames' or both 'normals' and 'warp'".into(),
                ))
            }
        };
        let surface = match (self.surface, self.surface_mesh) {
            (Some(s), None) => Some(TriMesh {
                vertices: s.vertices.iter().map(|v| DVec3::from(*v) * scale).collect(),
                faces: s.faces,
            }),
            (None, Some(p)) => {
                let p = dir.map(|d| d.join(&p)).unwrap_or_else(|| PathBuf::from(&p));
                let mut m = proximity3d_geometry::read_mesh(&p)
                    .map_err(|e| bad("surface_mesh", e.to_string()))?;
                m.transform(&proximity3d_geometry::Similarity {
                    scale,
                    translation: [0.0; 3],
                });
                Some(m)
            }
            (None, None) => None,
            (Some(_), Some(_)) => {
                return Err(bad(
                    "surface",
                    "give 'surface' or 'surface_mesh', not both".into(),
                ))
            }
        };
        let mut edges: Vec<[u32; 2]> = self.edges;
        let mut warnings = Vec::new();
        let electrodes = match self.electrodes {
            None => None,
            Some(e) => {
                warnings.extend(e.check(sites.len(), &edges, &bad)?);
                Some(ElectrodeLayout {
                    width: e.width.map(|w| w * scale),
                    separation: e.separation.map(|w| w * scale),
                    ..e
                })
            }
        };
        let m = SensingManifold {
            name: self.name,
            sites,
            frames,
            edges: edges.clone(),
            grid: self.grid,
            surface,
            electrodes,
        };
        warnings.splice(0..0, m.validate(origin)?);
        for e in &mut edges {
            *e = [e[0].min(e[1]), e[0].max(e[1])];
        }
        edges.sort_unstable();
        Ok((SensingManifold { edges, ..m }, warnings))
    }
}

/// [`SensingManifold::certified_free`] with the neighbour lists
/// ([`SensingManifold::neighbours`]) built once by the caller.
pub fn certified_free_among(
    neighbours: &[Vec<u32>],
    field: &[f32],
    is_zero: impl Fn(f32) -> bool,
    distrust: f64,
) -> Vec<bool> {
    let zero = |j: usize| field.get(j).is_none_or(|&g| is_zero(g));
    neighbours
        .iter()
        .enumerate()
        .map(|(j, nb)| {
            let felt = nb.iter().filter(|&&k| !zero(k as usize)).count();
            zero(j) && (felt as f64) < distrust * nb.len().max(1) as f64
        })
        .collect()
}
