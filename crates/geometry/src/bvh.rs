//! A bounding-volume hierarchy over a triangle mesh, and the queries the project
//! needs from it: first-hit rays, closest points and unsigned distance, the fast
//! generalized winding number (Barill et al. 2018) and signed distance.
//!
//! Written here rather than taken from obvhs or parry3d: one tree has to carry the
//! ray path (f32, the hottest code in the project), exact f64 closest points, and
//! the per-node dipole moments of the fast winding number, which neither crate has.
//! `bench/proximity3d-bench` measures the ray path against both and against Embree
//! (docs/design.md, "Ray casting").

use glam::{DMat3, DVec3, Vec3};
use rayon::prelude::*;

use crate::aabb::Aabb;
use crate::mesh::TriMesh;

/// A node: an f32 box (rounded outward) and either two children at
/// `first, first + 1` (`count == 0`) or `count` triangles from `first`.
#[derive(Debug, Clone, Copy)]
#[repr(C, align(32))]
struct Node {
    min: [f32; 3],
    first: u32,
    max: [f32; 3],
    count: u32,
}

/// Order-2 expansion of a node's triangles for the fast winding number.
#[derive(Debug, Clone, Copy)]
struct Dipole {
    /// Area-weighted centroid p̃.
    p: DVec3,
    /// Σ a_t n_t.
    n: DVec3,
    /// Σ a_t (c_t − p̃) n_tᵀ.
    m: DMat3,
    /// Radius of a ball around p̃ that holds the node's triangles.
    r: f64,
}

/// First hit of a ray.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RayHit {
    /// Distance along the (unit) direction, in the mesh's units.
    pub t: f32,
    /// The face hit.
    pub face: u32,
    /// Barycentric coordinates of the hit in the face (weights of v1 and v2).
    pub u: f32,
    /// (see `u`)
    pub v: f32,
}

/// Closest point on the surface.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClosestPoint {
    /// The closest point.
    pub point: DVec3,
    /// Its distance from the query.
    pub distance: f64,
    /// The face it lies on.
    pub face: u32,
}

/// A mesh with its BVH. Build once, query from many threads.
pub struct MeshBvh {
    mesh: TriMesh,
    nodes: Vec<Node>,
    /// Face index of each leaf slot.
    order: Vec<u32>,
    /// The ray path: this tree collapsed to four-wide nodes (crate::bvh4).
    rays: crate::bvh4::Bvh4,
    dipoles: Vec<Dipole>,
}

const LEAF_MAX: usize = 4;
/// Traversal stack size; the build keeps the depth below half of it.
const STACK: usize = 128;
/// Past this depth the build splits at the object median, which bounds the depth.
const SAH_MAX_DEPTH: usize = 40;
const BINS: usize = 16;

/// Accuracy of the winding-number far field: a node is approximated when the query
/// is farther than β times its radius (Barill et al. use β = 2; 2.5 with the order-2 term keeps |Δw| below about 0.03 on the test shapes).
pub const WINDING_BETA: f64 = 2.5;

impl MeshBvh {
    /// Builds the tree with a binned surface-area heuristic.
    pub fn new(mesh: TriMesh) -> Self {
        let nf = mesh.faces.len();
        let boxes: Vec<Aabb> = (0..nf)
            .map(|f| Aabb::from_points(&mesh.triangle(f)))
            .collect();
        let centroids: Vec<DVec3> = boxes.iter().map(|b| b.center()).collect();
        let mut order: Vec<u32> = (0..nf as u32).collect();
        let mut nodes = Vec::with_capacity(2 * nf.max(1));
        nodes.push(Node {
            min: [0.0; 3],
            first: 0,
            max: [0.0; 3],
            count: 0,
        });
        // (node index, start, end) still to split.
        let mut todo = vec![(0usize, 0usize, nf, 0usize)];
        let mut node_boxes = vec![Aabb::EMPTY];
        while let Some((ni, start, end, depth)) = todo.pop() {
            let bb = order[start..end]
                .iter()
                .fold(Aabb::EMPTY, |b, &f| b.union(&boxes[f as usize]));
            node_boxes[ni] = bb;
            let split = if end - start > LEAF_MAX && depth >= SAH_MAX_DEPTH {
                Some(median_split(&mut order[start..end], &centroids))
            } else if end - start > LEAF_MAX {
                sah_split(&mut order[start..end], &boxes, &centroids, &bb)
            } else {
                None
            };
            match split {
                None => {
                    nodes[ni].first = start as u32;
                    nodes[ni].count = (end - start) as u32;
                }
                Some(mid) => {
                    let left = nodes.len();
                    nodes.push(nodes[ni]);
                    nodes.push(nodes[ni]);
                    node_boxes.push(Aabb::EMPTY);
                    node_boxes.push(Aabb::EMPTY);
                    nodes[ni].first = left as u32;
                    nodes[ni].count = 0;
                    todo.push((left + 1, start + mid, end, depth + 1));
                    todo.push((left, start, start + mid, depth + 1));
                }
            }
        }
        for (n, b) in nodes.iter_mut().zip(&node_boxes) {
            n.min = b.min.to_array().map(round_down);
            n.max = b.max.to_array().map(round_up);
        }
        let tris: Vec<crate::bvh4::Tri> = order
            .iter()
            .map(|&f| crate::bvh4::Tri {
                v: mesh.triangle(f as usize).map(|p| p.as_vec3()),
                face: f,
            })
            .collect();
        let rays = crate::bvh4::Bvh4::build(&Binary(&nodes), &tris);
        let mut bvh = MeshBvh {
            mesh,
            nodes,
            order,
            rays,
            dipoles: Vec::new(),
        };
        bvh.dipoles = bvh.compute_dipoles(&node_boxes);
        bvh
    }

    /// The mesh the tree was built over.
    pub fn mesh(&self) -> &TriMesh {
        &self.mesh
    }

    /// Children are stored after their parents, so a reverse sweep sees children first.
    fn compute_dipoles(&self, boxes: &[Aabb]) -> Vec<Dipole> {
        let mut d = vec![
            Dipole {
                p: DVec3::ZERO,
                n: DVec3::ZERO,
                m: DMat3::ZERO,
                r: 0.0
            };
            self.nodes.len()
        ];
        // Per node: Σ a, Σ a c, Σ a n, Σ a c nᵀ (about the origin), then shift to p̃.
        let mut sums = vec![(0.0f64, DVec3::ZERO, DVec3::ZERO, DMat3::ZERO); self.nodes.len()];
        for ni in (0..self.nodes.len()).rev() {
            let node = self.nodes[ni];
            let s = if node.count > 0 {
                let mut s = (0.0, DVec3::ZERO, DVec3::ZERO, DMat3::ZERO);
                for k in node.first..node.first + node.count {
                    let f = self.order[k as usize] as usize;
                    let [a, b, c] = self.mesh.triangle(f);
                    let an = 0.5 * (b - a).cross(c - a);
                    let area = an.length();
                    let cen = (a + b + c) / 3.0;
                    s.0 += area;
                    s.1 += area * cen;
                    s.2 += an;
                    s.3 += outer(cen, an);
                }
                s
            } else {
                let (l, r) = (sums[node.first as usize], sums[node.first as usize + 1]);
                (l.0 + r.0, l.1 + r.1, l.2 + r.2, l.3 + r.3)
            };
            sums[ni] = s;
            let p = if s.0 > 0.0 {
                s.1 / s.0
            } else {
                boxes[ni].center()
            };
            // Σ a (c − p) nᵀ = Σ a c nᵀ − p (Σ a n)ᵀ
            let m = s.3 - outer(p, s.2);
            let b = boxes[ni];
            let mut r: f64 = 0.0;
            for k in 0..8 {
                let corner = DVec3::new(
                    if k & 1 == 0 { b.min.x } else { b.max.x },
                    if k & 2 == 0 { b.min.y } else { b.max.y },
                    if k & 4 == 0 { b.min.z } else { b.max.z },
                );
                r = r.max(corner.distance(p));
            }
            d[ni] = Dipole { p, n: s.2, m, r };
        }
        d
    }

    /// First hit along `dir` (unit length) from `origin`, within `(0, t_max)`.
    /// Both sides of a triangle count.
    #[inline]
    pub fn ray_cast(&self, origin: Vec3, dir: Vec3, t_max: f32) -> Option<RayHit> {
        self.rays.ray_cast(origin, dir, t_max).map(|h| RayHit {
            t: h.t,
            face: h.face,
            u: h.u,
            v: h.v,
        })
    }

    /// Hit distances for many rays, `t_max` for a miss; parallel with rayon.
    pub fn ray_distances(&self, origins: &[Vec3], dirs: &[Vec3], t_max: f32) -> Vec<f32> {
        origins
            .par_iter()
            .zip(dirs.par_iter())
            .with_min_len(256)
            .map(|(o, d)| self.ray_cast(*o, *d, t_max).map_or(t_max, |h| h.t))
            .collect()
    }

    /// Closest point on the surface to `p`, searched within `max_dist` (use
    /// `f64::INFINITY` for no limit). `None` if nothing lies that close.
    pub fn closest_point_within(&self, p: DVec3, max_dist: f64) -> Option<ClosestPoint> {
        let mut best_d2 = if max_dist.is_finite() {
            max_dist * max_dist
        } else {
            f64::INFINITY
        };
        let mut best: Option<(DVec3, u32)> = None;
        let mut stack = [(0u32, 0.0f64); STACK];
        let mut sp = 1usize;
        stack[0] = (0, node_dist2(&self.nodes[0], p));
        while sp > 0 {
            sp -= 1;
            let (ni, d2) = stack[sp];
            if d2 > best_d2 {
                continue;
            }
            let node = &self.nodes[ni as usize];
            if node.count > 0 {
                for k in node.first..node.first + node.count {
                    let f = self.order[k as usize];
                    let [a, b, c] = self.mesh.triangle(f as usize);
                    let q = closest_on_triangle(p, a, b, c);
                    let dd = q.distance_squared(p);
                    if dd <= best_d2 {
                        best_d2 = dd;
                        best = Some((q, f));
                    }
                }
            } else {
                let (a, b) = (node.first, node.first + 1);
                let da = node_dist2(&self.nodes[a as usize], p);
                let db = node_dist2(&self.nodes[b as usize], p);
                // Push the farther first so the nearer is searched first.
                let (near, far) = if da <= db {
                    ((a, da), (b, db))
                } else {
                    ((b, db), (a, da))
                };
                if far.1 <= best_d2 && sp < STACK {
                    stack[sp] = far;
                    sp += 1;
                }
                if near.1 <= best_d2 && sp < STACK {
                    stack[sp] = near;
                    sp += 1;
                }
            }
        }
        best.map(|(point, face)| ClosestPoint {
            point,
            distance: best_d2.sqrt(),
            face,
        })
    }

    /// Closest point on the surface (the mesh is never empty, so always found).
    pub fn closest_point(&self, p: DVec3) -> ClosestPoint {
        self.closest_point_within(p, f64::INFINITY)
            .expect("a MeshBvh always has at least one face")
    }

    /// Unsigned distance to the surface.
    pub fn distance(&self, p: DVec3) -> f64 {
        self.closest_point(p).distance
    }

    /// Whether any surface point lies within `r` of `p` (cheaper than the distance).
    pub fn is_within(&self, p: DVec3, r: f64) -> bool {
        self.closest_point_within(p, r).is_some()
    }

    /// Generalized winding number w(p): 1 inside a closed outward mesh, 0 outside,
    /// and a smooth, robust value in between for meshes with holes. Fast: nodes
    /// farther than β·r are taken from their order-2 dipole expansion.
    pub fn winding_number(&self, p: DVec3) -> f64 {
        self.winding_number_with(p, WINDING_BETA, true)
    }

    /// The fast winding number with a chosen β and with or without the order-2 term.
    pub fn winding_number_with(&self, p: DVec3, beta: f64, order2: bool) -> f64 {
        let mut w = 0.0;
        let mut stack = [0u32; STACK];
        let mut sp = 1usize;
        while sp > 0 {
            sp -= 1;
            let ni = stack[sp] as usize;
            let node = &self.nodes[ni];
            let dp = &self.dipoles[ni];
            let r = dp.p - p;
            let rho2 = r.length_squared();
            if rho2 > (beta * dp.r).powi(2) {
                let rho = rho2.sqrt();
                let rho3 = rho2 * rho;
                let first = dp.n.dot(r) / rho3;
                let second = (mat_trace(&dp.m) - 3.0 * r.dot(dp.m * r) / rho2) / rho3;
                // K(r) = r / ρ³, plus its Jacobian (I − 3 r̂ r̂ᵀ)/ρ³ contracted with M.
                w += if order2 { first + second } else { first };
            } else if node.count > 0 {
                for k in node.first..node.first + node.count {
                    let [a, b, c] = self.mesh.triangle(self.order[k as usize] as usize);
                    w += solid_angle(a - p, b - p, c - p);
                }
            } else if sp + 2 <= STACK {
                stack[sp] = node.first;
                stack[sp + 1] = node.first + 1;
                sp += 2;
            }
        }
        w / (4.0 * std::f64::consts::PI)
    }

    /// Exact winding number by summing every triangle's solid angle (for tests).
    pub fn winding_number_exact(&self, p: DVec3) -> f64 {
        let s: f64 = (0..self.mesh.faces.len())
            .map(|f| {
                let [a, b, c] = self.mesh.triangle(f);
                solid_angle(a - p, b - p, c - p)
            })
            .sum();
        s / (4.0 * std::f64::consts::PI)
    }

    /// Inside test: w(p) > 1/2.
    pub fn contains(&self, p: DVec3) -> bool {
        self.winding_number(p) > 0.5
    }

    /// Signed distance: negative inside (by winding number), positive outside.
    pub fn signed_distance(&self, p: DVec3) -> f64 {
        let d = self.distance(p);
        if self.contains(p) {
            -d
        } else {
            d
        }
    }

    /// Signed distances for many points, in parallel.
    pub fn signed_distances(&self, pts: &[DVec3]) -> Vec<f64> {
        pts.par_iter()
            .with_min_len(64)
            .map(|&p| self.signed_distance(p))
            .collect()
    }

    /// Unsigned distances for many points, in parallel.
    pub fn distances(&self, pts: &[DVec3]) -> Vec<f64> {
        pts.par_iter()
            .with_min_len(64)
            .map(|&p| self.distance(p))
            .collect()
    }

    /// The mesh's bounding box.
    pub fn bbox(&self) -> Aabb {
        let n = &self.nodes[0];
        Aabb::new(
            DVec3::from(n.min.map(|x| x as f64)),
            DVec3::from(n.max.map(|x| x as f64)),
        )
    }
}

fn mat_trace(m: &DMat3) -> f64 {
    m.x_axis.x + m.y_axis.y + m.z_axis.z
}

/// a bᵀ as a column-major matrix: column j is a · b_j.
fn outer(a: DVec3, b: DVec3) -> DMat3 {
    DMat3::from_cols(a * b.x, a * b.y, a * b.z)
}

/// Solid angle of triangle (a, b, c) seen from the origin (Van Oosterom and
/// Strackee 1983); positive when the origin is behind the triangle's front face.
#[inline]
pub fn solid_angle(a: DVec3, b: DVec3, c: DVec3) -> f64 {
    let (la, lb, lc) = (a.length(), b.length(), c.length());
    let det = a.dot(b.cross(c));
    let den = la * lb * lc + a.dot(b) * lc + b.dot(c) * la + c.dot(a) * lb;
    2.0 * det.atan2(den)
}

fn node_dist2(n: &Node, p: DVec3) -> f64 {
    let min = DVec3::from(n.min.map(|x| x as f64));
    let max = DVec3::from(n.max.map(|x| x as f64));
    Aabb::new(min, max).distance_squared(p)
}

fn round_down(x: f64) -> f32 {
    let f = x as f32;
    if (f as f64) > x {
        f.next_down()
    } else {
        f
    }
}

fn round_up(x: f64) -> f32 {
    let f = x as f32;
    if (f as f64) < x {
        f.next_up()
    } else {
        f
    }
}

/// Closest point to `p` on triangle (a, b, c), by Voronoi regions (Ericson,
/// Real-Time Collision Detection, 5.1.5).
pub fn closest_on_triangle(p: DVec3, a: DVec3, b: DVec3, c: DVec3) -> DVec3 {
    let ab = b - a;
    let ac = c - a;
    let ap = p - a;
    let d1 = ab.dot(ap);
    let d2 = ac.dot(ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return a;
    }
    let bp = p - b;
    let d3 = ab.dot(bp);
    let d4 = ac.dot(bp);
    if d3 >= 0.0 && d4 <= d3 {
        return b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return a + ab * v;
    }
    let cp = p - c;
    let d5 = ab.dot(cp);
    let d6 = ac.dot(cp);
    if d6 >= 0.0 && d5 <= d6 {
        return c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return a + ac * w;
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return b + (c - b) * w;
    }
    let denom = va + vb + vc;
    if denom == 0.0 {
        // Degenerate (zero-area) triangle: fall back to its longest edge.
        let cands = [seg(p, a, b), seg(p, b, c), seg(p, c, a)];
        return cands
            .into_iter()
            .min_by(|x, y| x.distance_squared(p).total_cmp(&y.distance_squared(p)))
            .unwrap_or(a);
    }
    let v = vb / denom;
    let w = vc / denom;
    a + ab * v + ac * w
}

fn seg(p: DVec3, a: DVec3, b: DVec3) -> DVec3 {
    let ab = b - a;
    let l2 = ab.length_squared();
    if l2 == 0.0 {
        return a;
    }
    a + ab * ((p - a).dot(ab) / l2).clamp(0.0, 1.0)
}

/// Splits `order` (the node's faces) by the binned SAH; returns the split index,
/// or `None` when a leaf is cheaper.
fn sah_split(order: &mut [u32], boxes: &[Aabb], cent: &[DVec3], bb: &Aabb) -> Option<usize> {
    let cb = order.iter().fold(Aabb::EMPTY, |mut b, &f| {
        b.grow(cent[f as usize]);
        b
    });
    let ext = cb.extent();
    let mut best = (f64::INFINITY, 0usize, 0usize); // cost, axis, bin
    for axis in 0..3 {
        if ext[axis] <= 0.0 {
            continue;
        }
        let scale = BINS as f64 / ext[axis];
        let bin_of =
            |f: u32| (((cent[f as usize][axis] - cb.min[axis]) * scale) as usize).min(BINS - 1);
        let mut bins = [(Aabb::EMPTY, 0usize); BINS];
        for &f in order.iter() {
            let b = &mut bins[bin_of(f)];
            b.0 = b.0.union(&boxes[f as usize]);
            b.1 += 1;
        }
        let mut right_area = [0.0; BINS];
        let mut right_count = [0usize; BINS];
        let (mut rb, mut rc) = (Aabb::EMPTY, 0);
        for i in (1..BINS).rev() {
            rb = rb.union(&bins[i].0);
            rc += bins[i].1;
            right_area[i] = rb.surface_area();
            right_count[i] = rc;
        }
        let (mut lb, mut lc) = (Aabb::EMPTY, 0);
        for i in 0..BINS - 1 {
            lb = lb.union(&bins[i].0);
            lc += bins[i].1;
            let rcount = right_count[i + 1];
            if lc == 0 || rcount == 0 {
                continue;
            }
            let cost = lb.surface_area() * lc as f64 + right_area[i + 1] * rcount as f64;
            if cost < best.0 {
                best = (cost, axis, i);
            }
        }
    }
    let n = order.len();
    if !best.0.is_finite() {
        // All centroids coincide: split in the middle so leaves stay small.
        return (n > LEAF_MAX).then_some(n / 2);
    }
    // Traversal cost 1 against intersection cost 1 per triangle, relative to the parent's area.
    let leaf_cost = n as f64;
    let split_cost = 1.0 + best.0 / bb.surface_area().max(f64::MIN_POSITIVE);
    if split_cost >= leaf_cost && n <= 8 {
        return None;
    }
    let (axis, bin) = (best.1, best.2);
    let scale = BINS as f64 / ext[axis];
    let mut i = 0;
    let mut j = n;
    while i < j {
        let b = (((cent[order[i] as usize][axis] - cb.min[axis]) * scale) as usize).min(BINS - 1);
        if b <= bin {
            i += 1;
        } else {
            j -= 1;
            order.swap(i, j);
        }
    }
    (i > 0 && i < n).then_some(i)
}

/// Splits at the median centroid along the widest centroid axis.
fn median_split(order: &mut [u32], cent: &[DVec3]) -> usize {
    let cb = order.iter().fold(Aabb::EMPTY, |mut b, &f| {
        b.grow(cent[f as usize]);
        b
    });
    let e = cb.extent();
    let axis = if e.x >= e.y && e.x >= e.z {
        0
    } else if e.y >= e.z {
        1
    } else {
        2
    };
    let mid = order.len() / 2;
    order.select_nth_unstable_by(mid, |&a, &b| {
        cent[a as usize][axis].total_cmp(&cent[b as usize][axis])
    });
    mid
}

/// The binary tree as the 4-wide builder sees it.
struct Binary<'a>(&'a [Node]);

impl crate::bvh4::Binary for Binary<'_> {
    fn bounds(&self, node: u32) -> ([f32; 3], [f32; 3]) {
        let n = &self.0[node as usize];
        (n.min, n.max)
    }
    fn kind(&self, node: u32) -> Result<(u32, u32), (u32, u32)> {
        let n = &self.0[node as usize];
        if n.count > 0 {
            Err((n.first, n.count))
        } else {
            Ok((n.first, n.first + 1))
        }
    }
}
