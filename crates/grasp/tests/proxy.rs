//! The proxies: hull, minimum box and axis-aligned box of sensed points.

use glam::{DMat3, DQuat, DVec3};
use proximity3d_geometry::{sample_surface, MeshBvh, TriMesh};
use proximity3d_grasp::proxy::{aabb, convex_hull, min_volume_box};

fn turned_box_points(half: DVec3, turn: DQuat, n: usize) -> Vec<DVec3> {
    let mut m = TriMesh::cuboid(-half, half);
    for v in &mut m.vertices {
        *v = turn * *v + DVec3::new(0.01, -0.02, 0.005);
    }
    sample_surface(&m, n, 4).points
}

#[test]
fn the_minimum_box_of_a_turned_box_is_that_box() {
    let half = DVec3::new(0.03, 0.02, 0.01);
    let turn = DQuat::from_euler(glam::EulerRot::XYZ, 0.4, -0.7, 1.1);
    let pts = turned_box_points(half, turn, 3000);
    let b = min_volume_box(&pts).unwrap();
    let want = 8.0 * half.x * half.y * half.z;
    // The hull's f32 face normals tilt the box by about 1e-7.
    assert!(
        b.volume() <= want * (1.0 + 1e-5) && b.volume() > want * 0.97,
        "{} against {want}",
        b.volume()
    );
    // Its axes are the box's, up to order and sign.
    let r = DMat3::from_quat(turn);
    for k in 0..3 {
        let a = b.axes.col(k);
        assert!((0..3).any(|j| a.dot(r.col(j)).abs() > 0.999), "{a}");
    }
    // The axis-aligned box of the same points is larger, and holds them all.
    let ab = aabb(&pts).unwrap();
    assert!(ab.volume() > 2.0 * b.volume());
    for (bx, name) in [(b, "min"), (ab, "aabb")] {
        for p in &pts {
            let q = bx.axes.transpose() * (*p - bx.center);
            assert!((q.abs() - bx.half).max_element() < 1e-9, "{name}: {q}");
        }
        let m = bx.mesh();
        assert!(m.report().watertight && m.signed_volume() > 0.0);
        assert!((m.signed_volume() - bx.volume()).abs() < 1e-9 * bx.volume().max(1e-12) + 1e-15);
    }
}

#[test]
fn the_hull_of_sphere_points_is_closed_and_contains_them() {
    let pts: Vec<DVec3> = (0..400)
        .map(|i| {
            // A Fibonacci sphere of radius 3 cm.
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / 400.0;
            let phi = i as f64 * std::f64::consts::PI * (3.0 - 5f64.sqrt());
            let r = (1.0 - z * z).sqrt();
            DVec3::new(r * phi.cos(), r * phi.sin(), z) * 0.03
        })
        .collect();
    let h = convex_hull(&pts).unwrap();
    let r = h.report();
    assert!(r.watertight && r.signed_volume > 0.0, "{r:?}");
    let ball = 4.0 / 3.0 * std::f64::consts::PI * 0.03f64.powi(3);
    assert!(
        r.signed_volume < ball && r.signed_volume > 0.95 * ball,
        "{}",
        r.signed_volume
    );
    let bvh = MeshBvh::new(h);
    assert!(pts
        .iter()
        .all(|p| bvh.distance(*p) < 1e-6 || bvh.contains(*p)));
}

#[test]
fn flat_or_too_few_points_are_refused() {
    let flat: Vec<DVec3> = (0..50)
        .map(|i| DVec3::new(i as f64 * 0.001, (i % 7) as f64 * 0.001, 0.0))
        .collect();
    assert!(convex_hull(&flat).is_err());
    assert!(min_volume_box(&flat).is_err());
    assert!(aabb(&flat).is_err());
    assert!(aabb(&flat[..3]).is_err());
    let mut nan = turned_box_points(DVec3::splat(0.01), DQuat::IDENTITY, 20);
    nan[5].x = f64::NAN;
    assert!(convex_hull(&nan).is_err());
}
