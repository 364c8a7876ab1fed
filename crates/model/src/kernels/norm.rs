//! Layer normalisation with its own backward pass, as a burn backend extension on
//! `flex` and its autodiff.
//!
//! y = γ ⊙ x̂ + β,  x̂ = (x − μ) / √(σ² + ε), over the last axis of each row.
//!
//! Written by hand because burn's autodiff has no layer-norm node: it records the
//! norm as its decomposition (mean, subtraction, variance, division, scale, shift),
//! and on the channel stage's [B·V·N, d] tensors each of those ops and its backward
//! is a full pass (0.013 s forward and 0.030 s backward at 51,200 × 64, measured).
//! Here the forward is one pass that keeps μ and 1/σ per row, and the backward the
//! closed form
//!
//! dx = (1/σ) (g − mean(g) − x̂ · mean(g ⊙ x̂)),  g = γ ⊙ dy,
//! dγ = Σ_rows dy ⊙ x̂,  dβ = Σ_rows dy,
//!
//! with the parameter sums taken per fixed block of rows and then added in block
//! order, so the results do not depend on the thread count.

use std::sync::Arc;

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{backend_extension, Autodiff, Dispatch, Flex};
use burn::nn::LayerNorm;
use burn::prelude::*;
use rayon::prelude::*;

use super::{flex, fused_available, parent_ids, register_grads, sum_blocks, tracked, zeroed, Host};

/// Rows per block of the parameter-gradient sums (fixed, for determinism).
const BLOCK: usize = 512;

/// The backend operation: x [.., d], γ \[d\], β \[d\] → [.., d].
#[backend_extension(Flex, Autodiff)]
pub trait LayerNormOps: burn::backend::Backend {
    /// The layer norm of x's rows, fused.
    fn fused_layer_norm(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        epsilon: f32,
    ) -> FloatTensor<Self>;
}

/// ε of the network's norms (burn's `LayerNormConfig` default, which they use).
pub const EPSILON: f32 = 1e-5;

/// `norm` applied to `x` [.., d]: the fused operation on flex, burn's elsewhere.
pub fn layer_norm<const D: usize>(norm: &LayerNorm, x: Tensor<D>) -> Tensor<D> {
    let beta = match &norm.beta {
        Some(b) if fused_available(&x.device()) => b.val(),
        _ => return norm.forward(x),
    };
    Tensor::from_dispatch(Dispatch::fused_layer_norm(
        x.into_dispatch(),
        norm.gamma.val().into_dispatch(),
        beta.into_dispatch(),
        EPSILON,
    ))
}

/// (μ, 1/σ) of one row.
#[inline]
fn row_stat(xr: &[f32], eps: f32) -> (f32, f32) {
    let d = xr.len() as f32;
    let mean = xr.iter().sum::<f32>() / d;
    let var = xr.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / d;
    (mean, 1.0 / (var + eps).sqrt())
}

/// The norm's backward for one row: dx from dy and x̂, and the row's terms added
/// to dγ and dβ.
#[inline]
fn row_backward(
    dyr: &[f32],
    xhat: &[f32],
    gamma: &[f32],
    rstd: f32,
    (dgamma, dbeta): (&mut [f32], &mut [f32]),
    dx: &mut [f32],
) {
    let d = gamma.len();
    let (mut sum_g, mut sum_gx) = (0f32, 0f32);
    for c in 0..d {
        let g = gamma[c] * dyr[c];
        sum_g += g;
        sum_gx += g * xhat[c];
        dgamma[c] += dyr[c] * xhat[c];
        dbeta[c] += dyr[c];
    }
    let (mg, mgx) = (sum_g / d as f32, sum_gx / d as f32);
    for c in 0..d {
        dx[c] = rstd * (gamma[c] * dyr[c] - mg - xhat[c] * mgx);
    }
}

/// Forward on the host: y, and μ and 1/σ per row.
fn forward_host(x: &Host, gamma: &[f32], beta: &[f32], eps: f32) -> (Vec<f32>, Vec<f32>) {
    let d = gamma.len();
    let rows = x.len / d.max(1);
    let x = x.data();
    let mut y = zeroed(rows * d);
    let mut stats = zeroed(rows * 2);
    y.par_chunks_mut(BLOCK * d)
        .zip(stats.par_chunks_mut(BLOCK * 2))
        .enumerate()
        .for_each(|(blk, (y, stats))| {
            for (r, (y, st)) in y.chunks_mut(d).zip(stats.chunks_mut(2)).enumerate() {
                let row = blk * BLOCK + r;
                let xr = &x[row * d..(row + 1) * d];
                let (mean, rstd) = row_stat(xr, eps);
                for (((o, v), g), b) in y.iter_mut().zip(xr).zip(gamma).zip(beta) {
                    *o = (v - mean) * rstd * g + b;
                }
                st[0] = mean;
                st[1] = rstd;
            }
        });
    (y, stats)
}

/// (dx, dγ, dβ) from the output's gradient `dy`.
fn backward_host(dy: &Host, x: &Host, gamma: &[f32], stats: &[f32]) -> [Vec<f32>; 3] {
    let d = gamma.len();
    let rows = x.len / d.max(1);
    let (dy, x) = (dy.data(), x.data());
    let mut dx = zeroed(rows * d);
    let blocks = rows.div_ceil(BLOCK);
    // Per block: Σ dy ⊙ x̂ and Σ dy.
    let mut partial = zeroed(blocks * 2 * d);
    dx.par_chunks_mut(BLOCK * d)
        .zip(partial.par_chunks_mut(2 * d))
        .enumerate()
        .for_each(|(blk, (dx, part))| {
            let (dg, db) = part.split_at_mut(d);
            let mut xhat = vec![0f32; d];
            for (r, dx) in dx.chunks_mut(d).enumerate() {
                let row = blk * BLOCK + r;
                let (mean, rstd) = (stats[2 * row], stats[2 * row + 1]);
                let (xr, dyr) = (&x[row * d..(row + 1) * d], &dy[row * d..(row + 1) * d]);
                for (h, v) in xhat.iter_mut().zip(xr) {
                    *h = (v - mean) * rstd;
                }
                row_backward(dyr, &xhat, gamma, rstd, (&mut *dg, &mut *db), dx);
            }
        });
    let total = sum_blocks(&partial, 2 * d);
    let (dgamma, dbeta) = total.split_at(d);
    [dx, dgamma.to_vec(), dbeta.to_vec()]
}

/// The forward pass on flex primitives: y, the row statistics and the contiguous x.
fn forward_flex(
    x: FlexTensor,
    gamma: FlexTensor,
    beta: FlexTensor,
    eps: f32,
) -> (FlexTensor, Vec<f32>, Host, Vec<f32>) {
    let (x, gamma, beta) = (Host::new(x), Host::new(gamma), Host::new(beta));
    let d = gamma.len;
    // Programming errors, not user data: the network builds these tensors.
    assert!(
        x.dims.last() == Some(&d) && beta.len == d,
        "layer norm: x [.., d], γ [d] and β [d] must agree"
    );
    let (y, stats) = forward_host(&x, gamma.data(), beta.data(), eps);
    let y = flex(y, &x.dims);
    (y, stats, x, gamma.data().to_vec())
}

impl LayerNormOps for Flex {
    fn fused_layer_norm(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        epsilon: f32,
    ) -> FloatTensor<Self> {
        forward_flex(x, gamma, beta, epsilon).0
    }
}

/// What the backward pass needs: x (contiguous), γ and the row statistics.
type State = (FlexTensor, Arc<Vec<f32>>, Arc<Vec<f32>>);

#[derive(Debug)]
struct LayerNormBackward;

impl Backward<Flex, 3> for LayerNormBackward {
    type State = State;

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _: &mut Checkpointer) {
        let ids = parent_ids(&ops);
        let dy = Host::new(grads.consume::<Flex>(&ops.node));
        let (x, gamma, stats) = ops.state;
        let x = Host::new(x);
        let d = gamma.len();
        let out = backward_host(&dy, &x, &gamma, &stats);
        register_grads(ids, grads, out, [x.dims.clone(), vec![d], vec![d]]);
    }
}

impl<C: CheckpointStrategy> LayerNormOps for Autodiff<Flex, C> {
    fn fused_layer_norm(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        epsilon: f32,
    ) -> FloatTensor<Self> {
        tracked::<_, C, 3>(LayerNormBackward, [x, gamma, beta], |[x, g, b]| {
            let (y, stats, x, gamma) = forward_flex(x, g, b, epsilon);
            (y, (x.t, Arc::new(gamma), Arc::new(stats)))
        })
    }
}

/// The norm followed by a Linear, fused: y = (γ ⊙ x̂ + β) W + b for x [R, d],
/// W [d, e] (the channel layers' packed q/k/v projection, e = 3d).
///
/// Each tile of rows is normalised and multiplied while it is in cache, so neither
/// the normalised [R, d] rows nor a separate bias pass over [R, e] is ever written;
/// the backward recomputes the tile's normalised rows from x and the kept row
/// statistics, then runs the product's and the norm's backward per tile, with the
/// parameter sums per fixed block of rows (thread-count independent).
#[backend_extension(Flex, Autodiff)]
pub trait NormLinearOps: burn::backend::Backend {
    /// The layer norm of x's rows followed by a Linear, fused.
    fn fused_norm_linear(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        w: FloatTensor<Self>,
        b: FloatTensor<Self>,
        epsilon: f32,
    ) -> FloatTensor<Self>;
}

/// (γ ⊙ x̂ + β) W + b for x [R, d] (flex only: see `nbhd::fused_available`).
pub fn norm_linear(
    x: Tensor<2>,
    gamma: Tensor<1>,
    beta: Tensor<1>,
    w: Tensor<2>,
    b: Tensor<1>,
) -> Tensor<2> {
    Tensor::from_dispatch(Dispatch::fused_norm_linear(
        x.into_dispatch(),
        gamma.into_dispatch(),
        beta.into_dispatch(),
        w.into_dispatch(),
        b.into_dispatch(),
        EPSILON,
    ))
}

/// Rows per tile of the fused norm and product.
const NL_TILE: usize = 256;

/// The parameters on the host.
struct NlParams {
    d: usize,
    e: usize,
    gamma: Vec<f32>,
    beta: Vec<f32>,
    w: Vec<f32>,
    b: Vec<f32>,
}

impl std::fmt::Debug for NlParams {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "NormLinear [{} → {}]", self.d, self.e)
    }
}

impl NlParams {
    fn w(&self) -> ndarray::ArrayView2<'_, f32> {
        ndarray::ArrayView2::from_shape((self.d, self.e), &self.w).expect("W is [d, e]")
    }

    /// x̂ and y = γ ⊙ x̂ + β of rows r0..r1, from x and the row statistics.
    fn normed(&self, x: &[f32], stats: &[f32], r0: usize, r1: usize) -> (Vec<f32>, Vec<f32>) {
        let d = self.d;
        let mut xhat = vec![0f32; (r1 - r0) * d];
        let mut y = vec![0f32; (r1 - r0) * d];
        for r in r0..r1 {
            let (mean, rstd) = (stats[2 * r], stats[2 * r + 1]);
            let o = (r - r0) * d;
            for c in 0..d {
                let v = (x[r * d + c] - mean) * rstd;
                xhat[o + c] = v;
                y[o + c] = v * self.gamma[c] + self.beta[c];
            }
        }
        (xhat, y)
    }
}

/// Row statistics (μ, 1/σ) of x [R, d].
fn row_stats(x: &[f32], d: usize, eps: f32) -> Vec<f32> {
    let rows = x.len() / d.max(1);
    let mut stats = zeroed(rows * 2);
    stats
        .par_chunks_mut(BLOCK * 2)
        .enumerate()
        .for_each(|(blk, st)| {
            for (r, s) in st.chunks_mut(2).enumerate() {
                let row = blk * BLOCK + r;
                (s[0], s[1]) = row_stat(&x[row * d..(row + 1) * d], eps);
            }
        });
    stats
}

fn nl_forward_host(x: &[f32], stats: &[f32], p: &NlParams) -> Vec<f32> {
    let rows = x.len() / p.d.max(1);
    let mut out = zeroed(rows * p.e);
    out.par_chunks_mut(NL_TILE * p.e)
        .enumerate()
        .for_each(|(t, out)| {
            let (r0, r1) = (t * NL_TILE, (t * NL_TILE + NL_TILE).min(rows));
            let (_, y) = p.normed(x, stats, r0, r1);
            let y = ndarray::ArrayView2::from_shape((r1 - r0, p.d), &y).expect("tile");
            let mut ov =
                ndarray::ArrayViewMut2::from_shape((r1 - r0, p.e), out).expect("tile rows");
            for mut row in ov.rows_mut() {
                row.assign(&ndarray::ArrayView1::from(&p.b));
            }
            ndarray::linalg::general_mat_mul(1.0, &y, &p.w(), 1.0, &mut ov);
        });
    out
}

/// (dx, dγ, dβ, dW, db) from the output's gradient g [R, e].
fn nl_backward_host(g: &[f32], x: &[f32], stats: &[f32], p: &NlParams) -> [Vec<f32>; 5] {
    use ndarray::linalg::general_mat_mul;
    use ndarray::{Array2, ArrayView2, ArrayViewMut2, Axis};
    let (d, e) = (p.d, p.e);
    let rows = x.len() / d.max(1);
    let part = d + d + d * e + e;
    let blocks = rows.div_ceil(BLOCK).max(1);
    let mut partial = zeroed(blocks * part);
    let mut dx = zeroed(rows * d);
    partial
        .par_chunks_mut(part)
        .zip(dx.par_chunks_mut(BLOCK * d))
        .enumerate()
        .for_each(|(blk, (part, dx))| {
            let (dgamma, rest) = part.split_at_mut(d);
            let (dbeta, rest) = rest.split_at_mut(d);
            let (dw, db) = rest.split_at_mut(d * e);
            let mut dw = ArrayViewMut2::from_shape((d, e), dw).expect("dW");
            let (b0, b1) = (blk * BLOCK, (blk * BLOCK + BLOCK).min(rows));
            let mut r0 = b0;
            while r0 < b1 {
                let r1 = (r0 + NL_TILE).min(b1);
                let n = r1 - r0;
                let (xhat, y) = p.normed(x, stats, r0, r1);
                let yv = ArrayView2::from_shape((n, d), &y).expect("tile");
                let gt = ArrayView2::from_shape((n, e), &g[r0 * e..r1 * e]).expect("tile");
                general_mat_mul(1.0, &yv.t(), &gt, 1.0, &mut dw);
                for (acc, s) in db.iter_mut().zip(gt.sum_axis(Axis(0))) {
                    *acc += s;
                }
                // dy = g Wᵀ, then the norm's backward row by row.
                let mut dy = Array2::<f32>::zeros((n, d));
                general_mat_mul(1.0, &gt, &p.w().t(), 0.0, &mut dy);
                let dy = dy.as_slice().expect("a fresh array is contiguous");
                for r in 0..n {
                    let o = (r0 - b0 + r) * d;
                    row_backward(
                        &dy[r * d..(r + 1) * d],
                        &xhat[r * d..(r + 1) * d],
                        &p.gamma,
                        stats[2 * (r0 + r) + 1],
                        (&mut *dgamma, &mut *dbeta),
                        &mut dx[o..o + d],
                    );
                }
                r0 = r1;
            }
        });
    let total = sum_blocks(&partial, part);
    let (dgamma, rest) = total.split_at(d);
    let (dbeta, rest) = rest.split_at(d);
    let (dw, db) = rest.split_at(d * e);
    [
        dx,
        dgamma.to_vec(),
        dbeta.to_vec(),
        dw.to_vec(),
        db.to_vec(),
    ]
}

fn nl_forward_flex(inputs: [FlexTensor; 5], eps: f32) -> (FlexTensor, Host, Vec<f32>, NlParams) {
    let [x, gamma, beta, w, b] = inputs.map(Host::new);
    let d = gamma.len;
    // Programming errors, not user data: the network builds these tensors.
    assert!(
        x.dims.len() == 2
            && x.dims[1] == d
            && beta.len == d
            && w.dims.len() == 2
            && w.dims[0] == d
            && b.len == w.dims[1],
        "norm + linear: x [R, d], γ, β [d], W [d, e], b [e] must agree"
    );
    let p = NlParams {
        d,
        e: w.dims[1],
        gamma: gamma.data().to_vec(),
        beta: beta.data().to_vec(),
        w: w.data().to_vec(),
        b: b.data().to_vec(),
    };
    let stats = row_stats(x.data(), d, eps);
    let rows = x.dims[0];
    let y = flex(nl_forward_host(x.data(), &stats, &p), &[rows, p.e]);
    (y, x, stats, p)
}

impl NormLinearOps for Flex {
    fn fused_norm_linear(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        w: FloatTensor<Self>,
        b: FloatTensor<Self>,
        epsilon: f32,
    ) -> FloatTensor<Self> {
        nl_forward_flex([x, gamma, beta, w, b], epsilon).0
    }
}

#[derive(Debug)]
struct NormLinearBackward;

impl Backward<Flex, 5> for NormLinearBackward {
    type State = (FlexTensor, Arc<Vec<f32>>, Arc<NlParams>);

    fn backward(self, ops: Ops<Self::State, 5>, grads: &mut Gradients, _: &mut Checkpointer) {
        let ids = parent_ids(&ops);
        let g = Host::new(grads.consume::<Flex>(&ops.node));
        let (x, stats, p) = ops.state;
        let x = Host::new(x);
        let rows = x.dims[0];
        let out = nl_backward_host(g.data(), x.data(), &stats, &p);
        let dims = [
            vec![rows, p.d],
            vec![p.d],
            vec![p.d],
            vec![p.d, p.e],
            vec![p.e],
        ];
        register_grads(ids, grads, out, dims);
    }
}

impl<C: CheckpointStrategy> NormLinearOps for Autodiff<Flex, C> {
    fn fused_norm_linear(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        w: FloatTensor<Self>,
        b: FloatTensor<Self>,
        epsilon: f32,
    ) -> FloatTensor<Self> {
        tracked::<_, C, 5>(NormLinearBackward, [x, gamma, beta, w, b], |inputs| {
            let (y, x, stats, p) = nl_forward_flex(inputs, epsilon);
            (y, (x.t, Arc::new(stats), Arc::new(p)))
        })
    }
}
