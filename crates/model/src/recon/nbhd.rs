//! Fused neighbourhood attention (the MSA and GAT layers of DESIGN §8.2) with its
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
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{backend_extension, Autodiff, Dispatch, DispatchDevice, Flex};
use burn::prelude::*;
use rayon::prelude::*;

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

/// The backend operation: q, k, v [BV, N, d], m [N, K, d] → [BV, N, d].
#[backend_extension(Flex, Autodiff)]
pub trait NeighbourhoodOps: burn::backend::Backend {
    fn neighbourhood_attention(
        q: FloatTensor<Self>,
        k: FloatTensor<Self>,
        v: FloatTensor<Self>,
        m: FloatTensor<Self>,
        nb: Neighbourhood,
        scale: f32,
    ) -> FloatTensor<Self>;
}

/// Whether the fused operation runs on `device` (flex, with or without autodiff);
/// elsewhere the callers use the dense masked form.
pub fn fused_available(device: &Device) -> bool {
    matches!(
        device.as_dispatch().clone().inner(),
        DispatchDevice::Flex(_)
    )
}

/// The fused layer on tensors: q, k, v [BV, N, d], m_jk [N, K, d] (zeros for GAT).
pub fn neighbourhood_attention(
    q: Tensor<3>,
    k: Tensor<3>,
    v: Tensor<3>,
    m: Tensor<3>,
    nb: &Neighbourhood,
    scale: f32,
) -> Tensor<3> {
    Tensor::from_dispatch(Dispatch::neighbourhood_attention(
        q.into_dispatch(),
        k.into_dispatch(),
        v.into_dispatch(),
        m.into_dispatch(),
        nb.clone(),
        scale,
    ))
}

/// A flex tensor's f32 values as one slice (copied only if the tensor is strided).
pub(super) struct Host {
    pub(super) t: FlexTensor,
    offset: usize,
    pub(super) len: usize,
    pub(super) dims: Vec<usize>,
}

impl Host {
    pub(super) fn new(t: FlexTensor) -> Self {
        let t = t.to_contiguous();
        let dims = t.layout().shape().to_vec();
        let len = dims.iter().product();
        let offset = t.layout().start_offset();
        Host {
            t,
            offset,
            len,
            dims,
        }
    }

    pub(super) fn data(&self) -> &[f32] {
        &self.t.storage::<f32>()[self.offset..self.offset + self.len]
    }
}

/// A zeroed buffer, written once in one thread. (`vec![0.0; n]` maps fresh zero
/// pages that the parallel passes then fault in from two threads at once, which was
/// measured 3–5× slower than this serial fill plus the pass.)
pub(super) fn zeroed(n: usize) -> Vec<f32> {
    let mut v = Vec::with_capacity(n);
    v.resize(n, 0f32);
    v
}

pub(super) fn flex(data: Vec<f32>, dims: &[usize]) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(data, dims.to_vec()))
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

/// Forward on the host: the output [BV, N, d] and the weights a [BV, N, K].
fn forward_host(
    q: &Host,
    k: &Host,
    v: &Host,
    m: &Host,
    nb: &Neighbourhood,
    scale: f32,
) -> (Vec<f32>, Vec<f32>) {
    let (n, kk) = (nb.n, nb.k);
    let d = q.dims[2];
    let bv = q.dims[0];
    let (q, k, v, m) = (q.data(), k.data(), v.data(), m.data());
    let mut out = zeroed(bv * n * d);
    let mut att = zeroed(bv * n * kk);
    out.par_chunks_mut(n * d)
        .zip(att.par_chunks_mut(n * kk))
        .enumerate()
        .for_each(|(b, (out, att))| {
            let row = |i: usize| (b * n + i) * d..(b * n + i + 1) * d;
            for j in 0..n {
                let qj = &q[row(j)];
                let a = &mut att[j * kk..(j + 1) * kk];
                let mut max = f32::NEG_INFINITY;
                for (s, a) in a.iter_mut().enumerate() {
                    *a = match slot(nb, j, s) {
                        Some(c) => {
                            let mj = &m[(j * kk + s) * d..(j * kk + s + 1) * d];
                            scale * dot_sum(qj, &k[row(c)], mj)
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
                        for ((o, x), y) in o.iter_mut().zip(&v[row(c)]).zip(mj) {
                            *o += *a * (x + y);
                        }
                    }
                }
            }
        });
    (out, att)
}

/// The gradients (dq, dk, dv, dm) from the output's gradient g [BV, N, d].
#[allow(clippy::too_many_arguments)]
fn backward_host(
    g: &Host,
    q: &Host,
    k: &Host,
    v: &Host,
    m: &Host,
    att: &[f32],
    nb: &Neighbourhood,
    scale: f32,
) -> [Vec<f32>; 4] {
    let (n, kk) = (nb.n, nb.k);
    let d = q.dims[2];
    let bv = q.dims[0];
    let (g, q, k, v, m) = (g.data(), q.data(), k.data(), v.data(), m.data());
    let mut dq = zeroed(bv * n * d);
    let mut dk = zeroed(bv * n * d);
    let mut dv = zeroed(bv * n * d);
    // ∂L/∂s_ijk, kept for m's gradient.
    let mut ds = zeroed(bv * n * kk);
    // Pass 1, one view at a time: its rows of dq, dk and dv only take terms from
    // the same view.
    dq.par_chunks_mut(n * d)
        .zip(dk.par_chunks_mut(n * d))
        .zip(dv.par_chunks_mut(n * d))
        .zip(ds.par_chunks_mut(n * kk))
        .enumerate()
        .for_each(|(b, (((dq, dk), dv), ds))| {
            let base = b * n * d;
            let row = |i: usize| base + i * d..base + (i + 1) * d;
            let local = |i: usize| i * d..(i + 1) * d;
            for j in 0..n {
                let gj = &g[row(j)];
                let qj = &q[row(j)];
                let a = &att[(b * n + j) * kk..(b * n + j + 1) * kk];
                let dsj = &mut ds[j * kk..(j + 1) * kk];
                // ∂L/∂a_ijk = g_ijᵀ(v_ik + m_jk); dv_ik += a_ijk g_ij.
                let mut weighted = 0f32;
                for s in 0..kk {
                    if let Some(c) = slot(nb, j, s) {
                        let mj = &m[(j * kk + s) * d..(j * kk + s + 1) * d];
                        dsj[s] = dot_sum(gj, &v[row(c)], mj);
                        weighted += a[s] * dsj[s];
                        for (x, y) in dv[local(c)].iter_mut().zip(gj) {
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
                        for ((x, y), z) in dq[local(j)].iter_mut().zip(&k[row(c)]).zip(mj) {
                            *x += w * (y + z);
                        }
                        for (x, y) in dk[local(c)].iter_mut().zip(qj) {
                            *x += w * y;
                        }
                    }
                }
            }
        });
    // Pass 2, one site at a time: dm_jk = Σ_i a_ijk g_ij + scale ds_ijk q_ij.
    let mut dm = zeroed(n * kk * d);
    dm.par_chunks_mut(kk * d).enumerate().for_each(|(j, dm)| {
        for b in 0..bv {
            let r = (b * n + j) * d..(b * n + j + 1) * d;
            let (gj, qj) = (&g[r.clone()], &q[r]);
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
    [dq, dk, dv, dm]
}

/// The shapes the operation needs (programming errors, not user data: the network
/// builds these tensors itself).
fn check(q: &Host, k: &Host, v: &Host, m: &Host, nb: &Neighbourhood) {
    assert!(
        q.dims.len() == 3 && k.dims == q.dims && v.dims == q.dims,
        "neighbourhood attention: q, k, v must share one [BV, N, d] shape"
    );
    assert_eq!(
        q.dims[1], nb.n,
        "neighbourhood attention: N differs from N(j)'s"
    );
    assert_eq!(
        m.dims,
        [nb.n, nb.k, q.dims[2]],
        "neighbourhood attention: m is [N, K, d]"
    );
}

/// The forward pass on flex primitives: the output, the weights a [BV, N, K] and
/// the inputs in the contiguous form that the backward pass reads again.
fn forward_flex(
    inputs: [FlexTensor; 4],
    nb: &Neighbourhood,
    scale: f32,
) -> (FlexTensor, Vec<f32>, [FlexTensor; 4]) {
    let [q, k, v, m] = inputs.map(Host::new);
    check(&q, &k, &v, &m, nb);
    let (out, att) = forward_host(&q, &k, &v, &m, nb, scale);
    (flex(out, &q.dims), att, [q.t, k.t, v.t, m.t])
}

impl NeighbourhoodOps for Flex {
    fn neighbourhood_attention(
        q: FloatTensor<Self>,
        k: FloatTensor<Self>,
        v: FloatTensor<Self>,
        m: FloatTensor<Self>,
        nb: Neighbourhood,
        scale: f32,
    ) -> FloatTensor<Self> {
        forward_flex([q, k, v, m], &nb, scale).0
    }
}

/// What the backward pass needs: the inputs, the weights a and the graph.
type State = ([FlexTensor; 4], Arc<Vec<f32>>, Neighbourhood, f32);

#[derive(Debug)]
struct NeighbourhoodBackward;

impl Backward<Flex, 4> for NeighbourhoodBackward {
    type State = State;

    fn backward(self, ops: Ops<Self::State, 4>, grads: &mut Gradients, _: &mut Checkpointer) {
        let g = Host::new(grads.consume::<Flex>(&ops.node));
        let ([q, k, v, m], att, nb, scale) = ops.state;
        let (q, k, v, m) = (Host::new(q), Host::new(k), Host::new(v), Host::new(m));
        let grads_host = backward_host(&g, &q, &k, &v, &m, &att, &nb, scale);
        let dims = [&q.dims, &k.dims, &v.dims, &m.dims];
        for ((parent, grad), dims) in ops.parents.iter().zip(grads_host).zip(dims) {
            if let Some(node) = parent {
                grads.register::<Flex>(node.id, flex(grad, dims));
            }
        }
    }
}

impl<C: CheckpointStrategy> NeighbourhoodOps for Autodiff<Flex, C> {
    fn neighbourhood_attention(
        q: FloatTensor<Self>,
        k: FloatTensor<Self>,
        v: FloatTensor<Self>,
        m: FloatTensor<Self>,
        nb: Neighbourhood,
        scale: f32,
    ) -> FloatTensor<Self> {
        let [(q, nq), (k, nk), (v, nv), (m, nm)] = [q, k, v, m].map(|t| t.into_parts());
        let (out, att, inputs) = forward_flex([q, k, v, m], &nb, scale);
        match NeighbourhoodBackward
            .prepare::<C>([nq, nk, nv, nm])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => prep.finish((inputs, Arc::new(att), nb, scale), out),
            OpsKind::UnTracked(prep) => prep.finish(out),
        }
    }
}
