//! `recon::average` (a weight-space average of reconstructors): a member with
//! all the weight predicts what it predicted alone, even in another feature
//! scale; a model averaged with itself is itself; the midpoint is the mean of
//! the tensors; models of other settings are refused.

mod common;

use std::path::{Path, PathBuf};

use burn::prelude::*;
use proximity3d_geometry::procedural::Family;
use proximity3d_model::prior::Prior;
use proximity3d_model::recon::model::ReconModelFile;
use proximity3d_model::recon::{average, FeatureScale, InputScale, ReconObject, Reconstructor};
use proximity3d_sim::scan_set::ScanSet;

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("p3d-average-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// An untrained tiny reconstructor initialised from `seed`, saved in `dir`,
/// predicting features in `scale`.
fn member(
    dir: &Path,
    prior: &Prior,
    objs: &[ReconObject],
    seed: u64,
    scale: FeatureScale,
    d_model: usize,
) {
    let mut cfg = common::tiny_config(1);
    cfg.net = cfg.net.with_d_model(d_model).with_standardise_inputs(true);
    let device = Device::flex();
    device.seed(seed);
    let net = cfg.net.init(&device);
    let sensor = common::sensor();
    let file = ReconModelFile::new(
        &cfg,
        &sensor,
        prior,
        scale,
        Some(InputScale::of(objs)),
        Default::default(),
    );
    Reconstructor::save(&net, file, &sensor, dir).unwrap();
}

#[test]
fn averages_keep_their_members_predictions_and_refuse_other_settings() {
    let dir = scratch("members");
    let prior = common::tiny_prior(&dir.join("prior"));
    let objs = common::objects(&prior, &[Family::Capsule, Family::Torus], 16);
    let scale = FeatureScale::of(&objs);
    // B predicts in another scale: its raw features are x · σ_B + μ_B.
    let other = FeatureScale {
        mean: scale.mean.iter().map(|m| m + 0.3).collect(),
        std: scale.std.iter().map(|s| s * 1.7).collect(),
    };
    let (a, b, c) = (dir.join("a"), dir.join("b"), dir.join("c"));
    member(&a, &prior, &objs, 1, scale.clone(), 32);
    member(&b, &prior, &objs, 2, other, 32);
    member(&c, &prior, &objs, 3, scale, 16);
    let scans = ScanSet::from_views(
        &common::sensor(),
        "prior",
        objs[0].poses.clone(),
        objs[0].fields.clone(),
        Default::default(),
    );
    let views: Vec<usize> = (0..16).collect();
    let predict = |d: &Path| Reconstructor::load(d).unwrap().predict(&scans, &views);

    // All the weight on B, with A's scales kept: B's raw predictions.
    let only_b = dir.join("only-b");
    let r = average(&[(a.clone(), 0.0), (b.clone(), 2.0)], &only_b).unwrap();
    assert_eq!(r.members[1].weight, 1.0);
    assert_eq!(r.input_scale_shift, 0.0);
    let (pb, pab) = (predict(&b), predict(&only_b));
    let loaded = Reconstructor::load(&only_b).unwrap();
    assert_eq!(loaded.file.feature_scale, FeatureScale::of(&objs));
    assert_eq!(loaded.file.averaged_from.as_ref().map(Vec::len), Some(2));
    assert_eq!(loaded.file.weights_sha256, r.weights_sha256);
    for (x, y) in pb.occupancy.iter().zip(&pab.occupancy) {
        assert!((x - y).abs() < 1e-5, "occupancy {x} against {y}");
    }
    assert_eq!(pb.latent.cells, pab.latent.cells);
    for (x, y) in pb.pool.iter().zip(&pab.pool) {
        assert!(
            (x - y).abs() < 1e-4 * (1.0 + x.abs()),
            "feature {x} against {y}"
        );
    }
    // Without the head's rescaling the raw features would be A's scale, not B's.
    let differ = pb
        .pool
        .iter()
        .zip(&predict(&a).pool)
        .any(|(x, y)| (x - y).abs() > 1e-2);
    assert!(differ, "A and B must predict different features");

    // A model averaged with itself is itself, to the bit.
    let twice = dir.join("twice");
    average(&[(a.clone(), 1.0), (a.clone(), 1.0)], &twice).unwrap();
    assert_eq!(
        common::tensors(&a.join("weights.safetensors")),
        common::tensors(&twice.join("weights.safetensors"))
    );
    assert_eq!(predict(&a).pool, predict(&twice).pool);

    // The midpoint is the mean of A and (head-rescaled) B, tensor by tensor.
    let mid = dir.join("mid");
    average(&[(a.clone(), 1.0), (b.clone(), 1.0)], &mid).unwrap();
    let (ta, tb, tm) = (
        common::tensors(&a.join("weights.safetensors")),
        common::tensors(&only_b.join("weights.safetensors")),
        common::tensors(&mid.join("weights.safetensors")),
    );
    for (((n, x), (_, y)), (_, m)) in ta.iter().zip(&tb).zip(&tm) {
        for ((x, y), m) in x.iter().zip(y).zip(m) {
            let want = 0.5 * (f64::from(*x) + f64::from(*y));
            assert!(
                (f64::from(*m) - want).abs() <= 1e-6 * (1.0 + want.abs()),
                "{n}: {m} against {want}"
            );
        }
    }

    // Another width, one model, a negative weight: refused with the reason.
    let e = average(&[(a.clone(), 1.0), (c.clone(), 1.0)], &dir.join("x"))
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("[net]") && e.contains(&c.display().to_string()),
        "{e}"
    );
    assert!(average(&[(a.clone(), 1.0)], &dir.join("x")).is_err());
    let e = average(&[(a.clone(), 1.0), (b.clone(), -1.0)], &dir.join("x"))
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("-1"), "{e}");
    assert!(!dir.join("x").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

/// One step of the moving average is β θ̄ + (1 − β) θ, parameter by parameter.
#[test]
fn the_moving_average_blends_every_parameter() {
    let cfg = common::tiny_config(1);
    let device = Device::flex();
    let (a, b) = (cfg.net.init(&device), cfg.net.init(&device));
    let host = |m: &proximity3d_model::recon::ReconNet| {
        let dir = scratch(&format!(
            "ema-{}",
            std::thread::current().name().unwrap_or("t").len()
        ));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("w.safetensors");
        proximity3d_model::store::save(m, &p).unwrap();
        let t = common::tensors(&p);
        let _ = std::fs::remove_dir_all(&dir);
        t
    };
    let (ha, hb) = (host(&a), host(&b));
    assert_ne!(ha, hb, "two initialisations must differ");
    let avg =
        proximity3d_model::train::ema_update(proximity3d_model::train::ema_start(&a), &b, 0.75)
            .unwrap();
    for (((n, x), (_, y)), (_, m)) in ha.iter().zip(&hb).zip(&host(&avg)) {
        for ((x, y), m) in x.iter().zip(y).zip(m) {
            let want = 0.75 * x + 0.25 * y;
            assert!(
                (m - want).abs() <= 1e-6 * (1.0 + want.abs()),
                "{n}: {m} against {want}"
            );
        }
    }
    // Another network's parameters are refused.
    let other = cfg.net.clone().with_d_model(16).init(&device);
    assert!(proximity3d_model::train::ema_update(other, &b, 0.5).is_err());
}
