//! The components figures against hand-built cases.

use glam::DVec3;
use proximity3d_geometry::metrics::{evaluate, MetricOptions};
use proximity3d_geometry::TriMesh;

/// An axis-aligned closed box from `lo` to `hi`.
fn cube(lo: DVec3, hi: DVec3) -> TriMesh {
    TriMesh::cuboid(lo, hi)
}

#[test]
fn one_piece_is_one_component_and_two_pieces_split_the_area() {
    let gt = cube(DVec3::splat(-0.05), DVec3::splat(0.05));
    let opts = MetricOptions {
        points: 512,
        emd_points: 64,
        ..Default::default()
    };
    let one = evaluate(&gt, &gt, &opts).unwrap();
    assert_eq!(one.components, 1);
    assert!((one.largest_component - 1.0).abs() < 1e-12);
    // The box and a small cube of side 0.02 beside it: areas 0.06 and 0.0024.
    let mut two = gt.clone();
    two.append(&cube(
        DVec3::new(0.06, 0.0, 0.0),
        DVec3::new(0.08, 0.02, 0.02),
    ));
    let m = evaluate(&two, &gt, &opts).unwrap();
    assert_eq!(m.components, 2);
    let want = 0.06 / (0.06 + 0.0024);
    assert!(
        (m.largest_component - want).abs() < 1e-9,
        "{}",
        m.largest_component
    );
}
