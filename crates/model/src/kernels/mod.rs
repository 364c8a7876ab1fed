//! Fused CPU operations with their own backward passes, as burn backend
//! extensions on `flex` and its autodiff: neighbourhood attention (`nbhd`), the
//! two-layer MLP (`mlp`), and the layer norm alone or followed by a Linear
//! (`norm`). They run where burn's op-by-op autodiff is memory-bound; each is
//! tested against burn's own ops, forward and every gradient, at several thread
//! counts. Below: the host-side helpers they share.

use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::autodiff::NodeId;
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::Autodiff;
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
pub(crate) fn register_grads<D: AsRef<[usize]>, const N: usize>(
    ids: [Option<NodeId>; N],
    grads: &mut Gradients,
    host: [Vec<f32>; N],
    dims: [D; N],
) {
    for ((id, grad), dims) in ids.into_iter().zip(host).zip(dims) {
        if let Some(id) = id {
            grads.register::<Flex>(id, flex(grad, dims.as_ref()));
        }
    }
}

/// The node ids of an op's parents (`None` where an input is not tracked), taken
/// before its state is moved out.
pub(crate) fn parent_ids<S, const N: usize>(ops: &Ops<S, N>) -> [Option<NodeId>; N] {
    ops.parents.each_ref().map(|p| p.as_ref().map(|n| n.id))
}

/// Runs a fused op under autodiff: `forward` maps the inputs' flex values to the
/// output and to what the op's backward pass keeps, and the op is recorded in
/// the graph when any input is tracked. The glue every fused op shares.
pub(crate) fn tracked<Op, C, const N: usize>(
    op: Op,
    inputs: [FloatTensor<Autodiff<Flex, C>>; N],
    forward: impl FnOnce([FlexTensor; N]) -> (FlexTensor, Op::State),
) -> FloatTensor<Autodiff<Flex, C>>
where
    Op: Backward<Flex, N>,
    C: CheckpointStrategy,
{
    let (values, nodes): (Vec<_>, Vec<_>) = inputs.into_iter().map(|t| t.into_parts()).unzip();
    let (Ok(values), Ok(nodes)) = (values.try_into(), nodes.try_into()) else {
        unreachable!("N inputs have N values and N nodes")
    };
    let (y, state) = forward(values);
    match op.prepare::<C>(nodes).compute_bound().stateful() {
        OpsKind::Tracked(prep) => prep.finish(state, y),
        OpsKind::UnTracked(prep) => prep.finish(y),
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
