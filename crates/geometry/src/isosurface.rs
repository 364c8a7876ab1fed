//! Marching cubes from a sampled scalar field (negative inside) to a welded,
//! consistently wound mesh, evaluated coarse to fine on a sparse set of blocks.
//!
//! The case table is derived at start-up from a rule rather than typed in: on each
//! cube face, every run of inside corners is cut off by one segment, so an
//! ambiguous face is always resolved the same way from both cubes that share it
//! and the result is watertight. The segments chain into loops around the cube,
//! and each loop is fanned into triangles from a corner none of whose diagonals
//! lies on a cube face, so no edge is shared by more than two triangles.

use std::collections::HashMap;
use std::sync::OnceLock;

use glam::DVec3;
use rayon::prelude::*;

use crate::mesh::TriMesh;

/// A regular lattice of `dims` cells of side `cell` from `origin`; the field is
/// sampled at the `(dims + 1)` lattice points per axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Grid {
    /// The position of sample (0, 0, 0).
    pub origin: DVec3,
    /// The spacing of the samples.
    pub cell: f64,
    /// Samples along x, y and z.
    pub dims: [usize; 3],
}

impl Grid {
    /// A cube of `res` cells per side covering `[center − half, center + half]³`.
    pub fn cube(center: DVec3, half: f64, res: usize) -> Grid {
        Grid {
            origin: center - DVec3::splat(half),
            cell: 2.0 * half / res as f64,
            dims: [res; 3],
        }
    }

    /// The position of sample (i, j, k).
    pub fn point(&self, i: usize, j: usize, k: usize) -> DVec3 {
        self.origin + DVec3::new(i as f64, j as f64, k as f64) * self.cell
    }

    fn lattice_id(&self, i: usize, j: usize, k: usize) -> u64 {
        let (nx, ny) = (self.dims[0] as u64 + 1, self.dims[1] as u64 + 1);
        i as u64 + nx * (j as u64 + ny * k as u64)
    }
}

/// A scalar field evaluated in batches (a network decodes thousands of points at once).
pub trait ScalarField: Sync {
    /// Writes the field's value at each point into `out` (the same length).
    fn eval(&self, points: &[DVec3], out: &mut [f64]);
}

impl<F: Fn(DVec3) -> f64 + Sync> ScalarField for F {
    fn eval(&self, points: &[DVec3], out: &mut [f64]) {
        points
            .par_iter()
            .zip(out.par_iter_mut())
            .with_min_len(256)
            .for_each(|(p, o)| *o = self(*p));
    }
}

/// Options of the sparse extraction.
#[derive(Debug, Clone, Copy)]
pub struct SparseOptions {
    /// Cells per side of the finest block.
    pub block: usize,
    /// A bound on |∇f|: a block whose centre value exceeds L × its half-diagonal
    /// cannot hold the surface and is skipped. 1 for a true distance field.
    pub lipschitz: f64,
}

impl Default for SparseOptions {
    fn default() -> Self {
        SparseOptions {
            block: 8,
            lipschitz: 1.0,
        }
    }
}

/// Corner c has offset (c & 1, c >> 1 & 1, c >> 2 & 1). Edge e runs along axis
/// e / 4 from the corner with the other two bits given by e % 4.
fn edge_corners(e: usize) -> (usize, usize) {
    let axis = e / 4;
    let rest = e % 4;
    let others: Vec<usize> = (0..3).filter(|&a| a != axis).collect();
    let base = ((rest & 1) << others[0]) | (((rest >> 1) & 1) << others[1]);
    (base, base | (1 << axis))
}

fn edge_between(c0: usize, c1: usize) -> usize {
    let diff = c0 ^ c1;
    let axis = diff.trailing_zeros() as usize;
    let base = c0 & !diff;
    let others: Vec<usize> = (0..3).filter(|&a| a != axis).collect();
    axis * 4 + ((base >> others[0]) & 1) + 2 * ((base >> others[1]) & 1)
}

/// Whether cube edges `a` and `b` lie on one face of the cube.
fn on_one_face(a: usize, b: usize) -> bool {
    let (a0, a1) = edge_corners(a);
    let (b0, b1) = edge_corners(b);
    (0..3).any(|axis| {
        let bit = |c: usize| (c >> axis) & 1;
        let v = bit(a0);
        [a1, b0, b1].iter().all(|&c| bit(c) == v)
    })
}

fn corner_pos(c: usize) -> DVec3 {
    DVec3::new((c & 1) as f64, ((c >> 1) & 1) as f64, ((c >> 2) & 1) as f64)
}

/// Triangles (as edge triples) for each of the 256 inside-corner patterns.
fn table() -> &'static Vec<Vec<[u8; 3]>> {
    static TABLE: OnceLock<Vec<Vec<[u8; 3]>>> = OnceLock::new();
    TABLE.get_or_init(build_table)
}

fn build_table() -> Vec<Vec<[u8; 3]>> {
    // The 6 faces, each as 4 corners counter-clockwise seen from outside.
    let mut faces: Vec<[usize; 4]> = Vec::new();
    for axis in 0..3 {
        for side in 0..2 {
            let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
            let c = |a: usize, b: usize| (side << axis) | (a << u) | (b << v);
            // (u, v, axis) is right-handed, so u→v is CCW seen from +axis.
            let quad = [c(0, 0), c(1, 0), c(1, 1), c(0, 1)];
            faces.push(if side == 1 {
                quad
            } else {
                [quad[0], quad[3], quad[2], quad[1]]
            });
        }
    }
    let mut tab = Vec::with_capacity(256);
    for case in 0..256usize {
        let inside = |c: usize| (case >> c) & 1 == 1;
        // Directed segments start edge -> end edge.
        let mut next: HashMap<usize, usize> = HashMap::new();
        for f in &faces {
            for q in 0..4 {
                let (prev, cur) = (f[(q + 3) % 4], f[q]);
                if inside(cur) && !inside(prev) {
                    // A run of inside corners starts at q; find where it ends.
                    let mut r = q;
                    while inside(f[(r + 1) % 4]) {
                        r = (r + 1) % 4;
                    }
                    let enter = edge_between(prev, cur);
                    let exit = edge_between(f[r], f[(r + 1) % 4]);
                    next.insert(exit, enter);
                }
            }
        }
        let mut tris = Vec::new();
        let mut starts: Vec<usize> = next.keys().copied().collect();
        starts.sort_unstable();
        let mut used = std::collections::HashSet::new();
        for s in starts {
            if used.contains(&s) {
                continue;
            }
            let mut lp = vec![s];
            used.insert(s);
            let mut e = next[&s];
            while e != s {
                lp.push(e);
                used.insert(e);
                e = next[&e];
            }
            // Fan from an apex none of whose diagonals lies on a cube face: a
            // diagonal on a face can meet the neighbouring cube's diagonal on the
            // same face, and that edge would then have four triangles.
            let n = lp.len();
            let apex = (0..n).find(|&a| (2..n - 1).all(|k| !on_one_face(lp[a], lp[(a + k) % n])));
            // Every loop of the 256 cases has one (so the fallback is never taken).
            let apex = apex.unwrap_or(0);
            lp.rotate_left(apex);
            for k in 1..lp.len() - 1 {
                tris.push([lp[0] as u8, lp[k] as u8, lp[k + 1] as u8]);
            }
        }
        tab.push(tris);
    }
    // Fix the orientation once: for corner 0 alone inside, the normal must point
    // away from corner 0 (towards positive values).
    let mid = |e: u8| {
        let (a, b) = edge_corners(e as usize);
        (corner_pos(a) + corner_pos(b)) * 0.5
    };
    let t = tab[1][0];
    let n = (mid(t[1]) - mid(t[0])).cross(mid(t[2]) - mid(t[0]));
    if n.dot(DVec3::ONE) < 0.0 {
        for tris in &mut tab {
            for t in tris.iter_mut() {
                t.swap(1, 2);
            }
        }
    }
    tab
}

/// Triangles of one block as global edge keys, plus the vertex of each key.
struct BlockMesh {
    tris: Vec<[u64; 3]>,
    verts: Vec<(u64, DVec3)>,
}

/// Marching cubes over the cells `[lo, lo + n)` of `grid`, from values at its
/// `(n + 1)³` lattice points (x fastest).
fn march_block(grid: &Grid, lo: [usize; 3], n: [usize; 3], vals: &[f64]) -> BlockMesh {
    let (sx, sy) = (n[0] + 1, n[1] + 1);
    let at = |i: usize, j: usize, k: usize| vals[i + sx * (j + sy * k)];
    let mut out = BlockMesh {
        tris: Vec::new(),
        verts: Vec::new(),
    };
    let mut seen: HashMap<u64, ()> = HashMap::new();
    for k in 0..n[2] {
        for j in 0..n[1] {
            for i in 0..n[0] {
                let mut cv = [0.0; 8];
                for (c, v) in cv.iter_mut().enumerate() {
                    *v = at(i + (c & 1), j + ((c >> 1) & 1), k + ((c >> 2) & 1));
                }
                march_voxel(
                    grid,
                    [lo[0] + i, lo[1] + j, lo[2] + k],
                    &cv,
                    &mut seen,
                    &mut out,
                );
            }
        }
    }
    out
}

/// The triangles of one voxel (lower corner `g`, corner values `cv`) into `out`.
fn march_voxel(
    grid: &Grid,
    g: [usize; 3],
    cv: &[f64; 8],
    seen: &mut HashMap<u64, ()>,
    out: &mut BlockMesh,
) {
    let mut case = 0usize;
    for (c, v) in cv.iter().enumerate() {
        if *v < 0.0 {
            case |= 1 << c;
        }
    }
    if case == 0 || case == 255 {
        return;
    }
    let mut key_of = |e: u8| -> u64 {
        let (a, b) = edge_corners(e as usize);
        let pa = (g[0] + (a & 1), g[1] + ((a >> 1) & 1), g[2] + ((a >> 2) & 1));
        let key = grid.lattice_id(pa.0, pa.1, pa.2) * 3 + (e as u64 / 4);
        if seen.insert(key, ()).is_none() {
            let (va, vb) = (cv[a], cv[b]);
            // Keep vertices strictly inside the edge so no triangle collapses.
            let t = (va / (va - vb)).clamp(1e-4, 1.0 - 1e-4);
            let p0 = grid.point(pa.0, pa.1, pa.2);
            let p1 = p0 + (corner_pos(b) - corner_pos(a)) * grid.cell;
            out.verts.push((key, p0 + (p1 - p0) * t));
        }
        key
    };
    for t in &table()[case] {
        out.tris.push([key_of(t[0]), key_of(t[1]), key_of(t[2])]);
    }
}

/// Welds block meshes in block order (deterministic whatever the thread count).
fn weld(blocks: Vec<BlockMesh>) -> TriMesh {
    let mut id: HashMap<u64, u32> = HashMap::new();
    let mut mesh = TriMesh::default();
    for b in &blocks {
        for &(key, p) in &b.verts {
            id.entry(key).or_insert_with(|| {
                mesh.vertices.push(p);
                (mesh.vertices.len() - 1) as u32
            });
        }
    }
    for b in blocks {
        mesh.faces.extend(b.tris.iter().map(|t| t.map(|k| id[&k])));
    }
    mesh
}

/// Marching cubes on a dense array of lattice values (x fastest, `(dims+1)³`).
pub fn marching_cubes(grid: &Grid, values: &[f64]) -> TriMesh {
    weld(vec![march_block(grid, [0; 3], grid.dims, values)])
}

/// Evaluates `field` at every lattice point and runs marching cubes.
pub fn extract_dense(field: &dyn ScalarField, grid: &Grid) -> TriMesh {
    let [nx, ny, nz] = grid.dims;
    let mut pts = Vec::with_capacity((nx + 1) * (ny + 1) * (nz + 1));
    for k in 0..=nz {
        for j in 0..=ny {
            for i in 0..=nx {
                pts.push(grid.point(i, j, k));
            }
        }
    }
    let mut vals = vec![0.0; pts.len()];
    field.eval(&pts, &mut vals);
    marching_cubes(grid, &vals)
}

/// Coarse-to-fine sparse extraction: blocks are refined only where the field's
/// value at their centre allows the surface inside (|f| ≤ L · half-diagonal), and
/// the lattice is evaluated only in the finest blocks kept. Returns the mesh and
/// the number of field evaluations made.
pub fn extract_sparse(
    field: &dyn ScalarField,
    grid: &Grid,
    opts: &SparseOptions,
) -> (TriMesh, usize) {
    extract_sparse_where(field, grid, opts, &|_| true)
}

/// [`extract_sparse`], refining only blocks whose box `keep` accepts (a decoder's
/// support, say): everything outside counts as empty space.
pub fn extract_sparse_where(
    field: &dyn ScalarField,
    grid: &Grid,
    opts: &SparseOptions,
    keep: &dyn Fn(&crate::aabb::Aabb) -> bool,
) -> (TriMesh, usize) {
    let b = opts.block.max(1);
    let maxdim = *grid.dims.iter().max().unwrap_or(&1);
    let mut size = b;
    while size < maxdim {
        size *= 2;
    }
    // Blocks as (lower cell corner, size), all starting from one root.
    let mut blocks: Vec<[usize; 3]> = vec![[0, 0, 0]];
    let mut evals = 0usize;
    let block_box = |lo: &[usize; 3], size: usize| {
        let hi = [0, 1, 2].map(|a| (lo[a] + size).min(grid.dims[a]));
        crate::aabb::Aabb::new(
            grid.point(lo[0], lo[1], lo[2]),
            grid.point(hi[0], hi[1], hi[2]),
        )
    };
    loop {
        blocks.retain(|lo| keep(&block_box(lo, size)));
        // Clip to the grid and test each block's centre.
        let centres: Vec<DVec3> = blocks
            .iter()
            .map(|lo| {
                let hi = [0, 1, 2].map(|a| (lo[a] + size).min(grid.dims[a]));
                let c = [0, 1, 2].map(|a| (lo[a] + hi[a]) as f64 * 0.5);
                grid.origin + DVec3::from(c) * grid.cell
            })
            .collect();
        let mut vals = vec![0.0; centres.len()];
        field.eval(&centres, &mut vals);
        evals += centres.len();
        let half_diag = 0.5 * (size as f64) * grid.cell * 3f64.sqrt();
        let thresh = opts.lipschitz * half_diag * 1.05 + 1e-12;
        let kept: Vec<[usize; 3]> = blocks
            .iter()
            .zip(&vals)
            .filter(|(_, v)| v.abs() <= thresh || !v.is_finite())
            .map(|(lo, _)| *lo)
            .collect();
        if size <= b {
            blocks = kept;
            break;
        }
        let half = size / 2;
        blocks = kept
            .iter()
            .flat_map(|lo| {
                (0..8).filter_map(move |c| {
                    let l = [
                        lo[0] + (c & 1) * half,
                        lo[1] + ((c >> 1) & 1) * half,
                        lo[2] + ((c >> 2) & 1) * half,
                    ];
                    (l[0] < grid.dims[0] && l[1] < grid.dims[1] && l[2] < grid.dims[2]).then_some(l)
                })
            })
            .collect();
        size = half;
    }
    blocks.sort_unstable_by_key(|l| (l[2], l[1], l[0]));
    // Evaluate every kept block's lattice in one batch, then march blocks in parallel.
    let dims: Vec<[usize; 3]> = blocks
        .iter()
        .map(|lo| [0, 1, 2].map(|a| (lo[a] + b).min(grid.dims[a]) - lo[a]))
        .collect();
    let mut offsets = Vec::with_capacity(blocks.len() + 1);
    let mut pts = Vec::new();
    for (lo, n) in blocks.iter().zip(&dims) {
        offsets.push(pts.len());
        for k in 0..=n[2] {
            for j in 0..=n[1] {
                for i in 0..=n[0] {
                    pts.push(grid.point(lo[0] + i, lo[1] + j, lo[2] + k));
                }
            }
        }
    }
    offsets.push(pts.len());
    let mut vals = vec![0.0; pts.len()];
    field.eval(&pts, &mut vals);
    evals += pts.len();
    let meshes: Vec<BlockMesh> = (0..blocks.len())
        .into_par_iter()
        .map(|bi| {
            march_block(
                grid,
                blocks[bi],
                dims[bi],
                &vals[offsets[bi]..offsets[bi + 1]],
            )
        })
        .collect();
    (weld(meshes), evals)
}

/// Options of [`extract_refined`].
#[derive(Debug, Clone, Copy)]
pub struct RefineOptions {
    /// Halvings from the coarsest lattice to the finest (3: 16³ → 128³).
    pub levels: u32,
    /// A bound on |∇f|: a voxel is refined when its corners change sign or one of
    /// them lies within L × the voxel's half-diagonal of zero. 1 for a true distance.
    pub lipschitz: f64,
}

impl Default for RefineOptions {
    fn default() -> Self {
        RefineOptions {
            levels: 3,
            lipschitz: 1.0,
        }
    }
}

/// Coarse-to-fine extraction by voxel refinement (as in Occupancy Networks'
/// MISE): the lattice is evaluated at `grid`'s resolution / 2^levels, and each
/// voxel that may hold the surface is split in eight, reusing the values already
/// known, down to the finest lattice. There, voxels across a face with a sign
/// change from a kept voxel are added until the surface closes, so a field
/// steeper than `lipschitz` still gives a watertight mesh (open only where it
/// meets the grid's border). Refinement starts only from voxels whose box `keep`
/// accepts; the closing step follows the surface wherever it goes. Returns the
/// mesh and the number of field evaluations (each lattice point once).
pub fn extract_refined(
    field: &dyn ScalarField,
    grid: &Grid,
    opts: &RefineOptions,
    keep: &dyn Fn(&crate::aabb::Aabb) -> bool,
) -> (TriMesh, usize) {
    let dims = grid.dims;
    // The coarse stride must divide every side.
    let mut levels = opts.levels;
    while levels > 0 && dims.iter().any(|d| d % (1 << levels) != 0) {
        levels -= 1;
    }
    let (sx, sy) = (dims[0] + 1, dims[1] + 1);
    let pid = |p: [usize; 3]| p[0] + sx * (p[1] + sy * p[2]);
    let vid = |v: [usize; 3]| v[0] + dims[0] * (v[1] + dims[1] * v[2]);
    // Lattice values (NaN: not evaluated yet) and the set of voxels at the finest level.
    let mut vals = vec![f64::NAN; sx * sy * (dims[2] + 1)];
    let mut evals = 0usize;
    let corners = |v: [usize; 3], s: usize| {
        (0..8).map(move |c| {
            [
                v[0] + (c & 1) * s,
                v[1] + ((c >> 1) & 1) * s,
                v[2] + ((c >> 2) & 1) * s,
            ]
        })
    };
    let voxel_box = |v: [usize; 3], s: usize| {
        crate::aabb::Aabb::new(
            grid.point(v[0], v[1], v[2]),
            grid.point(v[0] + s, v[1] + s, v[2] + s),
        )
    };
    // Evaluates the unknown corners of `voxels` (stride s) in one batch.
    let mut fill = |voxels: &[[usize; 3]], s: usize, vals: &mut [f64]| {
        let mut ids = Vec::new();
        for &v in voxels {
            for p in corners(v, s) {
                let i = pid(p);
                if vals[i].is_nan() {
                    vals[i] = f64::INFINITY; // queued
                    ids.push(p);
                }
            }
        }
        let pts: Vec<DVec3> = ids.iter().map(|p| grid.point(p[0], p[1], p[2])).collect();
        let mut out = vec![0.0; pts.len()];
        field.eval(&pts, &mut out);
        evals += pts.len();
        for (p, v) in ids.iter().zip(out) {
            // A non-finite value counts as far outside.
            vals[pid(*p)] = if v.is_finite() { v } else { f64::MAX };
        }
    };
    let s0 = 1usize << levels;
    let mut active: Vec<[usize; 3]> = Vec::new();
    for k in (0..dims[2]).step_by(s0) {
        for j in (0..dims[1]).step_by(s0) {
            for i in (0..dims[0]).step_by(s0) {
                if keep(&voxel_box([i, j, k], s0)) {
                    active.push([i, j, k]);
                }
            }
        }
    }
    let mut s = s0;
    loop {
        fill(&active, s, &mut vals);
        if s == 1 {
            break;
        }
        let thresh = opts.lipschitz * 0.5 * 3f64.sqrt() * (s as f64) * grid.cell * 1.05;
        let half = s / 2;
        active = active
            .iter()
            .filter(|&&v| {
                let cv: Vec<f64> = corners(v, s).map(|p| vals[pid(p)]).collect();
                let neg = cv.iter().any(|x| *x < 0.0);
                let pos = cv.iter().any(|x| *x >= 0.0);
                (neg && pos) || cv.iter().any(|x| x.abs() <= thresh)
            })
            .flat_map(|&v| corners(v, half).collect::<Vec<_>>())
            .filter(|&c| keep(&voxel_box(c, half)))
            .collect();
        s = half;
    }
    // Close the surface at the finest level.
    let mut member = vec![false; dims[0] * dims[1] * dims[2]];
    for &v in &active {
        member[vid(v)] = true;
    }
    let mut frontier = active.clone();
    while !frontier.is_empty() {
        let mut added = Vec::new();
        for &v in &frontier {
            let cv: Vec<f64> = corners(v, 1).map(|p| vals[pid(p)]).collect();
            for axis in 0..3 {
                for side in 0..2usize {
                    // The face's four corners have bit `axis` equal to `side`.
                    let face = (0..8).filter(|c| (c >> axis) & 1 == side);
                    let (mut neg, mut pos) = (false, false);
                    for c in face {
                        if cv[c] < 0.0 {
                            neg = true;
                        } else {
                            pos = true;
                        }
                    }
                    if !(neg && pos) {
                        continue;
                    }
                    let mut n = v;
                    if side == 1 {
                        n[axis] += 1;
                        if n[axis] >= dims[axis] {
                            continue;
                        }
                    } else if n[axis] == 0 {
                        continue;
                    } else {
                        n[axis] -= 1;
                    }
                    if !member[vid(n)] {
                        member[vid(n)] = true;
                        added.push(n);
                    }
                }
            }
        }
        fill(&added, 1, &mut vals);
        active.extend_from_slice(&added);
        frontier = added;
    }
    active.sort_unstable_by_key(|v| (v[2], v[1], v[0]));
    let meshes: Vec<BlockMesh> = active
        .par_chunks(4096)
        .map(|chunk| {
            let mut out = BlockMesh {
                tris: Vec::new(),
                verts: Vec::new(),
            };
            let mut seen = HashMap::new();
            for &v in chunk {
                let mut cv = [0.0; 8];
                for (c, p) in corners(v, 1).enumerate() {
                    cv[c] = vals[pid(p)];
                }
                march_voxel(grid, v, &cv, &mut seen, &mut out);
            }
            out
        })
        .collect();
    (weld(meshes), evals)
}
