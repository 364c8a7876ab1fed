//! Whether the open gripper, swept along its approach, hits the object.

use parry3d::math::{Isometry, Translation, Vector};
use parry3d::na::{Matrix3, Rotation3, UnitQuaternion};
use parry3d::query::intersection_test;
use parry3d::shape::Cuboid;

use crate::gripper::{GraspFrame, Gripper};
use crate::object::GraspObject;

/// Whether any of the gripper's swept boxes ([`Gripper::swept_boxes`]) meets the
/// object's surface (parry3d's box–mesh test) or lies inside it.
///
/// Each long swept box is cut along the approach into pieces about as long as it
/// is wide, tips first: a turned box's bounding box, which the mesh tree is
/// searched with, is then tight, and a collision near the fingertips (the usual
/// one) ends the search early. Planning takes half the time it did with whole
/// boxes (grasp-bench, BENCHMARKS.md).
pub fn collides(object: &GraspObject, frame: &GraspFrame, g: &Gripper) -> bool {
    let r = frame.rotation();
    let m = Matrix3::from_fn(|i, j| r.col(j)[i] as f32);
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m));
    let mut pieces = Vec::new();
    for (lo, hi) in g.swept_boxes() {
        let size = hi - lo;
        let n = (size.z / size.x.max(size.y)).ceil().max(1.0) as usize;
        for k in 0..n {
            // From the tip (hi.z) back.
            let (z1, z0) = (
                hi.z - size.z * k as f64 / n as f64,
                hi.z - size.z * (k + 1) as f64 / n as f64,
            );
            pieces.push((
                k,
                glam::DVec3::new(lo.x, lo.y, z0),
                glam::DVec3::new(hi.x, hi.y, z1),
            ));
        }
    }
    pieces.sort_by_key(|p| p.0);
    pieces.iter().any(|&(_, lo, hi)| {
        let centre = frame.to_object((lo + hi) / 2.0);
        let half = (hi - lo) / 2.0;
        let pose = Isometry::from_parts(
            Translation::new(centre.x as f32, centre.y as f32, centre.z as f32),
            rotation,
        );
        let cuboid = Cuboid::new(Vector::new(half.x as f32, half.y as f32, half.z as f32));
        let hit = intersection_test(&pose, &cuboid, &Isometry::identity(), object.collider())
            .unwrap_or(true);
        // A box wholly inside the object touches no triangle: its centre is inside.
        hit || object.bvh().contains(centre)
    })
}
