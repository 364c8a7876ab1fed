//! The preset manifolds of docs/sensing.md: 10 × 10 warp–weft grids on a dome, a palm
//! and an elbow, sensing side towards +z, with their surface meshes; and
//! [`SensingManifold::load`], which takes a preset's name or a manifold file.

use std::path::Path;

use glam::{DMat3, DVec3};
use proximity3d_geometry::TriMesh;

use crate::manifold::{ManifoldError, SensingManifold};
use crate::reference;

/// The built-in sensing manifolds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Preset {
    /// The hardware's dome of radius 50 mm: a latitude–longitude grid with its
    /// poles on the rim, and the woven 4-neighbourhood (docs/sensing.md).
    Hemisphere,
    /// The earlier, guessed layout of the dome: a gnomonic grid over ±65° with
    /// the 8-neighbourhood. The bundled reconstructors were trained on it.
    HemisphereGnomonic,
    /// A patch of a shallow surface, the palm of a hand.
    Palm,
    /// A patch of a torus, the outer side of a robot arm's elbow.
    Elbow,
}

/// Radius of the hemisphere dome.
pub const HEMISPHERE_RADIUS: f64 = 0.05;
/// The hardware dome's grid step along x on the unit sphere: x_i = (i − 4.5) · step.
pub const HEMISPHERE_X_STEP: f64 = 0.1951447;
/// Gnomonic grid angles: 10 values evenly in [−65°, 65°].
pub const HEMISPHERE_HALF_ANGLE_DEG: f64 = 65.0;
/// Palm patch (80 mm × 90 mm) and its principal radii.
pub const PALM_SIZE: [f64; 2] = [0.080, 0.090];
/// The palm's principal radii (m).
pub const PALM_RADII: [f64; 2] = [0.120, 0.200];
/// Elbow torus: major and minor radius, and the patch's extent (90° × 180°).
pub const ELBOW_RADII: [f64; 2] = [0.080, 0.040];
/// Thickness of the palm and elbow bodies behind their sensing surfaces.
pub const BODY_THICKNESS: f64 = 0.008;

const GRID: usize = 10;

impl Preset {
    /// Every preset.
    pub const ALL: [Preset; 4] = [
        Preset::Hemisphere,
        Preset::HemisphereGnomonic,
        Preset::Palm,
        Preset::Elbow,
    ];

    /// The preset's name on the command line and in files.
    pub fn name(&self) -> &'static str {
        match self {
            Preset::Hemisphere => "hemisphere",
            Preset::HemisphereGnomonic => "hemisphere-gnomonic",
            Preset::Palm => "palm",
            Preset::Elbow => "elbow",
        }
    }

    /// The preset of a name, if it is one.
    pub fn from_name(s: &str) -> Option<Preset> {
        Preset::ALL.into_iter().find(|p| p.name() == s)
    }

    /// The preset whose manifold has this content hash, if one has.
    pub fn with_hash(hash: &str) -> Option<Preset> {
        Preset::ALL
            .into_iter()
            .find(|p| p.build().content_hash() == hash)
    }

    /// The manifold.
    pub fn build(&self) -> SensingManifold {
        match self {
            Preset::Hemisphere => hemisphere(),
            Preset::HemisphereGnomonic => hemisphere_gnomonic(),
            Preset::Palm => palm(),
            Preset::Elbow => elbow(),
        }
    }
}

/// 8-neighbourhood on a warp × weft grid (site = a · weft + b).
pub fn grid_edges(warp: usize, weft: usize) -> Vec<[u32; 2]> {
    let id = |a: usize, b: usize| (a * weft + b) as u32;
    let mut e = Vec::new();
    for a in 0..warp {
        for b in 0..weft {
            for (da, db) in [(0i64, 1i64), (1, -1), (1, 0), (1, 1)] {
                let (a2, b2) = (a as i64 + da, b as i64 + db);
                if a2 >= 0 && b2 >= 0 && (a2 as usize) < warp && (b2 as usize) < weft {
                    let (p, q) = (id(a, b), id(a2 as usize, b2 as usize));
                    e.push([p.min(q), p.max(q)]);
                }
            }
        }
    }
    e.sort_unstable();
    e
}

/// 4-neighbourhood on a warp × weft grid (site = a · weft + b): the woven
/// threads' neighbours, ±1 along each, no diagonals, no wraparound.
pub fn grid4_edges(warp: usize, weft: usize) -> Vec<[u32; 2]> {
    let id = |a: usize, b: usize| (a * weft + b) as u32;
    let mut e = Vec::new();
    for a in 0..warp {
        for b in 0..weft {
            if b + 1 < weft {
                e.push([id(a, b), id(a, b + 1)]);
            }
            if a + 1 < warp {
                e.push([id(a, b), id(a + 1, b)]);
            }
        }
    }
    e.sort_unstable();
    e
}

/// The frame from two tangents: t¹ along `du`, t² = `dv` made orthogonal, n = t¹ × t².
fn frame(du: DVec3, dv: DVec3) -> DMat3 {
    let t1 = du.normalize();
    let t2 = (dv - t1 * t1.dot(dv)).normalize();
    DMat3::from_cols(t1, t2, t1.cross(t2))
}

fn linspace(lo: f64, hi: f64, n: usize) -> impl Iterator<Item = f64> {
    (0..n).map(move |i| lo + (hi - lo) * i as f64 / (n - 1) as f64)
}

/// Cell centres of `n` equal cells over [lo, hi].
fn centres(lo: f64, hi: f64, n: usize) -> impl Iterator<Item = f64> {
    (0..n).map(move |i| lo + (hi - lo) * (i as f64 + 0.5) / n as f64)
}

fn from_grid(
    name: &str,
    f: impl Fn(f64, f64) -> (DVec3, DVec3, DVec3),
    us: Vec<f64>,
    vs: Vec<f64>,
    surface: TriMesh,
) -> SensingManifold {
    let (mut sites, mut frames) = (Vec::new(), Vec::new());
    for &u in &us {
        for &v in &vs {
            let (p, du, dv) = f(u, v);
            sites.push(p);
            frames.push(frame(du, dv));
        }
    }
    SensingManifold {
        name: name.into(),
        sites,
        frames,
        edges: grid_edges(us.len(), vs.len()),
        grid: Some([us.len(), vs.len()]),
        surface: Some(surface),
        electrodes: None,
    }
}

/// The paper's main sensor as the hardware's released layout has it: site
/// 10 i + j at R · (x_i, r_i cos φ_j, r_i sin φ_j), x_i = (i − 4.5) · 0.1951447,
/// r_i = √(1 − x_i²), φ_j = 9° + 18° j; frame [t¹, n × t¹, n] with n outward and
/// t¹ the tangent along +x; the 4-neighbourhood (±1 in j, ±10 in i).
fn hemisphere() -> SensingManifold {
    let r = HEMISPHERE_RADIUS;
    let (mut sites, mut frames) = (Vec::new(), Vec::new());
    for i in 0..GRID {
        let x = (i as f64 - 4.5) * HEMISPHERE_X_STEP;
        let ri = (1.0 - x * x).sqrt();
        for j in 0..GRID {
            let phi = (9.0 + 18.0 * j as f64).to_radians();
            let n = DVec3::new(x, ri * phi.cos(), ri * phi.sin());
            let t1 = (DVec3::X - n * n.x).normalize();
            sites.push(n * r);
            frames.push(DMat3::from_cols(t1, n.cross(t1), n));
        }
    }
    SensingManifold {
        name: "hemisphere".into(),
        sites,
        frames,
        edges: grid4_edges(GRID, GRID),
        grid: Some([GRID, GRID]),
        surface: Some(dome(r, 24, 64)),
        electrodes: None,
    }
}

/// The earlier layout: site(a, b) = R · normalize(tan α_a, tan β_b, 1).
fn hemisphere_gnomonic() -> SensingManifold {
    let r = HEMISPHERE_RADIUS;
    let half = HEMISPHERE_HALF_ANGLE_DEG.to_radians();
    let f = |al: f64, be: f64| {
        let v = DVec3::new(al.tan(), be.tan(), 1.0);
        let vn = v.normalize();
        // ∂(v/|v|) = (I − v̂v̂ᵀ) ∂v / |v|, with ∂v/∂α = sec²α e_x and ∂v/∂β = sec²β e_y.
        let proj = |d: DVec3| (d - vn * vn.dot(d)) / v.length();
        let du = proj(DVec3::X / al.cos().powi(2));
        let dv = proj(DVec3::Y / be.cos().powi(2));
        (vn * r, du * r, dv * r)
    };
    let a: Vec<f64> = linspace(-half, half, GRID).collect();
    from_grid("hemisphere-gnomonic", f, a.clone(), a, dome(r, 24, 64))
}

/// A shallow concave patch, z = u²/2R₁ + v²/2R₂, sensing towards +z.
fn palm() -> SensingManifold {
    let [r1, r2] = PALM_RADII;
    let [w, h] = PALM_SIZE;
    let f = move |u: f64, v: f64| {
        let p = DVec3::new(u, v, u * u / (2.0 * r1) + v * v / (2.0 * r2));
        (
            p,
            DVec3::new(1.0, 0.0, u / r1),
            DVec3::new(0.0, 1.0, v / r2),
        )
    };
    let surface = slab(
        &f,
        linspace(-w / 2.0, w / 2.0, 33).collect(),
        linspace(-h / 2.0, h / 2.0, 37).collect(),
        BODY_THICKNESS,
    );
    from_grid(
        "palm",
        f,
        centres(-w / 2.0, w / 2.0, GRID).collect(),
        centres(-h / 2.0, h / 2.0, GRID).collect(),
        surface,
    )
}

/// The outer side of a torus (90° along the major circle, 180° around the minor
/// one), turned so that its centre faces +z with the tube's centre at the origin.
fn elbow() -> SensingManifold {
    let [big, small] = ELBOW_RADII;
    // Maps the torus's outward x axis to +z: rows (0,0,−1), (0,1,0), (1,0,0).
    let m = DMat3::from_cols(
        DVec3::new(0.0, 0.0, 1.0),
        DVec3::Y,
        DVec3::new(-1.0, 0.0, 0.0),
    );
    let f = move |phi: f64, th: f64| {
        let p = DVec3::new(
            (big + small * th.cos()) * phi.cos(),
            (big + small * th.cos()) * phi.sin(),
            small * th.sin(),
        );
        let dphi = DVec3::new(
            -(big + small * th.cos()) * phi.sin(),
            (big + small * th.cos()) * phi.cos(),
            0.0,
        );
        let dth = DVec3::new(
            -small * th.sin() * phi.cos(),
            -small * th.sin() * phi.sin(),
            small * th.cos(),
        );
        (m * (p - DVec3::new(big, 0.0, 0.0)), m * dphi, m * dth)
    };
    let (pq, tq) = (45f64.to_radians(), 90f64.to_radians());
    let surface = slab(
        &f,
        linspace(-pq, pq, 37).collect(),
        linspace(-tq, tq, 73).collect(),
        BODY_THICKNESS,
    );
    from_grid(
        "elbow",
        f,
        centres(-pq, pq, GRID).collect(),
        centres(-tq, tq, GRID).collect(),
        surface,
    )
}

/// A closed half-ball: the dome of radius `r` over z ≥ 0 and its base disc.
pub fn dome(r: f64, n_lat: usize, n_lon: usize) -> TriMesh {
    let mut v = vec![DVec3::new(0.0, 0.0, r)];
    for i in 1..=n_lat {
        let th = std::f64::consts::FRAC_PI_2 * i as f64 / n_lat as f64;
        for k in 0..n_lon {
            let ph = std::f64::consts::TAU * k as f64 / n_lon as f64;
            let z = if i == n_lat { 0.0 } else { r * th.cos() };
            v.push(DVec3::new(
                r * th.sin() * ph.cos(),
                r * th.sin() * ph.sin(),
                z,
            ));
        }
    }
    let centre = v.len() as u32;
    v.push(DVec3::ZERO);
    let ring = |i: usize, k: usize| (1 + (i - 1) * n_lon + k % n_lon) as u32;
    let mut f = Vec::new();
    for k in 0..n_lon {
        f.push([0, ring(1, k), ring(1, k + 1)]);
    }
    for i in 1..n_lat {
        for k in 0..n_lon {
            let (a, b, c, d) = (
                ring(i, k),
                ring(i, k + 1),
                ring(i + 1, k + 1),
                ring(i + 1, k),
            );
            f.push([a, d, c]);
            f.push([a, c, b]);
        }
    }
    for k in 0..n_lon {
        f.push([centre, ring(n_lat, k + 1), ring(n_lat, k)]);
    }
    outward(TriMesh {
        vertices: v,
        faces: f,
    })
}

/// A closed body of `thickness` behind a parametric patch (front surface, back
/// surface offset along −n, and the four side walls).
pub fn slab(
    f: &impl Fn(f64, f64) -> (DVec3, DVec3, DVec3),
    us: Vec<f64>,
    vs: Vec<f64>,
    thickness: f64,
) -> TriMesh {
    let (nu, nv) = (us.len(), vs.len());
    let mut v = Vec::with_capacity(2 * nu * nv);
    for back in [false, true] {
        for &u in &us {
            for &w in &vs {
                let (p, du, dv) = f(u, w);
                let n = du.cross(dv).normalize();
                v.push(if back { p - n * thickness } else { p });
            }
        }
    }
    let id = |b: usize, i: usize, j: usize| (b * nu * nv + i * nv + j) as u32;
    let mut faces = Vec::new();
    let mut quad = |a: u32, b: u32, c: u32, d: u32| {
        faces.push([a, b, c]);
        faces.push([a, c, d]);
    };
    for i in 0..nu - 1 {
        for j in 0..nv - 1 {
            quad(
                id(0, i, j),
                id(0, i + 1, j),
                id(0, i + 1, j + 1),
                id(0, i, j + 1),
            );
            quad(
                id(1, i, j),
                id(1, i, j + 1),
                id(1, i + 1, j + 1),
                id(1, i + 1, j),
            );
        }
    }
    // Walls: walk the border of the (i, j) grid counter-clockwise.
    let mut border = Vec::new();
    for i in 0..nu - 1 {
        border.push((i, 0));
    }
    for j in 0..nv - 1 {
        border.push((nu - 1, j));
    }
    for i in (1..nu).rev() {
        border.push((i, nv - 1));
    }
    for j in (1..nv).rev() {
        border.push((0, j));
    }
    for k in 0..border.len() {
        let (a, b) = (border[k], border[(k + 1) % border.len()]);
        quad(
            id(0, a.0, a.1),
            id(1, a.0, a.1),
            id(1, b.0, b.1),
            id(0, b.0, b.1),
        );
    }
    outward(TriMesh { vertices: v, faces })
}

fn outward(mut m: TriMesh) -> TriMesh {
    if m.signed_volume() < 0.0 {
        m.flip();
    }
    m
}

/// A sensor as users name it: a preset, or a manifold file.
impl SensingManifold {
    /// The sensor a file recorded by name (`spec`) and content hash: `spec`
    /// itself when its hash matches, or else the preset whose hash it is (a
    /// layout renamed since, as the gnomonic dome once called `hemisphere`),
    /// with a note saying so. Otherwise an error naming both.
    pub fn load_recorded(
        spec: &str,
        hash: &str,
    ) -> Result<(SensingManifold, Option<String>), ManifoldError> {
        let loaded = Self::load(spec).map(|(m, _)| m);
        if let Ok(m) = &loaded {
            if m.content_hash() == hash {
                return Ok((m.clone(), None));
            }
        }
        if let Some(p) = Preset::with_hash(hash) {
            let note = format!(
                "recorded as sensor '{spec}', made with the layout now called '{}'",
                p.name()
            );
            return Ok((p.build(), Some(note)));
        }
        let found = loaded?;
        Err(ManifoldError::Invalid {
            origin: spec.into(),
            element: "content hash".into(),
            reason: format!(
                "recorded {}…, but '{spec}' is {}… now, and no preset has the recorded one",
                &hash[..12.min(hash.len())],
                &found.content_hash()[..12]
            ),
        })
    }

    /// Loads a preset by name or a manifold file (.json or .toml): proximity3d's
    /// own format, or the reference's (a manifold JSON with `schema_version`, or
    /// a sensor TOML naming its `manifold`), whose unitless positions are scaled
    /// to the presets' 50 mm radius (`sensor import --radius` for another).
    pub fn load(spec: &str) -> Result<(SensingManifold, Vec<String>), ManifoldError> {
        if let Some(p) = Preset::from_name(spec) {
            return Ok((p.build(), Vec::new()));
        }
        let path = Path::new(spec);
        let ext = path.extension().and_then(|e| e.to_str());
        if !matches!(ext, Some("json") | Some("toml")) {
            return Err(ManifoldError::Unknown(spec.into()));
        }
        let text = std::fs::read_to_string(path).map_err(|source| ManifoldError::Io {
            path: path.into(),
            source,
        })?;
        let reference = match ext {
            Some("json") => reference::is_reference_manifold(&text),
            _ => reference::is_reference_config(&text),
        };
        if reference {
            let (m, _, _) = reference::load(path, reference::DEFAULT_RADIUS)?;
            let warnings = m.validate(spec)?;
            return Ok((m, warnings));
        }
        Self::read(path)
    }
}
