//! The fused neighbourhood attention against the dense masked form: the same
//! outputs and the same gradients for q, k, v and m_jk, on the hemisphere's graph.
//! And the fused layer norm, norm + linear and two-layer MLP against burn's.

use burn::prelude::*;
use burn::tensor::Distribution;
use proximity3d_model::recon::{dense_attention, neighbourhood_attention, SensorInputs};
use proximity3d_sensor::SensingManifold;

fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .unwrap()
}

fn close(a: &[f32], b: &[f32], tol: f32, what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: lengths");
    let scale = b.iter().fold(0f32, |m, x| m.max(x.abs())).max(1e-6);
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        assert!(
            (x - y).abs() <= tol * scale,
            "{what}[{i}]: fused {x} against dense {y} (scale {scale})"
        );
    }
}

struct Inputs {
    q: Tensor<3>,
    k: Tensor<3>,
    v: Tensor<3>,
    m: Tensor<3>,
    w: Tensor<3>,
}

fn inputs(s: &SensorInputs, bv: usize, d: usize, device: &Device) -> Inputs {
    device.seed(7);
    let (n, k) = (s.nbhd.n, s.nbhd.k);
    let r = |shape: [usize; 3]| Tensor::<3>::random(shape, Distribution::Normal(0.0, 1.0), device);
    Inputs {
        q: r([bv, n, d]),
        k: r([bv, n, d]),
        v: r([bv, n, d]),
        m: r([n, k, d]).mul_scalar(0.5),
        w: r([bv, n, d]),
    }
}

#[test]
fn fused_forward_is_the_dense_masked_attention() {
    let device = Device::flex();
    let (man, _) = SensingManifold::load("hemisphere").unwrap();
    let s = SensorInputs::new(&man, 0.05, &device);
    let d = 16;
    let x = inputs(&s, 3, d, &device);
    let scale = 1.0 / (d as f32).sqrt();
    for msa in [true, false] {
        let m = if msa {
            x.m.clone()
        } else {
            x.m.clone().zeros_like()
        };
        let fused = neighbourhood_attention(
            x.q.clone(),
            x.k.clone(),
            x.v.clone(),
            m.clone(),
            &s.nbhd,
            scale,
        );
        let dense = dense_attention(
            x.q.clone(),
            x.k.clone(),
            x.v.clone(),
            msa.then_some(&m),
            &s,
            false,
        );
        assert_eq!(fused.dims(), [3, man.len(), d]);
        close(&host(fused), &host(dense), 1e-5, "output");
    }
}

#[test]
fn fused_gradients_are_the_dense_gradients() {
    let device = Device::flex().autodiff();
    let (man, _) = SensingManifold::load("hemisphere").unwrap();
    let s = SensorInputs::new(&man, 0.05, &device);
    let d = 8;
    let x = inputs(&s, 2, d, &device);
    let scale = 1.0 / (d as f32).sqrt();
    let run = |fused: bool| {
        let [q, k, v, m] = [&x.q, &x.k, &x.v, &x.m].map(|t| t.clone().require_grad());
        let out = if fused {
            neighbourhood_attention(q.clone(), k.clone(), v.clone(), m.clone(), &s.nbhd, scale)
        } else {
            dense_attention(q.clone(), k.clone(), v.clone(), Some(&m), &s, false)
        };
        // A loss that weighs every output element differently.
        let grads = (out * x.w.clone()).sum().backward();
        [q, k, v, m].map(|t| host(t.grad(&grads).expect("a gradient")))
    };
    let (f, dn) = (run(true), run(false));
    for (name, (a, b)) in ["q", "k", "v", "m"].iter().zip(f.iter().zip(&dn)) {
        close(a, b, 1e-4, name);
    }
}

#[test]
fn fused_results_do_not_depend_on_the_thread_count() {
    let (man, _) = SensingManifold::load("hemisphere").unwrap();
    let run = || {
        let device = Device::flex().autodiff();
        let s = SensorInputs::new(&man, 0.05, &device);
        let x = inputs(&s, 4, 8, &device);
        let [q, m] = [&x.q, &x.m].map(|t| t.clone().require_grad());
        let out =
            neighbourhood_attention(q.clone(), x.k.clone(), x.v.clone(), m.clone(), &s.nbhd, 0.3);
        let grads = (out.clone() * x.w.clone()).sum().backward();
        (host(out), host(m.grad(&grads).unwrap()))
    };
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap()
        .install(run);
    let three = rayon::ThreadPoolBuilder::new()
        .num_threads(3)
        .build()
        .unwrap()
        .install(run);
    assert_eq!(one, three);
}

#[test]
fn fused_layer_norm_is_burns_both_ways() {
    use burn::module::Param;
    use burn::nn::LayerNormConfig;
    use proximity3d_model::kernels::norm::layer_norm;
    let device = Device::flex().autodiff();
    // Else `layer_norm` falls back to burn's and the comparison proves nothing.
    assert!(proximity3d_model::kernels::fused_available(&device));
    let d = 24;
    let mut state = 0x2545_F491_4F6C_DD1Du64;
    let mut normal = |n: usize, mean: f32, sd: f32| -> Vec<f32> {
        local_normal(&mut state, n, sd)
            .into_iter()
            .map(|v| v + mean)
            .collect()
    };
    // 1,100 rows: two full blocks of the parameter sums and a partial one.
    let r = |v: Vec<f32>| Tensor::<3>::from_data(TensorData::new(v, [5, 220, d]), &device);
    let (x, w) = (r(normal(1100 * d, 0.5, 2.0)), r(normal(1100 * d, 0.0, 1.0)));
    let p =
        |v: Vec<f32>| Param::from_tensor(Tensor::<1>::from_data(TensorData::new(v, [d]), &device));
    let mut norm = LayerNormConfig::new(d).init(&device);
    norm.gamma = p(normal(d, 1.0, 0.5));
    norm.beta = Some(p(normal(d, 0.0, 0.5)));
    let run = |fused: bool| {
        let x = x.clone().require_grad();
        let y = if fused {
            layer_norm(&norm, x.clone())
        } else {
            norm.forward(x.clone())
        };
        let grads = (y.clone() * w.clone()).sum().backward();
        let beta = norm.beta.as_ref().unwrap().val();
        vec![
            host(y),
            host(x.grad(&grads).unwrap()),
            host(norm.gamma.val().grad(&grads).unwrap()),
            host(beta.grad(&grads).unwrap()),
        ]
    };
    fused_matches_reference(&["y", "x", "gamma", "beta"], run);
}

/// `run(true)` (the fused op) against `run(false)` (burn's ops), each the output and
/// the gradients named by `names`; and the fused results at 1 and 3 threads.
fn fused_matches_reference(names: &[&str], run: impl Fn(bool) -> Vec<Vec<f32>> + Sync) {
    let (f, r) = (run(true), run(false));
    assert_eq!(f.len(), names.len());
    for (name, (a, b)) in names.iter().zip(f.iter().zip(&r)) {
        close(a, b, 1e-4, name);
    }
    let threads = |n: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .unwrap()
            .install(|| run(true))
    };
    assert_eq!(threads(1), threads(3));
}

/// Normal draws from a local stream (the backend's seed is process-wide, and the
/// other tests here draw from it at the same time).
fn local_normal(state: &mut u64, n: usize, sd: f32) -> Vec<f32> {
    (0..n)
        .map(|_| {
            let mut u = || {
                *state ^= *state << 13;
                *state ^= *state >> 7;
                *state ^= *state << 17;
                ((*state >> 11) as f64 + 0.5) / (1u64 << 53) as f64
            };
            let (a, b) = (u(), u());
            sd * ((-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()) as f32
        })
        .collect()
}

#[test]
fn fused_mlp_is_burns_both_ways() {
    use proximity3d_model::kernels::mlp::mlp2;
    let device = Device::flex().autodiff();
    assert!(proximity3d_model::kernels::fused_available(&device));
    // 5,000 rows: two full blocks of the weight-gradient sums and a partial one,
    // with a partial last tile.
    let (rows, i, h, o) = (5000, 9, 24, 16);
    let mut st = 0x9E37_79B9_7F4A_7C15u64;
    let t2 = |v: Vec<f32>, a: usize, b: usize| {
        Tensor::<2>::from_data(TensorData::new(v, [a, b]), &device)
    };
    let t1 = |v: Vec<f32>| Tensor::<1>::from_data(TensorData::new(v.clone(), [v.len()]), &device);
    let x = t2(local_normal(&mut st, rows * i, 1.0), rows, i);
    let w1 = t2(local_normal(&mut st, i * h, 0.5), i, h);
    let b1 = t1(local_normal(&mut st, h, 0.5));
    let w2 = t2(local_normal(&mut st, h * o, 0.3), h, o);
    let b2 = t1(local_normal(&mut st, o, 0.3));
    let wy = t2(local_normal(&mut st, rows * o, 1.0), rows, o);
    let run = |fused: bool| {
        let [x, w1, w2] = [&x, &w1, &w2].map(|t| t.clone().require_grad());
        let [b1, b2] = [&b1, &b2].map(|t| t.clone().require_grad());
        let y = if fused {
            mlp2(x.clone(), w1.clone(), b1.clone(), w2.clone(), b2.clone())
        } else {
            let z = x.clone().matmul(w1.clone()) + b1.clone().unsqueeze_dim::<2>(0);
            burn::tensor::activation::relu(z).matmul(w2.clone()) + b2.clone().unsqueeze_dim::<2>(0)
        };
        let grads = (y.clone() * wy.clone()).sum().backward();
        vec![
            host(y),
            host(x.grad(&grads).unwrap()),
            host(w1.grad(&grads).unwrap()),
            host(b1.grad(&grads).unwrap()),
            host(w2.grad(&grads).unwrap()),
            host(b2.grad(&grads).unwrap()),
        ]
    };
    fused_matches_reference(&["y", "x", "w1", "b1", "w2", "b2"], run);
}

#[test]
fn fused_norm_linear_is_burns_both_ways() {
    use burn::module::Param;
    use burn::nn::LayerNormConfig;
    use proximity3d_model::kernels::norm::norm_linear;
    let device = Device::flex().autodiff();
    assert!(proximity3d_model::kernels::fused_available(&device));
    // 4,700 rows: two full blocks of the parameter sums and a partial one.
    let (rows, d, e) = (4700, 24, 72);
    let mut st = 0x1234_5678_9ABC_DEF1u64;
    let t2 = |v: Vec<f32>, a: usize, b: usize| {
        Tensor::<2>::from_data(TensorData::new(v, [a, b]), &device)
    };
    let t1 = |v: Vec<f32>| Tensor::<1>::from_data(TensorData::new(v.clone(), [v.len()]), &device);
    let x = t2(local_normal(&mut st, rows * d, 2.0), rows, d).add_scalar(0.5);
    let gamma = t1(local_normal(&mut st, d, 0.5)).add_scalar(1.0);
    let beta = t1(local_normal(&mut st, d, 0.5));
    let w = t2(local_normal(&mut st, d * e, 0.3), d, e);
    let b = t1(local_normal(&mut st, e, 0.3));
    let wy = t2(local_normal(&mut st, rows * e, 1.0), rows, e);
    let run = |fused: bool| {
        let [x, w] = [&x, &w].map(|t| t.clone().require_grad());
        let [g, be, b] = [&gamma, &beta, &b].map(|t| t.clone().require_grad());
        let y = if fused {
            norm_linear(x.clone(), g.clone(), be.clone(), w.clone(), b.clone())
        } else {
            let mut norm = LayerNormConfig::new(d).init(&device);
            norm.gamma = Param::from_tensor(g.clone());
            norm.beta = Some(Param::from_tensor(be.clone()));
            norm.forward(x.clone()).matmul(w.clone()) + b.clone().unsqueeze_dim::<2>(0)
        };
        let grads = (y.clone() * wy.clone()).sum().backward();
        vec![
            host(y),
            host(x.grad(&grads).unwrap()),
            host(g.grad(&grads).unwrap()),
            host(be.grad(&grads).unwrap()),
            host(w.grad(&grads).unwrap()),
            host(b.grad(&grads).unwrap()),
        ]
    };
    fused_matches_reference(&["y", "x", "gamma", "beta", "w", "b"], run);
}
