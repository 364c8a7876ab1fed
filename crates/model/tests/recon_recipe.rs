//! The `reference` recipe's parts, each against a hand-computed case: the raw
//! feature loss, per-channel input standardisation, the per-sample offset, pose
//! jitter, the two-split views, old config files, and a tiny end-to-end run.

mod common;

use burn::prelude::*;
use proximity3d_geometry::procedural::Family;
use proximity3d_model::recon::batch::{make_batch, pose_input, BatchSpec};
use proximity3d_model::recon::loss::feature_term;
use proximity3d_model::recon::model::ReconModelFile;
use proximity3d_model::recon::trainer::{split_passes, TrainReconConfig};
use proximity3d_model::recon::{
    FeatureScale, FeatureUnits, FieldNoise, InputScale, ReconObject, Reconstructor,
};
use proximity3d_sim::scan_set::ScanSet;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn host<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .unwrap()
}

#[test]
fn the_feature_term_in_standardised_and_raw_units() {
    let device = Device::flex();
    let t3 = |v: Vec<f32>, s: [usize; 3]| Tensor::<3>::from_data(TensorData::new(v, s), &device);
    // Two cells of two channels; only cell 0 is active. σ = (2, 3).
    let pred = t3(vec![1.0, 2.0, 5.0, 5.0], [1, 2, 2]);
    let target = t3(vec![0.0; 4], [1, 2, 2]);
    let std = t3(vec![2.0, 3.0], [1, 1, 2]);
    let mask = Tensor::<2>::from_data(TensorData::new(vec![1.0f32, 0.0], [1, 2]), &device);
    let term = |units| {
        host(feature_term(
            pred.clone(),
            target.clone(),
            mask.clone(),
            std.clone(),
            units,
        ))[0]
    };
    // mean(1², 2²) = 2.5, and (1·2)² + (2·3)² = 40.
    assert!((term(FeatureUnits::Standardised) - 2.5).abs() < 1e-4);
    assert!((term(FeatureUnits::Raw) - 40.0).abs() < 1e-3);
}

/// Objects with hand-made fields (and the first object's target, which these
/// checks do not read).
fn with_fields(base: &ReconObject, fields: Vec<Vec<Vec<f32>>>) -> Vec<ReconObject> {
    fields
        .into_iter()
        .map(|f| ReconObject {
            poses: vec![base.poses[0]; f.len()],
            fields: f,
            ..base.clone()
        })
        .collect()
}

#[test]
fn input_standardisation_is_a_mean_per_channel_and_one_std() {
    let dir = std::env::temp_dir().join(format!("p3d-recipe-scale-{}", std::process::id()));
    let prior = common::tiny_prior(&dir.join("prior"));
    let base = &common::objects(&prior, &[Family::Capsule], 4)[0];
    // Three views of two channels: channel 0 reads 1, 2, 3 and channel 1 reads
    // 0, 0, 6, so μ = (2, 2) and σ² = (1 + 0 + 1 + 4 + 4 + 16) / 6 = 13/3.
    let objs = with_fields(
        base,
        vec![vec![vec![1.0, 0.0], vec![2.0, 0.0]], vec![vec![3.0, 6.0]]],
    );
    let s = InputScale::of(&objs);
    assert_eq!(s.mean, vec![2.0, 2.0]);
    assert!((s.std - (13.0f32 / 3.0).sqrt()).abs() < 1e-5, "{}", s.std);
    let mut f = vec![1.0, 0.0, 3.0, 6.0];
    s.apply(&mut f);
    let want = [-1.0, -2.0, 1.0, 4.0].map(|x: f32| x / s.std);
    for (a, b) in f.iter().zip(want) {
        assert!((a - b).abs() < 1e-6, "{f:?} against {want:?}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_per_sample_offset_and_the_pose_jitter_stay_in_their_bounds() {
    let dir = std::env::temp_dir().join(format!("p3d-recipe-noise-{}", std::process::id()));
    let prior = common::tiny_prior(&dir.join("prior"));
    let objs = common::objects(&prior, &[Family::Capsule, Family::Torus], 8);
    let refs: Vec<&ReconObject> = objs.iter().collect();
    let views = vec![(0..8).collect::<Vec<_>>(); 2];
    let scale = FeatureScale::of(&objs);
    let input_scale = InputScale::of(&objs);
    let mut spec = BatchSpec {
        grid: &prior.file.grid,
        position_scale: 0.05,
        queries: 16,
        feature_scale: &scale,
        evidence: None,
        input_scale: None,
    };
    let clean = make_batch(&refs, &views, &spec, None);
    let quiet = FieldNoise {
        gain: 0.0,
        offset: 0.0,
        noise: 0.0,
        drop: 0.0,
        ..FieldNoise::default()
    };
    // The offset alone: one value per sample, shared by all its views (fields
    // that stay above zero show it exactly).
    let offset = FieldNoise {
        offset: 0.05,
        offset_per_sample: true,
        ..quiet
    };
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let noisy = make_batch(&refs, &views, &spec, Some((&offset, &mut rng)));
    let per_sample = clean.views * clean.channels;
    let mut shifts = Vec::new();
    for i in 0..2 {
        let d: Vec<f32> = (i * per_sample..(i + 1) * per_sample)
            .filter(|&k| noisy.fields[k] > 0.0)
            .map(|k| noisy.fields[k] - clean.fields[k])
            .collect();
        assert!(!d.is_empty());
        let (lo, hi) = d
            .iter()
            .fold((f32::MAX, f32::MIN), |(a, b), &x| (a.min(x), b.max(x)));
        assert!(hi - lo < 1e-6, "sample {i}: offsets from {lo} to {hi}");
        shifts.push(lo);
    }
    assert_ne!(shifts[0], shifts[1], "each sample draws its own offset");
    assert_eq!(noisy.xi, clean.xi, "no pose jitter was asked for");

    // Pose jitter alone: the fields are the true pose's, the poses move by at
    // most 1° and 1 mm per axis, and they do move.
    let jitter = FieldNoise {
        pose_rotation: 1f64.to_radians(),
        pose_translation: 0.001,
        ..quiet
    };
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let moved = make_batch(&refs, &views, &spec, Some((&jitter, &mut rng)));
    assert_eq!(moved.fields, clean.fields);
    let mut largest = [0f64; 2];
    for (a, b) in moved.xi.chunks(9).zip(clean.xi.chunks(9)) {
        for k in 0..3 {
            let d = ((a[k] - b[k]) as f64 * 0.05).abs();
            assert!(d <= 0.001 + 1e-6, "moved {d} m");
            largest[0] = largest[0].max(d);
        }
        // ρ holds two unit vectors of R; each turns by at most the angle.
        for c in [3, 6] {
            let dot: f64 = (0..3).map(|k| (a[c + k] * b[c + k]) as f64).sum();
            let angle = dot.clamp(-1.0, 1.0).acos();
            assert!(angle <= 1f64.to_radians() + 1e-3, "turned {angle} rad");
            largest[1] = largest[1].max(angle);
        }
    }
    assert!(largest[0] > 1e-4 && largest[1] > 1e-3, "{largest:?}");
    assert_eq!(
        pose_input(&objs[0].poses[0], 0.05).to_vec(),
        clean.xi[..9].to_vec()
    );

    // With standardised inputs the batch holds (C − μ) / σ.
    spec.input_scale = Some(&input_scale);
    let standard = make_batch(&refs, &views, &spec, None);
    for (k, (&s, &c)) in standard.fields.iter().zip(&clean.fields).enumerate() {
        let want = (c - input_scale.mean[k % clean.channels]) / input_scale.std;
        assert!((s - want).abs() < 1e-5);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn two_split_views_partition_every_sample_at_one_cut() {
    let views: Vec<Vec<usize>> = (0..3).map(|i| (0..128).map(|k| k + i).collect()).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut cuts = std::collections::BTreeSet::new();
    for _ in 0..200 {
        let passes = split_passes(views.clone(), Some([32, 96]), &mut rng);
        assert_eq!(passes.len(), 2);
        let s = passes[0][0].len();
        assert!((32..=96).contains(&s), "cut at {s}");
        for (i, v) in views.iter().enumerate() {
            assert_eq!(passes[0][i].len(), s, "one cut for the whole batch");
            assert_eq!([passes[0][i].clone(), passes[1][i].clone()].concat(), *v);
        }
        cuts.insert(s);
    }
    assert!(cuts.len() > 20, "the cut varies: {cuts:?}");
    // Without a split, or with too few views to cut, one pass holds them all.
    assert_eq!(split_passes(views.clone(), None, &mut rng), vec![views]);
    let one = vec![vec![4usize]];
    assert_eq!(
        split_passes(one.clone(), Some([32, 96]), &mut rng),
        vec![one]
    );
    // A range beyond V is kept inside 1..V.
    let few = vec![(0..10).collect::<Vec<usize>>()];
    let p = split_passes(few, Some([32, 96]), &mut rng);
    assert_eq!((p[0][0].len(), p[1][0].len()), (9, 1));
}

#[test]
fn trained_views_are_the_view_counts_one_pass_saw() {
    // Against the passes themselves: every V of the range, many cuts each.
    let seen = |t: &proximity3d_model::recon::trainer::ReconSettings| {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let (mut lo, mut hi) = (usize::MAX, 0);
        for v in t.views_min..=t.views_max {
            let views = vec![(0..v).collect::<Vec<usize>>()];
            for _ in 0..2000 {
                for p in split_passes(views.clone(), t.split_views, &mut rng) {
                    lo = lo.min(p[0].len());
                    hi = hi.max(p[0].len());
                }
            }
        }
        [lo, hi]
    };
    let reference = TrainReconConfig::preset("reference").unwrap().train;
    assert_eq!(reference.pass_views(), [32, 96]);
    let cpu = TrainReconConfig::preset("cpu").unwrap().train;
    assert_eq!(cpu.pass_views(), [16, 96]);
    let mut few = reference;
    (few.views_min, few.views_max) = (10, 40);
    for t in [reference, cpu, few] {
        assert_eq!(t.pass_views(), seen(&t), "{:?}", t.split_views);
    }
}

#[test]
fn presets_round_trip_and_older_configs_load_with_todays_behaviour() {
    let reference = TrainReconConfig::preset("reference").unwrap();
    assert!(reference.net.cell_self_attention && !reference.net.evidence);
    assert_eq!(reference.train.weights.feature_units, FeatureUnits::Raw);
    assert_eq!(reference.train.split_views, Some([32, 96]));
    let text = toml::to_string(&reference).unwrap();
    assert_eq!(
        TrainReconConfig::from_toml_over(&TrainReconConfig::cpu(), &text).unwrap(),
        reference
    );
    assert!(TrainReconConfig::preset("cpux").is_none());
    // A config.toml written before the recipe's fields existed.
    let cpu = TrainReconConfig::cpu();
    let old: String = toml::to_string(&cpu)
        .unwrap()
        .lines()
        .filter(|l| {
            ![
                "cell_self_attention",
                "shape_projection",
                "fusion_post_norm",
                "standardise_inputs",
                "lr_floor",
                "feature_units",
                "offset_per_sample",
                "pose_rotation",
                "pose_translation",
            ]
            .iter()
            .any(|k| l.starts_with(k))
        })
        .collect::<Vec<_>>()
        .join("\n");
    assert!(!old.contains("lr_floor"));
    let loaded: TrainReconConfig = toml::from_str(&old).unwrap();
    assert_eq!(loaded, cpu);
    assert_eq!(loaded.train.lr_floor, 0.05);
    // The bundled model, written before them, loads with them off.
    let bundled = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../models/recon-hemisphere-gnomonic"
    );
    let m = Reconstructor::load(std::path::Path::new(bundled)).unwrap();
    assert!(!m.file.net.cell_self_attention && !m.file.net.standardise_inputs);
    assert_eq!(m.file.input_scale, None);
}

#[test]
fn a_tiny_run_with_the_reference_switches_learns_and_reloads_exactly() {
    let dir = std::env::temp_dir().join(format!("p3d-recipe-train-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let prior = common::tiny_prior(&dir.join("prior"));
    let objs = common::objects(&prior, &[Family::Capsule, Family::Torus], 24);
    let sensor = common::sensor();
    let reference = TrainReconConfig::reference();
    let mut cfg = common::tiny_config(300);
    cfg.net = cfg
        .net
        .with_evidence(false)
        .with_cell_self_attention(true)
        .with_shape_projection(true)
        .with_fusion_post_norm(true)
        .with_fourier(10)
        .with_standardise_inputs(true);
    cfg.train.views_min = 16;
    cfg.train.views_max = 16;
    cfg.train.split_views = Some([4, 12]);
    cfg.train.weights = reference.train.weights;
    cfg.train.noise = FieldNoise {
        offset_per_sample: true,
        pose_rotation: 1f64.to_radians(),
        pose_translation: 0.001,
        ..cfg.train.noise
    };
    let (cpu, hist) =
        common::train_and_check_drop(&cfg, &prior, &objs, &dir, 3.0, "reference switches");
    assert!(hist.train.iter().all(|s| s.views == 16));

    // The input standardisation is recorded, applied on reload, and required.
    let file = ReconModelFile::new(
        &cfg,
        &sensor,
        &prior,
        FeatureScale::of(&objs),
        Some(InputScale::of(&objs)),
        Default::default(),
    );
    Reconstructor::save(&cpu, file, &sensor, &dir.join("model")).unwrap();
    let a = Reconstructor::load(&dir.join("model")).unwrap();
    let b = Reconstructor::load(&dir.join("model")).unwrap();
    assert_eq!(a.file.input_scale, Some(InputScale::of(&objs)));
    let scans = ScanSet::from_views(
        &sensor,
        "prior",
        objs[1].poses.clone(),
        objs[1].fields.clone(),
        Default::default(),
    );
    let views: Vec<usize> = (0..16).collect();
    let (pa, pb) = (a.predict(&scans, &views), b.predict(&scans, &views));
    assert_eq!(pa.latent, pb.latent);
    let iou = common::cell_iou(&objs[1].target.cells, &pa.latent.cells);
    assert!(iou > 0.5, "cell IoU {iou}");
    let mt = dir.join("model/model.toml");
    let text = std::fs::read_to_string(&mt).unwrap();
    let cut = text
        .find("[input_scale]")
        .expect("model.toml records input_scale");
    let rest = &text[cut + 1..];
    let end = rest.find("\n[").map_or(text.len(), |e| cut + 1 + e + 1);
    std::fs::write(&mt, format!("{}{}", &text[..cut], &text[end..])).unwrap();
    let e = Reconstructor::load(&dir.join("model"))
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("input_scale") && e.contains("model.toml"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_config_file_may_set_the_split_over_a_preset_without_one() {
    let c = TrainReconConfig::from_toml_over(
        &TrainReconConfig::cpu(),
        "[train]\nsplit_views = [8, 24]\nlr_floor = 0.2\nema = 0.99\n",
    )
    .unwrap();
    assert_eq!(c.train.split_views, Some([8, 24]));
    assert_eq!(c.train.ema, 0.99);
    assert_eq!(TrainReconConfig::cpu().train.ema, 0.0);
    assert_eq!(c.train.lr_floor, 0.2);
    let e = TrainReconConfig::from_toml_over(&TrainReconConfig::cpu(), "[train]\nsplit = 3\n")
        .unwrap_err();
    assert!(e.contains("train.split"), "{e}");
}
