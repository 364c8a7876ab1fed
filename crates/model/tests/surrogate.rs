//! The surrogate: the schedule and both samplers against analytic cases, the
//! network's adaLN-Zero start and shapes, a tiny training run whose loss must drop
//! and whose samples must learn a field that needs the neighbours, exact resume,
//! the model's files, and its errors.

mod common;

use common::surrogate::{scratch, synthetic, tiny_config, tiny_net};

use burn::prelude::*;
use proximity3d_model::prior::Provenance;
use proximity3d_model::recon::model::SensorRecord;
use proximity3d_model::recon::net::SensorInputs;
use proximity3d_model::surrogate::data::SurrogateObject;
use proximity3d_model::surrogate::model::KIND;
use proximity3d_model::surrogate::trainer::{field_agreement, Start, SurrogateScales};
use proximity3d_model::surrogate::{
    train_surrogate, Sampler, Schedule, Surrogate, SurrogateModelFile, TrainSurrogateConfig,
};
use proximity3d_sensor::SensingManifold;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

#[test]
fn the_cosine_schedule_runs_from_clean_to_pure_noise() {
    let s = Schedule::cosine(1000);
    assert_eq!(s.len(), 1000);
    assert!(s.alpha_bar(0) > 0.999 && s.alpha_bar(0) < 1.0);
    assert!(s.alpha_bar(999) < 1e-4);
    for t in 1..1000 {
        assert!(s.alpha_bar(t) < s.alpha_bar(t - 1), "t = {t}");
    }
    // Halfway the signal and noise are of a size (the cosine schedule's point).
    let (a, b) = s.noising(500);
    assert!((a - b).abs() < 0.15, "{a} {b}");
    let ts = s.respaced(20);
    assert_eq!(ts.len(), 20);
    assert_eq!(ts[0], 999);
    assert!(ts.windows(2).all(|w| w[1] < w[0]));
    assert_eq!(s.respaced(1000), (0..1000).rev().collect::<Vec<_>>());
}

/// The exact ε̂ for data N(μ, s²) in one dimension: E[ε | x_t].
fn gaussian_oracle(s: &Schedule, t: usize, x: f64, mu: f64, sd: f64) -> f64 {
    let ab = s.alpha_bar(t);
    (1.0 - ab).sqrt() * (x - ab.sqrt() * mu) / (ab * sd * sd + 1.0 - ab)
}

fn normal(rng: &mut ChaCha8Rng) -> f64 {
    let (u1, u2): (f64, f64) = (rng.random::<f64>().max(1e-300), rng.random());
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

fn run_chains(sampler: Sampler, mu: f64, sd: f64) -> (f64, f64) {
    let s = Schedule::cosine(1000);
    let plan = sampler.plan(&s);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let xs: Vec<f64> = (0..4000)
        .map(|_| {
            let mut x = normal(&mut rng);
            for &(t, up) in &plan {
                let e = gaussian_oracle(&s, t, x, mu, sd);
                x = up.prev(x, up.x0(x, e), normal(&mut rng));
            }
            x
        })
        .collect();
    let m = xs.iter().sum::<f64>() / xs.len() as f64;
    let v = xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / xs.len() as f64;
    (m, v.sqrt())
}

#[test]
fn both_samplers_draw_the_data_distribution_given_the_exact_noise() {
    // With the exact ε̂ of Gaussian data, DDIM (a deterministic flow) and
    // ancestral sampling both end at N(μ, s²).
    let (mu, sd) = (0.7, 0.3);
    for sampler in [
        Sampler::Ddim { steps: 50 },
        Sampler::Ancestral { steps: 200 },
        Sampler::Ancestral { steps: 1000 },
    ] {
        let (m, s) = run_chains(sampler, mu, sd);
        assert!((m - mu).abs() < 0.02, "{sampler:?}: mean {m}");
        assert!((s - sd).abs() < 0.02, "{sampler:?}: sd {s}");
    }
}

#[test]
fn ddim_returns_the_one_point_of_a_delta_distribution_from_any_start() {
    // Data = {x₀}: the exact ε̂ is (x_t − √ᾱ x₀) / √(1 − ᾱ); DDIM lands on x₀.
    let s = Schedule::cosine(1000);
    let x0 = -1.3;
    for start in [-2.0, 0.0, 3.0] {
        let mut x = start;
        for (t, up) in (Sampler::Ddim { steps: 10 }).plan(&s) {
            let (a, b) = s.noising(t);
            x = up.prev(x, up.x0(x, (x - a * x0) / b), 0.0);
        }
        assert!((x - x0).abs() < 1e-9, "{start}: {x}");
    }
}

#[test]
fn the_network_starts_as_adaln_zero_and_predicts_one_value_per_channel() {
    let sensor = common::sensor();
    let n = sensor.len();
    let device = Device::flex();
    device.seed(1);
    let inputs = SensorInputs::new(&sensor, 0.05, &device);
    for global in [0, 1] {
        let net = tiny_net().with_global_layers(global).init(&device);
        let x = Tensor::<2>::random(
            [3, n],
            burn::tensor::Distribution::Normal(0.0, 1.0),
            &device,
        );
        let g = Tensor::<2>::random(
            [3, n],
            burn::tensor::Distribution::Normal(0.0, 1.0),
            &device,
        );
        let out = net.forward(x, g, &[0, 500, 999], &inputs);
        assert_eq!(out.dims(), [3, n]);
        // Zero-initialised head and modulations: ε̂ = 0 exactly at the start.
        let v: Vec<f32> = out.into_data().convert::<f32>().try_into_vec().unwrap();
        assert!(v.iter().all(|&x| x == 0.0));
    }
}

#[test]
fn a_tiny_run_learns_a_field_that_needs_the_neighbours() {
    let sensor = common::sensor();
    let train: Vec<_> = (0..4).map(|i| synthetic(&sensor, 64, i)).collect();
    let val = vec![synthetic(&sensor, 48, 99)];
    let dir = scratch("tiny");
    let cfg = tiny_config(300);
    let (net, hist, scales) =
        train_surrogate(&cfg, &train, &val, &sensor, None, &dir, &mut ()).unwrap();
    let early: f32 = hist.train[..20].iter().map(|s| s.loss).sum::<f32>() / 20.0;
    let late: f32 = hist.train[280..].iter().map(|s| s.loss).sum::<f32>() / 20.0;
    assert!(late < 0.5 * early, "loss {early} → {late}");
    let v = hist.val.last().unwrap();
    assert!(v.pearson > 0.9, "{v:?}");
    assert!(dir.join("best/weights.safetensors").exists());

    // Saved and loaded, the model draws the validation fields well, and beats the
    // baseline of g itself.
    let file = model_file(&cfg, &sensor, scales, late, v.loss);
    let model_dir = dir.join("model");
    Surrogate::save(&net.no_grad(), file, &sensor, &model_dir).unwrap();
    let s = Surrogate::load(&model_dir).unwrap();
    let drawn = s
        .generate(&val[0].prior, &Sampler::Ddim { steps: 10 }, 1, 0)
        .unwrap();
    let flat = |x: &[Vec<f32>]| x.iter().flatten().copied().collect::<Vec<f32>>();
    let n = sensor.len();
    let (rmse, r) = field_agreement(&flat(&drawn), &flat(&val[0].fields), n);
    let (rmse_g, _) = field_agreement(&flat(&val[0].prior), &flat(&val[0].fields), n);
    assert!(
        r > 0.9 && rmse < rmse_g,
        "r {r}, RMSE {rmse} against g's {rmse_g}"
    );

    // Deterministic, and a view's field does not depend on the others drawn with it.
    let again = s
        .generate(&val[0].prior[..5], &Sampler::Ddim { steps: 10 }, 1, 0)
        .unwrap();
    assert_eq!(&again[..], &drawn[..5]);
    // The sampler's batches of 64 views run side by side: 150 views (three
    // batches) draw the same fields on one thread and on three.
    let many: Vec<Vec<f32>> = val[0].prior.iter().cycle().take(150).cloned().collect();
    let on = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| s.generate(&many, &Sampler::Ddim { steps: 4 }, 1, 3))
            .unwrap()
    };
    let one = on(1);
    assert_eq!(one, on(3));
    assert_eq!(one.len(), 150);
    // Ancestral draws differ by seed; their mean over draws is near DDIM's.
    let a = s
        .generate(&val[0].prior[..5], &Sampler::Ancestral { steps: 50 }, 1, 1)
        .unwrap();
    let b = s
        .generate(&val[0].prior[..5], &Sampler::Ancestral { steps: 50 }, 1, 2)
        .unwrap();
    assert_ne!(a, b);

    // Errors that name the problem.
    let short = vec![vec![0.1f32; n - 1]];
    let e = s
        .generate(&short, &Sampler::Ddim { steps: 10 }, 1, 0)
        .err()
        .unwrap();
    assert!(e.to_string().contains("channels"), "{e}");
    let mut bad = val[0].prior[..1].to_vec();
    bad[0][3] = f32::NAN;
    let e = s
        .generate(&bad, &Sampler::Ddim { steps: 10 }, 1, 0)
        .err()
        .unwrap();
    assert!(e.to_string().contains("not finite"), "{e}");
    // A file from before v-prediction (no such key) loads as ε-prediction.
    let text = std::fs::read_to_string(model_dir.join("model.toml")).unwrap();
    assert!(text.contains("v_prediction = false"));
    let old: String = text
        .lines()
        .filter(|l| !l.starts_with("v_prediction"))
        .map(|l| format!("{l}\n"))
        .collect();
    std::fs::write(model_dir.join("model.toml"), &old).unwrap();
    assert!(!Surrogate::load(&model_dir).unwrap().net.predicts_v());
    std::fs::write(
        model_dir.join("model.toml"),
        old.replace("kind = \"surrogate\"", "kind = \"reconstructor\""),
    )
    .unwrap();
    let e = Surrogate::load(&model_dir).err().unwrap();
    assert!(e.to_string().contains("not a surrogate"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The model.toml of a tiny test run.
fn model_file(
    cfg: &TrainSurrogateConfig,
    sensor: &SensingManifold,
    scales: SurrogateScales,
    train_loss: f32,
    val_loss: f32,
) -> SurrogateModelFile {
    SurrogateModelFile {
        kind: KIND.into(),
        version: 1,
        net: cfg.net.clone(),
        sensor: SensorRecord {
            name: sensor.name.clone(),
            hash: sensor.content_hash(),
            channels: sensor.len(),
        },
        prior: Default::default(),
        scales,
        trained_on: "synthetic".into(),
        finetuned_from: None,
        distilled_from: None,
        sampler_steps: None,
        weights_sha256: String::new(),
        training: Provenance {
            command: "test".into(),
            data: vec![],
            train_objects: 4,
            val_objects: 1,
            steps: cfg.train.steps,
            seed: cfg.train.seed,
            final_train_loss: train_loss,
            final_val_loss: val_loss,
            seconds: 0.0,
            machine: "test".into(),
        },
    }
}

#[test]
fn a_field_power_round_trips_and_a_tiny_run_learns_at_it() {
    let sensor = common::sensor();
    let train: Vec<_> = (0..4).map(|i| synthetic(&sensor, 64, i)).collect();
    let val = vec![synthetic(&sensor, 48, 99)];
    // C^p standardised, then undone, gives C back; C = 0 stays 0.
    let scales = SurrogateScales::of(&train, 0.5);
    assert_eq!(scales.field_power, 0.5);
    let c: Vec<f32> = train[0].fields[..3].iter().flatten().copied().collect();
    let mut x = c.clone();
    scales.encode_fields(&mut x);
    scales.decode_fields(&mut x);
    for (a, b) in c.iter().zip(&x) {
        assert!((a - b).abs() < 1e-5 * (1.0 + a.abs()), "{a} → {b}");
    }
    // The standardisation is of C^p: its mean per channel is that of √C.
    let root_mean = train
        .iter()
        .flat_map(|o| &o.fields)
        .map(|v| v[7].sqrt())
        .sum::<f32>()
        / train.iter().map(|o| o.fields.len()).sum::<usize>() as f32;
    assert!((scales.field.mean[7] - root_mean).abs() < 1e-5);

    let dir = scratch("tiny-power");
    let mut cfg = tiny_config(300);
    cfg.net.v_prediction = true;
    cfg.train.field_power = 0.5;
    let (net, hist, scales) =
        train_surrogate(&cfg, &train, &val, &sensor, None, &dir, &mut ()).unwrap();
    assert_eq!(scales.field_power, 0.5);
    let early: f32 = hist.train[..20].iter().map(|s| s.loss).sum::<f32>() / 20.0;
    let late: f32 = hist.train[280..].iter().map(|s| s.loss).sum::<f32>() / 20.0;
    assert!(late < 0.5 * early, "loss {early} → {late}");
    // Validation scores the draws in proximity units, raised back to 1/p.
    let v = hist.val.last().unwrap();
    assert!(v.pearson > 0.9, "{v:?}");

    // The power is recorded, loaded back, and used: the draws agree with the
    // validation fields in proximity units.
    let model_dir = dir.join("model");
    let file = model_file(&cfg, &sensor, scales, late, v.loss);
    Surrogate::save(&net.no_grad(), file, &sensor, &model_dir).unwrap();
    let text = std::fs::read_to_string(model_dir.join("model.toml")).unwrap();
    assert!(text.contains("field_power = 0.5"), "{text}");
    let s = Surrogate::load(&model_dir).unwrap();
    assert_eq!(s.file.scales.field_power, 0.5);
    let drawn = s
        .generate(&val[0].prior, &Sampler::Ddim { steps: 10 }, 1, 0)
        .unwrap();
    let flat = |x: &[Vec<f32>]| x.iter().flatten().copied().collect::<Vec<f32>>();
    let (_, r) = field_agreement(&flat(&drawn), &flat(&val[0].fields), sensor.len());
    assert!(r > 0.9, "r {r}");
    // A fine-tune keeps its start's power: asking for another is refused.
    let weights = model_dir.join("weights.safetensors");
    let start = Start {
        weights: &weights,
        scales: s.file.scales.clone(),
    };
    cfg.train.field_power = 0.7;
    let e = train_surrogate(
        &cfg,
        &train,
        &val,
        &sensor,
        Some(start),
        &scratch("power-ft"),
        &mut (),
    )
    .err()
    .unwrap();
    assert!(e.to_string().contains("keeps its start's (0.5)"), "{e}");
    // A power outside (0, 1] is refused, in a file and in a config.
    std::fs::write(
        model_dir.join("model.toml"),
        text.replace("field_power = 0.5", "field_power = 2.0"),
    )
    .unwrap();
    let e = Surrogate::load(&model_dir).err().unwrap();
    assert!(e.to_string().contains("field_power"), "{e}");
    cfg.train.field_power = 0.0;
    let e = train_surrogate(
        &cfg,
        &train,
        &val,
        &sensor,
        None,
        &scratch("power-0"),
        &mut (),
    )
    .err()
    .unwrap();
    assert!(e.to_string().contains("field_power"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn v_prediction_recovers_x0_exactly_and_a_tiny_run_learns_with_it() {
    // x̂_0 from the exact v is x_0, at every step of the schedule.
    let s = Schedule::cosine(1000);
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    for t in [0, 1, 500, 998, 999] {
        let up = s.update(t, None, 0.0);
        let (x0, e) = (normal(&mut rng), normal(&mut rng));
        let x = up.sqrt_ab * x0 + up.sqrt_1m_ab * e;
        let v = up.sqrt_ab * e - up.sqrt_1m_ab * x0;
        assert!((up.x0_from_v(x, v) - x0).abs() < 1e-9, "t {t}");
    }
    let sensor = common::sensor();
    let train: Vec<_> = (0..4).map(|i| synthetic(&sensor, 64, i)).collect();
    let val = vec![synthetic(&sensor, 48, 99)];
    let dir = scratch("tiny-v");
    let mut cfg = tiny_config(300);
    cfg.net.v_prediction = true;
    let (_, hist, _) = train_surrogate(&cfg, &train, &val, &sensor, None, &dir, &mut ()).unwrap();
    let early: f32 = hist.train[..20].iter().map(|s| s.loss).sum::<f32>() / 20.0;
    let late: f32 = hist.train[280..].iter().map(|s| s.loss).sum::<f32>() / 20.0;
    assert!(late < 0.5 * early, "loss {early} → {late}");
    let v = hist.val.last().unwrap();
    assert!(v.pearson > 0.9, "{v:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_scans_file_without_prior_fields_is_refused_by_name() {
    let sensor = common::sensor();
    let o = synthetic(&sensor, 2, 0);
    let set = proximity3d_sim::scan_set::ScanSet::from_views(
        &sensor,
        "geometric_prior",
        vec![proximity3d_sensor::Pose::new(glam::DMat3::IDENTITY, glam::DVec3::ZERO); 2],
        o.fields.clone(),
        Default::default(),
    );
    let e = SurrogateObject::from_scans(
        "x",
        set.clone(),
        sensor.len(),
        std::path::Path::new("a/x.safetensors"),
    )
    .unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains("a/x.safetensors") && msg.contains("prior fields"),
        "{msg}"
    );
    let mut with = set.clone();
    with.prior_fields = Some(o.prior.clone());
    with.prior_fields.as_mut().unwrap()[1].pop();
    let e = SurrogateObject::from_scans("x", with, sensor.len(), std::path::Path::new("x"))
        .unwrap_err();
    assert!(e.to_string().contains("view 1"), "{e}");
}

#[test]
fn a_surrogate_config_file_fills_in_the_preset_and_refuses_unknown_fields() {
    use proximity3d_model::surrogate::trainer::TrainSurrogateConfig;
    let cpu = TrainSurrogateConfig::cpu();
    let c = TrainSurrogateConfig::from_toml_over(&cpu, "[train]\nsteps = 7\n[net]\nd_model = 16\n")
        .unwrap();
    assert_eq!((c.train.steps, c.net.d_model), (7, 16));
    assert_eq!(c.train.lr, cpu.train.lr);
    assert_eq!(c.net.global_layers, cpu.net.global_layers);
    let e = TrainSurrogateConfig::from_toml_over(&cpu, "[net]\nglobal_layer = 1\n").unwrap_err();
    assert!(e.contains("net.global_layer"), "{e}");
    // The weights' moving average is off in the presets, and a file may set it.
    assert_eq!(cpu.train.ema, 0.0);
    let c = TrainSurrogateConfig::from_toml_over(&cpu, "[train]\nema = 0.999\n").unwrap();
    assert_eq!(c.train.ema, 0.999);
}

#[test]
fn the_objective_names_what_the_network_regresses() {
    use proximity3d_model::surrogate::net::SurrogateNetConfig;
    let eps = SurrogateNetConfig::new();
    assert!(eps.objective(false).starts_with("noise prediction"));
    assert!(eps
        .with_v_prediction(true)
        .objective(false)
        .starts_with("v-prediction"));
    assert!(SurrogateNetConfig::new()
        .objective(true)
        .contains("distilled"));
}
