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
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{backend_extension, Autodiff, Dispatch, Flex};
use burn::nn::LayerNorm;
use burn::prelude::*;
use rayon::prelude::*;

use super::nbhd::{flex, fused_available, zeroed, Host};

/// Rows per block of the parameter-gradient sums (fixed, for determinism).
const BLOCK: usize = 512;

/// The backend operation: x [.., d], γ [d], β [d] → [.., d].
#[backend_extension(Flex, Autodiff)]
pub trait LayerNormOps: burn::backend::Backend {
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
                let mean = xr.iter().sum::<f32>() / d as f32;
                let var = xr.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / d as f32;
                let rstd = 1.0 / (var + eps).sqrt();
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
            let mut g = vec![0f32; d];
            for (r, dx) in dx.chunks_mut(d).enumerate() {
                let row = blk * BLOCK + r;
                let (mean, rstd) = (stats[2 * row], stats[2 * row + 1]);
                let (xr, dyr) = (&x[row * d..(row + 1) * d], &dy[row * d..(row + 1) * d]);
                let (mut sum_g, mut sum_gx) = (0f32, 0f32);
                for i in 0..d {
                    xhat[i] = (xr[i] - mean) * rstd;
                    g[i] = gamma[i] * dyr[i];
                    sum_g += g[i];
                    sum_gx += g[i] * xhat[i];
                    dg[i] += dyr[i] * xhat[i];
                    db[i] += dyr[i];
                }
                let (mg, mgx) = (sum_g / d as f32, sum_gx / d as f32);
                for i in 0..d {
                    dx[i] = rstd * (g[i] - mg - xhat[i] * mgx);
                }
            }
        });
    let mut dgamma = vec![0f32; d];
    let mut dbeta = vec![0f32; d];
    for part in partial.chunks(2 * d) {
        for i in 0..d {
            dgamma[i] += part[i];
            dbeta[i] += part[d + i];
        }
    }
    [dx, dgamma, dbeta]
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
        let dy = Host::new(grads.consume::<Flex>(&ops.node));
        let (x, gamma, stats) = ops.state;
        let x = Host::new(x);
        let d = gamma.len();
        let out = backward_host(&dy, &x, &gamma, &stats);
        let dims = [x.dims.clone(), vec![d], vec![d]];
        for ((parent, grad), dims) in ops.parents.iter().zip(out).zip(dims) {
            if let Some(node) = parent {
                grads.register::<Flex>(node.id, flex(grad, &dims));
            }
        }
    }
}

impl<C: CheckpointStrategy> LayerNormOps for Autodiff<Flex, C> {
    fn fused_layer_norm(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        epsilon: f32,
    ) -> FloatTensor<Self> {
        let [(x, nx), (g, ng), (b, nb)] = [x, gamma, beta].map(|t| t.into_parts());
        let (y, stats, x, gamma) = forward_flex(x, g, b, epsilon);
        match LayerNormBackward
            .prepare::<C>([nx, ng, nb])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => prep.finish((x.t, Arc::new(gamma), Arc::new(stats)), y),
            OpsKind::UnTracked(prep) => prep.finish(y),
        }
    }
}
