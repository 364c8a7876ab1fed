//! The decoder's query MLP for inference, fused per tile of queries.
//!
//! Written by hand because burn's CPU backend runs the query path op by op
//! (row select, concatenation, eight sines and cosines, three matmuls, ReLUs,
//! tanh), each a full pass over a [Q·8, H] tensor in memory. Here a tile of
//! queries stays in cache, the Fourier features come from one sine and cosine per
//! coordinate by angle doubling, and the products go through matrixmultiply (via
//! ndarray). It computes the function of `ShapeDecoder::query_from_cells`; the
//! tests hold the two together to float rounding.

use burn::prelude::*;
use glam::DVec3;
use ndarray::linalg::general_mat_mul;
use ndarray::{Array1, Array2, Axis};
use rayon::prelude::*;

use super::batch::QueryGeometry;
use super::net::ShapeDecoder;
use crate::grid::LatentGrid;

/// Queries per tile (8 corner rows each).
const TILE: usize = 256;

/// The query MLP's weights on the host, with the per-cell first-layer terms.
pub struct QueryMlp {
    fourier: usize,
    tau: f32,
    /// W_g · feature + b₁ per cell: [cells, H].
    cell_hidden: Array2<f32>,
    /// The local-coordinate half of the first layer: [3 + 6·bands, H].
    w1: Array2<f32>,
    w2: Array2<f32>,
    b2: Array1<f32>,
    w3: Array1<f32>,
    b3: f32,
}

fn host(t: Tensor<2>) -> Array2<f32> {
    let [r, c] = t.dims();
    let v = crate::host::host_f32(t.into_data());
    Array2::from_shape_vec((r, c), v).expect("a [r, c] tensor holds r · c values")
}

impl QueryMlp {
    /// From a decoder and its `cell_hidden` output [1, cells, H] for one object.
    pub fn new(decoder: &ShapeDecoder, cell_hidden: Tensor<3>) -> Self {
        let w = decoder.query_weights();
        let [_, cells, h] = cell_hidden.dims();
        let mut ch = host(cell_hidden.reshape([cells, h]));
        let b1 = host(w.b1.reshape([1, h]));
        ch += &b1.row(0);
        QueryMlp {
            fourier: w.fourier,
            tau: w.truncation as f32,
            cell_hidden: ch,
            w1: host(w.w1),
            w2: host(w.w2),
            b2: host(w.b2.reshape([1, h])).row(0).to_owned(),
            w3: host(w.w3).column(0).to_owned(),
            b3: host(w.b3.reshape([1, 1]))[[0, 0]],
        }
    }

    /// The truncated signed distance at `points`.
    pub fn distances(&self, grid: &LatentGrid, points: &[DVec3]) -> Vec<f64> {
        let tiles: Vec<Vec<f64>> = points
            .par_chunks(TILE)
            .map(|chunk| self.tile(&QueryGeometry::new(grid, chunk), chunk.len()))
            .collect();
        tiles.concat()
    }

    /// The activations of a tile's 8 · n corner rows: the first and second
    /// hidden layers after their ReLUs, and the output before its tanh.
    fn activations(&self, q: &QueryGeometry, n: usize) -> (Array2<f32>, Array2<f32>, Array1<f32>) {
        let rows = 8 * n;
        let h = self.cell_hidden.ncols();
        let mut x = Array2::<f32>::zeros((rows, self.w1.nrows()));
        let mut h1 = Array2::<f32>::zeros((rows, h));
        for (r, (mut xr, mut hr)) in x
            .axis_iter_mut(Axis(0))
            .zip(h1.axis_iter_mut(Axis(0)))
            .enumerate()
        {
            let l = &q.local[3 * r..3 * r + 3];
            let mut s = [0f32; 3];
            let mut c = [0f32; 3];
            for a in 0..3 {
                xr[a] = l[a];
                let t = std::f32::consts::FRAC_PI_4 * l[a];
                (s[a], c[a]) = t.sin_cos();
            }
            for k in 0..self.fourier {
                for a in 0..3 {
                    xr[3 + 6 * k + a] = s[a];
                    xr[6 + 6 * k + a] = c[a];
                    // sin 2t = 2 sin t cos t, cos 2t = 1 − 2 sin² t.
                    let s2 = 2.0 * s[a] * c[a];
                    c[a] = 1.0 - 2.0 * s[a] * s[a];
                    s[a] = s2;
                }
            }
            hr.assign(&self.cell_hidden.row(q.corner[r] as usize));
        }
        general_mat_mul(1.0, &x, &self.w1, 1.0, &mut h1);
        h1.mapv_inplace(|v| v.max(0.0));
        let mut h2 = Array2::<f32>::zeros((rows, h));
        h2 += &self.b2;
        general_mat_mul(1.0, &h1, &self.w2, 1.0, &mut h2);
        h2.mapv_inplace(|v| v.max(0.0));
        let raw = h2.dot(&self.w3) + self.b3;
        (h1, h2, raw)
    }

    fn tile(&self, q: &QueryGeometry, n: usize) -> Vec<f64> {
        let (_, _, raw) = self.activations(q, n);
        (0..n)
            .map(|i| {
                (0..8)
                    .map(|k| {
                        let r = 8 * i + k;
                        (q.weight[r] * self.tau * raw[r].tanh()) as f64
                    })
                    .sum()
            })
            .collect()
    }

    /// ∂(Σ_i g_i f(p_i)) / ∂h for the per-cell first-layer terms h (the
    /// `cell_hidden` this was built from), [cells · H] row-major: the query
    /// MLP's backward pass on the host, so that burn's autodiff only has to
    /// run from h back to the latent, once per cell instead of eight times
    /// per point. Tiles are summed in order, so the result is the same at
    /// any thread count.
    pub fn hidden_gradient(&self, grid: &LatentGrid, points: &[DVec3], g: &[f64]) -> Vec<f32> {
        let (cells, h) = self.cell_hidden.dim();
        let parts: Vec<(Vec<usize>, Array2<f32>)> = points
            .par_chunks(TILE)
            .zip(g.par_chunks(TILE))
            .map(|(chunk, g)| self.tile_gradient(&QueryGeometry::new(grid, chunk), g))
            .collect();
        let mut out = vec![0f32; cells * h];
        for (corners, rows) in parts {
            for (&c, row) in corners.iter().zip(rows.axis_iter(Axis(0))) {
                for (o, v) in out[c * h..(c + 1) * h].iter_mut().zip(row) {
                    *o += v;
                }
            }
        }
        out
    }

    /// One tile's share of [`Self::hidden_gradient`]: the cells its corners
    /// name (sorted) and the gradient rows of those cells.
    fn tile_gradient(&self, q: &QueryGeometry, g: &[f64]) -> (Vec<usize>, Array2<f32>) {
        let n = g.len();
        let (h1, mut d2, raw) = self.activations(q, n);
        // δ at the second layer: g w τ (1 − tanh²) w₃, through its ReLU.
        for (r, mut row) in d2.axis_iter_mut(Axis(0)).enumerate() {
            let s = raw[r].tanh();
            let d = g[r / 8] as f32 * q.weight[r] * self.tau * (1.0 - s * s);
            for (v, w) in row.iter_mut().zip(&self.w3) {
                *v = if *v > 0.0 { d * w } else { 0.0 };
            }
        }
        // δ at the first layer: through W₂ᵀ and its ReLU.
        let mut d1 = d2.dot(&self.w2.t());
        d1.zip_mut_with(&h1, |d, &a| {
            if a <= 0.0 {
                *d = 0.0
            }
        });
        let mut corners: Vec<usize> = q.corner.iter().map(|&c| c as usize).collect();
        corners.sort_unstable();
        corners.dedup();
        let mut acc = Array2::<f32>::zeros((corners.len(), d1.ncols()));
        for (r, row) in d1.axis_iter(Axis(0)).enumerate() {
            let k = corners.partition_point(|&c| c < q.corner[r] as usize);
            let mut out = acc.row_mut(k);
            out += &row;
        }
        (corners, acc)
    }
}
