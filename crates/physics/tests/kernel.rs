//! The triangle potential integral against its closed form at the centroid and
//! against brute-force quadrature everywhere else.

use glam::DVec3;
use proptest::prelude::*;
use proximity3d_physics::kernel::{triangle_integral, PanelGeometry, FAR_CENTROID, FAR_QUADRATURE};

/// ∫_T 1/|p − r'| dA' by the three-point rule on 4^level congruent sub-triangles.
fn brute(p: DVec3, tri: [DVec3; 3], level: u32) -> f64 {
    if level == 0 {
        let g = PanelGeometry::new(tri);
        let [a, b, c] = tri;
        let q = |u: f64, v: f64| 1.0 / (p - (a * (1.0 - u - v) + b * u + c * v)).length();
        return g.area
            * (q(1.0 / 6.0, 1.0 / 6.0) + q(2.0 / 3.0, 1.0 / 6.0) + q(1.0 / 6.0, 2.0 / 3.0))
            / 3.0;
    }
    let [a, b, c] = tri;
    let (ab, bc, ca) = ((a + b) / 2.0, (b + c) / 2.0, (c + a) / 2.0);
    [[a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca]]
        .into_iter()
        .map(|t| brute(p, t, level - 1))
        .sum()
}

fn v(x: f64, y: f64, z: f64) -> DVec3 {
    DVec3::new(x, y, z)
}

#[test]
fn equilateral_centroid_closed_form() {
    // At the centroid of an equilateral triangle of side s: √3 s ln(2 + √3).
    let s = 0.7;
    let tri = [
        v(0.0, 0.0, 0.0),
        v(s, 0.0, 0.0),
        v(s / 2.0, s * 3f64.sqrt() / 2.0, 0.0),
    ];
    let c = (tri[0] + tri[1] + tri[2]) / 3.0;
    let want = 3f64.sqrt() * s * (2.0 + 3f64.sqrt()).ln();
    assert!((triangle_integral(c, &tri) - want).abs() < 1e-12 * want);
    // Both orientations give the same integral.
    let rev = [tri[0], tri[2], tri[1]];
    assert!((triangle_integral(c, &rev) - want).abs() < 1e-12 * want);
}

#[test]
fn far_field_rules_are_accurate_at_their_thresholds() {
    let tri = [v(0.0, 0.0, 0.0), v(1.0, 0.1, 0.0), v(0.3, 0.8, 0.05)];
    let g = PanelGeometry::new(tri);
    for dir in [
        v(1.0, 0.0, 0.0),
        v(0.0, 0.0, 1.0),
        v(0.6, 0.0, 0.8),
        v(-0.3, -0.9, 0.3),
    ] {
        for ratio in [FAR_QUADRATURE * 1.001, FAR_CENTROID * 1.001, 30.0] {
            let p = g.centroid + dir.normalize() * ratio * g.diameter;
            let exact = triangle_integral(p, &tri) / g.area;
            let rule = g.mean_inverse_distance(p);
            let err = (rule - exact).abs() / exact;
            let tol = if ratio < FAR_CENTROID { 1e-4 } else { 5e-4 };
            assert!(err < tol, "ratio {ratio}, direction {dir}: {err:.2e}");
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    #[test]
    fn exact_matches_brute_force(
        c in prop::array::uniform3(prop::array::uniform3(-1.0f64..1.0)),
        p in prop::array::uniform3(-2.0f64..2.0),
    ) {
        let tri = c.map(|[x, y, z]| v(x, y, z));
        let g = PanelGeometry::new(tri);
        prop_assume!(g.area > 0.05 && g.area / (g.diameter * g.diameter) > 0.1);
        let p = v(p[0], p[1], p[2]);
        // Keep brute force converged: the point at least 0.15 diameters off the panel's plane.
        let n = (tri[1] - tri[0]).cross(tri[2] - tri[0]).normalize();
        prop_assume!((p - tri[0]).dot(n).abs() > 0.15 * g.diameter);
        let exact = triangle_integral(p, &tri);
        let reference = brute(p, tri, 6);
        prop_assert!((exact - reference).abs() < 2e-5 * reference, "{exact} against {reference}");
    }

    #[test]
    fn in_plane_points_outside_and_inside(
        u in -1.0f64..2.0, w in -1.0f64..2.0,
    ) {
        // Points in the triangle's own plane, where only the logarithms remain.
        let tri = [v(0.0, 0.0, 0.0), v(1.0, 0.0, 0.0), v(0.2, 0.9, 0.0)];
        let p = tri[0] + (tri[1] - tri[0]) * u + (tri[2] - tri[0]) * w;
        let exact = triangle_integral(p, &tri);
        prop_assert!(exact.is_finite() && exact > 0.0);
        // Off the panel, brute force converges; on it, compare with a point 1e-9 above.
        let inside = u > 0.0 && w > 0.0 && u + w < 1.0;
        let reference = if inside {
            triangle_integral(p + DVec3::Z * 1e-9, &tri)
        } else {
            let d = [(tri[0], tri[1]), (tri[1], tri[2]), (tri[2], tri[0])]
                .iter()
                .map(|&(a, b)| proximity3d_geometry::bvh::closest_on_triangle(p, a, b, b).distance(p))
                .fold(f64::INFINITY, f64::min);
            prop_assume!(d > 0.1);
            brute(p, tri, 6)
        };
        prop_assert!((exact - reference).abs() < 2e-5 * reference, "{exact} against {reference}");
    }
}
