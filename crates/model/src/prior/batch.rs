//! What the networks read, computed on the CPU from samples: per-point inputs,
//! the pooling from points to active-cell tokens, cell positions, the placement
//! of tokens into the dense grid, and each query's 8 corner cells.

use glam::DVec3;

use crate::grid::{CellState, LatentGrid};
use crate::samples::PriorSamples;

/// Sinusoidal frequencies of the cell-position encoding.
pub const POS_BANDS: usize = 4;
/// Width of the cell-position encoding: sin and cos per axis per band.
pub const POS_DIM: usize = 3 * 2 * POS_BANDS;

/// 3D sinusoidal encoding of a cell's integer coordinates.
pub fn cell_position(grid: &LatentGrid, l: usize) -> [f32; POS_DIM] {
    let c = grid.coords(l);
    let mut out = [0.0f32; POS_DIM];
    let mut k = 0;
    for a in c {
        let x = (a as f64 + 0.5) / grid.res as f64; // (0, 1)
        for b in 0..POS_BANDS {
            let f = std::f64::consts::PI * (1 << b) as f64;
            out[k] = (f * x).sin() as f32;
            out[k + 1] = (f * x).cos() as f32;
            k += 2;
        }
    }
    out
}

/// The 8 cells around a query, their trilinear weights and the query's local
/// coordinates in each (cell half-widths from its centre).
#[derive(Debug, Clone, Default)]
pub struct QueryGeometry {
    /// [Q · 8] cell indices.
    pub corner: Vec<i64>,
    /// [Q · 8] weights, summing to 1 per query.
    pub weight: Vec<f32>,
    /// [Q · 8 · 3] local coordinates.
    pub local: Vec<f32>,
}

impl QueryGeometry {
    /// The 8 corner cells, local coordinates and trilinear weights of each point.
    pub fn new(grid: &LatentGrid, points: &[DVec3]) -> Self {
        let n = grid.res as i64;
        let cs = grid.cell_size();
        let mut q = QueryGeometry {
            corner: Vec::with_capacity(points.len() * 8),
            weight: Vec::with_capacity(points.len() * 8),
            local: Vec::with_capacity(points.len() * 24),
        };
        for p in points {
            // Continuous coordinates on the lattice of cell centres.
            let c = (*p - grid.origin()) / cs - DVec3::splat(0.5);
            let i0 = c.floor().clamp(DVec3::ZERO, DVec3::splat((n - 2) as f64));
            let t = (c - i0).clamp(DVec3::ZERO, DVec3::ONE);
            for corner in 0..8 {
                let d = [
                    (corner & 1) as i64,
                    ((corner >> 1) & 1) as i64,
                    ((corner >> 2) & 1) as i64,
                ];
                let (i, j, k) = (i0.x as i64 + d[0], i0.y as i64 + d[1], i0.z as i64 + d[2]);
                let l = grid.index(i as usize, j as usize, k as usize);
                let w = (if d[0] == 1 { t.x } else { 1.0 - t.x })
                    * (if d[1] == 1 { t.y } else { 1.0 - t.y })
                    * (if d[2] == 1 { t.z } else { 1.0 - t.z });
                q.corner.push(l as i64);
                q.weight.push(w as f32);
                let u = grid.local(l, *p);
                q.local
                    .extend_from_slice(&[u.x as f32, u.y as f32, u.z as f32]);
            }
        }
        q
    }
}

/// One batch of objects, as flat row-major arrays (shapes in the doc comments).
#[derive(Debug, Clone)]
pub struct PriorBatch {
    /// Objects B.
    pub batch: usize,
    /// Points per object (Np).
    pub points: usize,
    /// Active tokens per object, padded (A).
    pub tokens: usize,
    /// Queries per object (Q).
    pub queries: usize,
    /// [B, Np, 6]: local offset in the point's cell and the normal.
    pub point_input: Vec<f32>,
    /// [B, A, Np]: mean pooling from points to tokens.
    pub pool: Vec<f32>,
    /// [B, A, POS_DIM].
    pub token_pos: Vec<f32>,
    /// [B, A]: true for padding.
    pub pad: Vec<bool>,
    /// [B, 512, A]: one-hot placement of tokens in the dense grid.
    pub place: Vec<f32>,
    /// [B, 512]: empty cells outside / inside (1 or 0).
    pub empty_outside: Vec<f32>,
    /// (see `empty_outside`)
    pub empty_inside: Vec<f32>,
    /// Per object: the active cells in token order.
    pub active_cells: Vec<Vec<usize>>,
    /// Per object: every cell's state.
    pub states: Vec<Vec<CellState>>,
    /// Query geometry, concatenated over objects.
    pub query: QueryGeometry,
    /// [B, Q] targets and weights (empty when decoding only).
    pub target: Vec<f32>,
    /// (see `target`)
    pub weight: Vec<f32>,
}

impl PriorBatch {
    /// Builds a batch from samples; every object must have the same sample counts.
    /// `near_weight` weights queries near the surface: w = 1 + near_weight · exp(−|d|/σ).
    pub fn new(
        grid: &LatentGrid,
        samples: &[&PriorSamples],
        near_weight: f32,
        sigma: f32,
    ) -> PriorBatch {
        let b = samples.len();
        let np = samples
            .iter()
            .map(|s| s.surface_points.len())
            .min()
            .unwrap_or(0);
        let nq = samples
            .iter()
            .map(|s| s.query_points.len())
            .min()
            .unwrap_or(0);
        let cells = grid.cells();
        let active: Vec<Vec<usize>> = samples
            .iter()
            .map(|s| (0..cells).filter(|&l| s.active[l]).collect())
            .collect();
        let a = active.iter().map(|v| v.len()).max().unwrap_or(1).max(1);
        let mut out = PriorBatch {
            batch: b,
            points: np,
            tokens: a,
            queries: nq,
            point_input: Vec::with_capacity(b * np * 6),
            pool: vec![0.0; b * a * np],
            token_pos: vec![0.0; b * a * POS_DIM],
            pad: vec![true; b * a],
            place: vec![0.0; b * cells * a],
            empty_outside: vec![0.0; b * cells],
            empty_inside: vec![0.0; b * cells],
            active_cells: active.clone(),
            states: samples.iter().map(|s| s.state.clone()).collect(),
            query: QueryGeometry::default(),
            target: Vec::with_capacity(b * nq),
            weight: Vec::with_capacity(b * nq),
        };
        for (bi, s) in samples.iter().enumerate() {
            let token_of: std::collections::HashMap<usize, usize> = active[bi]
                .iter()
                .enumerate()
                .map(|(t, &l)| (l, t))
                .collect();
            let mut count = vec![0usize; a];
            let mut tok = vec![usize::MAX; np];
            for (k, (p, n)) in s
                .surface_points
                .iter()
                .zip(&s.surface_normals)
                .take(np)
                .enumerate()
            {
                let l = grid.cell_of(*p).unwrap_or(0);
                let u = grid.local(l, *p);
                out.point_input.extend_from_slice(&[
                    u.x as f32, u.y as f32, u.z as f32, n.x as f32, n.y as f32, n.z as f32,
                ]);
                if let Some(&t) = token_of.get(&l) {
                    tok[k] = t;
                    count[t] += 1;
                }
            }
            for (k, &t) in tok.iter().enumerate() {
                if t != usize::MAX {
                    out.pool[(bi * a + t) * np + k] = 1.0 / count[t] as f32;
                }
            }
            for (t, &l) in active[bi].iter().enumerate() {
                out.pad[bi * a + t] = false;
                let pe = cell_position(grid, l);
                out.token_pos[(bi * a + t) * POS_DIM..(bi * a + t + 1) * POS_DIM]
                    .copy_from_slice(&pe);
                out.place[(bi * cells + l) * a + t] = 1.0;
            }
            for l in 0..cells {
                match s.state[l] {
                    CellState::Outside => out.empty_outside[bi * cells + l] = 1.0,
                    CellState::Inside => out.empty_inside[bi * cells + l] = 1.0,
                    CellState::Active => {}
                }
            }
            let qg = QueryGeometry::new(grid, &s.query_points[..nq]);
            out.query.corner.extend(qg.corner);
            out.query.weight.extend(qg.weight);
            out.query.local.extend(qg.local);
            for d in &s.sdf[..nq] {
                out.target.push(*d as f32);
                out.weight
                    .push(1.0 + near_weight * (-(d.abs() as f32) / sigma).exp());
            }
        }
        out
    }
}
