//! The crude proxies of an object built from sensed points (the paper's
//! comparison): their convex hull, the minimum-volume oriented box, and the
//! axis-aligned box in the workspace frame.

use glam::{DMat3, DVec2, DVec3};
use proximity3d_geometry::TriMesh;

use crate::GraspError;

fn too_few(what: &str, reason: &str) -> GraspError {
    GraspError::Mesh {
        name: what.into(),
        reason: reason.into(),
    }
}

fn check(points: &[DVec3], what: &str) -> Result<(), GraspError> {
    if points.len() < 4 {
        return Err(too_few(what, "fewer than 4 points"));
    }
    if points.iter().any(|p| !p.is_finite()) {
        return Err(too_few(what, "a point is not finite"));
    }
    Ok(())
}

/// The convex hull of `points` as a closed, outward mesh (parry3d's quickhull).
pub fn convex_hull(points: &[DVec3]) -> Result<TriMesh, GraspError> {
    check(points, "convex hull")?;
    let pts: Vec<parry3d::math::Point<f32>> = points
        .iter()
        .map(|p| parry3d::math::Point::new(p.x as f32, p.y as f32, p.z as f32))
        .collect();
    let (v, f) = parry3d::transformation::try_convex_hull(&pts)
        .map_err(|e| too_few("convex hull", &format!("{e:?}")))?;
    let mut mesh = TriMesh {
        vertices: v
            .iter()
            .map(|p| DVec3::new(p.x as f64, p.y as f64, p.z as f64))
            .collect(),
        faces: f,
    };
    if mesh.faces.len() < 4 || mesh.signed_volume().abs() <= 0.0 {
        return Err(too_few("convex hull", "the points are flat: no volume"));
    }
    if mesh.signed_volume() < 0.0 {
        mesh.flip();
    }
    Ok(mesh)
}

/// An oriented box: centre, unit axes (columns) and half extents.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrientedBox {
    /// Centre.
    pub center: DVec3,
    /// Its axes, the columns.
    pub axes: DMat3,
    /// Half its size along each axis.
    pub half: DVec3,
}

impl OrientedBox {
    /// Volume.
    pub fn volume(&self) -> f64 {
        8.0 * self.half.x * self.half.y * self.half.z
    }

    /// The closed box mesh.
    pub fn mesh(&self) -> TriMesh {
        let mut m = TriMesh::cuboid(-self.half, self.half);
        for v in &mut m.vertices {
            *v = self.center + self.axes * *v;
        }
        if self.axes.determinant() < 0.0 {
            m.flip();
        }
        m
    }
}

/// The axis-aligned box of `points` (in their frame).
pub fn aabb(points: &[DVec3]) -> Result<OrientedBox, GraspError> {
    check(points, "box")?;
    let lo = points.iter().fold(DVec3::INFINITY, |a, &p| a.min(p));
    let hi = points.iter().fold(DVec3::NEG_INFINITY, |a, &p| a.max(p));
    if (hi - lo).min_element() <= 0.0 {
        return Err(too_few("box", "the points are flat: no volume"));
    }
    Ok(OrientedBox {
        center: (lo + hi) / 2.0,
        axes: DMat3::IDENTITY,
        half: (hi - lo) / 2.0,
    })
}

/// The smallest box with a face flush with a face of the points' convex hull:
/// for each hull face normal, the points projected onto its plane, and there the
/// minimum-area rectangle by rotating calipers (it has a side on a 2-D hull edge,
/// Freeman & Shapira 1975). The exact minimum-volume box can instead have two
/// faces each flush with a hull edge only (O'Rourke 1985, O(n³)); the face-flush
/// box is the common near-optimal stand-in. Written here: no maintained crate
/// offers an oriented minimum box in 3-D.
pub fn min_volume_box(points: &[DVec3]) -> Result<OrientedBox, GraspError> {
    min_volume_box_on(points, &convex_hull(points)?)
}

/// [`min_volume_box`] with the points' convex hull already at hand.
pub fn min_volume_box_on(points: &[DVec3], hull: &TriMesh) -> Result<OrientedBox, GraspError> {
    // The hull (f32 inside parry) gives the directions; the extents come from
    // the points themselves, in f64, so that the box holds every one of them.
    let verts = points;
    let mut best: Option<OrientedBox> = None;
    let mut seen: Vec<DVec3> = Vec::new();
    for f in 0..hull.faces.len() {
        let Some(n) = hull.face_area_normal(f).try_normalize() else {
            continue;
        };
        // Faces of one hull facet share a normal: try it once.
        if seen.iter().any(|s| s.dot(n).abs() > 1.0 - 1e-9) {
            continue;
        }
        seen.push(n);
        let (u, w) = n.any_orthonormal_pair();
        let flat: Vec<DVec2> = verts
            .iter()
            .map(|p| DVec2::new(p.dot(u), p.dot(w)))
            .collect();
        let (lo_n, hi_n) = verts
            .iter()
            .map(|p| p.dot(n))
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), d| {
                (a.min(d), b.max(d))
            });
        let Some((rect_axis, lo2, hi2)) = min_area_rectangle(&flat) else {
            continue;
        };
        let e1 = rect_axis.x * u + rect_axis.y * w;
        let e2 = n.cross(e1);
        let half = DVec3::new(
            (hi2.x - lo2.x) / 2.0,
            (hi2.y - lo2.y) / 2.0,
            (hi_n - lo_n) / 2.0,
        );
        let mid = (lo2 + hi2) / 2.0;
        // Back to 3-D: the rectangle's centre in the (e1, e2) frame.
        let perp = DVec2::new(-rect_axis.y, rect_axis.x);
        let centre2 = rect_axis * mid.x + perp * mid.y;
        let centre = centre2.x * u + centre2.y * w + n * (lo_n + hi_n) / 2.0;
        let b = OrientedBox {
            center: centre,
            axes: DMat3::from_cols(e1, e2, n),
            half,
        };
        if best.is_none_or(|x| b.volume() < x.volume()) {
            best = Some(b);
        }
    }
    best.ok_or_else(|| too_few("oriented box", "no hull face to rest on"))
}

/// The minimum-area rectangle around 2-D points: its first axis (unit) and the
/// extents along it and its perpendicular, as (min, max) corners.
fn min_area_rectangle(points: &[DVec2]) -> Option<(DVec2, DVec2, DVec2)> {
    let hull = hull_2d(points);
    if hull.len() < 3 {
        return None;
    }
    let mut best: Option<(f64, DVec2, DVec2, DVec2)> = None;
    for i in 0..hull.len() {
        let Some(axis) = (hull[(i + 1) % hull.len()] - hull[i]).try_normalize() else {
            continue;
        };
        let perp = DVec2::new(-axis.y, axis.x);
        let (mut lo, mut hi) = (DVec2::INFINITY, DVec2::NEG_INFINITY);
        for p in &hull {
            let q = DVec2::new(p.dot(axis), p.dot(perp));
            lo = lo.min(q);
            hi = hi.max(q);
        }
        let area = (hi.x - lo.x) * (hi.y - lo.y);
        if best.is_none_or(|b| area < b.0) {
            best = Some((area, axis, lo, hi));
        }
    }
    best.map(|(_, a, lo, hi)| (a, lo, hi))
}

/// Andrew's monotone chain: the 2-D convex hull, counter-clockwise.
fn hull_2d(points: &[DVec2]) -> Vec<DVec2> {
    let mut p: Vec<DVec2> = points.to_vec();
    p.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    p.dedup();
    if p.len() < 3 {
        return p;
    }
    let cross = |o: DVec2, a: DVec2, b: DVec2| (a - o).perp_dot(b - o);
    let mut lower: Vec<DVec2> = Vec::new();
    for &q in &p {
        while lower.len() >= 2 && cross(lower[lower.len() - 2], lower[lower.len() - 1], q) <= 0.0 {
            lower.pop();
        }
        lower.push(q);
    }
    let mut upper: Vec<DVec2> = Vec::new();
    for &q in p.iter().rev() {
        while upper.len() >= 2 && cross(upper[upper.len() - 2], upper[upper.len() - 1], q) <= 0.0 {
            upper.pop();
        }
        upper.push(q);
    }
    lower.pop();
    upper.pop();
    lower.extend(upper);
    lower
}
