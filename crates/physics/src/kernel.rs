//! The potential integral of a uniformly charged flat triangle: the boundary-element
//! kernel, exact near a panel and by quadrature far from it.
//!
//! Written by hand: this is the one formula every collocation BEM needs, and no
//! maintained crate provides it for single-layer triangles.

use glam::DVec3;

/// The distance, in panel diameters, beyond which a panel is one point charge at its
/// centroid (the error is below 5e-4 relative there; tests/kernel.rs).
pub const FAR_CENTROID: f64 = 12.0;
/// The distance, in panel diameters, beyond which the three-point rule replaces the
/// exact integral (below 1e-4 relative; tests/kernel.rs).
pub const FAR_QUADRATURE: f64 = 4.0;

/// ∫_T dA' / |p − r'| over the flat triangle `tri`, exactly (Wilton et al. 1984,
/// "Potential integrals for uniform and linear source distributions on polygonal and
/// polyhedral domains"). Metres; finite everywhere, including on the triangle.
pub fn triangle_integral(p: DVec3, tri: &[DVec3; 3]) -> f64 {
    let [a, b, c] = *tri;
    let n = (b - a).cross(c - a);
    let twice_area = n.length();
    if twice_area == 0.0 {
        return 0.0;
    }
    let n = n / twice_area;
    let d = (p - a).dot(n);
    let ad = d.abs();
    let rho = p - d * n;
    let mut sum = 0.0;
    for (s, e) in [(a, b), (b, c), (c, a)] {
        let edge = e - s;
        let len = edge.length();
        let t_hat = edge / len;
        // In-plane outward normal of the edge (the triangle turns counter-clockwise
        // about n, so the interior lies on n × t̂).
        let u = t_hat.cross(n);
        let l_minus = (s - rho).dot(t_hat);
        let l_plus = (e - rho).dot(t_hat);
        // Signed distance from the projected point to the edge's line, > 0 inside.
        let t0 = (s - rho).dot(u);
        let r0_sq = t0 * t0 + d * d;
        let r_minus = (s - p).length();
        let r_plus = (e - p).length();
        if t0.abs() > 1e-14 * len {
            // ln((R⁺ + l⁺)/(R⁻ + l⁻)), in whichever of its two equal forms avoids
            // cancellation ((R + l)(R − l) = R0² along an edge).
            let log = if l_plus + l_minus >= 0.0 {
                ((r_plus + l_plus) / (r_minus + l_minus)).ln()
            } else {
                ((r_minus - l_minus) / (r_plus - l_plus)).ln()
            };
            sum += t0 * log;
        }
        if ad > 1e-14 * len {
            sum -= ad
                * ((t0 * l_plus / (r0_sq + ad * r_plus)).atan()
                    - (t0 * l_minus / (r0_sq + ad * r_minus)).atan());
        }
    }
    sum
}

/// A panel's geometry as the assembly needs it.
#[derive(Debug, Clone, Copy)]
pub struct PanelGeometry {
    /// The three corners, counter-clockwise about the outward normal.
    pub corners: [DVec3; 3],
    /// The centroid: the collocation point.
    pub centroid: DVec3,
    /// Area (m²).
    pub area: f64,
    /// The longest edge (m): the panel's size for the near/far test.
    pub diameter: f64,
}

impl PanelGeometry {
    /// The geometry of the triangle `corners`.
    pub fn new(corners: [DVec3; 3]) -> Self {
        let [a, b, c] = corners;
        PanelGeometry {
            corners,
            centroid: (a + b + c) / 3.0,
            area: 0.5 * (b - a).cross(c - a).length(),
            diameter: (b - a).length().max((c - b).length()).max((a - c).length()),
        }
    }

    /// The mean of 1/|p − r'| over the panel: exact near it, a three-point rule at
    /// moderate range and the centroid far away.
    pub fn mean_inverse_distance(&self, p: DVec3) -> f64 {
        let r = (p - self.centroid).length();
        if r > FAR_CENTROID * self.diameter {
            1.0 / r
        } else if r > FAR_QUADRATURE * self.diameter {
            // Strang–Fix three-point rule, exact for quadratics.
            let [a, b, c] = self.corners;
            let q = |u: f64, v: f64| {
                let x = a * (1.0 - u - v) + b * u + c * v;
                1.0 / (p - x).length()
            };
            (q(1.0 / 6.0, 1.0 / 6.0) + q(2.0 / 3.0, 1.0 / 6.0) + q(1.0 / 6.0, 2.0 / 3.0)) / 3.0
        } else {
            triangle_integral(p, &self.corners) / self.area
        }
    }
}
