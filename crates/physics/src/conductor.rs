//! Conductors as panel sets, and the checks that make a capacitance well defined.

use proximity3d_geometry::{MeshBvh, TriMesh};

use crate::kernel::PanelGeometry;
use crate::PhysicsError;

/// One conductor: a closed surface, or a zero-thickness sheet (a plate or an
/// electrode strip, whose panels carry the charge of both faces).
#[derive(Debug, Clone)]
pub struct Conductor {
    /// A name for messages and tables (a file, or a role such as `weft 3`).
    pub name: String,
    /// Its surface, in metres.
    pub mesh: TriMesh,
    /// Whether it is a sheet rather than a closed surface.
    pub sheet: bool,
    /// The panels, one per triangle of `mesh`.
    pub panels: Vec<PanelGeometry>,
}

/// The edges that keep `mesh` from bounding a volume: those with one panel
/// (boundary) and those shared by an odd number above two.
pub fn open_edges(mesh: &TriMesh) -> (usize, usize) {
    let mut uses: std::collections::HashMap<(u32, u32), u32> =
        std::collections::HashMap::with_capacity(mesh.faces.len() * 3 / 2);
    for f in &mesh.faces {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            *uses.entry((a.min(b), a.max(b))).or_default() += 1;
        }
    }
    let boundary = uses.values().filter(|&&n| n == 1).count();
    let odd = uses.values().filter(|&&n| n > 2 && n % 2 == 1).count();
    (boundary, odd)
}

impl Conductor {
    /// A closed conductor: every edge shared by an even number of panels, so the
    /// surface bounds a volume. Pinched edges (four panels, two sheets of the surface
    /// touching along it) are allowed: the charge is still that of a closed body.
    /// `index` only numbers it in errors.
    pub fn closed(name: &str, mesh: TriMesh, index: usize) -> Result<Self, PhysicsError> {
        let (boundary, odd) = open_edges(&mesh);
        if boundary > 0 || odd > 0 {
            return Err(PhysicsError::NotClosed {
                conductor: index,
                name: name.to_string(),
                boundary,
                non_manifold: odd,
            });
        }
        Self::build(name, mesh, false, index)
    }

    /// A zero-thickness sheet (open or closed).
    pub fn sheet(name: &str, mesh: TriMesh, index: usize) -> Result<Self, PhysicsError> {
        Self::build(name, mesh, true, index)
    }

    fn build(name: &str, mesh: TriMesh, sheet: bool, index: usize) -> Result<Self, PhysicsError> {
        if mesh.faces.is_empty() {
            return Err(PhysicsError::Empty {
                conductor: index,
                name: name.to_string(),
            });
        }
        let scale = mesh.bbox().extent().length().max(f64::MIN_POSITIVE);
        let mut panels = Vec::with_capacity(mesh.faces.len());
        for f in 0..mesh.faces.len() {
            let corners = mesh.triangle(f);
            let bad = |reason: String| PhysicsError::BadPanel {
                conductor: index,
                name: name.to_string(),
                panel: f,
                reason,
            };
            if corners.iter().any(|c| !c.is_finite()) {
                return Err(bad("a corner is not finite".into()));
            }
            let panel = PanelGeometry::new(corners);
            if is_sliver(panel.area, scale) {
                return Err(bad(format!("zero area ({:.3e} m²)", panel.area)));
            }
            panels.push(panel);
        }
        Ok(Conductor {
            name: name.to_string(),
            mesh,
            sheet,
            panels,
        })
    }

    /// Surface area (m²).
    pub fn area(&self) -> f64 {
        self.panels.iter().map(|p| p.area).sum()
    }
}

/// All panels of `conductors` in order, and the conductor each belongs to.
pub fn flatten(conductors: &[Conductor]) -> (Vec<PanelGeometry>, Vec<usize>) {
    let panels = conductors
        .iter()
        .flat_map(|c| c.panels.iter().copied())
        .collect();
    let owner = conductors
        .iter()
        .enumerate()
        .flat_map(|(i, c)| std::iter::repeat_n(i, c.panels.len()))
        .collect();
    (panels, owner)
}

/// Refuses conductors that touch or intersect: a vertex of one closer to another than
/// `gap` (m), or inside a closed one.
pub fn check_apart(conductors: &[Conductor], gap: f64) -> Result<(), PhysicsError> {
    let bvhs: Vec<MeshBvh> = conductors
        .iter()
        .map(|c| MeshBvh::new(c.mesh.clone()))
        .collect();
    for (a, ca) in conductors.iter().enumerate() {
        for (b, cb) in conductors.iter().enumerate() {
            if a == b {
                continue;
            }
            let touching = |reason: String| PhysicsError::Touching {
                a,
                name_a: ca.name.clone(),
                b,
                name_b: cb.name.clone(),
                reason,
            };
            for (v, p) in ca.mesh.vertices.iter().enumerate() {
                if bvhs[b].is_within(*p, gap) {
                    let d = bvhs[b].distance(*p);
                    return Err(touching(format!("vertex {v} of {a} is {d:.3e} m from {b}")));
                }
                if !cb.sheet && bvhs[b].contains(*p) {
                    return Err(touching(format!("vertex {v} of {a} lies inside {b}")));
                }
            }
        }
    }
    Ok(())
}

/// A panel too thin to carry charge: area at most 10⁻¹² of the squared diagonal
/// `scale` of its conductor's box. Its self-term is singular, so the solve refuses it.
pub fn is_sliver(area: f64, scale: f64) -> bool {
    area <= 1e-12 * scale * scale
}

/// How many of `mesh`'s faces are slivers (see [`is_sliver`]).
pub fn slivers(mesh: &TriMesh) -> usize {
    let scale = mesh.bbox().extent().length().max(f64::MIN_POSITIVE);
    (0..mesh.faces.len())
        .filter(|&f| is_sliver(mesh.face_area(f), scale))
        .count()
}
