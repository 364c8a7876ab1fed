//! Small fixtures for the model tests: tiny prior networks (one on disk),
//! simulated objects, a tiny reconstructor training config.
#![allow(dead_code)]

pub mod surrogate;

use std::path::Path;

use burn::prelude::*;
use proximity3d_geometry::procedural::{generate, Family, ProceduralOptions};
use proximity3d_geometry::sample_surface;
use proximity3d_model::prior::model::KIND;
use proximity3d_model::prior::trainer::TrainPriorConfig;
use proximity3d_model::prior::{Prior, PriorModelFile, PriorNetConfig, Provenance};
use proximity3d_model::recon::trainer::{ReconSettings, TrainReconConfig};
use proximity3d_model::recon::{FieldNoise, LossWeights, ReconNetConfig, ReconObject};
use proximity3d_model::samples::SampleConfig;
use proximity3d_model::LatentGrid;
use proximity3d_sensor::SensingManifold;
use proximity3d_sim::response::{GeometricPrior, GeometricPriorConfig, Scene};
use proximity3d_sim::scanner::{object_key, ScanConfig, Scanner};

pub fn sensor() -> SensingManifold {
    SensingManifold::load("hemisphere").unwrap().0
}

/// The small prior network the prior's own tests train (overfit, resume,
/// fine-tune): big enough to fit one shape within a minute.
pub fn tiny_prior_net() -> PriorNetConfig {
    PriorNetConfig::new()
        .with_d_model(64)
        .with_encoder_layers(1)
        .with_decoder_layers(1)
        .with_feature(32)
        .with_query_hidden(64)
        .with_point_hidden(32)
}

/// A prior training config small enough for a test: [`tiny_prior_net`], a few
/// hundred samples per object, two objects per step.
pub fn tiny_train_config(steps: usize) -> TrainPriorConfig {
    let mut cfg = TrainPriorConfig {
        net: tiny_prior_net(),
        ..Default::default()
    };
    cfg.samples = SampleConfig {
        surface: 512,
        near: 512,
        uniform: 256,
        ..Default::default()
    };
    cfg.train.steps = steps;
    cfg.train.batch = 2;
    cfg.train.points = 256;
    cfg.train.queries = 256;
    cfg
}

/// A tiny, untrained shape prior saved in `dir` (its decoder is still a fixed,
/// differentiable function, which is all the reconstructor's loss needs).
pub fn tiny_prior(dir: &Path) -> Prior {
    tiny_prior_with(dir, 11, None)
}

/// [`tiny_prior`] initialised from `seed`, recording `latent_space` (a stand-in
/// for a decoder fine-tune of the prior with those weights).
pub fn tiny_prior_with(dir: &Path, seed: u64, latent_space: Option<String>) -> Prior {
    let net = PriorNetConfig::new()
        .with_d_model(32)
        .with_encoder_layers(1)
        .with_decoder_layers(1)
        .with_feature(16)
        .with_query_hidden(32)
        .with_point_hidden(16);
    let device = Device::flex();
    device.seed(seed);
    let model = net.init(&device);
    let file = PriorModelFile {
        kind: KIND.into(),
        version: 1,
        net,
        grid: LatentGrid::default(),
        samples: Default::default(),
        object_size: 0.1,
        weights_sha256: String::new(),
        latent_space,
        training: Provenance::default(),
    };
    Prior::save(&model, file, dir).unwrap();
    Prior::load(dir).unwrap()
}

/// Procedural objects with `views` simulated valid views each.
pub fn objects(prior: &Prior, families: &[Family], views: usize) -> Vec<ReconObject> {
    objects_on(&sensor(), prior, families, views)
}

/// [`objects`] scanned by the sensor `s`.
pub fn objects_on(
    s: &SensingManifold,
    prior: &Prior,
    families: &[Family],
    views: usize,
) -> Vec<ReconObject> {
    let gp = GeometricPrior::new(GeometricPriorConfig::default());
    let scanner = Scanner::new(&gp, s, ScanConfig::default());
    families
        .iter()
        .enumerate()
        .map(|(i, &f)| {
            let mesh = generate(
                f,
                i as u64,
                &ProceduralOptions {
                    resolution: 40,
                    ..Default::default()
                },
            );
            let key = object_key(&mesh);
            let scene = Scene::new(mesh.clone());
            let v = scanner.scan(&scene, 0, key, views).unwrap();
            ReconObject {
                name: f.name().into(),
                fields: v.iter().map(|x| x.field.clone()).collect(),
                poses: v.iter().map(|x| x.pose).collect(),
                target: prior.encode(&mesh).unwrap(),
                surface: sample_surface(&mesh, 256, 3).points,
            }
        })
        .collect()
}

pub fn tiny_config(steps: usize) -> TrainReconConfig {
    TrainReconConfig {
        net: ReconNetConfig::new()
            .with_d_model(32)
            .with_heads(2)
            .with_fusion_layers(2)
            .with_cell_layers(1),
        train: ReconSettings {
            seed: 3,
            steps,
            batch: 2,
            views_min: 12,
            views_max: 16,
            val_views: 16,
            lr: 3e-3,
            weight_decay: 0.0,
            clip: 1.0,
            warmup: 10,
            weights: LossWeights::default(),
            surface_points: 256,
            noise: FieldNoise::default(),
            val_every: 1_000_000,
            checkpoint_every: 1_000_000,
            lr_floor: 0.05,
            split_views: None,
            ema: 0.0,
        },
        init_from: None,
        calibrate_on: None,
    }
}

/// Trains `cfg` on `objs` against `prior` (frozen from `dir/prior`) into
/// `dir/run`, and checks that the loss fell by `factor`: the mean of the last
/// five steps below the first five's over `factor`. Returns the net to save (the
/// best checkpoint's, or the last) and the run's history.
pub fn train_and_check_drop(
    cfg: &TrainReconConfig,
    prior: &Prior,
    objs: &[ReconObject],
    dir: &Path,
    factor: f32,
    what: &str,
) -> (
    proximity3d_model::recon::ReconNet,
    proximity3d_model::recon::trainer::ReconHistory,
) {
    use proximity3d_model::recon::trainer::{final_net, frozen_prior, train_recon};
    let frozen = frozen_prior(&dir.join("prior"), prior).unwrap();
    let t0 = std::time::Instant::now();
    let (net, hist) = train_recon(
        cfg,
        objs,
        &[],
        &sensor(),
        &frozen,
        &prior.file.grid,
        &dir.join("run"),
        &mut (),
    )
    .unwrap();
    let mean = |r: &[proximity3d_model::recon::trainer::ReconStep]| {
        r.iter().map(|x| x.total).sum::<f32>() / r.len() as f32
    };
    let (first, last) = (
        mean(&hist.train[..5]),
        mean(&hist.train[hist.train.len() - 5..]),
    );
    eprintln!("{what}: loss {first} → {last} in {:?}", t0.elapsed());
    assert!(last < first / factor, "{what}: loss {first} → {last}");
    (final_net(cfg, &dir.join("run"), &net).unwrap(), hist)
}

/// The IoU of two cell sets.
pub fn cell_iou(truth: &[usize], found: &[usize]) -> f64 {
    let t: std::collections::HashSet<usize> = truth.iter().copied().collect();
    let f: std::collections::HashSet<usize> = found.iter().copied().collect();
    t.intersection(&f).count() as f64 / t.union(&f).count().max(1) as f64
}

/// The f32 tensors of a safetensors file, by name in sorted order.
pub fn tensors(path: &Path) -> Vec<(String, Vec<f32>)> {
    let bytes = std::fs::read(path).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let mut names: Vec<String> = st.names().into_iter().map(str::to_string).collect();
    names.sort();
    names
        .into_iter()
        .map(|n| {
            let data = st
                .tensor(&n)
                .unwrap()
                .data()
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect();
            (n, data)
        })
        .collect()
}
