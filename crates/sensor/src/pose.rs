//! Rotations in the continuous 6D representation and rigid poses.

use glam::{DMat3, DVec3};
use serde::{Deserialize, Serialize};

/// ρ(R) = [t¹, t²]: the first two columns of R (Zhou et al. 2019).
pub fn rho(r: &DMat3) -> [f64; 6] {
    let (a, b) = (r.x_axis, r.y_axis);
    [a.x, a.y, a.z, b.x, b.y, b.z]
}

/// ρ⁻¹: Gram–Schmidt on the two columns, the third is their cross product.
/// `None` if the columns are (nearly) parallel or not finite.
pub fn rho_inverse(v: &[f64; 6]) -> Option<DMat3> {
    let a = DVec3::new(v[0], v[1], v[2]);
    let b = DVec3::new(v[3], v[4], v[5]);
    let t1 = a.try_normalize()?;
    let t2 = (b - t1 * t1.dot(b)).try_normalize()?;
    Some(DMat3::from_cols(t1, t2, t1.cross(t2)))
}

/// A pose maps the sensor frame into the object frame: x_obj = R̄ · x_sensor + b.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// R̄: the sensor's axes in the object frame.
    pub rotation: DMat3,
    /// b: the sensor origin in the object frame (m).
    pub translation: DVec3,
}

/// A pose that is not a rigid motion, or a poses file that can't be read.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PoseError {
    /// A pose that is not a rigid motion.
    #[error("pose {index}: {reason}")]
    Invalid {
        /// The pose's index.
        index: usize,
        /// Why it is not a rigid motion.
        reason: String,
    },
    /// A poses file that can't be read.
    #[error("poses file {path}: {reason}")]
    File {
        /// The poses file.
        path: String,
        /// Why.
        reason: String,
    },
}

/// The JSON form of docs/formats.md: rows of R̄ first, then the translation, in metres.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseJson {
    /// R̄, row by row.
    pub rotation: [[f64; 3]; 3],
    /// b, in metres.
    pub translation: [f64; 3],
}

impl Pose {
    /// The pose that leaves the sensor frame as it is.
    pub const IDENTITY: Pose = Pose {
        rotation: DMat3::IDENTITY,
        translation: DVec3::ZERO,
    };

    /// The pose (R̄, b).
    pub fn new(rotation: DMat3, translation: DVec3) -> Self {
        Pose {
            rotation,
            translation,
        }
    }

    /// A point of the sensor frame in the object frame: R̄ p + b.
    pub fn apply(&self, p: DVec3) -> DVec3 {
        self.rotation * p + self.translation
    }

    /// A direction of the sensor frame in the object frame: R̄ v.
    pub fn apply_vector(&self, v: DVec3) -> DVec3 {
        self.rotation * v
    }

    /// The pose that maps the object frame back into the sensor frame.
    pub fn inverse(&self) -> Pose {
        let rt = self.rotation.transpose();
        Pose {
            rotation: rt,
            translation: -(rt * self.translation),
        }
    }

    /// `self ∘ other`: first `other`, then `self`.
    pub fn compose(&self, other: &Pose) -> Pose {
        Pose {
            rotation: self.rotation * other.rotation,
            translation: self.rotation * other.translation + self.translation,
        }
    }

    /// [R̄ | b] as 12 numbers, row-major (the scans file layout).
    pub fn to_rows(&self) -> [f64; 12] {
        let r = self.rotation.transpose(); // columns of the transpose are rows of R̄
        let (a, b, c) = (r.x_axis, r.y_axis, r.z_axis);
        let t = self.translation;
        [a.x, a.y, a.z, t.x, b.x, b.y, b.z, t.y, c.x, c.y, c.z, t.z]
    }

    /// From the 12 numbers of [R̄ | b], row-major (the scans files' layout).
    pub fn from_rows(m: &[f64; 12]) -> Pose {
        let rows = [
            DVec3::new(m[0], m[1], m[2]),
            DVec3::new(m[4], m[5], m[6]),
            DVec3::new(m[8], m[9], m[10]),
        ];
        Pose {
            rotation: DMat3::from_cols(rows[0], rows[1], rows[2]).transpose(),
            translation: DVec3::new(m[3], m[7], m[11]),
        }
    }

    /// Checks that R̄ is a rotation (orthonormal to 1e-4, det +1) and all is finite.
    /// Files round numbers; [`Pose::orthonormalized`] removes what is left.
    pub fn validate(&self, index: usize) -> Result<(), PoseError> {
        let bad = |reason: String| PoseError::Invalid { index, reason };
        if !self.rotation.is_finite() || !self.translation.is_finite() {
            return Err(bad("a non-finite number".into()));
        }
        let e = orthonormality_error(&self.rotation);
        if e > 1e-6 {
            return Err(bad(format!(
                "the rotation is not orthonormal (max |RᵀR − I| = {e:.2e})"
            )));
        }
        if self.rotation.determinant() < 0.0 {
            return Err(bad("the rotation is a reflection (det R = −1)".into()));
        }
        Ok(())
    }

    /// The nearest rotation by Gram–Schmidt on the first two columns.
    pub fn orthonormalized(&self) -> Pose {
        match crate::rho_inverse(&crate::rho(&self.rotation)) {
            Some(r) => Pose {
                rotation: r,
                ..*self
            },
            None => *self,
        }
    }

    /// The JSON form (rows of R̄, then b).
    pub fn to_json(&self) -> PoseJson {
        let r = self.rotation.transpose();
        PoseJson {
            rotation: [
                r.x_axis.to_array(),
                r.y_axis.to_array(),
                r.z_axis.to_array(),
            ],
            translation: self.translation.to_array(),
        }
    }

    /// From the JSON form (not checked: see [`Pose::validate`]).
    pub fn from_json(p: &PoseJson) -> Pose {
        let rows = p.rotation.map(DVec3::from);
        Pose {
            rotation: DMat3::from_cols(rows[0], rows[1], rows[2]).transpose(),
            translation: DVec3::from(p.translation),
        }
    }
}

/// max |RᵀR − I| over the entries.
pub fn orthonormality_error(r: &DMat3) -> f64 {
    let m = r.transpose() * *r - DMat3::IDENTITY;
    m.to_cols_array()
        .iter()
        .fold(0.0f64, |a, &b| a.max(b.abs()))
}

/// Reads a POSES.json file (a list of poses, docs/formats.md) and checks every pose.
pub fn read_poses_json(path: &std::path::Path) -> Result<Vec<Pose>, PoseError> {
    let err = |reason: String| PoseError::File {
        path: path.display().to_string(),
        reason,
    };
    let text = std::fs::read_to_string(path).map_err(|e| err(e.to_string()))?;
    let list: Vec<PoseJson> = serde_json::from_str(&text).map_err(|e| err(e.to_string()))?;
    if list.is_empty() {
        return Err(err("the list of poses is empty".into()));
    }
    let poses: Vec<Pose> = list.iter().map(Pose::from_json).collect();
    for (i, p) in poses.iter().enumerate() {
        p.validate(i).map_err(|e| err(e.to_string()))?;
    }
    Ok(poses.iter().map(|p| p.orthonormalized()).collect())
}
