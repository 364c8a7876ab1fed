//! The two-layer MLP ψ(x) = relu(x W₁ + b₁) W₂ + b₂ as one fused operation with its
//! own backward pass, as a burn backend extension on `flex` and its autodiff.
//!
//! Written by hand because burn runs the MLP op by op, each a full pass over the
//! channel stage's [B·V·N, d] rows (two products, two bias additions, the ReLU, and
//! as many again backwards: about 16 ms forward for one ψ at 51,200 × 64, measured).
//! Here each tile of rows goes through both layers while it is in cache; the
//! backward recomputes the tile's hidden layer (its first layer is narrow: 1 or 9
//! inputs) instead of keeping [rows, h] alive, and sums the weight gradients per
//! fixed block of rows, added in block order, so the results do not depend on the
//! thread count. The products go through ndarray (matrixmultiply).

use std::sync::Arc;

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{backend_extension, Autodiff, Dispatch, Flex};
use burn::prelude::*;
use ndarray::linalg::general_mat_mul;
use ndarray::{Array2, ArrayView2, ArrayViewMut2, Axis};
use rayon::prelude::*;

use super::{flex, parent_ids, register_grads, sum_blocks, tracked, zeroed, Host};

/// Rows per tile (both layers while the tile is in cache).
const TILE: usize = 256;
/// Rows per block of the weight-gradient sums (fixed, for determinism).
const BLOCK: usize = 8 * TILE;

/// The backend operation: x [R, i], W₁ [i, h], b₁ \[h\], W₂ [h, o], b₂ \[o\] → [R, o].
#[backend_extension(Flex, Autodiff)]
pub trait MlpOps: burn::backend::Backend {
    /// ψ(x) = relu(x W₁ + b₁) W₂ + b₂, fused.
    fn fused_mlp2(
        x: FloatTensor<Self>,
        w1: FloatTensor<Self>,
        b1: FloatTensor<Self>,
        w2: FloatTensor<Self>,
        b2: FloatTensor<Self>,
    ) -> FloatTensor<Self>;
}

/// relu(x W₁ + b₁) W₂ + b₂ for x [R, i] (flex only: see `nbhd::fused_available`).
pub fn mlp2(x: Tensor<2>, w1: Tensor<2>, b1: Tensor<1>, w2: Tensor<2>, b2: Tensor<1>) -> Tensor<2> {
    Tensor::from_dispatch(Dispatch::fused_mlp2(
        x.into_dispatch(),
        w1.into_dispatch(),
        b1.into_dispatch(),
        w2.into_dispatch(),
        b2.into_dispatch(),
    ))
}

/// The weights on the host, with their sizes.
struct Weights {
    i: usize,
    h: usize,
    o: usize,
    w1: Vec<f32>,
    b1: Vec<f32>,
    w2: Vec<f32>,
    b2: Vec<f32>,
}

impl Weights {
    fn w1(&self) -> ArrayView2<'_, f32> {
        ArrayView2::from_shape((self.i, self.h), &self.w1).expect("W₁ is [i, h]")
    }
    fn w2(&self) -> ArrayView2<'_, f32> {
        ArrayView2::from_shape((self.h, self.o), &self.w2).expect("W₂ is [h, o]")
    }

    /// z = x W₁ + b₁ for the rows of one tile.
    fn hidden(&self, x: ArrayView2<'_, f32>) -> Array2<f32> {
        let mut z = Array2::from_shape_fn((x.nrows(), self.h), |(_, c)| self.b1[c]);
        general_mat_mul(1.0, &x, &self.w1(), 1.0, &mut z);
        z
    }
}

fn rows_of(x: &[f32], width: usize, r0: usize, r1: usize) -> ArrayView2<'_, f32> {
    ArrayView2::from_shape((r1 - r0, width), &x[r0 * width..r1 * width]).expect("tile rows")
}

fn forward_host(x: &[f32], rows: usize, w: &Weights) -> Vec<f32> {
    let mut y = zeroed(rows * w.o);
    y.par_chunks_mut(TILE * w.o).enumerate().for_each(|(t, y)| {
        let (r0, r1) = (t * TILE, (t * TILE + TILE).min(rows));
        let mut z = w.hidden(rows_of(x, w.i, r0, r1));
        z.mapv_inplace(|v| v.max(0.0));
        let mut yv = ArrayViewMut2::from_shape((r1 - r0, w.o), y).expect("tile rows");
        for mut row in yv.rows_mut() {
            row.assign(&ndarray::ArrayView1::from(&w.b2));
        }
        general_mat_mul(1.0, &z, &w.w2(), 1.0, &mut yv);
    });
    y
}

/// (dx, dW₁, db₁, dW₂, db₂) from the output's gradient dy [R, o]; dx only if asked.
fn backward_host(dy: &[f32], x: &[f32], rows: usize, w: &Weights, want_dx: bool) -> [Vec<f32>; 5] {
    let (i, h, o) = (w.i, w.h, w.o);
    let part = i * h + h + h * o + o;
    let blocks = rows.div_ceil(BLOCK).max(1);
    let mut partial = zeroed(blocks * part);
    let mut dx = if want_dx {
        zeroed(rows * i)
    } else {
        Vec::new()
    };
    let work = |b: usize, part: &mut [f32], dx: Option<&mut [f32]>| {
        let (dw1, rest) = part.split_at_mut(i * h);
        let (db1, rest) = rest.split_at_mut(h);
        let (dw2, db2) = rest.split_at_mut(h * o);
        let mut dw1 = ArrayViewMut2::from_shape((i, h), dw1).expect("dW₁");
        let mut dw2 = ArrayViewMut2::from_shape((h, o), dw2).expect("dW₂");
        let mut dx = dx;
        let (b0, b1) = (b * BLOCK, (b * BLOCK + BLOCK).min(rows));
        let mut r0 = b0;
        while r0 < b1 {
            let r1 = (r0 + TILE).min(b1);
            let xt = rows_of(x, i, r0, r1);
            let dyt = rows_of(dy, o, r0, r1);
            let z = w.hidden(xt);
            let a = z.mapv(|v| v.max(0.0));
            general_mat_mul(1.0, &a.t(), &dyt, 1.0, &mut dw2);
            for (acc, s) in db2.iter_mut().zip(dyt.sum_axis(Axis(0))) {
                *acc += s;
            }
            let mut dz = Array2::<f32>::zeros((r1 - r0, h));
            general_mat_mul(1.0, &dyt, &w.w2().t(), 0.0, &mut dz);
            ndarray::Zip::from(&mut dz).and(&z).for_each(|g, &v| {
                if v <= 0.0 {
                    *g = 0.0;
                }
            });
            general_mat_mul(1.0, &xt.t(), &dz, 1.0, &mut dw1);
            for (acc, s) in db1.iter_mut().zip(dz.sum_axis(Axis(0))) {
                *acc += s;
            }
            if let Some(dx) = dx.as_deref_mut() {
                let off = (r0 - b0) * i;
                let mut dxt =
                    ArrayViewMut2::from_shape((r1 - r0, i), &mut dx[off..off + (r1 - r0) * i])
                        .expect("tile rows");
                general_mat_mul(1.0, &dz, &w.w1().t(), 0.0, &mut dxt);
            }
            r0 = r1;
        }
    };
    if want_dx {
        partial
            .par_chunks_mut(part)
            .zip(dx.par_chunks_mut(BLOCK * i))
            .enumerate()
            .for_each(|(b, (p, d))| work(b, p, Some(d)));
    } else {
        partial
            .par_chunks_mut(part)
            .enumerate()
            .for_each(|(b, p)| work(b, p, None));
    }
    let total = sum_blocks(&partial, part);
    let (dw1, rest) = total.split_at(i * h);
    let (db1, rest) = rest.split_at(h);
    let (dw2, db2) = rest.split_at(h * o);
    [dx, dw1.to_vec(), db1.to_vec(), dw2.to_vec(), db2.to_vec()]
}

/// The inputs on the host, checked (programming errors, not user data: the network
/// builds these tensors itself).
fn host_inputs(inputs: [FlexTensor; 5]) -> (Host, Weights) {
    let [x, w1, b1, w2, b2] = inputs.map(Host::new);
    assert!(
        x.dims.len() == 2
            && w1.dims.len() == 2
            && w2.dims.len() == 2
            && w1.dims[0] == x.dims[1]
            && w2.dims[0] == w1.dims[1]
            && b1.len == w1.dims[1]
            && b2.len == w2.dims[1],
        "mlp2: x [R, i], W₁ [i, h], b₁ [h], W₂ [h, o], b₂ [o] must agree"
    );
    let w = Weights {
        i: w1.dims[0],
        h: w1.dims[1],
        o: w2.dims[1],
        w1: w1.data().to_vec(),
        b1: b1.data().to_vec(),
        w2: w2.data().to_vec(),
        b2: b2.data().to_vec(),
    };
    (x, w)
}

fn forward_flex(inputs: [FlexTensor; 5]) -> (FlexTensor, Host, Weights) {
    let (x, w) = host_inputs(inputs);
    let rows = x.dims[0];
    let y = flex(forward_host(x.data(), rows, &w), &[rows, w.o]);
    (y, x, w)
}

impl MlpOps for Flex {
    fn fused_mlp2(
        x: FloatTensor<Self>,
        w1: FloatTensor<Self>,
        b1: FloatTensor<Self>,
        w2: FloatTensor<Self>,
        b2: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        forward_flex([x, w1, b1, w2, b2]).0
    }
}

/// What the backward pass needs: x (contiguous) and the weights.
type State = (FlexTensor, Arc<Weights>);

impl std::fmt::Debug for Weights {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Weights [{} → {} → {}]", self.i, self.h, self.o)
    }
}

#[derive(Debug)]
struct MlpBackward;

impl Backward<Flex, 5> for MlpBackward {
    type State = State;

    fn backward(self, ops: Ops<Self::State, 5>, grads: &mut Gradients, _: &mut Checkpointer) {
        let ids = parent_ids(&ops);
        let dy = Host::new(grads.consume::<Flex>(&ops.node));
        let (x, w) = ops.state;
        let x = Host::new(x);
        let rows = x.dims[0];
        let want_dx = ops.parents[0].is_some();
        let out = backward_host(dy.data(), x.data(), rows, &w, want_dx);
        let dims = [
            vec![rows, w.i],
            vec![w.i, w.h],
            vec![w.h],
            vec![w.h, w.o],
            vec![w.o],
        ];
        register_grads(ids, grads, out, dims);
    }
}

impl<C: CheckpointStrategy> MlpOps for Autodiff<Flex, C> {
    fn fused_mlp2(
        x: FloatTensor<Self>,
        w1: FloatTensor<Self>,
        b1: FloatTensor<Self>,
        w2: FloatTensor<Self>,
        b2: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        tracked::<_, C, 5>(MlpBackward, [x, w1, b1, w2, b2], |inputs| {
            let (y, x, w) = forward_flex(inputs);
            (y, (x.t, Arc::new(w)))
        })
    }
}
