//! The ray path: the binary tree of [`crate::bvh`] collapsed into a 4-wide tree
//! whose four child boxes are tested at once, with leaves stored as packets of
//! four triangles intersected at once (glam's `Vec4` lanes, SSE2 on x86-64).

use glam::{BVec4A, Vec3, Vec4};

/// Four child boxes, one lane each; `child` is a node index, a leaf index
/// (with [`LEAF`] set) or [`EMPTY`].
#[derive(Debug, Clone, Copy)]
#[repr(C, align(16))]
struct Node4 {
    min: [Vec4; 3],
    max: [Vec4; 3],
    child: [u32; 4],
}

/// Four triangles: v0 and the two edges, per axis, one lane each.
#[derive(Debug, Clone, Copy)]
#[repr(C, align(16))]
struct Packet {
    v0: [Vec4; 3],
    e1: [Vec4; 3],
    e2: [Vec4; 3],
    face: [u32; 4],
}

const LEAF: u32 = 1 << 31;
const EMPTY: u32 = u32::MAX;
const STACK: usize = 96;
const DEEP_STACK: usize = 512;

/// A triangle for the builder: its corners in f32 and its face index.
pub(crate) struct Tri {
    pub v: [Vec3; 3],
    pub face: u32,
}

/// What the builder needs of the binary tree: per node its f32 box and either
/// two children or a run of triangles.
pub(crate) trait Binary {
    fn bounds(&self, node: u32) -> ([f32; 3], [f32; 3]);
    /// `Ok((left, right))` or `Err((first, count))` for a leaf.
    fn kind(&self, node: u32) -> Result<(u32, u32), (u32, u32)>;
}

pub(crate) struct Bvh4 {
    nodes: Vec<Node4>,
    /// Leaf i covers packets `leaves[i].0 .. leaves[i].0 + leaves[i].1`.
    leaves: Vec<(u32, u32)>,
    packets: Vec<Packet>,
    /// The root, as a child reference (a leaf when the tree is one leaf).
    root: u32,
    /// Stack entries a traversal can need: 3 per level, plus one.
    stack_need: usize,
}

#[derive(Debug, Clone, Copy)]
pub(crate) struct Hit4 {
    pub t: f32,
    pub face: u32,
    pub u: f32,
    pub v: f32,
}

fn area(lo: [f32; 3], hi: [f32; 3]) -> f32 {
    let e = [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]];
    e[0] * e[1] + e[1] * e[2] + e[2] * e[0]
}

impl Bvh4 {
    /// Collapses a binary tree: each node takes up to four descendants, opening
    /// the largest internal child first.
    pub(crate) fn build(b: &impl Binary, tris: &[Tri]) -> Bvh4 {
        let mut out = Bvh4 {
            nodes: Vec::new(),
            leaves: Vec::new(),
            packets: Vec::new(),
            root: EMPTY,
            stack_need: 1,
        };
        if tris.is_empty() {
            return out;
        }
        out.root = out.collapse(b, tris, 0);
        out.stack_need = 3 * out.depth(out.root) + 1;
        debug_assert!(out.stack_need <= DEEP_STACK);
        out
    }

    fn depth(&self, c: u32) -> usize {
        if c == EMPTY || c & LEAF != 0 {
            return 0;
        }
        1 + self.nodes[c as usize]
            .child
            .iter()
            .map(|&k| self.depth(k))
            .max()
            .unwrap_or(0)
    }

    fn make_leaf(&mut self, tris: &[Tri], first: u32, count: u32) -> u32 {
        let start = self.packets.len() as u32;
        for chunk in tris[first as usize..(first + count) as usize].chunks(4) {
            let mut p = Packet {
                v0: [Vec4::ZERO; 3],
                e1: [Vec4::ZERO; 3],
                e2: [Vec4::ZERO; 3],
                face: [EMPTY; 4],
            };
            for (lane, t) in chunk.iter().enumerate() {
                let (a, e1, e2) = (t.v[0], t.v[1] - t.v[0], t.v[2] - t.v[0]);
                for k in 0..3 {
                    p.v0[k][lane] = a[k];
                    p.e1[k][lane] = e1[k];
                    p.e2[k][lane] = e2[k];
                }
                p.face[lane] = t.face;
            }
            self.packets.push(p);
        }
        self.leaves.push((start, self.packets.len() as u32 - start));
        (self.leaves.len() as u32 - 1) | LEAF
    }

    fn collapse(&mut self, b: &impl Binary, tris: &[Tri], node: u32) -> u32 {
        let (l, r) = match b.kind(node) {
            Err((first, count)) => return self.make_leaf(tris, first, count),
            Ok(lr) => lr,
        };
        let mut kids = vec![l, r];
        while kids.len() < 4 {
            let best = kids
                .iter()
                .enumerate()
                .filter(|(_, &k)| b.kind(k).is_ok())
                .max_by(|x, y| {
                    let (a, c) = (b.bounds(*x.1), b.bounds(*y.1));
                    area(a.0, a.1).total_cmp(&area(c.0, c.1))
                })
                .map(|(i, _)| i);
            let Some(i) = best else { break };
            let Ok((a, c)) = b.kind(kids[i]) else { break };
            kids.swap_remove(i);
            kids.push(a);
            kids.push(c);
        }
        let idx = self.nodes.len();
        self.nodes.push(Node4 {
            min: [Vec4::splat(f32::INFINITY); 3],
            max: [Vec4::splat(f32::NEG_INFINITY); 3],
            child: [EMPTY; 4],
        });
        for (lane, &k) in kids.iter().enumerate() {
            let (lo, hi) = b.bounds(k);
            let c = self.collapse(b, tris, k);
            let n = &mut self.nodes[idx];
            for a in 0..3 {
                n.min[a][lane] = lo[a];
                n.max[a][lane] = hi[a];
            }
            n.child[lane] = c;
        }
        idx as u32
    }

    /// First hit in (0, t_max) along unit `dir`.
    #[inline]
    pub(crate) fn ray_cast(&self, origin: Vec3, dir: Vec3, t_max: f32) -> Option<Hit4> {
        if self.stack_need <= STACK {
            self.traverse::<STACK>(origin, dir, t_max)
        } else {
            self.ray_cast_deep(origin, dir, t_max)
        }
    }

    /// A very deep tree: the binary build bounds its depth (bvh::SAH_MAX_DEPTH),
    /// so this stack always suffices.
    #[cold]
    #[inline(never)]
    fn ray_cast_deep(&self, origin: Vec3, dir: Vec3, t_max: f32) -> Option<Hit4> {
        self.traverse::<DEEP_STACK>(origin, dir, t_max)
    }

    #[inline(always)]
    fn traverse<const N: usize>(&self, origin: Vec3, dir: Vec3, t_max: f32) -> Option<Hit4> {
        let mut stack = [(0u32, 0.0f32); N];
        if self.root == EMPTY {
            return None;
        }
        // A zero component would give 0 · ∞ = NaN in the slab test.
        let safe = |x: f32| {
            if x.abs() < 1e-30 {
                1e-30f32.copysign(x)
            } else {
                x
            }
        };
        let inv = [1.0 / safe(dir.x), 1.0 / safe(dir.y), 1.0 / safe(dir.z)];
        let o = [
            Vec4::splat(origin.x),
            Vec4::splat(origin.y),
            Vec4::splat(origin.z),
        ];
        let d = [Vec4::splat(dir.x), Vec4::splat(dir.y), Vec4::splat(dir.z)];
        let iv = [
            Vec4::splat(inv[0]),
            Vec4::splat(inv[1]),
            Vec4::splat(inv[2]),
        ];
        let mut best = Hit4 {
            t: t_max,
            face: EMPTY,
            u: 0.0,
            v: 0.0,
        };
        let mut sp = 0usize;
        let mut cur = self.root;
        loop {
            if cur & LEAF != 0 && cur != EMPTY {
                let (first, count) = self.leaves[(cur & !LEAF) as usize];
                for p in &self.packets[first as usize..(first + count) as usize] {
                    intersect4(p, &o, &d, &mut best);
                }
            } else if cur != EMPTY {
                let n = &self.nodes[cur as usize];
                let tx0 = (n.min[0] - o[0]) * iv[0];
                let tx1 = (n.max[0] - o[0]) * iv[0];
                let ty0 = (n.min[1] - o[1]) * iv[1];
                let ty1 = (n.max[1] - o[1]) * iv[1];
                let tz0 = (n.min[2] - o[2]) * iv[2];
                let tz1 = (n.max[2] - o[2]) * iv[2];
                let tmin = tx0
                    .min(tx1)
                    .max(ty0.min(ty1))
                    .max(tz0.min(tz1))
                    .max(Vec4::ZERO);
                let tmax = tx0
                    .max(tx1)
                    .min(ty0.max(ty1))
                    .min(tz0.max(tz1))
                    .min(Vec4::splat(best.t));
                let mut mask = tmin.cmple(tmax).bitmask();
                // Hit children, nearest first.
                let mut hits = [(0u32, 0.0f32); 4];
                let mut nh = 0;
                while mask != 0 {
                    let lane = mask.trailing_zeros() as usize;
                    mask &= mask - 1;
                    let c = n.child[lane];
                    if c == EMPTY {
                        continue;
                    }
                    let t = tmin[lane];
                    let mut k = nh;
                    while k > 0 && hits[k - 1].1 > t {
                        hits[k] = hits[k - 1];
                        k -= 1;
                    }
                    hits[k] = (c, t);
                    nh += 1;
                }
                if nh > 0 {
                    for h in hits[1..nh].iter().rev() {
                        if sp < N {
                            stack[sp] = *h;
                            sp += 1;
                        }
                    }
                    cur = hits[0].0;
                    continue;
                }
            }
            // Pop the next entry the best hit does not rule out.
            loop {
                if sp == 0 {
                    return (best.face != EMPTY).then_some(best);
                }
                sp -= 1;
                let (c, t) = stack[sp];
                if t <= best.t {
                    cur = c;
                    break;
                }
            }
        }
    }
}

/// Möller–Trumbore on four triangles at once; keeps the nearest hit in `best`.
#[inline(always)]
fn intersect4(p: &Packet, o: &[Vec4; 3], d: &[Vec4; 3], best: &mut Hit4) {
    let cross = |a: &[Vec4; 3], b: &[Vec4; 3]| {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    };
    let dot = |a: &[Vec4; 3], b: &[Vec4; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let pv = cross(d, &p.e2);
    let det = dot(&p.e1, &pv);
    let ok_det: BVec4A = det.abs().cmpge(Vec4::splat(1e-20));
    let inv = Vec4::ONE / det;
    let s = [o[0] - p.v0[0], o[1] - p.v0[1], o[2] - p.v0[2]];
    let u = dot(&s, &pv) * inv;
    let q = cross(&s, &p.e1);
    let v = dot(d, &q) * inv;
    let t = dot(&p.e2, &q) * inv;
    let m = ok_det
        & u.cmpge(Vec4::ZERO)
        & u.cmple(Vec4::ONE)
        & v.cmpge(Vec4::ZERO)
        & (u + v).cmple(Vec4::ONE)
        & t.cmpgt(Vec4::ZERO)
        & t.cmplt(Vec4::splat(best.t));
    let mut mask = m.bitmask();
    while mask != 0 {
        let lane = mask.trailing_zeros() as usize;
        mask &= mask - 1;
        if t[lane] < best.t {
            *best = Hit4 {
                t: t[lane],
                face: p.face[lane],
                u: u[lane],
                v: v[lane],
            };
        }
    }
}
