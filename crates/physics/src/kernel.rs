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
    match Edges::new(tri) {
        Some(e) => e.integral(p),
        None => 0.0,
    }
}

/// What the closed form needs of a triangle, computed once per panel.
#[derive(Debug, Clone, Copy)]
struct Edges {
    /// Unit normal (the corners turn counter-clockwise about it).
    normal: DVec3,
    /// A corner on the plane.
    origin: DVec3,
    /// Each edge's start and end corner, unit tangent t̂, in-plane outward normal
    /// u = t̂ × n, and length.
    edges: [(DVec3, DVec3, DVec3, DVec3, f64); 3],
}

impl Edges {
    fn new(tri: &[DVec3; 3]) -> Option<Self> {
        let [a, b, c] = *tri;
        let n = (b - a).cross(c - a);
        let twice_area = n.length();
        if twice_area == 0.0 {
            return None;
        }
        let normal = n / twice_area;
        let edge = |s: DVec3, e: DVec3| {
            let len = (e - s).length();
            let t_hat = (e - s) / len;
            // The interior lies on n × t̂, so t̂ × n points out of the triangle.
            (s, e, t_hat, t_hat.cross(normal), len)
        };
        Some(Edges {
            normal,
            origin: a,
            edges: [edge(a, b), edge(b, c), edge(c, a)],
        })
    }

    fn integral(&self, p: DVec3) -> f64 {
        let d = (p - self.origin).dot(self.normal);
        let ad = d.abs();
        let rho = p - d * self.normal;
        let mut sum = 0.0;
        for &(s, e, t_hat, u, len) in &self.edges {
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
    /// The three-point rule's points.
    points: [DVec3; 3],
    /// The closed form's per-panel part (`None` for a degenerate triangle).
    edges: Option<Edges>,
}

impl PanelGeometry {
    /// The geometry of the triangle `corners`.
    pub fn new(corners: [DVec3; 3]) -> Self {
        let [a, b, c] = corners;
        let at = |u: f64, v: f64| a * (1.0 - u - v) + b * u + c * v;
        PanelGeometry {
            corners,
            centroid: (a + b + c) / 3.0,
            area: 0.5 * (b - a).cross(c - a).length(),
            diameter: (b - a).length().max((c - b).length()).max((a - c).length()),
            points: [
                at(1.0 / 6.0, 1.0 / 6.0),
                at(2.0 / 3.0, 1.0 / 6.0),
                at(1.0 / 6.0, 2.0 / 3.0),
            ],
            edges: Edges::new(&corners),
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
            self.points
                .iter()
                .map(|x| 1.0 / (p - *x).length())
                .sum::<f64>()
                / 3.0
        } else {
            self.edges.map_or(0.0, |e| e.integral(p)) / self.area
        }
    }
}
