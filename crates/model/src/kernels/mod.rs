//! Fused CPU operations with their own backward passes, as burn backend
//! extensions on `flex` and its autodiff: neighbourhood attention (`nbhd`), the
//! two-layer MLP (`mlp`), and the layer norm alone or followed by a Linear
//! (`norm`). They run where burn's op-by-op autodiff is memory-bound; each is
//! tested against burn's own ops, forward and every gradient, at several thread
//! counts. Below: the host-side helpers they share.

use burn::backend::autodiff::grads::Gradients;
use burn::backend::flex::FlexTensor;
use burn::backend::{DispatchDevice, Flex};
use burn::prelude::*;

pub mod mlp;
pub mod nbhd;
pub mod norm;

/// Whether the fused operation runs on `device` (flex, with or without autodiff);
/// elsewhere the callers use the dense masked form.
pub fn fused_available(device: &Device) -> bool {
    matches!(
        device.as_dispatch().clone().inner(),
        DispatchDevice::Flex(_)
    )
}

/// A flex tensor's f32 values as one slice (copied only if the tensor is strided).
pub(crate) struct Host {
    pub(crate) t: FlexTensor,
    offset: usize,
    pub(crate) len: usize,
    pub(crate) dims: Vec<usize>,
}

impl Host {
    pub(crate) fn new(t: FlexTensor) -> Self {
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

    pub(crate) fn data(&self) -> &[f32] {
        &self.t.storage::<f32>()[self.offset..self.offset + self.len]
    }
}

/// A zeroed buffer, written once in one thread. (`vec![0.0; n]` maps fresh zero
/// pages that the parallel passes then fault in from two threads at once, which was
/// measured 3–5× slower than this serial fill plus the pass.)
pub(crate) fn zeroed(n: usize) -> Vec<f32> {
    let mut v = Vec::with_capacity(n);
    v.resize(n, 0f32);
    v
}

pub(crate) fn flex(data: Vec<f32>, dims: &[usize]) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(data, dims.to_vec()))
}

/// Registers each host gradient with its parent's node (`ids`: the parents' node
/// ids, `None` where a parent is not tracked).
pub(crate) fn register_grads<const N: usize>(
    ids: [Option<burn::backend::autodiff::NodeId>; N],
    grads: &mut Gradients,
    host: [Vec<f32>; N],
    dims: [&[usize]; N],
) {
    for ((id, grad), dims) in ids.into_iter().zip(host).zip(dims) {
        if let Some(id) = id {
            grads.register::<Flex>(id, flex(grad, dims));
        }
    }
}

/// The per-block partial sums `partial` (blocks of `part` values) added in block
/// order: the parameter gradients, the same at any thread count.
pub(crate) fn sum_blocks(partial: &[f32], part: usize) -> Vec<f32> {
    let mut total = vec![0f32; part];
    for p in partial.chunks(part) {
        for (t, v) in total.iter_mut().zip(p) {
            *t += v;
        }
    }
    total
}
