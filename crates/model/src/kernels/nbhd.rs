//! Fused neighbourhood attention (the MSA and GAT layers of docs/recon.md) with its
//! own backward pass, as a burn backend extension on `flex` and its autodiff.
//!
//! h'_ij = Σ_{k ∈ N(j)} a_ijk (v_ik + m_jk),  a_ijk = softmax_k(s · q_ijᵀ(k_ik + m_jk)).
//!
//! Written by hand because burn has no sparse or neighbourhood attention: the dense
//! masked form does N × N work for the K ≪ N neighbours of each site (100 × 100
//! against 100 × 9 on the hemisphere), and its autodiff keeps every [B·V, N, N]
//! intermediate. Here each (view, site) row reads its K neighbours' rows in place,
//! and the backward pass is the closed form below, so the layer costs
//! O(B·V · N · K · d) both ways. Every output element is summed by one thread in a
//! fixed order, so the results do not depend on the thread count.

use std::sync::Arc;

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{backend_extension, Autodiff, Dispatch, Flex};
use burn::prelude::*;
use rayon::prelude::*;

use super::{flex, parent_ids, register_grads, tracked, zeroed, Host};

/// N(j) of every site j, K slots each (j itself first), on the host.
#[derive(Clone, Debug)]
pub struct Neighbourhood {
    /// Sites N.
    pub n: usize,
    /// Slots per site K.
    pub k: usize,
    /// Slot (j, s) → site index, or `None` for padding: [N · K].
    pub idx: Arc<[Option<u32>]>,
}

/// The backend operation: qkv = [q | k | v] [BV, N, 3d], m [N, K, d] → [BV, N, d].
#[backend_extension(Flex, Autodiff)]
pub trait NeighbourhoodOps: burn::backend::Backend {
    /// The attention of every (view, site) row over its neighbours' rows.
    fn neighbourhood_attention(
        qkv: FloatTensor<Self>,
        m: FloatTensor<Self>,
        nb: Neighbourhood,
        scale: f32,
    ) -> FloatTensor<Self>;
}

/// The fused layer on packed projections: qkv = [q | k | v] [BV, N, 3d] (one
/// matrix product makes all three), m_jk [N, K, d] (zeros for GAT) → [BV, N, d].
pub fn neighbourhood_attention_packed(
    qkv: Tensor<3>,
    m: Tensor<3>,
    nb: &Neighbourhood,
    scale: f32,
) -> Tensor<3> {
    Tensor::from_dispatch(Dispatch::neighbourhood_attention(
        qkv.into_dispatch(),
        m.into_dispatch(),
        nb.clone(),
        scale,
    ))
}

/// The fused layer on separate q, k, v [BV, N, d] (packed first).
pub fn neighbourhood_attention(
    q: Tensor<3>,
    k: Tensor<3>,
    v: Tensor<3>,
    m: Tensor<3>,
    nb: &Neighbourhood,
    scale: f32,
) -> Tensor<3> {
    neighbourhood_attention_packed(Tensor::cat(vec![q, k, v], 2), m, nb, scale)
}

/// Slot (j, s) → the neighbour's site (padding: `None`).
#[inline]
fn slot(nb: &Neighbourhood, j: usize, s: usize) -> Option<usize> {
    nb.idx[j * nb.k + s].map(|c| c as usize)
}

/// aᵀ(b + c), in eight lanes so that it vectorises (a plain f32 sum is one
/// sequential chain: the compiler may not reorder it).
#[inline]
fn dot_sum(a: &[f32], b: &[f32], c: &[f32]) -> f32 {
    let mut acc = [0f32; 8];
    let (a8, b8, c8) = (a.chunks_exact(8), b.chunks_exact(8), c.chunks_exact(8));
    let tail: f32 = a8
        .remainder()
        .iter()
        .zip(b8.remainder())
        .zip(c8.remainder())
        .map(|((x, y), z)| x * (y + z))
        .sum();
    for ((x, y), z) in a8.zip(b8).zip(c8) {
        for l in 0..8 {
            acc[l] += x[l] * (y[l] + z[l]);
        }
    }
    acc.iter().sum::<f32>() + tail
}

/// Rows of the packed projections: q_i, k_i and v_i of channel i of one view.
#[derive(Clone, Copy)]
struct Rows {
    d: usize,
}

impl Rows {
    #[inline]
    fn q(self, i: usize) -> std::ops::Range<usize> {
        3 * self.d * i..3 * self.d * i + self.d
    }
    #[inline]
    fn k(self, i: usize) -> std::ops::Range<usize> {
        3 * self.d * i + self.d..3 * self.d * i + 2 * self.d
    }
    #[inline]
    fn v(self, i: usize) -> std::ops::Range<usize> {
        3 * self.d * i + 2 * self.d..3 * self.d * (i + 1)
    }
}

/// Forward on the host: the output [BV, N, d] and the weights a [BV, N, K].
fn forward_host(qkv: &Host, m: &Host, nb: &Neighbourhood, scale: f32) -> (Vec<f32>, Vec<f32>) {
    let (n, kk) = (nb.n, nb.k);
    let d = qkv.dims[2] / 3;
    let bv = qkv.dims[0];
    let r = Rows { d };
    let (qkv, m) = (qkv.data(), m.data());
    let mut out = zeroed(bv * n * d);
    let mut att = zeroed(bv * n * kk);
    out.par_chunks_mut(n * d)
        .zip(att.par_chunks_mut(n * kk))
        .zip(qkv.par_chunks(n * 3 * d))
        .for_each(|((out, att), x)| {
            for j in 0..n {
                let qj = &x[r.q(j)];
                let a = &mut att[j * kk..(j + 1) * kk];
                let mut max = f32::NEG_INFINITY;
                for (s, a) in a.iter_mut().enumerate() {
                    *a = match slot(nb, j, s) {
                        Some(c) => {
                            let mj = &m[(j * kk + s) * d..(j * kk + s + 1) * d];
                            scale * dot_sum(qj, &x[r.k(c)], mj)
                        }
                        None => f32::NEG_INFINITY,
                    };
                    max = max.max(*a);
                }
                let mut total = 0f32;
                for a in a.iter_mut() {
                    *a = if a.is_finite() { (*a - max).exp() } else { 0.0 };
                    total += *a;
                }
                let o = &mut out[j * d..(j + 1) * d];
                for (s, a) in a.iter_mut().enumerate() {
                    *a /= total;
                    if let Some(c) = slot(nb, j, s) {
                        let mj = &m[(j * kk + s) * d..(j * kk + s + 1) * d];
                        for ((o, x), y) in o.iter_mut().zip(&x[r.v(c)]).zip(mj) {
                            *o += *a * (x + y);
                        }
                    }
                }
            }
        });
    (out, att)
}

/// The gradients (dqkv, dm) from the output's gradient g [BV, N, d].
fn backward_host(
    g: &Host,
    qkv: &Host,
    m: &Host,
    att: &[f32],
    nb: &Neighbourhood,
    scale: f32,
) -> [Vec<f32>; 2] {
    let (n, kk) = (nb.n, nb.k);
    let d = qkv.dims[2] / 3;
    let bv = qkv.dims[0];
    let r = Rows { d };
    let (g, qkv, m) = (g.data(), qkv.data(), m.data());
    let mut dqkv = zeroed(bv * n * 3 * d);
    // ∂L/∂s_ijk, kept for m's gradient.
    let mut ds = zeroed(bv * n * kk);
    // Pass 1, one view at a time: its rows of dq, dk and dv only take terms from
    // the same view.
    dqkv.par_chunks_mut(n * 3 * d)
        .zip(ds.par_chunks_mut(n * kk))
        .zip(qkv.par_chunks(n * 3 * d))
        .zip(g.par_chunks(n * d))
        .enumerate()
        .for_each(|(b, (((dx, ds), x), g))| {
            for j in 0..n {
                let gj = &g[j * d..(j + 1) * d];
                let a = &att[(b * n + j) * kk..(b * n + j + 1) * kk];
                let dsj = &mut ds[j * kk..(j + 1) * kk];
                // ∂L/∂a_ijk = g_ijᵀ(v_ik + m_jk); dv_ik += a_ijk g_ij.
                let mut weighted = 0f32;
                for s in 0..kk {
                    if let Some(c) = slot(nb, j, s) {
                        let mj = &m[(j * kk + s) * d..(j * kk + s + 1) * d];
                        dsj[s] = dot_sum(gj, &x[r.v(c)], mj);
                        weighted += a[s] * dsj[s];
                        for (x, y) in dx[r.v(c)].iter_mut().zip(gj) {
                            *x += a[s] * y;
                        }
                    }
                }
                // Softmax: ∂L/∂s = a (∂L/∂a − Σ a ∂L/∂a).
                for s in 0..kk {
                    dsj[s] = a[s] * (dsj[s] - weighted);
                }
                // dq_ij = scale Σ_k ds (k_ik + m_jk); dk_ik += scale ds q_ij.
                for s in 0..kk {
                    if let Some(c) = slot(nb, j, s) {
                        let w = scale * dsj[s];
                        let mj = &m[(j * kk + s) * d..(j * kk + s + 1) * d];
                        let (qj, kc) = (&x[r.q(j)], &x[r.k(c)]);
                        for ((o, y), z) in dx[r.q(j)].iter_mut().zip(kc).zip(mj) {
                            *o += w * (y + z);
                        }
                        for (o, y) in dx[r.k(c)].iter_mut().zip(qj) {
                            *o += w * y;
                        }
                    }
                }
            }
        });
    // Pass 2, one site at a time: dm_jk = Σ_i a_ijk g_ij + scale ds_ijk q_ij.
    let mut dm = zeroed(n * kk * d);
    dm.par_chunks_mut(kk * d).enumerate().for_each(|(j, dm)| {
        for b in 0..bv {
            let gj = &g[(b * n + j) * d..(b * n + j + 1) * d];
            let qj = &qkv[b * n * 3 * d..][r.q(j)];
            for s in 0..kk {
                if slot(nb, j, s).is_none() {
                    continue;
                }
                let i = (b * n + j) * kk + s;
                let (a, w) = (att[i], scale * ds[i]);
                for ((x, y), z) in dm[s * d..(s + 1) * d].iter_mut().zip(gj).zip(qj) {
                    *x += a * y + w * z;
                }
            }
        }
    });
    [dqkv, dm]
}

/// The shapes the operation needs (programming errors, not user data: the network
/// builds these tensors itself).
fn check(qkv: &Host, m: &Host, nb: &Neighbourhood) {
    assert!(
        qkv.dims.len() == 3 && qkv.dims[2].is_multiple_of(3),
        "neighbourhood attention: qkv must be [BV, N, 3d]"
    );
    assert_eq!(
        qkv.dims[1], nb.n,
        "neighbourhood attention: N differs from N(j)'s"
    );
    assert_eq!(
        m.dims,
        [nb.n, nb.k, qkv.dims[2] / 3],
        "neighbourhood attention: m is [N, K, d]"
    );
}

/// The forward pass on flex primitives: the output, the weights a [BV, N, K] and
/// the inputs in the contiguous form that the backward pass reads again.
fn forward_flex(
    qkv: FlexTensor,
    m: FlexTensor,
    nb: &Neighbourhood,
    scale: f32,
) -> (FlexTensor, Vec<f32>, [FlexTensor; 2]) {
    let (qkv, m) = (Host::new(qkv), Host::new(m));
    check(&qkv, &m, nb);
    let (out, att) = forward_host(&qkv, &m, nb, scale);
    let dims = [qkv.dims[0], qkv.dims[1], qkv.dims[2] / 3];
    (flex(out, &dims), att, [qkv.t, m.t])
}

impl NeighbourhoodOps for Flex {
    fn neighbourhood_attention(
        qkv: FloatTensor<Self>,
        m: FloatTensor<Self>,
        nb: Neighbourhood,
        scale: f32,
    ) -> FloatTensor<Self> {
        forward_flex(qkv, m, &nb, scale).0
    }
}

/// What the backward pass needs: the inputs, the weights a and the graph.
type State = ([FlexTensor; 2], Arc<Vec<f32>>, Neighbourhood, f32);

#[derive(Debug)]
struct NeighbourhoodBackward;

impl Backward<Flex, 2> for NeighbourhoodBackward {
    type State = State;

    fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _: &mut Checkpointer) {
        let ids = parent_ids(&ops);
        let g = Host::new(grads.consume::<Flex>(&ops.node));
        let ([qkv, m], att, nb, scale) = ops.state;
        let (qkv, m) = (Host::new(qkv), Host::new(m));
        let grads_host = backward_host(&g, &qkv, &m, &att, &nb, scale);
        register_grads(ids, grads, grads_host, [&qkv.dims, &m.dims]);
    }
}

impl<C: CheckpointStrategy> NeighbourhoodOps for Autodiff<Flex, C> {
    fn neighbourhood_attention(
        qkv: FloatTensor<Self>,
        m: FloatTensor<Self>,
        nb: Neighbourhood,
        scale: f32,
    ) -> FloatTensor<Self> {
        tracked::<_, C, 2>(NeighbourhoodBackward, [qkv, m], |[qkv, m]| {
            let (out, att, inputs) = forward_flex(qkv, m, &nb, scale);
            (out, (inputs, Arc::new(att), nb, scale))
        })
    }
}
