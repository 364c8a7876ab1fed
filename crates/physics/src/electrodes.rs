//! The woven sensor's electrodes as conductors: one strip per weft and per warp
//! thread, meshed from the manifold's sites and frames.
//!
//! Site j of a warp × weft grid (j = a · n_weft + b) is the crossing of weft a,
//! which runs along the frame's t² through the sites of row a, and warp b, which
//! runs along t¹ through the sites of column b. A manifold file may instead name
//! each site's weft and warp (its `electrodes` section). The wefts lie on the sensor's
//! surface; the warps lie `separation` beneath it, along −n. Each strip's centre line
//! is a cubic Hermite curve through its sites with the frame's tangent at each, so
//! it follows the surface's curvature, and it runs `lead` past its outer sites.

use glam::{DMat3, DVec3};
use proximity3d_geometry::TriMesh;
use proximity3d_sensor::SensingManifold;

use crate::conductor::Conductor;
use crate::PhysicsError;

/// How the electrodes are drawn and meshed (docs/physics.md, "Electrodes").
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ElectrodeSettings {
    /// Strip width (m): the conductive thread bundle's width.
    pub width: f64,
    /// Layer separation (m): the warps lie this far beneath the wefts, the textile's
    /// thickness.
    pub separation: f64,
    /// How far each strip runs past its outer sites, in site pitches.
    pub lead: f64,
    /// Panels along a strip between two neighbouring sites (cosine-graded, so dense
    /// at the crossings).
    pub along: usize,
    /// Panel rows across a strip's width (graded towards its edges when > 2).
    pub across: usize,
    /// Fabrication tolerance of the strips' widths: each weft and warp gets its
    /// own width, × (1 ± width_jitter) drawn uniformly (0: as designed).
    #[serde(skip_serializing_if = "is_zero")]
    pub width_jitter: f64,
    /// Fabrication tolerance of the strips' placement: each weft and warp is
    /// moved sideways, in the surface, by up to ± spacing_jitter site pitches
    /// drawn uniformly, so the spacing between neighbouring lines varies
    /// (0: as designed).
    #[serde(skip_serializing_if = "is_zero")]
    pub spacing_jitter: f64,
    /// Seed of the fabrication draws, one per line.
    #[serde(skip_serializing_if = "is_default")]
    pub jitter_seed: u64,
}

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

fn is_default(x: &u64) -> bool {
    *x == 0
}

impl Default for ElectrodeSettings {
    fn default() -> Self {
        ElectrodeSettings {
            width: 1.5e-3,
            separation: 0.5e-3,
            lead: 0.5,
            along: 4,
            across: 2,
            width_jitter: 0.0,
            spacing_jitter: 0.0,
            jitter_seed: 0,
        }
    }
}

impl ElectrodeSettings {
    /// Refuses settings outside their ranges.
    pub fn validate(&self) -> Result<(), PhysicsError> {
        let bad = |name, value: f64, reason: &str| {
            Err(PhysicsError::Setting {
                name,
                value: value.to_string(),
                reason: reason.into(),
            })
        };
        if !(self.width.is_finite() && self.width > 0.0) {
            return bad("width", self.width, "a strip width must be positive (m)");
        }
        if !(self.separation.is_finite() && self.separation > 0.0) {
            return bad(
                "separation",
                self.separation,
                "the layers must be apart (m)",
            );
        }
        if !(self.lead.is_finite() && (0.0..=10.0).contains(&self.lead)) {
            return bad("lead", self.lead, "0 to 10 site pitches");
        }
        if !(1..=64).contains(&self.along) {
            return bad("along", self.along as f64, "1 to 64 panels between sites");
        }
        if !(self.width_jitter.is_finite() && (0.0..=0.5).contains(&self.width_jitter)) {
            return bad("width_jitter", self.width_jitter, "0 to 0.5 of the width");
        }
        if !(self.spacing_jitter.is_finite() && (0.0..=0.5).contains(&self.spacing_jitter)) {
            return bad(
                "spacing_jitter",
                self.spacing_jitter,
                "0 to 0.5 site pitches",
            );
        }
        if !(1..=16).contains(&self.across) {
            return bad(
                "across",
                self.across as f64,
                "1 to 16 panel rows across a strip",
            );
        }
        Ok(())
    }
}

/// The sensor's electrodes: wefts first, then warps.
#[derive(Debug, Clone)]
pub struct Electrodes {
    /// One conductor per weft, then one per warp.
    pub conductors: Vec<Conductor>,
    /// Number of wefts (the first conductors).
    pub wefts: usize,
    /// Each site's weft (a conductor index).
    pub site_weft: Vec<usize>,
    /// Each site's warp (a conductor index, ≥ `wefts`).
    pub site_warp: Vec<usize>,
}

impl Electrodes {
    /// All panels.
    pub fn panels(&self) -> usize {
        self.conductors.iter().map(|c| c.panels.len()).sum()
    }
}

/// The electrodes of a manifold: from its file's electrode section when it has one
/// (whose width, separation and lead then replace the settings'), else from its
/// warp × weft grid.
pub fn layout(m: &SensingManifold, s: &ElectrodeSettings) -> Result<Electrodes, PhysicsError> {
    s.validate()?;
    let (wefts, warps, s) = match &m.electrodes {
        Some(e) => {
            let (wefts, warps) = e.lines();
            let s = ElectrodeSettings {
                width: e.width.unwrap_or(s.width),
                separation: e.separation.unwrap_or(s.separation),
                lead: e.lead.unwrap_or(s.lead),
                ..*s
            };
            s.validate()?;
            (wefts, warps, s)
        }
        None => {
            let Some([na, nb]) = m.grid else {
                return Err(PhysicsError::Setting {
                    name: "sensor",
                    value: m.name.clone(),
                    reason: "its file has no electrode section and its sites form no warp × weft grid, so its electrodes are unknown".into(),
                });
            };
            if na < 2 || nb < 2 || na * nb != m.len() {
                return Err(PhysicsError::Setting {
                    name: "sensor",
                    value: m.name.clone(),
                    reason: format!("grid {na} × {nb} does not hold its {} sites", m.len()),
                });
            }
            let wefts = (0..na)
                .map(|a| (0..nb).map(|b| a * nb + b).collect())
                .collect();
            let warps = (0..nb)
                .map(|b| (0..na).map(|a| a * nb + b).collect())
                .collect();
            (wefts, warps, *s)
        }
    };
    let (nw, ns) = (wefts.len(), warps.len());
    let mut conductors = Vec::with_capacity(nw + ns);
    let mut site_weft = vec![0; m.len()];
    let mut site_warp = vec![0; m.len()];
    for (a, sites) in wefts.iter().enumerate() {
        let mesh = strip(m, sites, 1, 0.0, &s, fabricated(&s, a));
        conductors.push(Conductor::sheet(&format!("weft {a}"), mesh, a)?);
        for &j in sites {
            site_weft[j] = a;
        }
    }
    for (b, sites) in warps.iter().enumerate() {
        let mesh = strip(m, sites, 0, -s.separation, &s, fabricated(&s, nw + b));
        conductors.push(Conductor::sheet(&format!("warp {b}"), mesh, nw + b)?);
        for &j in sites {
            site_warp[j] = nw + b;
        }
    }
    Ok(Electrodes {
        conductors,
        wefts: nw,
        site_weft,
        site_warp,
    })
}

/// As fabricated, line `line` (wefts first): its width (m) and its sideways
/// shift (site pitches), drawn from the line's own generator so that one line's
/// draw does not depend on how many others there are.
fn fabricated(s: &ElectrodeSettings, line: usize) -> (f64, f64) {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(
        s.jitter_seed ^ (line as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15),
    );
    let (u, v): (f64, f64) = (rng.random_range(-1.0..=1.0), rng.random_range(-1.0..=1.0));
    (s.width * (1.0 + s.width_jitter * u), s.spacing_jitter * v)
}

/// A strip through `sites` in order, along frame column `axis`, offset `offset`
/// along the normal, of `width` (m) and moved `shift` site pitches sideways.
fn strip(
    m: &SensingManifold,
    sites: &[usize],
    axis: usize,
    offset: f64,
    s: &ElectrodeSettings,
    (width, shift): (f64, f64),
) -> TriMesh {
    let p: Vec<DVec3> = sites.iter().map(|&j| m.sites[j]).collect();
    let frames: Vec<DMat3> = sites.iter().map(|&j| m.frames[j]).collect();
    // Tangents along the strip's direction of travel.
    let tangent = |k: usize| {
        let t = frames[k].col(axis);
        let towards = if k + 1 < p.len() {
            p[k + 1] - p[k]
        } else {
            p[k] - p[k - 1]
        };
        if t.dot(towards) < 0.0 {
            -t
        } else {
            t
        }
    };
    let pitch = p.windows(2).map(|w| (w[1] - w[0]).length()).sum::<f64>() / (p.len() - 1) as f64;
    // Stations: (centre, unit tangent, unit normal).
    let mut stations: Vec<(DVec3, DVec3, DVec3)> = Vec::new();
    let lead = s.lead * pitch;
    let lead_steps = (s.lead * s.along as f64).ceil().max(1.0) as usize;
    if lead > 0.0 {
        let (t0, n0) = (tangent(0), frames[0].col(2));
        for k in 0..lead_steps {
            let u = 1.0 - k as f64 / lead_steps as f64;
            stations.push((p[0] - t0 * lead * u, t0, n0));
        }
    }
    for k in 0..p.len() - 1 {
        let chord = (p[k + 1] - p[k]).length();
        let (m0, m1) = (tangent(k) * chord, tangent(k + 1) * chord);
        let (n0, n1) = (frames[k].col(2), frames[k + 1].col(2));
        for i in 0..s.along {
            let u = 0.5 * (1.0 - (std::f64::consts::PI * i as f64 / s.along as f64).cos());
            let (c, d) = hermite(p[k], m0, p[k + 1], m1, u);
            stations.push((c, d.normalize(), (n0 * (1.0 - u) + n1 * u).normalize()));
        }
    }
    let last = p.len() - 1;
    let (tl, nl) = (tangent(last), frames[last].col(2));
    stations.push((p[last], tl, nl));
    if lead > 0.0 {
        for k in 1..=lead_steps {
            stations.push((p[last] + tl * lead * k as f64 / lead_steps as f64, tl, nl));
        }
    }
    ribbon(&stations, offset, width, shift * pitch, s.across)
}

/// The cubic Hermite curve from p0 (tangent m0) to p1 (tangent m1) at u ∈ [0, 1], and
/// its derivative.
fn hermite(p0: DVec3, m0: DVec3, p1: DVec3, m1: DVec3, u: f64) -> (DVec3, DVec3) {
    let (u2, u3) = (u * u, u * u * u);
    let c = p0 * (2.0 * u3 - 3.0 * u2 + 1.0)
        + m0 * (u3 - 2.0 * u2 + u)
        + p1 * (-2.0 * u3 + 3.0 * u2)
        + m1 * (u3 - u2);
    let d = p0 * (6.0 * u2 - 6.0 * u)
        + m0 * (3.0 * u2 - 4.0 * u + 1.0)
        + p1 * (-6.0 * u2 + 6.0 * u)
        + m1 * (3.0 * u2 - 2.0 * u);
    (c, d)
}

/// A ribbon `width` wide (m) of `rows` panel rows over the stations, `offset`
/// along their normals and `shift` (m) sideways.
fn ribbon(
    stations: &[(DVec3, DVec3, DVec3)],
    offset: f64,
    width: f64,
    shift: f64,
    rows: usize,
) -> TriMesh {
    let across: Vec<f64> = (0..=rows)
        .map(|i| {
            let u = i as f64 / rows as f64;
            if rows > 2 {
                -0.5 * (std::f64::consts::PI * u).cos()
            } else {
                u - 0.5
            }
        })
        .collect();
    let mut vertices = Vec::with_capacity(stations.len() * across.len());
    for &(c, t, n) in stations {
        // Side direction in the tangent plane; the normal made orthogonal to t.
        let n = (n - t * t.dot(n)).normalize();
        let side = n.cross(t);
        for &w in &across {
            vertices.push(c + n * offset + side * (w * width + shift));
        }
    }
    let k = across.len();
    let mut faces = Vec::new();
    for i in 0..stations.len() - 1 {
        for j in 0..rows {
            let (a, b) = ((i * k + j) as u32, (i * k + j + 1) as u32);
            let (c, d) = (a + k as u32, b + k as u32);
            faces.push([a, b, d]);
            faces.push([a, d, c]);
        }
    }
    TriMesh { vertices, faces }
}
