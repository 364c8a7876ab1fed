//! Contact wrenches and the Ferrari–Canny ε (Ferrari & Canny 1992): the radius of the
//! largest ball about the origin inside the convex hull of the unit contact
//! wrenches. ε > 0 is force closure; it is the smallest disturbance wrench the grasp
//! resists with unit normal force per contact.
//!
//! The hull comes from qhull, the standard N-D hull code, through `qhull-enhanced`:
//! the fork of the qhull-rs binding that ships its generated bindings, so it builds
//! with a plain Rust toolchain (qhull-rs itself runs bindgen, which needs libclang).
//! An LP (clarabel) could decide force closure, but ε is a distance to the hull's
//! boundary, which needs the facets. The pure-Rust hull crates stop at 3-D or fail
//! in 6-D.

use glam::DVec3;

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
    /// A mesh that cannot be grasped or judged.
    #[error("mesh {name}: {reason}")]
    Mesh {
        /// Its file or role.
        name: String,
        /// Why.
        reason: String,
    },
    /// qhull failed on a wrench set.
    #[error("the wrench hull failed: {reason}")]
    Hull {
        /// qhull's message.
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

/// The most wrenches accepted (ten contacts' worth at the default cone).
pub const MAX_WRENCHES: usize = 100;

/// ε of the wrench set: `Some(ε)` with ε > 0 in force closure, `None` when the origin
/// is not strictly inside the hull (no closure: the wrenches span less than 6-D, a
/// facet separates the origin, or the origin lies on a facet, within 1e-9 of the
/// wrenches' scale).
///
/// The hull is qhull's (Barber et al. 1996, through the `qhull-enhanced` binding):
/// ε is the least distance −offset over its facets, each facet's unit outward normal
/// n and offset o giving n·x + o ≤ 0 inside. qhull merges the coplanar facets that
/// a friction cone's edges make, where a hand-written hull would need exact
/// degeneracy handling. About 1 ms for a two-contact grasp (20 wrenches).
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
    // The wrenches must span all six directions (qhull would refuse a flat set).
    let rows = nalgebra::DMatrix::from_fn(w.len(), 6, |i, j| w[i][j] / scale);
    let sv = rows.singular_values();
    if sv.min() <= 1e-9 * sv.max() {
        return Ok(None);
    }
    let scaled: Vec<[f64; 6]> = w.iter().map(|x| x.map(|v| v / scale)).collect();
    // The binding captures qhull's messages in a temporary file and panics if it
    // cannot make one; that, like a qhull error, becomes an error here.
    let hull = std::panic::catch_unwind(|| {
        let qh = qhull_enhanced::Qh::builder()
            .capture_stderr(true)
            .build_from_iter(scaled.iter().copied())
            .map_err(|e| e.to_string())?;
        Ok::<_, String>(qh.facets().map(|f| f.offset()).collect::<Vec<f64>>())
    });
    let offsets = match hull {
        Ok(Ok(o)) => o,
        Ok(Err(reason)) => {
            return Err(GraspError::Hull { reason });
        }
        Err(_) => {
            return Err(GraspError::Hull {
                reason: "qhull could not open a temporary file for its messages".into(),
            })
        }
    };
    let eps = offsets.iter().map(|o| -o).fold(f64::INFINITY, f64::min);
    Ok((eps.is_finite() && eps > 1e-9).then_some(eps * scale))
}
