//! Signed distance functions of primitives and their compositions (negative
//! inside). The procedural shapes are built from these and meshed with
//! [`crate::isosurface`].

use glam::{DMat3, DVec2, DVec3};

use crate::aabb::Aabb;

/// A signed distance tree. Primitives sit at the origin in their own frame.
#[derive(Debug, Clone, PartialEq)]
pub enum Sdf {
    /// A ball.
    Sphere {
        /// Radius.
        r: f64,
    },
    /// A box of half-extents `h`.
    Cuboid {
        /// Half-extents.
        h: DVec3,
    },
    /// A box of half-extents `h` with edges rounded by `r` (`r` ≤ min h).
    RoundBox {
        /// Half-extents.
        h: DVec3,
        /// Edge radius.
        r: f64,
    },
    /// A capped cylinder along z: radius `r`, half-height `h`.
    Cylinder {
        /// Radius.
        r: f64,
        /// Half-height.
        h: f64,
    },
    /// A capped cone along z from radius `r0` at z = −h to `r1` at z = +h.
    Cone {
        /// Radius at z = −h.
        r0: f64,
        /// Radius at z = +h.
        r1: f64,
        /// Half-height.
        h: f64,
    },
    /// A segment from `a` to `b` swept by a ball of radius `r`.
    Capsule {
        /// One end.
        a: DVec3,
        /// The other end.
        b: DVec3,
        /// Radius.
        r: f64,
    },
    /// A torus in the xy-plane: major radius `big`, tube radius `small`.
    Torus {
        /// Major radius.
        big: f64,
        /// Tube radius.
        small: f64,
    },
    /// A tube along z: outer and inner radius, half-height.
    Ring {
        /// Outer radius.
        outer: f64,
        /// Inner radius.
        inner: f64,
        /// Half-height.
        h: f64,
    },
    /// A superquadric of half-extents `h` and shape exponents `e1` (z), `e2` (xy).
    /// Its distance is radial, not Euclidean: see [`Sdf::lipschitz`].
    Superquadric {
        /// Half-extents.
        h: DVec3,
        /// Exponent along z.
        e1: f64,
        /// Exponent in the xy-plane.
        e2: f64,
    },
    /// A simple polygon in the xy-plane (counter-clockwise), extruded to ±h in z.
    Extrusion {
        /// The outline (counter-clockwise).
        polygon: Vec<DVec2>,
        /// Half-height.
        h: f64,
    },
    /// `inner` rotated by `rot` and moved by `t`: evaluates inner(rotᵀ(p − t)).
    Transform {
        /// The shape moved.
        inner: Box<Sdf>,
        /// Its rotation.
        rot: DMat3,
        /// Its translation.
        t: DVec3,
    },
    /// The union of the shapes.
    Union(Vec<Sdf>),
    /// A union with the seams filleted over width `k`.
    SmoothUnion {
        /// One shape.
        a: Box<Sdf>,
        /// The other.
        b: Box<Sdf>,
        /// Fillet width.
        k: f64,
    },
    /// `a` minus `b`.
    Difference {
        /// The shape cut from.
        a: Box<Sdf>,
        /// The shape cut away.
        b: Box<Sdf>,
    },
    /// What `a` and `b` share.
    Intersection {
        /// One shape.
        a: Box<Sdf>,
        /// The other.
        b: Box<Sdf>,
    },
    /// A hollow version of `inner` with walls of thickness `t` (centred on its surface).
    Shell {
        /// The shape hollowed.
        inner: Box<Sdf>,
        /// Wall thickness.
        t: f64,
    },
}

impl Sdf {
    /// This shape rotated by `rot` and moved by `t`.
    pub fn at(self, rot: DMat3, t: DVec3) -> Sdf {
        Sdf::Transform {
            inner: Box::new(self),
            rot,
            t,
        }
    }

    /// This shape minus `b`.
    pub fn minus(self, b: Sdf) -> Sdf {
        Sdf::Difference {
            a: Box::new(self),
            b: Box::new(b),
        }
    }

    /// The signed distance at `p` (negative inside).
    pub fn eval(&self, p: DVec3) -> f64 {
        match self {
            Sdf::Sphere { r } => p.length() - r,
            Sdf::Cuboid { h } => {
                let d = p.abs() - *h;
                d.max(DVec3::ZERO).length() + d.max_element().min(0.0)
            }
            Sdf::RoundBox { h, r } => {
                let d = p.abs() - (*h - DVec3::splat(*r));
                d.max(DVec3::ZERO).length() + d.max_element().min(0.0) - r
            }
            Sdf::Cylinder { r, h } => {
                let d = DVec2::new(p.truncate().length() - r, p.z.abs() - h);
                d.max(DVec2::ZERO).length() + d.max_element().min(0.0)
            }
            Sdf::Cone { r0, r1, h } => capped_cone(p, *h, *r0, *r1),
            Sdf::Capsule { a, b, r } => {
                let (pa, ba) = (p - *a, *b - *a);
                let t = (pa.dot(ba) / ba.length_squared().max(1e-300)).clamp(0.0, 1.0);
                (pa - ba * t).length() - r
            }
            Sdf::Torus { big, small } => {
                DVec2::new(p.truncate().length() - big, p.z).length() - small
            }
            Sdf::Ring { outer, inner, h } => {
                let rr = p.truncate().length();
                let radial = (rr - outer).max(inner - rr);
                let d = DVec2::new(radial, p.z.abs() - h);
                d.max(DVec2::ZERO).length() + d.max_element().min(0.0)
            }
            Sdf::Superquadric { h, e1, e2 } => {
                let q = (p / *h).abs();
                let f =
                    (q.x.powf(2.0 / e2) + q.y.powf(2.0 / e2)).powf(e2 / e1) + q.z.powf(2.0 / e1);
                let lambda = f.powf(e1 / 2.0);
                let r = p.length();
                if lambda <= 1e-12 {
                    return -h.min_element();
                }
                // Radial distance to the surface point on the ray through p.
                r * (1.0 - 1.0 / lambda)
            }
            Sdf::Extrusion { polygon, h } => {
                let d2 = polygon_sdf(polygon, p.truncate());
                let w = DVec2::new(d2, p.z.abs() - h);
                w.max_element().min(0.0) + w.max(DVec2::ZERO).length()
            }
            Sdf::Transform { inner, rot, t } => inner.eval(rot.transpose() * (p - *t)),
            Sdf::Union(v) => v.iter().map(|s| s.eval(p)).fold(f64::INFINITY, f64::min),
            Sdf::SmoothUnion { a, b, k } => {
                let (da, db) = (a.eval(p), b.eval(p));
                let hh = (0.5 + 0.5 * (db - da) / k).clamp(0.0, 1.0);
                db + (da - db) * hh - k * hh * (1.0 - hh)
            }
            Sdf::Difference { a, b } => a.eval(p).max(-b.eval(p)),
            Sdf::Intersection { a, b } => a.eval(p).max(b.eval(p)),
            Sdf::Shell { inner, t } => inner.eval(p).abs() - 0.5 * t,
        }
    }

    /// A conservative bounding box.
    pub fn bounds(&self) -> Aabb {
        let sym = |h: DVec3| Aabb::new(-h, h);
        match self {
            Sdf::Sphere { r } => sym(DVec3::splat(*r)),
            Sdf::Cuboid { h } | Sdf::RoundBox { h, .. } | Sdf::Superquadric { h, .. } => sym(*h),
            Sdf::Cylinder { r, h } => sym(DVec3::new(*r, *r, *h)),
            Sdf::Cone { r0, r1, h } => sym(DVec3::new(r0.max(*r1), r0.max(*r1), *h)),
            Sdf::Capsule { a, b, r } => Aabb::new(a.min(*b), a.max(*b)).expand(*r),
            Sdf::Torus { big, small } => sym(DVec3::new(big + small, big + small, *small)),
            Sdf::Ring { outer, h, .. } => sym(DVec3::new(*outer, *outer, *h)),
            Sdf::Extrusion { polygon, h } => {
                let mut b = Aabb::EMPTY;
                for q in polygon {
                    b.grow(DVec3::new(q.x, q.y, -h));
                    b.grow(DVec3::new(q.x, q.y, *h));
                }
                b
            }
            Sdf::Transform { inner, rot, t } => {
                let b = inner.bounds();
                let mut out = Aabb::EMPTY;
                for k in 0..8 {
                    let c = DVec3::new(
                        if k & 1 == 0 { b.min.x } else { b.max.x },
                        if k & 2 == 0 { b.min.y } else { b.max.y },
                        if k & 4 == 0 { b.min.z } else { b.max.z },
                    );
                    out.grow(*rot * c + *t);
                }
                out
            }
            Sdf::Union(v) => v.iter().fold(Aabb::EMPTY, |b, s| b.union(&s.bounds())),
            Sdf::SmoothUnion { a, b, k } => a.bounds().union(&b.bounds()).expand(*k),
            Sdf::Difference { a, .. } => a.bounds(),
            Sdf::Intersection { a, b } => {
                let (x, y) = (a.bounds(), b.bounds());
                Aabb::new(x.min.max(y.min), x.max.min(y.max))
            }
            Sdf::Shell { inner, t } => inner.bounds().expand(*t),
        }
    }

    /// A bound on |∇f|: 1 for exact distances and their min/max; superquadrics
    /// have a radial distance, which can change faster.
    pub fn lipschitz(&self) -> f64 {
        match self {
            Sdf::Superquadric { h, .. } => 2.0 * h.max_element() / h.min_element(),
            Sdf::Transform { inner, .. } | Sdf::Shell { inner, .. } => inner.lipschitz(),
            Sdf::Union(v) => v.iter().map(|s| s.lipschitz()).fold(1.0, f64::max),
            Sdf::SmoothUnion { a, b, .. }
            | Sdf::Difference { a, b }
            | Sdf::Intersection { a, b } => a.lipschitz().max(b.lipschitz()),
            _ => 1.0,
        }
    }
}

/// Inigo Quilez's exact capped cone.
fn capped_cone(p: DVec3, h: f64, r1: f64, r2: f64) -> f64 {
    let q = DVec2::new(p.truncate().length(), p.z);
    let k1 = DVec2::new(r2, h);
    let k2 = DVec2::new(r2 - r1, 2.0 * h);
    let ca = DVec2::new(
        q.x - q.x.min(if q.y < 0.0 { r1 } else { r2 }),
        q.y.abs() - h,
    );
    let cb = q - k1 + k2 * ((k1 - q).dot(k2) / k2.length_squared()).clamp(0.0, 1.0);
    let s = if cb.x < 0.0 && ca.y < 0.0 { -1.0 } else { 1.0 };
    s * ca.length_squared().min(cb.length_squared()).sqrt()
}

/// Exact signed distance to a simple polygon (negative inside).
pub fn polygon_sdf(poly: &[DVec2], p: DVec2) -> f64 {
    let n = poly.len();
    let mut d = f64::INFINITY;
    let mut inside = false;
    for i in 0..n {
        let (a, b) = (poly[i], poly[(i + 1) % n]);
        let (e, w) = (b - a, p - a);
        let t = (w.dot(e) / e.length_squared().max(1e-300)).clamp(0.0, 1.0);
        d = d.min((w - e * t).length_squared());
        if (a.y > p.y) != (b.y > p.y) && p.x < a.x + (p.y - a.y) / (b.y - a.y) * (b.x - a.x) {
            inside = !inside;
        }
    }
    if inside {
        -d.sqrt()
    } else {
        d.sqrt()
    }
}
