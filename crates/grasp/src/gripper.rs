//! The parallel-jaw gripper and the frame a grasp puts it in.

use glam::DVec3;

/// A parallel-jaw gripper (defaults: a Robotiq 2F-85 and Dex-Net's friction), in
/// metres. In the grasp frame the jaws close along x (the grasp axis), y runs across
/// the pads (the binormal) and z is the approach, the fingertips pointing along +z.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Gripper {
    /// Largest jaw opening (m).
    pub max_opening: f64,
    /// Coulomb friction coefficient μ at the pads.
    pub friction: f64,
    /// Edges of each linearised friction cone.
    pub cone_edges: usize,
    /// Radius of a pad's contact patch (m): the soft-finger torsion about the
    /// contact normal is at most μ · radius · f_n.
    pub patch_radius: f64,
    /// The pad's size across the jaw, along y (m).
    pub pad_width: f64,
    /// The pad's length along the approach, from the fingertip back (m). A contact
    /// must fall on it.
    pub pad_length: f64,
    /// Finger length from the palm to the tip (m): how deep an object may sit
    /// between the jaws.
    pub finger_depth: f64,
    /// Finger thickness along x (m).
    pub finger_thickness: f64,
    /// The palm (the gripper's body behind the fingers) along y (m).
    pub palm_width: f64,
    /// The palm along the approach (m).
    pub palm_depth: f64,
    /// How far a soft pad presses in (m): the surface within this of the first
    /// touch, along the closing direction, is the contact patch.
    pub pad_compliance: f64,
    /// How far back along the approach the gripper starts (m): the fingers and palm
    /// are swept over it in the collision check.
    pub approach_distance: f64,
    /// The success threshold on ε. ε is per unit total normal force: with a grip
    /// force F per finger a grasp resists any disturbance wrench of norm up to
    /// 2F·ε. At the 2F-85's full 235 N, ε ≥ 0.01 resists 4.7 N: gravity plus
    /// GraspGen's 1 g tug (2 m g) for objects up to 0.24 kg, the range of most
    /// hand-sized household objects. Below it a grasp is in force closure but
    /// marginal.
    pub min_epsilon: f64,
}

impl Default for Gripper {
    fn default() -> Self {
        Gripper {
            max_opening: 0.085,
            friction: 0.5,
            cone_edges: 8,
            patch_radius: 0.005,
            pad_width: 0.022,
            pad_length: 0.038,
            finger_depth: 0.06,
            finger_thickness: 0.010,
            palm_width: 0.06,
            palm_depth: 0.09,
            pad_compliance: 0.001,
            approach_distance: 0.15,
            min_epsilon: 0.01,
        }
    }
}

impl Gripper {
    /// Checks every setting, naming the first bad one.
    pub fn validate(&self) -> Result<(), crate::GraspError> {
        let lengths = [
            ("max_opening", self.max_opening),
            ("pad_width", self.pad_width),
            ("pad_length", self.pad_length),
            ("finger_depth", self.finger_depth),
            ("finger_thickness", self.finger_thickness),
            ("palm_width", self.palm_width),
            ("palm_depth", self.palm_depth),
        ];
        let bad = |what: &str, reason: &str| crate::GraspError::Invalid {
            what: what.into(),
            reason: reason.into(),
        };
        for (what, v) in lengths {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(what, "must be a positive length"));
            }
        }
        for (what, v) in [
            ("friction", self.friction),
            ("patch_radius", self.patch_radius),
            ("approach_distance", self.approach_distance),
            ("pad_compliance", self.pad_compliance),
            ("min_epsilon", self.min_epsilon),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(what, "must be finite and ≥ 0"));
            }
        }
        if self.pad_length > self.finger_depth {
            return Err(bad("pad_length", "must not exceed finger_depth"));
        }
        if !(3..=64).contains(&self.cone_edges) {
            return Err(bad("cone_edges", "must be 3 to 64"));
        }
        Ok(())
    }

    /// cos of the friction cone's half-angle, atan μ.
    pub fn cone_cos(&self) -> f64 {
        1.0 / (1.0 + self.friction * self.friction).sqrt()
    }

    /// z of the fingertips in the grasp frame: the pad is centred on the grasp
    /// centre along the approach.
    pub fn tip_z(&self) -> f64 {
        self.pad_length / 2.0
    }

    /// The open gripper's boxes in the grasp frame, each swept back along the
    /// approach: the two fingers (at ±x) and the palm. `(lo, hi)` corners.
    pub fn swept_boxes(&self) -> [(DVec3, DVec3); 3] {
        let tip = self.tip_z();
        let base = tip - self.finger_depth;
        let back = base - self.palm_depth - self.approach_distance;
        let (inner, outer) = (
            self.max_opening / 2.0,
            self.max_opening / 2.0 + self.finger_thickness,
        );
        let y = self.pad_width / 2.0;
        let py = self.palm_width / 2.0;
        [
            (DVec3::new(inner, -y, back), DVec3::new(outer, y, tip)),
            (DVec3::new(-outer, -y, back), DVec3::new(-inner, y, tip)),
            (DVec3::new(-outer, -py, back), DVec3::new(outer, py, base)),
        ]
    }
}

impl Gripper {
    /// The gripper at `frame` with the jaws `width` apart, as one closed mesh in
    /// the object frame (not swept): both fingers, and the palm when `palm`. For
    /// pictures.
    pub fn body(
        &self,
        frame: &GraspFrame,
        width: f64,
        palm: bool,
    ) -> proximity3d_geometry::TriMesh {
        let tip = self.tip_z();
        let base = tip - self.finger_depth;
        let (inner, outer) = (width / 2.0, width / 2.0 + self.finger_thickness);
        let (y, py) = (self.pad_width / 2.0, self.palm_width / 2.0);
        let boxes = [
            (DVec3::new(inner, -y, base), DVec3::new(outer, y, tip)),
            (DVec3::new(-outer, -y, base), DVec3::new(-inner, y, tip)),
            (
                DVec3::new(-outer, -py, base - self.palm_depth),
                DVec3::new(outer, py, base),
            ),
        ];
        let mut out = proximity3d_geometry::TriMesh {
            vertices: Vec::new(),
            faces: Vec::new(),
        };
        for &(lo, hi) in &boxes[..if palm { 3 } else { 2 }] {
            let mut b = proximity3d_geometry::TriMesh::cuboid(lo, hi);
            for v in &mut b.vertices {
                *v = frame.to_object(*v);
            }
            out.append(&b);
        }
        out
    }
}

/// Where a grasp puts the gripper: its centre between the jaws, the unit axis the
/// jaws close along (finger 1 on its + side), and the unit approach, ⟂ the axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraspFrame {
    /// Centre between the jaws.
    pub center: DVec3,
    /// The closing axis x.
    pub axis: DVec3,
    /// The approach z.
    pub approach: DVec3,
}

impl GraspFrame {
    /// The binormal y = z × x, completing the right-handed frame (x, y, z).
    pub fn binormal(&self) -> DVec3 {
        self.approach.cross(self.axis)
    }

    /// A grasp-frame point in the object frame.
    pub fn to_object(&self, p: DVec3) -> DVec3 {
        self.center + p.x * self.axis + p.y * self.binormal() + p.z * self.approach
    }

    /// The rotation whose columns are x, y, z.
    pub fn rotation(&self) -> glam::DMat3 {
        glam::DMat3::from_cols(self.axis, self.binormal(), self.approach)
    }

    /// The frame with the approach turned by `angle` about the axis.
    pub fn turned(&self, angle: f64) -> GraspFrame {
        let q = glam::DQuat::from_axis_angle(self.axis, angle);
        GraspFrame {
            approach: q * self.approach,
            ..*self
        }
    }
}
