//! The shape prior's networks: shapes, a gradient check, a tiny overfit, and
//! save → load reproducing the outputs.

mod common;

use burn::prelude::*;
use common::tiny_prior_net;
use proximity3d_geometry::metrics::{evaluate, MetricOptions};
use proximity3d_geometry::procedural::{generate, Family, ProceduralOptions};
use proximity3d_geometry::DVec3;
use proximity3d_model::prior::net::BatchTensors;
use proximity3d_model::prior::trainer::fit;
use proximity3d_model::prior::{DecodedShape, PriorBatch};
use proximity3d_model::samples::{prior_samples, SampleConfig};
use proximity3d_model::train::{clip_global_norm, learning_rate};
use proximity3d_model::LatentGrid;

fn shape(f: Family, seed: u64) -> proximity3d_geometry::TriMesh {
    let mut m = generate(
        f,
        seed,
        &ProceduralOptions {
            resolution: 48,
            ..Default::default()
        },
    );
    m.normalize(0.1).unwrap();
    m
}

/// Sample counts per object: surface points, near and uniform queries.
fn sample_config(surface: usize, near: usize, uniform: usize) -> SampleConfig {
    SampleConfig {
        surface,
        near,
        uniform,
        ..Default::default()
    }
}

#[test]
fn tensor_shapes() {
    let device = Device::flex();
    let g = LatentGrid::default();
    let cfg = sample_config(512, 256, 128);
    let a = prior_samples(&shape(Family::Torus, 1), &g, &cfg, 1).unwrap();
    let b = prior_samples(&shape(Family::Box, 2), &g, &cfg, 2).unwrap();
    let batch = PriorBatch::new(&g, &[&a, &b], 4.0, 0.002);
    let t = BatchTensors::new(&batch, &device);
    let model = tiny_prior_net().init(&device);
    let (mu, logvar) = model.encoder.forward(&t);
    assert_eq!(mu.dims(), [2, batch.tokens, 32]);
    assert_eq!(logvar.dims(), mu.dims());
    let dense = model.decoder.cell_features(mu, &t);
    assert_eq!(dense.dims(), [2, 512, 32]);
    let d = model.decoder.query(dense, &t);
    assert_eq!(d.dims(), [2, 384]);
    let v: Vec<f32> = d.into_data().try_into_vec::<f32>().unwrap();
    assert!(v.iter().all(|x| x.abs() <= 0.0175 + 1e-6), "truncated");
    // Trilinear weights sum to one.
    for q in batch.query.weight.chunks(8) {
        assert!((q.iter().sum::<f32>() - 1.0).abs() < 1e-5);
    }
}

#[test]
fn gradients_match_finite_differences() {
    // d loss / d (the outside embedding) against central differences.
    let device = Device::flex().autodiff();
    let g = LatentGrid::default();
    let cfg = sample_config(256, 128, 64);
    let s = prior_samples(&shape(Family::Sphere, 0), &g, &cfg, 5).unwrap();
    let batch = PriorBatch::new(&g, &[&s], 4.0, 0.002);
    let t = BatchTensors::new(&batch, &device);
    let model = tiny_prior_net().init(&device);
    let zeros = || Tensor::<3>::zeros([1, batch.tokens, 32], &device);
    let loss = model.loss(&t, zeros(), 0.0).total;
    let grads = loss.backward();
    let p = model.decoder.empty_outside_param();
    let g_an: Vec<f32> = p
        .val()
        .grad(&grads)
        .unwrap()
        .into_data()
        .try_into_vec::<f32>()
        .unwrap();
    let base: Vec<f32> = p.val().into_data().try_into_vec::<f32>().unwrap();
    let h = 1e-2f32;
    for k in [0usize, 5, 17] {
        let eval = |delta: f32| {
            let mut v = base.clone();
            v[k] += delta;
            let m = model
                .clone()
                .with_empty_outside(Tensor::<1>::from_data(TensorData::new(v, [32]), &device));
            m.loss(&t, zeros(), 0.0).total.into_scalar::<f32>()
        };
        let fd = (eval(h) - eval(-h)) / (2.0 * h);
        assert!(
            (fd - g_an[k]).abs() <= 2e-3 + 0.05 * fd.abs(),
            "component {k}: analytic {} vs numeric {fd}",
            g_an[k]
        );
    }
}

#[test]
fn schedule_and_clipping() {
    assert!((learning_rate(0, 1e-3, 10, 100, 0.0) - 1e-4).abs() < 1e-12);
    assert!((learning_rate(9, 1e-3, 10, 100, 0.0) - 1e-3).abs() < 1e-12);
    assert!(learning_rate(100, 1e-3, 10, 100, 0.05) <= 0.05e-3 + 1e-12);
    let device = Device::flex().autodiff();
    let g = LatentGrid::default();
    let cfg = sample_config(256, 128, 64);
    let s = prior_samples(&shape(Family::Cone, 0), &g, &cfg, 5).unwrap();
    let t = BatchTensors::new(&PriorBatch::new(&g, &[&s], 4.0, 0.002), &device);
    let model = tiny_prior_net().init(&device);
    let loss = model
        .loss(
            &t,
            Tensor::<3>::zeros([1, t.token_pos.dims()[1], 32], &device),
            0.0,
        )
        .total;
    let mut grads = burn::optim::GradientsParams::from_grads(loss.backward(), &model);
    let before = clip_global_norm(&model, &mut grads, 1e-3);
    let after = clip_global_norm(&model, &mut grads, f64::INFINITY);
    assert!(
        before > 1e-3 && (after - 1e-3).abs() < 1e-6,
        "{before} → {after}"
    );
}

#[test]
fn a_tiny_prior_overfits_one_shape_and_reloads_exactly() {
    let device = Device::flex().autodiff();
    let g = LatentGrid::default();
    let gt = shape(Family::Capsule, 3);
    let cfg = sample_config(2048, 2048, 1024);
    let batches: Vec<BatchTensors> = (0..4)
        .map(|i| {
            BatchTensors::new(
                &PriorBatch::new(
                    &g,
                    &[&prior_samples(&gt, &g, &cfg, 10 + i).unwrap()],
                    4.0,
                    0.002,
                ),
                &device,
            )
        })
        .collect();
    let t0 = std::time::Instant::now();
    let (model, losses) = fit(
        tiny_prior_net().init(&device),
        &batches,
        300,
        3e-3,
        1e-4,
        &device,
    );
    let first: f32 = losses[..10].iter().sum::<f32>() / 10.0;
    let last: f32 = losses[losses.len() - 10..].iter().sum::<f32>() / 10.0;
    assert!(last < first / 5.0, "loss {first} → {last}");
    // Decode the shape and compare with the ground truth.
    let s = prior_samples(&gt, &g, &cfg, 99).unwrap();
    let b = PriorBatch::new(&g, &[&s], 0.0, 1.0);
    let t = BatchTensors::new(&b, &device);
    let (mu, _) = model.encoder.forward(&t);
    let dense = model.decoder.cell_features(mu, &t);
    let shape = DecodedShape::new(
        &model.decoder,
        dense,
        g,
        g.support(&s.active),
        device.clone(),
    );
    // The fused host path computes the same function as burn's tensor ops.
    let pts: Vec<DVec3> = (0..3000)
        .map(|i| {
            let t = i as f64 * 0.618_034;
            DVec3::new(t.fract(), (3.0 * t).fract(), (7.0 * t).fract()) * 0.14 - DVec3::splat(0.07)
        })
        .collect();
    let (fast, slow) = (shape.distances(&pts), shape.distances_reference(&pts));
    let worst = fast
        .iter()
        .zip(&slow)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(worst < 1e-6, "fused and burn decoders differ by {worst} m");
    // Its hand-written backward gives burn's gradient of Σ g_i f(p_i) in the
    // cells' first-layer terms.
    let g: Vec<f64> = (0..pts.len())
        .map(|i| ((i % 7) as f64 - 3.0) * 0.5)
        .collect();
    let fused = shape.mlp.hidden_gradient(&shape.grid, &pts, &g);
    let h = shape.hidden.clone().detach().require_grad();
    let q = proximity3d_model::prior::batch::QueryGeometry::new(&shape.grid, &pts);
    let qt = BatchTensors::queries_only(&q, pts.len(), &device);
    let f = model.decoder.query_from_cells(h.clone(), &qt);
    let weights = Tensor::<2>::from_data(
        TensorData::new(
            g.iter().map(|&v| v as f32).collect::<Vec<_>>(),
            [1, pts.len()],
        ),
        &device,
    );
    let grads = (f * weights).sum().backward();
    let want: Vec<f32> = h
        .grad(&grads)
        .unwrap()
        .into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .unwrap();
    assert_eq!(fused.len(), want.len());
    let scale = want.iter().fold(0f32, |m, v| m.max(v.abs()));
    assert!(scale > 0.0, "no gradient reached the cells");
    let worst = fused
        .iter()
        .zip(&want)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f32::max);
    assert!(
        worst < 1e-4 * scale,
        "fused and burn gradients differ by {worst} (largest {scale})"
    );
    let mesh = shape.mesh(64);
    let m = evaluate(
        &mesh,
        &gt,
        &MetricOptions {
            points: 2048,
            emd_points: 256,
            ..Default::default()
        },
    )
    .unwrap();
    eprintln!(
        "overfit: loss {first} → {last}, CD-L2² {} in {:?}",
        m.cd_l2,
        t0.elapsed()
    );
    assert!(
        m.cd_l2 < 0.01,
        "CD-L2² {} after {:?}",
        m.cd_l2,
        t0.elapsed()
    );
    // Save → load reproduces the outputs exactly.
    let dir = std::env::temp_dir().join(format!("p3d-prior-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("w.safetensors");
    proximity3d_model::store::save(&model, &path).unwrap();
    // The same weights are the same bytes every time (their hash is recorded).
    for _ in 0..3 {
        let again = dir.join("again.safetensors");
        proximity3d_model::store::save(&model, &again).unwrap();
        assert_eq!(
            std::fs::read(&again).unwrap(),
            std::fs::read(&path).unwrap()
        );
    }
    let loaded =
        proximity3d_model::store::load_into(tiny_prior_net().init(&device), &path).unwrap();
    let a: Vec<f32> = model
        .roundtrip(&t)
        .1
        .into_data()
        .try_into_vec::<f32>()
        .unwrap();
    let c: Vec<f32> = loaded
        .roundtrip(&t)
        .1
        .into_data()
        .try_into_vec::<f32>()
        .unwrap();
    assert!(a == c, "identical outputs after reload");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_frozen_encoder_fine_tune_keeps_the_latents_and_moves_the_decoder() {
    use proximity3d_model::prior::trainer::{
        procedural_sources, sample_sets, thin_wall_sources, train_prior, Finetune, TrainPriorConfig,
    };
    let cfg = common::tiny_train_config(3);
    let mut src = procedural_sources(0, 2, 1, 32);
    src.extend(thin_wall_sources(
        1,
        3,
        TrainPriorConfig::default().train.thin_wall,
    ));
    let sets = sample_sets(&src, &cfg, 1).unwrap();
    let dir = std::env::temp_dir().join(format!("p3d-finetune-{}", std::process::id()));
    let (base, _) = train_prior(&cfg, &sets, &[], &dir.join("base"), &mut ()).unwrap();
    proximity3d_model::store::save(&base, &dir.join("base/weights.safetensors")).unwrap();
    let mut ft = cfg.clone();
    ft.train.lr = 1e-2;
    ft.finetune = Some(Finetune {
        from: dir.join("base"),
        freeze_encoder: true,
    });
    let (tuned, _) = train_prior(&ft, &sets, &[], &dir.join("tuned"), &mut ()).unwrap();
    let device = Device::flex();
    let refs: Vec<_> = sets.iter().collect();
    let t = BatchTensors::new(&PriorBatch::new(&cfg.grid, &refs, 4.0, 0.002), &device);
    let host = |x: Tensor<3>| {
        x.into_data()
            .convert::<f32>()
            .try_into_vec::<f32>()
            .unwrap()
    };
    let (mu_a, _) = base.encoder.forward(&t);
    let (mu_b, _) = tuned.encoder.forward(&t);
    assert_eq!(host(mu_a.clone()), host(mu_b.clone()), "the latents moved");
    let da = base.decoder.query(base.decoder.cell_features(mu_a, &t), &t);
    let db = tuned
        .decoder
        .query(tuned.decoder.cell_features(mu_b, &t), &t);
    let diff = (da - db).abs().max().into_scalar::<f32>();
    assert!(diff > 1e-5, "the decoder did not train ({diff})");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn thin_wall_range_is_read_checked_and_defaults_to_one_to_three_mm() {
    use proximity3d_model::prior::trainer::TrainPriorConfig;
    let base = toml::to_string(&TrainPriorConfig::default()).unwrap();
    // Older configs have no `thin_wall`: 1–3 mm.
    let old: String = base
        .lines()
        .filter(|l| !l.starts_with("thin_wall ="))
        .map(|l| format!("{l}\n"))
        .collect();
    let c: TrainPriorConfig = toml::from_str(&old).unwrap();
    assert_eq!(c.train.thin_wall, [0.001, 0.003]);
    let with = |v: &str| {
        toml::from_str::<TrainPriorConfig>(
            &old.replace("[train]\n", &format!("[train]\nthin_wall = {v}\n")),
        )
    };
    assert_eq!(
        with("[0.0005, 0.002]").unwrap().train.thin_wall,
        [0.0005, 0.002]
    );
    for bad in [
        "[0.002, 0.001]",
        "[0.0, 0.001]",
        "[0.001]",
        "[0.001, 0.002, 0.003]",
        "[0.001, 0.05]",
    ] {
        let e = with(bad).unwrap_err().to_string();
        assert!(e.contains("thin_wall"), "{bad}: {e}");
    }
}

/// Mean |decoded − true| truncated distance at `s`'s queries.
fn sdf_error(
    prior: &proximity3d_model::prior::Prior,
    z: &proximity3d_model::prior::Latent,
    s: &proximity3d_model::samples::PriorSamples,
) -> f64 {
    let d = prior.decoded(z).distances(&s.query_points);
    d.iter()
        .zip(&s.sdf)
        .map(|(a, b)| (a - b).abs())
        .sum::<f64>()
        / d.len() as f64
}

#[test]
fn latent_refinement_fits_held_out_distances_better_and_is_deterministic() {
    use proximity3d_model::prior::RefineOptions;
    let dir = std::env::temp_dir().join(format!("p3d-refine-{}", std::process::id()));
    let prior = common::tiny_prior(&dir);
    let gt = shape(Family::Torus, 5);
    let z0 = prior.encode(&gt).unwrap();
    let opts = RefineOptions {
        steps: 120,
        lr: 0.1,
        queries: 4096,
        batch: 2048,
        ..Default::default()
    };
    let z = prior.refine(&gt, &z0, &opts).unwrap();
    assert_eq!(
        (&z.cells, &z.state, z.width),
        (&z0.cells, &z0.state, z0.width)
    );
    assert_ne!(z.features, z0.features);
    // Held out: queries of another seed than the refinement drew.
    let held = prior_samples(&gt, &prior.file.grid, &sample_config(1024, 4096, 1024), 77).unwrap();
    let (before, after) = (sdf_error(&prior, &z0, &held), sdf_error(&prior, &z, &held));
    // An untrained decoder is a poor function of its latent, so the gain is
    // modest; a step the wrong way would make it worse.
    eprintln!("held-out |Δd| {before} → {after} m");
    assert!(after < 0.9 * before, "held-out |Δd| {before} → {after} m");
    // Same options, same latent, at any thread count; no steps, the encoder's.
    for n in [1, 3] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .unwrap();
        let again = pool.install(|| prior.refine(&gt, &z0, &opts).unwrap());
        assert_eq!(again, z, "{n} threads");
    }
    let none = RefineOptions { steps: 0, ..opts };
    assert_eq!(prior.refine(&gt, &z0, &none).unwrap(), z0);
    assert_eq!(prior.encode_refined(&gt, &opts).unwrap(), z);
    // A latent that does not fit the prior is an error, not a panic.
    let mut bad = z0.clone();
    bad.features.pop();
    let err = prior.refine(&gt, &bad, &opts).unwrap_err().to_string();
    assert!(err.contains("does not fit"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
