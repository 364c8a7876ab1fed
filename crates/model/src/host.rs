//! Reading tensors back to the host.

use burn::tensor::TensorData;

/// A tensor's values as f32, in row-major order.
///
/// The data is converted to f32 first, so reading it as f32 cannot fail: a
/// failure is a bug in this crate, not bad input, and it stops here rather
/// than handing zeros to the caller.
pub fn host_f32(data: TensorData) -> Vec<f32> {
    data.convert::<f32>()
        .try_into_vec::<f32>()
        .unwrap_or_else(|e| panic!("tensor data did not read back as f32: {e:?}"))
}
