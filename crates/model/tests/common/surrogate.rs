//! Fixtures of the surrogate tests: synthetic field pairs that need the
//! neighbours, a tiny network and training config, scratch folders.

use proximity3d_model::surrogate::data::SurrogateObject;
use proximity3d_model::surrogate::trainer::SurrogateSettings;
use proximity3d_model::surrogate::{SurrogateNetConfig, TrainSurrogateConfig};
use proximity3d_sensor::SensingManifold;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A fresh folder for one test.
pub fn scratch(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("p3d-surrogate-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

pub fn tiny_net() -> SurrogateNetConfig {
    SurrogateNetConfig::new()
        .with_d_model(32)
        .with_msa_layers(2)
        .with_step_frequencies(8)
}

/// Smooth synthetic g per view (a bump at a random site) and a "physics" C that
/// needs the neighbours: C_j = 0.5 g_j^1.5 + 0.4 mean_{k ∈ N(j)} g_k.
pub fn synthetic(sensor: &SensingManifold, views: usize, seed: u64) -> SurrogateObject {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let nb = sensor.neighbours();
    let (mut fields, mut prior) = (Vec::new(), Vec::new());
    for _ in 0..views {
        let c = sensor.sites[rng.random_range(0..sensor.len())];
        let w = rng.random_range(0.01..0.03);
        let amp = rng.random_range(0.2..0.9);
        let g: Vec<f32> = sensor
            .sites
            .iter()
            .map(|x| (amp * (-(x - c).length_squared() / (w * w)).exp()) as f32)
            .collect();
        let f: Vec<f32> = (0..sensor.len())
            .map(|j| {
                let m =
                    nb[j].iter().map(|&k| g[k as usize]).sum::<f32>() / nb[j].len().max(1) as f32;
                0.5 * g[j].powf(1.5) + 0.4 * m
            })
            .collect();
        fields.push(f);
        prior.push(g);
    }
    SurrogateObject {
        name: format!("synthetic-{seed}"),
        fields,
        prior,
    }
}

pub fn tiny_config(steps: usize) -> TrainSurrogateConfig {
    TrainSurrogateConfig {
        net: tiny_net(),
        train: SurrogateSettings {
            seed: 5,
            steps,
            batch: 32,
            lr: 2e-3,
            weight_decay: 0.0,
            clip: 1.0,
            warmup: 20,
            lr_floor: 0.1,
            val_every: steps,
            checkpoint_every: 10,
            val_views: 48,
            val_sampler_steps: 10,
            field_power: 1.0,
            ema: 0.0,
        },
    }
}
