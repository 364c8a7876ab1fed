//! Forward and backward time of single ops at the channel stage's size (B·V = 512,
//! N = 100, d = 64 or the argument): where a layer's time goes.
//! `cargo run --release -p proximity3d-model --example op_profile [-- 384]`
use burn::nn::{LayerNormConfig, LinearConfig};
use burn::prelude::*;
use proximity3d_model::kernels::nbhd::neighbourhood_attention_packed;
use proximity3d_model::kernels::norm::layer_norm;
use proximity3d_model::recon::{neighbourhood_attention, SensorInputs};
use std::time::Instant;

fn time(name: &str, f: impl Fn() -> Tensor<3>) {
    for _ in 0..3 {
        let t0 = Instant::now();
        let y = f();
        let l = y.sum();
        let _ = l.clone().into_scalar::<f32>();
        let t1 = Instant::now();
        let _g = l.backward();
        let t2 = Instant::now();
        println!(
            "{name}: fwd {:.4} bwd {:.4}",
            (t1 - t0).as_secs_f64(),
            (t2 - t1).as_secs_f64()
        );
    }
}

fn main() {
    proximity3d_model::alloc::reuse_freed_memory();
    let device = Device::flex().autodiff();
    let sensor = proximity3d_sensor::SensingManifold::load("hemisphere-gnomonic")
        .unwrap()
        .0;
    let s = SensorInputs::new(&sensor, 0.05, &device);
    // d from the first argument (64: the cpu config; 384: paper).
    let d: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(64);
    let (bv, n) = (512, 100);
    let x = Tensor::<3>::random([bv, n, d], burn::tensor::Distribution::Default, &device)
        .require_grad();
    let m =
        Tensor::<3>::random([n, 9, d], burn::tensor::Distribution::Default, &device).require_grad();
    let ln = LayerNormConfig::new(d).init(&device);
    let lin = LinearConfig::new(d, d).init(&device);
    time("add", || x.clone() + x.clone());
    time("mul_scalar", || x.clone().mul_scalar(2.0));
    time("layernorm", || ln.forward(x.clone()));
    time("layernorm fused", || layer_norm(&ln, x.clone()));
    time("linear", || lin.forward(x.clone()));
    time("relu", || burn::tensor::activation::relu(x.clone()));
    time("gelu", || burn::tensor::activation::gelu(x.clone()));
    time("fused", || {
        neighbourhood_attention(x.clone(), x.clone(), x.clone(), m.clone(), &s.nbhd, 0.125)
    });
    let qkv = Tensor::<3>::random([bv, n, 3 * d], burn::tensor::Distribution::Default, &device)
        .require_grad();
    let lin3 = LinearConfig::new(d, 3 * d).init(&device);
    time("linear d→3d", || lin3.forward(x.clone()));
    time("linear d→3d 2d", || {
        lin3.forward(x.clone().reshape([bv * n, d]))
            .reshape([bv, n, 3 * d])
    });
    time("3 linears + cat", || {
        Tensor::cat(
            vec![
                lin.forward(x.clone()),
                lin.forward(x.clone()),
                lin.forward(x.clone()),
            ],
            2,
        )
    });
    time("fused packed", || {
        neighbourhood_attention_packed(qkv.clone(), m.clone(), &s.nbhd, 0.125)
    });
    time("reshape2d-linear", || {
        lin.forward(x.clone().reshape([bv * n, d]))
            .reshape([bv, n, d])
    });
}
