//! The shake test: a grasp executed in a rigid-body simulation (rapier3d), a
//! stronger check than ε. The open fingers close on the true object along the
//! grasp axis with a bounded grip force, then tugs of `tug_g` × the object's weight
//! pull it along ±x, ±y and ±z of the grasp frame, `tug_seconds` each, one after
//! another (the tugs of GraspGen's data tests). The grasp holds when both fingers
//! still touch the object at the end of every tug. There is no gravity besides
//! the tugs, and the gripper's palm stays where the plan put it.
//!
//! The object is a dynamic body with the true mesh as its collider (solid mass
//! properties at `density`); each finger is a box, the length of the finger and
//! the pad's width. The gripper is modelled as a vise: finger 2 is rigid where
//! it stopped on closing, and finger 1, on a prismatic joint to the palm, presses
//! toward it with a motor that closes at `closing_speed` with at most
//! `grip_force`. (Two independent force-controlled fingers would let any tug
//! along the axis carry the object and both fingers with it; a real gripper's
//! linkage keeps its fingers symmetric, so the object cannot drift along the axis
//! either.)

use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};

use crate::close::Closure;
use crate::gripper::{GraspFrame, Gripper};
use crate::object::GraspObject;
use crate::GraspError;

/// Settings of the shake test.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ShakeConfig {
    /// Most force each finger's motor pushes with (N). 20 N is the Robotiq
    /// 2F-85's lowest setting (its range is 20–235 N), the hardest case for a
    /// grasp that holds by friction.
    pub grip_force: f64,
    /// The object's mass per enclosed volume (kg/m³), for [`ShakeBody::new`].
    /// Household objects are mostly hollow: a 0.3 kg mug encloses about 0.6 l,
    /// so 500.
    pub density: f64,
    /// The tug's acceleration in g (the object's weight times this).
    pub tug_g: f64,
    /// How long each tug pulls (s).
    pub tug_seconds: f64,
    /// Time for the fingers to close and settle before the first tug (s).
    pub settle_seconds: f64,
    /// The motors' closing speed (m/s); the 2F-85 closes at 20–150 mm/s.
    pub closing_speed: f64,
    /// Gap between each finger and the surface when the test starts (m).
    pub start_gap: f64,
    /// The simulation's time step (s).
    pub dt: f64,
}

impl Default for ShakeConfig {
    fn default() -> Self {
        ShakeConfig {
            grip_force: 20.0,
            density: 500.0,
            tug_g: 1.0,
            tug_seconds: 0.5,
            settle_seconds: 0.3,
            closing_speed: 0.05,
            start_gap: 0.003,
            dt: 1.0 / 500.0,
        }
    }
}

impl ShakeConfig {
    /// Refuses a setting that is not a positive, finite number.
    pub fn validate(&self) -> Result<(), GraspError> {
        for (what, v) in [
            ("grip_force", self.grip_force),
            ("density", self.density),
            ("tug_seconds", self.tug_seconds),
            ("settle_seconds", self.settle_seconds),
            ("closing_speed", self.closing_speed),
            ("dt", self.dt),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(GraspError::Invalid {
                    what: format!("shake.{what}"),
                    reason: "must be a positive number".into(),
                });
            }
        }
        for (what, v) in [("tug_g", self.tug_g), ("start_gap", self.start_gap)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(GraspError::Invalid {
                    what: format!("shake.{what}"),
                    reason: "must be finite and ≥ 0".into(),
                });
            }
        }
        Ok(())
    }
}

/// What the shake test found.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ShakeResult {
    /// Both fingers touched the object at the end of every tug.
    pub held: bool,
    /// The first tug it was lost in (0–5: +x, −x, +y, −y, +z, −z of the grasp
    /// frame), or 6 when the fingers did not both touch it after closing.
    pub lost_at: Option<usize>,
    /// How far the object's centre of mass moved during the tugs (m).
    pub drift: f64,
    /// The object's mass (kg).
    pub mass: f64,
}

/// The object as the simulation holds it: convex parts (V-HACD) for contacts,
/// since a triangle mesh is a hollow shell that a squeezing finger can pass
/// through, and the solid mesh's own mass properties. Built once per object.
pub struct ShakeBody {
    shape: SharedShape,
    mass: MassProperties,
}

impl ShakeBody {
    /// Decomposes `object` and gives it `density` (kg/m³).
    pub fn new(object: &GraspObject, density: f64) -> Result<ShakeBody, GraspError> {
        if !(density.is_finite() && density > 0.0) {
            return Err(GraspError::Invalid {
                what: "shake.density".into(),
                reason: "must be a positive number".into(),
            });
        }
        let m = object.mesh();
        let points: Vec<Vec3> = m.vertices.iter().map(|v| v.as_vec3()).collect();
        // The parts' hulls from the mesh's own points, not the voxels' (closer
        // to the surface the fingers were placed on).
        let params = rapier3d::parry::transformation::vhacd::VHACDParameters {
            convex_hull_approximation: false,
            ..Default::default()
        };
        let shape = SharedShape::convex_decomposition_with_params(&points, &m.faces, &params);
        let mass = MassProperties::from_trimesh(density as f32, &points, &m.faces);
        Ok(ShakeBody { shape, mass })
    }

    /// Its mass (kg).
    pub fn mass(&self) -> f64 {
        self.mass.mass() as f64
    }
}

/// Runs the shake test of the gripper at `frame` on `body`, from `closure`: where
/// the jaws stopped on its object ([`crate::close::close`]).
pub fn shake(
    body: &ShakeBody,
    frame: &GraspFrame,
    closure: &Closure,
    g: &Gripper,
    cfg: &ShakeConfig,
) -> Result<ShakeResult, GraspError> {
    cfg.validate()?;
    let mut world = PhysicsWorld::new();
    world.gravity = Vec3::ZERO;
    world.integration_parameters.dt = cfg.dt as f32;
    // Tolerances scale with the length unit: objects here are about 0.1 m.
    world.integration_parameters.length_unit = 0.1;
    world.integration_parameters.num_solver_iterations = 8;
    let collider = ColliderBuilder::new(body.shape.clone())
        .mass_properties(body.mass)
        .friction(g.friction as f32);
    let (body_of_object, object_collider) = world.insert(RigidBodyBuilder::dynamic(), collider);

    let rotation = glam::Quat::from_mat3(&frame.rotation().as_mat3());
    let palm_pose = Pose::from_parts(frame.center.as_vec3(), rotation);
    let palm = world.insert_body(RigidBodyBuilder::fixed().pose(palm_pose));

    // The fingers: boxes the length of the finger and the pad's width, each
    // `start_gap` back from where it stopped on closing (the convex parts may
    // stand a little proud of the mesh; a finger that starts inside them would be
    // thrown off). Finger 2 is rigid there; finger 1 presses with the grip force,
    // carrying the object over to finger 2.
    let half = [
        g.finger_thickness / 2.0,
        g.pad_width / 2.0,
        g.finger_depth / 2.0,
    ]
    .map(|x| x as f32);
    let z = (g.tip_z() - g.finger_depth / 2.0) as f32;
    let along = |k: usize| closure.fingers[k].stop;
    let box_at = || ColliderBuilder::cuboid(half[0], half[1], half[2]).friction(g.friction as f32);
    let fixed_x = (along(1) - cfg.start_gap - g.finger_thickness / 2.0) as f32;
    let fixed = world.insert_collider(box_at().translation(Vec3::new(fixed_x, 0.0, z)), Some(palm));
    let travel = (2.0 * cfg.start_gap + closure.width).min(g.max_opening) as f32;
    let local = Vec3::new(
        (along(0) + cfg.start_gap + g.finger_thickness / 2.0) as f32,
        0.0,
        z,
    );
    let (body, pressing) = world.insert(
        RigidBodyBuilder::dynamic().pose(Pose::from_parts(palm_pose * local, rotation)),
        box_at().mass(0.05),
    );
    // The joint's coordinate is finger 1's travel toward finger 2.
    let joint = PrismaticJointBuilder::new(-Vec3::X)
        .local_anchor1(local)
        .local_anchor2(Vec3::ZERO)
        .limits([0.0, travel])
        // A velocity motor: the force c (v* − v), at most the grip force. Free, the
        // finger closes at v* = `closing_speed`; stalled on the object, c v* is ten
        // times the grip force, so it squeezes with exactly the grip force.
        .motor_model(MotorModel::ForceBased)
        .motor_velocity(
            cfg.closing_speed as f32,
            (10.0 * cfg.grip_force / cfg.closing_speed) as f32,
        )
        .motor_max_force(cfg.grip_force as f32)
        .contacts_enabled(false);
    world.insert_impulse_joint(palm, body, joint);
    let fingers = [pressing, fixed];
    let mass = world.bodies[body_of_object].mass() as f64;
    let touching = |w: &PhysicsWorld| {
        fingers.iter().all(|&f| {
            w.narrow_phase
                .contact_pair(object_collider, f)
                .is_some_and(|p| p.has_any_active_contact())
        })
    };
    let steps = |seconds: f64| (seconds / cfg.dt).ceil() as usize;
    for _ in 0..steps(cfg.settle_seconds) {
        world.step();
    }
    let start = world.bodies[body_of_object].center_of_mass();
    let mut lost_at = (!touching(&world)).then_some(6);
    let axes = [frame.axis, frame.binormal(), frame.approach];
    let weight = (mass * 9.81 * cfg.tug_g) as f32;
    for k in 0..6 {
        if lost_at.is_some() {
            break;
        }
        let dir = axes[k / 2].as_vec3() * if k % 2 == 0 { 1.0 } else { -1.0 };
        let body = &mut world.bodies[body_of_object];
        body.reset_forces(true);
        body.add_force(dir * weight, true);
        for _ in 0..steps(cfg.tug_seconds) {
            world.step();
        }
        if !touching(&world) {
            lost_at = Some(k);
        }
    }
    let end = world.bodies[body_of_object].center_of_mass();
    let drift = (end - start).length() as f64;
    if !drift.is_finite() {
        return Err(GraspError::Invalid {
            what: "shake".into(),
            reason: "the simulation diverged".into(),
        });
    }
    Ok(ShakeResult {
        held: lost_at.is_none(),
        lost_at,
        drift,
        mass,
    })
}
