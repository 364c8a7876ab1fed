//! Contact wrenches and the Ferrari–Canny ε (Ferrari & Canny 1992): the radius of the
//! largest ball about the origin inside the convex hull of the unit contact
//! wrenches. ε > 0 is force closure; it is the smallest disturbance wrench the grasp
//! resists with unit normal force per contact.
//!
//! The hull's facets are enumerated by hand. qhull's Rust binding needs libclang at
//! build time, which a plain Rust toolchain lacks, and the pure-Rust hull crates stop
//! at 3-D. A two-contact grasp has only ~20 wrenches in 6-D, so trying every 6-subset
//! as a facet (nalgebra's fixed-size LU per subset) is exact and takes milliseconds.

use glam::DVec3;
use nalgebra::{Matrix6, SMatrix, Vector6};

/// A wrench: force (3) then torque over the torque scale (3).
pub type Wrench = [f64; 6];

/// A grasp quality that could not be computed.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum GraspError {
    /// A contact, a normal or a setting is not finite or out of range.
    #[error("{what}: {reason}")]
    Invalid {
        /// The element (`contacts[1].normal`, `friction`).
        what: String,
        /// Why.
        reason: String,
    },
}

/// A contact of a pad with the object.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Contact {
    /// Where (m).
    pub point: DVec3,
    /// The inward surface normal: the direction the pad pushes the object.
    pub normal: DVec3,
}

/// The unit wrenches of `contacts` about `centre` (the object's centre of mass): per
/// contact, the `edges` edges of the linearised friction cone,
/// f_k = n + μ (cos θ_k u + sin θ_k v), each with its torque (p − c) × f_k / ρ; and
/// the soft-finger torsions ±μ r n / ρ about the normal (r the patch radius). Two
/// point contacts cannot resist a torque about the line through them, so without
/// the torsion no two-finger grasp is ever in force closure. ρ, the object's radius,
/// makes forces and torques weigh alike.
pub fn wrenches(
    contacts: &[Contact],
    centre: DVec3,
    friction: f64,
    edges: usize,
    patch_radius: f64,
    torque_scale: f64,
) -> Result<Vec<Wrench>, GraspError> {
    let bad = |what: String, reason: &str| GraspError::Invalid {
        what,
        reason: reason.into(),
    };
    if !(friction.is_finite() && friction >= 0.0) {
        return Err(bad("friction".into(), "must be finite and ≥ 0"));
    }
    if !(3..=64).contains(&edges) {
        return Err(bad("cone_edges".into(), "must be 3 to 64"));
    }
    if !(patch_radius.is_finite() && patch_radius >= 0.0) {
        return Err(bad("patch_radius".into(), "must be finite and ≥ 0"));
    }
    if !(torque_scale.is_finite() && torque_scale > 0.0) {
        return Err(bad("torque_scale".into(), "must be a positive length"));
    }
    if !centre.is_finite() {
        return Err(bad("centre".into(), "is not finite"));
    }
    let mut out = Vec::with_capacity(contacts.len() * (edges + 2));
    for (i, c) in contacts.iter().enumerate() {
        if !c.point.is_finite() {
            return Err(bad(format!("contacts[{i}].point"), "is not finite"));
        }
        let n = c
            .normal
            .try_normalize()
            .ok_or_else(|| bad(format!("contacts[{i}].normal"), "is zero or not finite"))?;
        let (u, v) = n.any_orthonormal_pair();
        let arm = (c.point - centre) / torque_scale;
        let mut push = |f: DVec3, t: DVec3| out.push([f.x, f.y, f.z, t.x, t.y, t.z]);
        for k in 0..edges {
            let th = std::f64::consts::TAU * k as f64 / edges as f64;
            let f = n + friction * (th.cos() * u + th.sin() * v);
            push(f, arm.cross(f));
        }
        let torsion = friction * patch_radius / torque_scale;
        if torsion > 0.0 {
            push(DVec3::ZERO, n * torsion);
            push(DVec3::ZERO, -n * torsion);
        }
    }
    Ok(out)
}

/// The most wrenches accepted (the 6-subsets grow as its sixth power).
pub const MAX_WRENCHES: usize = 40;

/// ε of the wrench set: `Some(ε)` with ε > 0 in force closure, `None` when the origin
/// is not strictly inside the hull (no closure: the wrenches span less than 6-D, a
/// facet separates the origin, or the origin lies on a facet).
///
/// Limitation: a facet through the origin is recognised only when six of the
/// wrenches lie on it; one spanned by five wrenches and the origin is missed, and ε
/// is then the distance to the nearest other facet instead of 0.
pub fn ferrari_canny(w: &[Wrench]) -> Result<Option<f64>, GraspError> {
    if w.len() > MAX_WRENCHES {
        return Err(GraspError::Invalid {
            what: "wrenches".into(),
            reason: format!("{} of them, at most {MAX_WRENCHES}", w.len()),
        });
    }
    if w.iter().flatten().any(|x| !x.is_finite()) {
        return Err(GraspError::Invalid {
            what: "wrenches".into(),
            reason: "not finite".into(),
        });
    }
    if w.len() < 7 {
        return Ok(None);
    }
    let scale = w.iter().flatten().fold(0.0f64, |a, &b| a.max(b.abs()));
    // The wrenches must span all six directions.
    let rows = nalgebra::DMatrix::from_fn(w.len(), 6, |i, j| w[i][j] / scale);
    let sv = rows.singular_values();
    if sv.min() <= 1e-9 * sv.max() {
        return Ok(None);
    }
    let tol = 1e-9;
    let mut eps = f64::INFINITY;
    let mut subset = [0usize; 6];
    let n = w.len();
    // Every 6-subset, in lexicographic order.
    for (k, s) in subset.iter_mut().enumerate() {
        *s = k;
    }
    loop {
        let a = Matrix6::from_fn(|r, c| w[subset[r]][c] / scale);
        // A hyperplane less than 1e-8 (of the wrenches' scale) from the origin is one
        // through it: the LU of a singular matrix rarely meets an exact zero pivot.
        let solved = a
            .lu()
            .solve(&Vector6::repeat(1.0))
            .filter(|n| n.norm() < 1e8);
        if let Some(normal) = solved {
            // The hyperplane n·x = 1 through the six: a facet when every wrench lies
            // on one side of it.
            let side: Vec<f64> = w
                .iter()
                .map(|x| normal.dot(&Vector6::from_fn(|r, _| x[r] / scale)))
                .collect();
            if side.iter().all(|&d| d <= 1.0 + tol) {
                eps = eps.min(scale / normal.norm());
            } else if side.iter().all(|&d| d >= 1.0 - tol) {
                // The hull lies beyond it, away from the origin.
                return Ok(None);
            }
        } else if through_origin_facet(&a, w, scale) {
            return Ok(None);
        }
        // Next subset.
        let mut i = 6;
        loop {
            if i == 0 {
                return Ok((eps.is_finite() && eps > 0.0).then_some(eps));
            }
            i -= 1;
            if subset[i] < n - 6 + i {
                subset[i] += 1;
                for j in i + 1..6 {
                    subset[j] = subset[j - 1] + 1;
                }
                break;
            }
        }
    }
}

/// Whether the six rows of `a` (singular) lie on a hyperplane through the origin
/// with every wrench on one side of it: the origin is then on the hull's boundary.
fn through_origin_facet(a: &Matrix6<f64>, w: &[Wrench], scale: f64) -> bool {
    let svd = a.svd(false, true);
    let Some(vt) = svd.v_t else { return false };
    let (k, smallest) =
        svd.singular_values
            .iter()
            .enumerate()
            .fold(
                (0, f64::INFINITY),
                |m, (i, &s)| if s < m.1 { (i, s) } else { m },
            );
    if smallest > 1e-9 * svd.singular_values.max() {
        return false;
    }
    let d: SMatrix<f64, 1, 6> = vt.row(k).into_owned();
    let side: Vec<f64> = w
        .iter()
        .map(|x| (0..6).map(|r| d[r] * x[r] / scale).sum())
        .collect();
    // The six must span a 5-D face for it to be a facet.
    let rank5 = svd
        .singular_values
        .iter()
        .filter(|&&s| s > 1e-9 * svd.singular_values.max())
        .count()
        == 5;
    rank5 && (side.iter().all(|&s| s <= 1e-9) || side.iter().all(|&s| s >= -1e-9))
}
