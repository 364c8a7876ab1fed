//! Where the reconstructor's training step spends its time: forward and backward
//! of the channel stage by layer count, then of the whole network (cpu config,
//! B = 8, V = 64).  `cargo run --release -p proximity3d-model --example recon_profile`
use burn::prelude::*;
use proximity3d_model::recon::{ReconNetConfig, SensorInputs};
use std::time::Instant;
fn main() {
    proximity3d_model::alloc::reuse_freed_memory();
    let device = Device::flex().autodiff();
    let sensor = proximity3d_sensor::SensingManifold::load("hemisphere-gnomonic")
        .unwrap()
        .0;
    let cfg = ReconNetConfig::cpu();
    let inputs = SensorInputs::new(&sensor, 0.05, &device);
    let net = cfg.init(&device);
    let (b, v, n) = (8, 64, 100);
    let f = Tensor::<3>::random([b, v, n], burn::tensor::Distribution::Default, &device);
    let x = Tensor::<3>::random([b, v, 9], burn::tensor::Distribution::Default, &device);
    for layers in [0usize, 1, 2] {
        for _ in 0..2 {
            let t0 = Instant::now();
            let terms = net.sensor_terms(&inputs);
            let h = net.channels(f.clone(), x.clone(), &inputs, &terms, layers);
            let l = h.powf_scalar(2.0).mean();
            let _ = l.clone().into_scalar::<f32>();
            let t1 = Instant::now();
            let _g = l.backward();
            let t2 = Instant::now();
            println!(
                "channels {layers} layers: fwd {:.3} bwd {:.3}",
                (t1 - t0).as_secs_f64(),
                (t2 - t1).as_secs_f64()
            );
        }
    }
    for _ in 0..2 {
        let t0 = Instant::now();
        let terms = net.sensor_terms(&inputs);
        let out = net.forward(f.clone(), x.clone(), &inputs, &terms, None);
        let l = out.features.powf_scalar(2.0).mean() + out.occupancy.mean();
        let _ = l.clone().into_scalar::<f32>();
        let t1 = Instant::now();
        let _g = l.backward();
        let t2 = Instant::now();
        println!(
            "full: fwd {:.3} bwd {:.3}",
            (t1 - t0).as_secs_f64(),
            (t2 - t1).as_secs_f64()
        );
    }
}
