//! Matrix-product throughput of the flex backend at the reconstructor's shapes
//! (channel stage: 51,200 rows of d = 64; paper config: d = 384; the weight
//! gradients' [d, rows] · [rows, d'] form). Best of 5, on the global thread pool.
//! `cargo run --release -p proximity3d-model --example matmul_probe`
use burn::prelude::*;
use std::time::Instant;
fn main() {
    proximity3d_model::alloc::reuse_freed_memory();
    let device = Device::flex();
    for (m, k, n) in [
        (51200, 64, 64),
        (51200, 64, 128),
        (51200, 64, 192),
        (51200, 192, 64),
        (64, 51200, 192),
        (64, 51200, 64),
        (8192, 384, 384),
        (8192, 384, 1152),
        (384, 8192, 1152),
    ] {
        let a = Tensor::<2>::random([m, k], burn::tensor::Distribution::Default, &device);
        let b = Tensor::<2>::random([k, n], burn::tensor::Distribution::Default, &device);
        let mut best = f64::MAX;
        for _ in 0..5 {
            let t0 = Instant::now();
            let c = a.clone().matmul(b.clone());
            let _ = c.slice([0..1, 0..1]).into_scalar::<f32>();
            best = best.min(t0.elapsed().as_secs_f64());
        }
        let gf = 2.0 * m as f64 * k as f64 * n as f64 / best / 1e9;
        println!("{m}x{k}x{n}: {:.4} s, {gf:.1} GFLOP/s", best);
    }
}
