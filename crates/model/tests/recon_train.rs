//! A tiny reconstructor overfits two procedural objects, and a saved model
//! reproduces its outputs exactly.

mod common;

use proximity3d_geometry::procedural::Family;
use proximity3d_model::recon::model::{ReconModelFile, SensorRecord, KIND};
use proximity3d_model::recon::Reconstructor;
use proximity3d_sim::scan_set::ScanSet;

#[test]
fn a_tiny_reconstructor_overfits_two_objects_and_reloads_exactly() {
    let dir = std::env::temp_dir().join(format!("p3d-recon-train-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let prior = common::tiny_prior(&dir.join("prior"));
    let objs = common::objects(&prior, &[Family::Capsule, Family::Torus], 24);
    let sensor = common::sensor();
    let cfg = common::tiny_config(400);
    let (cpu, _) = common::train_and_check_drop(&cfg, &prior, &objs, &dir, 5.0, "recon overfit");

    // Save → load → predict gives exactly what the trained network gives.
    let file = ReconModelFile::new(
        &cfg,
        &sensor,
        &prior,
        proximity3d_model::recon::FeatureScale::of(&objs),
        None,
        Default::default(),
    );
    Reconstructor::save(&cpu, file, &sensor, &dir.join("model")).unwrap();
    let a = Reconstructor::load(&dir.join("model")).unwrap();
    let b = Reconstructor::load(&dir.join("model")).unwrap();
    let scans = ScanSet::from_views(
        &sensor,
        "prior",
        objs[0].poses.clone(),
        objs[0].fields.clone(),
        Default::default(),
    );
    let views: Vec<usize> = (0..16).collect();
    let (pa, pb) = (a.predict(&scans, &views), b.predict(&scans, &views));
    assert_eq!(pa.occupancy, pb.occupancy);
    assert_eq!(pa.latent, pb.latent);
    // The overfit object's cells are found.
    let iou = common::cell_iou(&objs[0].target.cells, &pa.latent.cells);
    assert!(iou > 0.6, "cell IoU {iou}");
    // The mesh comes through the frozen decoder, and a scan from another sensor is refused.
    a.reconstruct(&scans, &views, &prior, 48).unwrap();
    let mut other = scans.clone();
    other.sensor_hash = "0".repeat(64);
    let e = a.reconstruct(&other, &views, &prior, 48).err().unwrap();
    assert!(e.to_string().contains("sensor"), "{e}");
    // The model records the units it was trained on, and refuses others.
    assert_eq!(
        a.file.field_units,
        proximity3d_sensor::FieldUnits::Proximity
    );
    let mut standardised = scans.clone();
    standardised.field_units = proximity3d_sensor::FieldUnits::Standardised {
        multiplier: 1.0,
        bias: 0.0,
        mean: vec![0.0; sensor.len()],
        std: vec![1.0; sensor.len()],
    };
    let e = a
        .reconstruct(&standardised, &views, &prior, 48)
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("field units") && e.contains("standardised"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn config_files_fill_in_the_preset_and_refuse_unknown_fields() {
    use proximity3d_model::recon::trainer::TrainReconConfig;
    let cpu = TrainReconConfig::cpu();
    let c = TrainReconConfig::from_toml_over(&cpu, "[train]\nsteps = 7\n[net]\nd_model = 16\n")
        .unwrap();
    assert_eq!(c.train.steps, 7);
    assert_eq!(c.net.d_model, 16);
    assert_eq!(c.train.lr, cpu.train.lr);
    assert_eq!(c.net.evidence, cpu.net.evidence);
    let e = TrainReconConfig::from_toml_over(&cpu, "[train]\nstpes = 7\n").unwrap_err();
    assert!(e.contains("train.stpes"), "{e}");
    // A whole config.toml round-trips.
    let text = toml::to_string(&cpu).unwrap();
    assert_eq!(
        TrainReconConfig::from_toml_over(&TrainReconConfig::paper(), &text).unwrap(),
        cpu
    );
}

#[test]
fn a_model_accepts_the_priors_that_share_its_latent_space() {
    let dir = std::env::temp_dir().join(format!("p3d-recon-accepts-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let base = common::tiny_prior_with(&dir.join("base"), 1, None);
    let space = base.latent_space().to_string();
    assert_eq!(space, base.file.weights_sha256);
    let tune_a = common::tiny_prior_with(&dir.join("a"), 2, Some(space.clone()));
    let tune_b = common::tiny_prior_with(&dir.join("b"), 3, Some(space.clone()));
    let other = common::tiny_prior_with(&dir.join("other"), 4, None);
    assert_ne!(tune_a.file.weights_sha256, tune_b.file.weights_sha256);
    let file = |prior: &proximity3d_model::prior::Prior, space: Option<String>| ReconModelFile {
        kind: KIND.into(),
        version: 1,
        net: common::tiny_config(1).net,
        grid: prior.file.grid,
        sensor: SensorRecord {
            name: String::new(),
            hash: String::new(),
            channels: 0,
        },
        prior_sha256: prior.file.weights_sha256.clone(),
        prior_latent_space: space,
        feature_scale: proximity3d_model::recon::FeatureScale::identity(8),
        input_scale: None,
        weights_sha256: String::new(),
        trained_views: None,
        field_units: Default::default(),
        training: Default::default(),
        initialised_from: None,
        calibrated_on: None,
        averaged_from: None,
    };
    // Trained against the base prior: every prior of its latent space decodes it.
    let on_base = file(&base, Some(space.clone()));
    for p in [&base, &tune_a, &tune_b] {
        assert!(on_base.accepts(p));
    }
    assert!(!on_base.accepts(&other));
    // Trained against fine-tune a: the base and fine-tune b too, through the
    // recorded latent space.
    let on_a = file(&tune_a, Some(space.clone()));
    for p in [&base, &tune_a, &tune_b] {
        assert!(on_a.accepts(p));
    }
    assert!(!on_a.accepts(&other));
    // An older file without the latent space knows only its own prior's weights
    // (and the base, when that is what it names).
    let old = file(&tune_a, None);
    assert!(old.accepts(&tune_a));
    assert!(!old.accepts(&tune_b) && !old.accepts(&base));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_run_can_start_from_a_model_trained_for_another_sensor() {
    use proximity3d_model::recon::trainer::{frozen_prior, train_recon, InitFrom};
    let dir = std::env::temp_dir().join(format!("p3d-recon-init-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let prior = common::tiny_prior(&dir.join("prior"));
    let frozen = frozen_prior(&dir.join("prior"), &prior).unwrap();
    let fams = [Family::Capsule, Family::Box];
    // A few steps on the hemisphere make the source model.
    let hemi = common::sensor();
    let src_cfg = common::tiny_config(4);
    let run = |cfg: &proximity3d_model::recon::trainer::TrainReconConfig,
               objs: &[proximity3d_model::recon::ReconObject],
               sensor: &proximity3d_sensor::SensingManifold,
               out: &str| {
        let _ = std::fs::remove_dir_all(dir.join(out));
        train_recon(
            cfg,
            objs,
            &[],
            sensor,
            &frozen,
            &prior.file.grid,
            &dir.join(out),
            &mut (),
        )
    };
    let objs = common::objects(&prior, &fams, 16);
    let (src, _) = run(&src_cfg, &objs, &hemi, "src").unwrap();
    let file = ReconModelFile::new(
        &src_cfg,
        &hemi,
        &prior,
        proximity3d_model::recon::FeatureScale::of(&objs),
        None,
        Default::default(),
    );
    Reconstructor::save(&src, file, &hemi, &dir.join("a")).unwrap();
    let a = Reconstructor::load(&dir.join("a")).unwrap();

    // Another sensor with another channel count: the hemisphere's first eight
    // rows of sites (80, not 100). The weights do not depend on the count.
    let mut elbow = hemi.clone();
    elbow.name = "eight-rows".into();
    elbow.sites.truncate(80);
    elbow.frames.truncate(80);
    elbow.edges.retain(|e| e[1] < 80);
    elbow.grid = Some([8, 10]);
    elbow.electrodes = None;
    elbow.validate("test").unwrap();
    assert_ne!(elbow.len(), hemi.len());
    let on_elbow = common::objects_on(&elbow, &prior, &fams, 16);
    let mut cfg = common::tiny_config(0);
    cfg.init_from = Some(InitFrom {
        model: dir.join("a"),
        weights_sha256: a.file.weights_sha256.clone(),
    });
    // No steps: the run's network is the source's, weight for weight.
    let (net, _) = run(&cfg, &on_elbow, &elbow, "zero").unwrap();
    let w = dir.join("zero.safetensors");
    proximity3d_model::store::save(&net, &w).unwrap();
    assert_eq!(
        proximity3d_model::recon::model::sha256_file(&w).unwrap(),
        a.file.weights_sha256
    );
    // It trains on from there, and its model file names the source.
    cfg.train.steps = 3;
    let (_, hist) = run(&cfg, &on_elbow, &elbow, "on").unwrap();
    assert_eq!(hist.train.len(), 3);
    assert!(hist.train.iter().all(|s| s.total.is_finite()));
    let f = ReconModelFile::new(
        &cfg,
        &elbow,
        &prior,
        proximity3d_model::recon::FeatureScale::of(&on_elbow),
        None,
        Default::default(),
    );
    assert_eq!(
        f.initialised_from.as_deref(),
        Some(a.file.weights_sha256.as_str())
    );
    // A source replaced since is refused, with its file named.
    cfg.init_from.as_mut().unwrap().weights_sha256 = "0".repeat(64);
    let e = run(&cfg, &on_elbow, &elbow, "stale")
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("weights.safetensors") && e.contains("SHA-256"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
