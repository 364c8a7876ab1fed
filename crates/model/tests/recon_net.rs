//! The reconstructor's network: shapes, locality of MSA, invariance to the order
//! of the views, and the sensor-only terms.

use burn::prelude::*;
use proximity3d_model::recon::{Aggregation, ReconNetConfig, SensorInputs, SiteFrame};
use proximity3d_sensor::SensingManifold;

fn tiny(agg: Aggregation) -> ReconNetConfig {
    ReconNetConfig::new()
        .with_d_model(32)
        .with_heads(2)
        .with_fusion_layers(2)
        .with_cell_layers(1)
        .with_aggregation(agg)
}

fn sensor() -> SensingManifold {
    SensingManifold::load("hemisphere").unwrap().0
}

fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .unwrap()
}

fn inputs(b: usize, v: usize, n: usize, seed: u64, device: &Device) -> (Tensor<3>, Tensor<3>) {
    device.seed(seed);
    let f = Tensor::<3>::random(
        [b, v, n],
        burn::tensor::Distribution::Uniform(0.0, 0.8),
        device,
    );
    let xi = Tensor::<3>::random(
        [b, v, 9],
        burn::tensor::Distribution::Uniform(-1.0, 1.0),
        device,
    );
    (f, xi)
}

#[test]
fn output_shapes_for_every_aggregation_and_site_frame() {
    let device = Device::flex();
    let m = sensor();
    let s = SensorInputs::new(&m, 0.05, &device);
    for agg in [Aggregation::Msa, Aggregation::Gat, Aggregation::Full] {
        for frame in [SiteFrame::World, SiteFrame::Sensor] {
            device.seed(1);
            let net = tiny(agg).with_site_frame(frame).init(&device);
            assert_eq!(net.aggregation(), agg);
            let terms = net.sensor_terms(&s);
            // The site terms are shared by all views only in the sensor frame.
            let site = terms.site.as_ref().map(|(g, h)| (g.dims(), h.dims()));
            match frame {
                SiteFrame::Sensor => assert_eq!(site, Some(([m.len(), 32], [m.len(), 32]))),
                SiteFrame::World => assert_eq!(site, None),
            }
            let (f, xi) = inputs(2, 5, m.len(), 2, &device);
            let out = net.forward(f, xi, &s, &terms, None);
            assert_eq!(out.occupancy.dims(), [2, 512]);
            assert_eq!(out.features.dims(), [2, 512, 32]);
            assert!(host(out.features).iter().all(|x| x.is_finite()));
        }
    }
}

#[test]
fn relative_pose_terms_belong_to_the_sensor_not_the_views() {
    let device = Device::flex();
    let m = sensor();
    let s = SensorInputs::new(&m, 0.05, &device);
    let net = tiny(Aggregation::Msa).init(&device);
    let terms = net.sensor_terms(&s);
    // m_jk: one [N, K, d] tensor per layer, no batch or view axis, computed once
    // and reused by batches of any size and view count.
    let k = s.pad.dims()[2];
    assert_eq!(k, 5, "the woven 4-neighbourhood plus the site itself");
    for mk in &terms.m {
        assert_eq!(mk.as_ref().unwrap().dims(), [m.len(), k, 32]);
    }
    for (b, v) in [(1, 3), (2, 7)] {
        let (f, xi) = inputs(b, v, m.len(), 3, &device);
        assert_eq!(
            net.forward(f, xi, &s, &terms, None).occupancy.dims(),
            [b, 512]
        );
    }
    // GAT and full attention have no m_jk at all.
    let gat = tiny(Aggregation::Gat).init(&device);
    assert!(gat.sensor_terms(&s).m.iter().all(Option::is_none));
}

#[test]
fn msa_is_local_to_the_graph_neighbourhood() {
    let device = Device::flex();
    let m = sensor();
    let s = SensorInputs::new(&m, 0.05, &device);
    let nb = m.neighbours();
    for agg in [Aggregation::Msa, Aggregation::Gat] {
        let net = tiny(agg).init(&device);
        let terms = net.sensor_terms(&s);
        let (f, xi) = inputs(1, 1, m.len(), 4, &device);
        let base = host(net.channels(f.clone(), xi.clone(), &s, &terms, 1));
        let j = 44;
        let d = 32;
        let far = (0..m.len())
            .find(|&k| k != j && !nb[j].contains(&(k as u32)))
            .unwrap();
        let near = nb[j][0] as usize;
        let poke = |k: usize| {
            let mut v = host(f.clone());
            v[k] += 0.5;
            let t = Tensor::<3>::from_data(TensorData::new(v, [1, 1, m.len()]), &device);
            host(net.channels(t, xi.clone(), &s, &terms, 1))
        };
        let hf = poke(far);
        assert_eq!(
            &hf[j * d..(j + 1) * d],
            &base[j * d..(j + 1) * d],
            "{agg:?}: a non-neighbour changed h_j"
        );
        let hn = poke(near);
        assert_ne!(
            &hn[j * d..(j + 1) * d],
            &base[j * d..(j + 1) * d],
            "{agg:?}: a neighbour did not"
        );
    }
    // Full attention is not local.
    let net = tiny(Aggregation::Full).init(&device);
    let terms = net.sensor_terms(&s);
    let (f, xi) = inputs(1, 1, m.len(), 4, &device);
    let base = host(net.channels(f.clone(), xi.clone(), &s, &terms, 1));
    let mut v = host(f);
    v[99] += 0.5;
    let t = Tensor::<3>::from_data(TensorData::new(v, [1, 1, m.len()]), &device);
    assert_ne!(
        &host(net.channels(t, xi.clone(), &s, &terms, 1))[..32],
        &base[..32]
    );
}

#[test]
fn the_output_does_not_depend_on_the_order_of_the_views() {
    let device = Device::flex();
    let m = sensor();
    let s = SensorInputs::new(&m, 0.05, &device);
    let net = tiny(Aggregation::Msa).init(&device);
    let terms = net.sensor_terms(&s);
    let v = 6;
    let (f, xi) = inputs(1, v, m.len(), 5, &device);
    let a = net.forward(f.clone(), xi.clone(), &s, &terms, None);
    let perm: Vec<i64> = vec![3, 0, 5, 1, 4, 2];
    let idx = Tensor::<1, Int>::from_data(TensorData::new(perm, [v]), &device);
    let b = net.forward(
        f.select(1, idx.clone()),
        xi.select(1, idx),
        &s,
        &terms,
        None,
    );
    let worst = max_abs_diff(&host(a.features), &host(b.features));
    assert!(
        worst < 1e-4,
        "permuting the views changed the features by {worst}"
    );
    let wo = max_abs_diff(&host(a.occupancy), &host(b.occupancy));
    assert!(wo < 1e-4, "and the occupancy by {wo}");
}

#[test]
fn folded_view_pooling_is_attention_with_a_learned_query() {
    let device = Device::flex();
    let net = tiny(Aggregation::Msa).init(&device);
    device.seed(9);
    let hs = Tensor::<3>::random(
        [5, 100, 64],
        burn::tensor::Distribution::Normal(0.0, 1.0),
        &device,
    );
    let a = host(net.pool.forward(hs.clone()));
    let b = host(net.pool.forward_unfolded(hs.clone()));
    // And with the site half given by its hidden layer: s = W₂ r + b₂.
    let second = burn::nn::LinearConfig::new(48, 32).init(&device);
    let h = hs.slice([0..5, 0..100, 0..32]);
    let r = Tensor::<3>::random(
        [5, 100, 48],
        burn::tensor::Distribution::Normal(0.0, 1.0),
        &device,
    );
    let s = second.forward(r.clone());
    let c = host(net.pool.forward(Tensor::cat(vec![h.clone(), s], 2)));
    let split = host(net.pool.forward_split(h, r, &second));
    let worst_split = max_abs_diff(&c, &split);
    assert!(
        worst_split < 1e-4,
        "split and concatenated pooling differ by {worst_split}"
    );
    let worst = max_abs_diff(&a, &b);
    assert!(
        worst < 1e-4,
        "folded and unfolded pooling differ by {worst}"
    );
}

/// χ_ij carried into the workspace by each view's pose equals R̄_i x_j + b_i and
/// ρ(R̄_i R_j), computed on the host.
#[test]
fn posed_sites_are_the_sites_in_the_workspace() {
    use glam::{DMat3, DVec3, EulerRot};
    use proximity3d_model::recon::{batch::pose_input, posed_sites};
    use proximity3d_sensor::{rho, Pose};
    let device = Device::flex();
    let m = sensor();
    let scale = 0.05;
    let s = SensorInputs::new(&m, scale, &device);
    let poses = [
        Pose::new(
            DMat3::from_euler(EulerRot::XYZ, 0.3, -1.1, 2.0),
            DVec3::new(0.01, -0.04, 0.07),
        ),
        Pose::new(
            DMat3::from_euler(EulerRot::ZYX, -2.5, 0.7, 0.2),
            DVec3::new(-0.06, 0.02, 0.0),
        ),
    ];
    let xi: Vec<f32> = poses.iter().flat_map(|p| pose_input(p, scale)).collect();
    let xi = Tensor::<3>::from_data(TensorData::new(xi, [1, 2, 9]), &device);
    let got = host(posed_sites(&s.chi, xi));
    for (i, p) in poses.iter().enumerate() {
        for j in [0, 17, 63, m.len() - 1] {
            let x = (p.rotation * m.sites[j] + p.translation) / scale;
            let r = rho(&(p.rotation * m.frames[j]));
            let want = [x.x, x.y, x.z, r[0], r[1], r[2], r[3], r[4], r[5]];
            let row = &got[(i * m.len() + j) * 9..(i * m.len() + j + 1) * 9];
            for (a, b) in row.iter().zip(want) {
                assert!(
                    (*a as f64 - b).abs() < 1e-4,
                    "view {i} site {j}: {row:?} vs {want:?}"
                );
            }
        }
    }
}

/// The largest elementwise difference of two equally long vectors.
fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0f32, f32::max)
}

#[test]
fn cells_talk_to_each_other_only_with_cell_self_attention() {
    let device = Device::flex();
    let (b, cells, d) = (1, 512, 32);
    device.seed(9);
    let x = Tensor::<3>::random(
        [b, cells, d],
        burn::tensor::Distribution::Uniform(-1.0, 1.0),
        &device,
    );
    let shape = Tensor::<3>::random(
        [b, 8, d],
        burn::tensor::Distribution::Uniform(-1.0, 1.0),
        &device,
    );
    // Change cell 7's query alone (not by a constant, which LayerNorm removes).
    let bump = Tensor::<3>::zeros([b, cells, d], &device).slice_assign(
        [0..1, 7..8, 0..d],
        Tensor::<3>::random(
            [1, 1, d],
            burn::tensor::Distribution::Uniform(-1.0, 1.0),
            &device,
        ),
    );
    for (self_attention, cells_coupled) in [(false, false), (true, true)] {
        device.seed(1);
        let net = tiny(Aggregation::Msa)
            .with_cell_self_attention(self_attention)
            .init(&device);
        let a = host(net.decode_cells(x.clone(), shape.clone()).features);
        let c = host(
            net.decode_cells(x.clone() + bump.clone(), shape.clone())
                .features,
        );
        let latent = 32;
        let own = max_abs_diff(&a[7 * latent..8 * latent], &c[7 * latent..8 * latent]);
        let others = max_abs_diff(
            &[&a[..7 * latent], &a[8 * latent..]].concat(),
            &[&c[..7 * latent], &c[8 * latent..]].concat(),
        );
        assert!(own > 1e-3, "cell 7's own features moved by {own}");
        if cells_coupled {
            assert!(
                others > 1e-5,
                "with self-attention the others moved by {others}"
            );
        } else {
            assert_eq!(others, 0.0, "without self-attention the others moved");
        }
    }
}

#[test]
fn the_reference_switches_keep_the_output_shapes_and_the_view_order_invariance() {
    let device = Device::flex();
    let m = sensor();
    let s = SensorInputs::new(&m, 0.05, &device);
    device.seed(4);
    let net = tiny(Aggregation::Msa)
        .with_cell_self_attention(true)
        .with_shape_projection(true)
        .with_fusion_post_norm(true)
        .with_fourier(10)
        .with_evidence(false)
        .init(&device);
    let terms = net.sensor_terms(&s);
    let (f, xi) = inputs(2, 5, m.len(), 6, &device);
    let a = net.forward(f.clone(), xi.clone(), &s, &terms, None);
    assert_eq!(a.occupancy.dims(), [2, 512]);
    assert_eq!(a.features.dims(), [2, 512, 32]);
    let idx = Tensor::<1, Int>::from_data(TensorData::new(vec![4i64, 2, 0, 3, 1], [5]), &device);
    let b = net.forward(
        f.select(1, idx.clone()),
        xi.select(1, idx),
        &s,
        &terms,
        None,
    );
    let worst = max_abs_diff(&host(a.features), &host(b.features));
    assert!(
        worst < 1e-4,
        "permuting the views changed the features by {worst}"
    );
}

#[test]
fn the_best_weights_carry_their_own_step_ahead_of_any_checkpoint() {
    use proximity3d_model::train::{best_weights, keep_best, read_best_record};
    let d = tempfile::tempdir().unwrap();
    let net = tiny(Aggregation::Msa).init(&Device::flex());
    let mut best = None;
    assert_eq!(read_best_record(d.path()), None);
    keep_best(&net, &mut best, 250, 5.5, d.path()).unwrap();
    keep_best(&net, &mut best, 500, 6.0, d.path()).unwrap();
    assert_eq!(read_best_record(d.path()), Some((250, 5.5)));
    // A new best is on disk, with its step, before a checkpoint records it.
    keep_best(&net, &mut best, 750, 5.0, d.path()).unwrap();
    assert_eq!(read_best_record(d.path()), Some((750, 5.0)));
    assert_eq!(best, Some((750, 5.0)));
    assert!(best_weights(d.path()).exists());
}
