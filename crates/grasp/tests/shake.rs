//! The shake test: a box held across its faces survives the tugs, without
//! friction or against a weak grip it slides out, a ball pinched outside the
//! friction cone is squeezed out, and the mass is the solid's.

use glam::DVec3;
use proximity3d_geometry::procedural::mesh_sdf;
use proximity3d_geometry::sdf::Sdf;
use proximity3d_geometry::TriMesh;
use proximity3d_grasp::close::close;
use proximity3d_grasp::{
    shake, GraspFrame, GraspObject, Gripper, ShakeBody, ShakeConfig, ShakeResult,
};

fn cuboid(x: f64, y: f64, z: f64) -> TriMesh {
    let h = DVec3::new(x, y, z) / 2.0;
    TriMesh::cuboid(-h, h)
}

/// Closes the jaws at `frame` on `m`, then shakes.
fn run(m: &TriMesh, frame: &GraspFrame, g: &Gripper, cfg: &ShakeConfig) -> Option<ShakeResult> {
    let object = GraspObject::new("box", m.clone()).unwrap();
    let closure = close(&object, frame, g)?;
    let body = ShakeBody::new(&object, cfg.density).unwrap();
    Some(shake(&body, frame, &closure, g, cfg).unwrap())
}

/// Closing along x, approaching from +z (the palm above the box).
fn across_x(center: DVec3) -> GraspFrame {
    GraspFrame {
        center,
        axis: DVec3::X,
        approach: -DVec3::Z,
    }
}

#[test]
fn a_box_held_across_its_faces_survives_the_tugs() {
    let m = cuboid(0.05, 0.04, 0.04);
    let g = Gripper::default();
    let cfg = ShakeConfig::default();
    let r = run(&m, &across_x(DVec3::ZERO), &g, &cfg).unwrap();
    assert!(r.held, "{r:?}");
    assert!(r.drift < 0.002, "{r:?}");
    // The solid's mass: 80 cm³ at 500 kg/m³.
    assert!((r.mass - 0.04).abs() < 1e-3, "{r:?}");
    // Deterministic.
    let again = run(&m, &across_x(DVec3::ZERO), &g, &cfg).unwrap();
    assert_eq!(again, r);
}

#[test]
fn without_friction_the_box_slides_out() {
    let m = cuboid(0.05, 0.04, 0.04);
    let g = Gripper {
        friction: 0.0,
        ..Gripper::default()
    };
    let r = run(&m, &across_x(DVec3::ZERO), &g, &ShakeConfig::default()).unwrap();
    assert!(!r.held, "{r:?}");
}

#[test]
fn a_heavy_box_slips_from_a_weak_grip() {
    // 2 kg (at 10,000 kg/m³) against 2 × 0.5 × 2 N of friction.
    let m = cuboid(0.05, 0.04, 0.1);
    let cfg = ShakeConfig {
        density: 10_000.0,
        grip_force: 2.0,
        ..ShakeConfig::default()
    };
    let r = run(&m, &across_x(DVec3::ZERO), &Gripper::default(), &cfg).unwrap();
    assert!(!r.held, "{r:?}");
}

#[test]
fn a_ball_pinched_above_its_equator_is_squeezed_out() {
    // Pads from 1.7 cm above the centre of a 3 cm ball: the contact normals lean
    // 34° from the axis, outside the 27° friction cone of μ = 0.5.
    let ball = mesh_sdf(&Sdf::Sphere { r: 1.0 }, 40, 0.06);
    let g = Gripper::default();
    let frame = across_x(DVec3::new(0.0, 0.0, 0.036));
    let r = run(&ball, &frame, &g, &ShakeConfig::default()).unwrap();
    assert!(!r.held, "{r:?}");
    // At the equator it holds.
    let r = run(&ball, &across_x(DVec3::ZERO), &g, &ShakeConfig::default()).unwrap();
    assert!(r.held, "{r:?}");
    // Beside the ball, the jaws close on nothing.
    let away = across_x(DVec3::new(0.0, 0.1, 0.0));
    assert!(run(&ball, &away, &g, &ShakeConfig::default()).is_none());
}

#[test]
fn bad_settings_are_refused() {
    let m = cuboid(0.05, 0.04, 0.04);
    let cfg = ShakeConfig {
        grip_force: f64::NAN,
        ..ShakeConfig::default()
    };
    let object = GraspObject::new("box", m.clone()).unwrap();
    let frame = across_x(DVec3::ZERO);
    let g = Gripper::default();
    let closure = close(&object, &frame, &g).unwrap();
    let body = ShakeBody::new(&object, 500.0).unwrap();
    let e = shake(&body, &frame, &closure, &g, &cfg)
        .unwrap_err()
        .to_string();
    assert!(e.contains("shake.grip_force"), "{e}");
}
