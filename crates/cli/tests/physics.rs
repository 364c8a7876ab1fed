//! `proximity3d physics`: the validation table and capacitance matrices of mesh
//! files, and the errors for meshes that cannot be conductors.

mod common;
use common::{run_err, run_json};
use glam::DVec3;
use proximity3d_geometry::write_mesh;
use proximity3d_physics::shapes::icosphere;

#[test]
fn physics_check_passes_and_reports_every_row() {
    let v = run_json(&["physics", "check"]);
    assert_eq!(v["passed"], true);
    let rows = v["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 9);
    assert!(rows.iter().all(|r| r["passed"] == true));
}

#[test]
fn capacitance_of_sphere_files_grounded_and_floating() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a.ply");
    let b = dir.path().join("b.ply");
    write_mesh(&a, &icosphere(DVec3::ZERO, 0.01, 3)).unwrap();
    write_mesh(&b, &icosphere(DVec3::X * 0.03, 0.01, 3)).unwrap();
    let (a, b) = (a.to_str().unwrap(), b.to_str().unwrap());
    let one = run_json(&["physics", "capacitance", "--mesh", a]);
    let c = one["capacitance"][0][0].as_f64().unwrap();
    // 4π ε₀ · 1 cm = 1.1127 pF; flat panels at level 3 give 0.33 % less.
    assert!((c / 1.1127e-12 - 0.9967).abs() < 0.001, "{c}");
    assert_eq!(one["panels"][0], 1280);
    let two = run_json(&["physics", "capacitance", "--mesh", a, "--mesh", b]);
    let m = &two["capacitance"];
    assert!(m[0][1].as_f64().unwrap() < 0.0);
    assert!((m[0][1].as_f64().unwrap() - m[1][0].as_f64().unwrap()).abs() < 1e-24);
    let f = run_json(&[
        "physics",
        "capacitance",
        "--mesh",
        a,
        "--mesh",
        b,
        "--floating",
        "1",
    ]);
    assert_eq!(f["conductors"], serde_json::json!([0]));
    let cf = f["capacitance"][0][0].as_f64().unwrap();
    assert!(cf > c && cf < m[0][0].as_f64().unwrap());
    // A budget below the mesh's faces decimates it.
    let small = run_json(&["physics", "capacitance", "--mesh", a, "--panels", "320"]);
    assert!(small["panels"][0].as_u64().unwrap() <= 336);
    let cs = small["capacitance"][0][0].as_f64().unwrap();
    assert!((cs / c - 1.0).abs() < 0.02, "{cs} against {c}");
}

#[test]
fn meshes_that_cannot_be_conductors_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a.ply");
    let overlapping = dir.path().join("overlap.ply");
    let open = dir.path().join("open.ply");
    write_mesh(&a, &icosphere(DVec3::ZERO, 0.01, 2)).unwrap();
    write_mesh(&overlapping, &icosphere(DVec3::X * 0.015, 0.01, 2)).unwrap();
    let mut o = icosphere(DVec3::ZERO, 0.01, 2);
    o.faces.pop();
    write_mesh(&open, &o).unwrap();
    let (a, ov, op) = (
        a.to_str().unwrap(),
        overlapping.to_str().unwrap(),
        open.to_str().unwrap(),
    );
    let e = run_err(&["physics", "capacitance", "--mesh", op]);
    assert!(
        e.contains("open.ply") && e.contains("not a closed surface"),
        "{e}"
    );
    // As a sheet it is accepted.
    run_json(&["physics", "capacitance", "--mesh", op, "--sheet", "0"]);
    let e = run_err(&["physics", "capacitance", "--mesh", a, "--mesh", ov]);
    assert!(e.contains("touch or intersect"), "{e}");
    let e = run_err(&["physics", "capacitance", "--mesh", a, "--panels", "5"]);
    assert!(e.contains("panel budget 5"), "{e}");
    let e = run_err(&["physics", "capacitance", "--mesh", a, "--floating", "0"]);
    assert!(e.contains("must not float"), "{e}");
    let e = run_err(&["physics", "capacitance", "--mesh", a, "--floating", "2"]);
    assert!(e.contains("conductor 2 does not exist"), "{e}");
    let e = run_err(&["physics", "capacitance", "--mesh", a, "--eps-r", "0.5"]);
    assert!(e.contains("eps_r"), "{e}");
}

#[test]
fn simulate_with_physics_keeps_the_raw_capacitances() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = dir.path().join("ball.ply");
    write_mesh(&mesh, &icosphere(DVec3::ZERO, 0.04, 3)).unwrap();
    let out = dir.path().join("phys.safetensors");
    let (m, o) = (mesh.to_str().unwrap(), out.to_str().unwrap());
    let v = run_json(&[
        "simulate",
        "--mesh",
        m,
        "--views",
        "3",
        "--response",
        "physics",
        "--out",
        o,
    ]);
    assert_eq!(v["response_model"], "physics");
    let set = proximity3d_sim::ScanSet::read(&out).unwrap();
    assert_eq!(set.response_model, "physics");
    let raw = set.raw.as_ref().expect("physics scans keep C̃ and C0");
    for (f, c) in set.fields.iter().zip(&raw.capacitance) {
        for ((g, c), c0) in f.iter().zip(c).zip(&raw.baseline) {
            assert!((*g as f64 - ((c - c0).abs() / c0).min(1.0)).abs() < 1e-5);
        }
    }
    // A grounded ball lowers every site's capacitance, most where it is nearest.
    assert!(raw
        .capacitance
        .iter()
        .flatten()
        .zip(raw.baseline.iter().cycle())
        .all(|(c, c0)| c < c0));
    assert!(set.metadata["physics_solver"].contains("collocation"));
    // The JSON form keeps them too.
    let json = dir.path().join("phys.json");
    set.write(&json).unwrap();
    let back = proximity3d_sim::ScanSet::read(&json).unwrap();
    assert_eq!(back.raw.as_ref().unwrap().baseline.len(), 100);

    let cfg = dir.path().join("p.toml");
    std::fs::write(&cfg, "object_panels = 500\n[electrodes]\nwidht = 0.002\n").unwrap();
    let c = cfg.to_str().unwrap();
    let e = run_err(&[
        "simulate",
        "--mesh",
        m,
        "--views",
        "1",
        "--response",
        "physics",
        "--physics",
        c,
        "--out",
        o,
    ]);
    assert!(e.contains("p.toml") && e.contains("widht"), "{e}");
    let e = run_err(&[
        "simulate",
        "--mesh",
        m,
        "--views",
        "1",
        "--physics",
        c,
        "--out",
        o,
    ]);
    assert!(e.contains("--physics needs --response physics"), "{e}");
    // Settings with a readout are the bench-sensor stand-in's, never physics'.
    std::fs::write(&cfg, "[readout]\nnoise = 1e-4\n").unwrap();
    let e = run_err(&[
        "simulate",
        "--mesh",
        m,
        "--views",
        "1",
        "--response",
        "physics",
        "--physics",
        c,
        "--out",
        o,
    ]);
    assert!(e.contains("--response bench-stand-in"), "{e}");
    std::fs::write(&cfg, "object = \"floating\"\n").unwrap();
    let e = run_err(&[
        "simulate",
        "--mesh",
        m,
        "--views",
        "1",
        "--response",
        "bench-stand-in",
        "--physics",
        c,
        "--out",
        o,
    ]);
    assert!(e.contains("needs a [readout] section"), "{e}");
}

#[test]
fn sensor_render_draws_the_electrodes_of_every_preset() {
    let dir = tempfile::tempdir().unwrap();
    for s in ["hemisphere", "palm", "elbow"] {
        let out = dir.path().join(format!("{s}.png"));
        common::run_ok(&[
            "sensor",
            "render",
            s,
            "--electrodes",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(std::fs::metadata(&out).unwrap().len() > 1000);
    }
}

#[test]
fn train_surrogate_learns_from_a_physics_dataset_and_refuses_others() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("phys");
    let d = data.to_str().unwrap();
    run_json(&[
        "dataset",
        "build",
        "--procedural",
        "4",
        "--procedural-val",
        "0.5",
        "--views",
        "4",
        "--response",
        "physics",
        "--out",
        d,
    ]);
    let cfg = dir.path().join("s.toml");
    std::fs::write(
        &cfg,
        "[net]\nd_model = 16\nmsa_layers = 1\n[train]\nsteps = 4\nbatch = 4\nval_every = 4\nval_views = 4\nval_sampler_steps = 2\n",
    )
    .unwrap();
    let run = dir.path().join("run");
    let v = run_json(&[
        "train",
        "surrogate",
        "--data",
        d,
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        run.to_str().unwrap(),
    ]);
    assert_eq!(v["steps"], 4);
    let (t, val) = (
        v["train_objects"].as_u64().unwrap(),
        v["val_objects"].as_u64().unwrap(),
    );
    assert!(t >= 1 && val >= 1 && t + val <= 4, "{v}");
    assert!(v["best_val_rmse"].as_f64().unwrap().is_finite());
    let s = proximity3d_model::surrogate::Surrogate::load(&run).unwrap();
    assert_eq!(s.file.trained_on, "physics");
    assert_eq!(s.file.net.d_model, 16);
    assert!(run.join("loss.png").exists());

    // Fine-tuning keeps the base's network and scales, and records it.
    let tuned = dir.path().join("tuned");
    run_json(&[
        "train",
        "surrogate",
        "--data",
        d,
        "--finetune-from",
        run.to_str().unwrap(),
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        tuned.to_str().unwrap(),
    ]);
    let t = proximity3d_model::surrogate::Surrogate::load(&tuned).unwrap();
    assert_eq!(
        t.file.finetuned_from.as_deref(),
        Some(s.file.weights_sha256.as_str())
    );
    assert_eq!(t.file.scales, s.file.scales);

    // Distilled, a one-step student keeps the teacher's scales, predicts v, and
    // says it is drawn in one step.
    let student = dir.path().join("student");
    run_json(&[
        "train",
        "surrogate",
        "--data",
        d,
        "--distill-from",
        run.to_str().unwrap(),
        "--teacher-steps",
        "2",
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        student.to_str().unwrap(),
    ]);
    let st = proximity3d_model::surrogate::Surrogate::load(&student).unwrap();
    assert_eq!(
        st.file.distilled_from.as_deref(),
        Some(s.file.weights_sha256.as_str())
    );
    assert_eq!(st.file.sampler_steps, Some(1));
    assert!(st.file.net.v_prediction && st.file.scales == s.file.scales);
    assert!(student.join("targets.bin").exists());

    // Table 2's rows on the val split: physics against itself is exact, and
    // every row is scored on the same views.
    let v = run_json(&[
        "compare-fields",
        "--reference",
        d,
        "--split",
        "val",
        "--calibrate-on",
        d,
        "--physics",
        d,
        "--surrogate",
        &format!("pre={}", run.display()),
        "--surrogate",
        &format!("student={}", student.display()),
        "--samples",
        "2",
        "--figure",
        dir.path().join("fields.png").to_str().unwrap(),
        "--figure-view",
        "1",
    ]);
    // The reference, physics, the draw and g on the sensor, and the scatter.
    let png = std::fs::read(dir.path().join("fields.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    let rows = v["rows"].as_array().unwrap();
    let names: Vec<&str> = rows.iter().map(|r| r["model"].as_str().unwrap()).collect();
    assert_eq!(
        names,
        [
            "g, calibrated per channel",
            "physics",
            "pre, seed 0",
            "pre, mean of 2",
            "student, seed 0",
            "student, mean of 2"
        ]
    );
    assert_eq!(rows[1]["rmse"], 0.0);
    assert!((rows[1]["pearson"].as_f64().unwrap() - 1.0).abs() < 1e-9);
    for r in rows {
        assert_eq!(r["views"], rows[0]["views"]);
        assert!(r["rmse"].as_f64().unwrap().is_finite(), "{r}");
    }
    let e = run_err(&["compare-fields", "--reference", d, "--split", "val"]);
    assert!(e.contains("nothing to compare"), "{e}");

    // eval reads physics fields through a per-channel map into the prior's units.
    let eval = |name: &str, extra: &[&str]| {
        let out = dir.path().join(name);
        let mut args = vec![
            "eval",
            "--data",
            d,
            "--split",
            "val",
            "--baseline",
            "hull",
            "--views",
            "4",
            "--points",
            "256",
            "--emd-points",
            "64",
            "--gallery",
            "1",
            "--out",
        ];
        args.push(out.to_str().unwrap());
        args.extend_from_slice(extra);
        let v = run_json(&args);
        let summary: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap())
                .unwrap();
        (v["rows"][0].clone(), summary["calibrated"].clone())
    };
    let (raw, no) = eval("eval-raw", &[]);
    let (cal, yes) = eval("eval-cal", &["--calibrate-on", d]);
    assert_eq!((no, yes), (false.into(), true.into()));
    assert_eq!(raw["objects"], cal["objects"]);
    assert_ne!(raw["cd_l2"], cal["cd_l2"], "the map changed no field");

    // A surrogate-field dataset keeps g beside the drawn fields, verifies, and is
    // the same when built again.
    let sur_data = |name: &str| {
        let out = dir.path().join(name);
        run_json(&[
            "dataset",
            "build",
            "--procedural",
            "2",
            "--views",
            "3",
            "--response",
            "surrogate",
            "--surrogate",
            run.to_str().unwrap(),
            "--sampler-steps",
            "2",
            "--out",
            out.to_str().unwrap(),
        ]);
        out
    };
    let (a, b) = (sur_data("sur-a"), sur_data("sur-b"));
    let m = proximity3d_sim::dataset::DatasetManifest::read(&a).unwrap();
    assert_eq!(m.response_model, "surrogate");
    assert_eq!(
        m.learned.as_ref().unwrap().weights_sha256,
        s.file.weights_sha256
    );
    let v = run_json(&["dataset", "verify", a.to_str().unwrap()]);
    assert_eq!(v["ok"], 2, "{v}");
    for o in &m.objects {
        let p = proximity3d_sim::dataset::DatasetManifest::scans_path(&a, &o.id);
        let set = proximity3d_sim::ScanSet::read(&p).unwrap();
        assert_eq!(set.response_model, "surrogate");
        assert!(set.prior_fields.as_ref().unwrap() != &set.fields);
        let q = proximity3d_sim::dataset::DatasetManifest::scans_path(&b, &o.id);
        assert_eq!(std::fs::read(&p).unwrap(), std::fs::read(&q).unwrap());
    }
    let e = run_err(&[
        "dataset",
        "build",
        "--procedural",
        "1",
        "--views",
        "2",
        "--response",
        "surrogate",
        "--surrogate",
        run.to_str().unwrap(),
        "--k",
        "64",
        "--out",
        dir.path().join("sur-c").to_str().unwrap(),
    ]);
    assert!(e.contains("--k and --d-max"), "{e}");

    // It draws fields for simulate, keeping g beside them, and refuses prior
    // fields made with other settings than the ones it was conditioned on.
    let mesh = dir.path().join("ball.ply");
    write_mesh(&mesh, &icosphere(DVec3::ZERO, 0.04, 3)).unwrap();
    let scans = dir.path().join("s.safetensors");
    let (m, o, r) = (
        mesh.to_str().unwrap(),
        scans.to_str().unwrap(),
        run.to_str().unwrap(),
    );
    let v = run_json(&[
        "simulate",
        "--mesh",
        m,
        "--views",
        "3",
        "--response",
        "surrogate",
        "--surrogate",
        r,
        "--sampler-steps",
        "3",
        "--out",
        o,
    ]);
    assert_eq!(v["response_model"], "surrogate");
    let set = proximity3d_sim::ScanSet::read(&scans).unwrap();
    let g = set
        .prior_fields
        .as_ref()
        .expect("the prior's fields are kept");
    assert_eq!(g.len(), 3);
    assert!(set.fields.iter().flatten().all(|x| (0.0..=1.0).contains(x)));
    assert_ne!(&set.fields, g);
    let e = run_err(&[
        "simulate",
        "--mesh",
        m,
        "--views",
        "3",
        "--response",
        "surrogate",
        "--surrogate",
        r,
        "--k",
        "256",
        "--out",
        o,
    ]);
    assert!(e.contains("K = 512") && e.contains("--k"), "{e}");
    let e = run_err(&[
        "simulate",
        "--mesh",
        m,
        "--views",
        "3",
        "--surrogate",
        r,
        "--out",
        o,
    ]);
    assert!(e.contains("--surrogate needs --response surrogate"), "{e}");

    // A dataset of prior fields has nothing to learn from.
    let prior = dir.path().join("prior");
    run_json(&[
        "dataset",
        "build",
        "--procedural",
        "2",
        "--procedural-val",
        "0.5",
        "--views",
        "4",
        "--out",
        prior.to_str().unwrap(),
    ]);
    let e = run_err(&[
        "train",
        "surrogate",
        "--data",
        prior.to_str().unwrap(),
        "--out",
        dir.path().join("bad").to_str().unwrap(),
    ]);
    assert!(
        e.contains("physics or bench-stand-in dataset") && e.contains("prior"),
        "{e}"
    );
    // Nor anything to calibrate with.
    let e = run_err(&[
        "eval",
        "--data",
        d,
        "--baseline",
        "hull",
        "--calibrate-on",
        prior.to_str().unwrap(),
        "--out",
        dir.path().join("bad-eval").to_str().unwrap(),
    ]);
    assert!(e.contains("--calibrate-on") && e.contains("prior"), "{e}");
}

/// One object's capture in the JSON form, as hardware would give it: raw
/// capacitances C̃ = C₀ (1 + ½ g) with a per-channel baseline C₀.
fn capture_json(set: &proximity3d_sim::ScanSet) -> serde_json::Value {
    let n = set.channels;
    let base: Vec<f64> = (0..n).map(|j| 1e-12 * (1.0 + j as f64 / 100.0)).collect();
    let raw: Vec<Vec<f64>> = set
        .fields
        .iter()
        .map(|f| {
            f.iter()
                .zip(&base)
                .map(|(g, c0)| c0 * (1.0 + 0.5 * *g as f64))
                .collect()
        })
        .collect();
    let poses: Vec<serde_json::Value> = set
        .poses
        .iter()
        .map(|p| {
            let r = p.rotation.transpose();
            serde_json::json!({
                "rotation": [r.x_axis.to_array(), r.y_axis.to_array(), r.z_axis.to_array()],
                "translation": p.translation.to_array(),
            })
        })
        .collect();
    serde_json::json!({
        "format": "proximity3d-scans",
        "version": 1,
        "sensor": {"name": set.sensor_name, "hash": set.sensor_hash, "channels": n},
        "response_model": "measured",
        "units": "m",
        "poses": poses,
        "raw": raw,
        "baseline": base,
    })
}

#[test]
fn dataset_import_turns_captures_into_field_pairs_and_names_bad_ones() {
    use proximity3d_sim::dataset::DatasetManifest;
    use proximity3d_sim::ScanSet;
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    let src = p("prior");
    run_json(&[
        "dataset",
        "build",
        "--procedural",
        "3",
        "--procedural-val",
        "0.4",
        "--procedural-test",
        "0",
        "--views",
        "4",
        "--resolution",
        "32",
        "--out",
        src.to_str().unwrap(),
    ]);
    let m = DatasetManifest::read(&src).unwrap();
    let caps = p("caps");
    let mut originals = Vec::new();
    for o in &m.objects {
        let d = caps.join(&o.split);
        std::fs::create_dir_all(&d).unwrap();
        let set = ScanSet::read(&DatasetManifest::scans_path(&src, &o.id)).unwrap();
        let j = capture_json(&set);
        std::fs::write(d.join(format!("{}.json", o.id)), j.to_string()).unwrap();
        std::fs::copy(
            DatasetManifest::mesh_path(&src, &o.id),
            d.join(format!("{}.ply", o.id)),
        )
        .unwrap();
        originals.push((format!("{}__{}", o.split, o.id), set));
    }
    let splits: Vec<String> = m
        .split_counts()
        .iter()
        .map(|(s, _)| format!("{}:{s}", caps.join(s).display()))
        .collect();
    let imp = p("imported");
    let mut args = vec!["dataset", "import", "--out", imp.to_str().unwrap()];
    for s in &splits {
        args.extend(["--captures", s.as_str()]);
    }
    let v = run_json(&args);
    assert_eq!(v["built"], 3, "{v}");

    // The fields are the relative change, ½ g; g is recomputed at the captured poses.
    for (id, set) in &originals {
        let got = ScanSet::read(&DatasetManifest::scans_path(&imp, id)).unwrap();
        assert_eq!(got.response_model, "measured");
        let g = got.prior_fields.as_ref().unwrap();
        for ((f, g2), g0) in got.fields.iter().zip(g).zip(&set.fields) {
            for ((a, b), c) in f.iter().zip(g2).zip(g0) {
                assert!((a - 0.5 * c).abs() < 1e-5, "{id}: {a} vs ½ {c}");
                assert!((b - c).abs() < 2e-3, "{id}: g {b} vs {c}");
            }
        }
        assert!(got.raw.is_some());
    }
    run_json(&["dataset", "verify", imp.to_str().unwrap()]);
    let info = run_json(&["dataset", "info", imp.to_str().unwrap()]);
    assert_eq!(info["imported"]["normalisation"], "relative");
    assert_eq!(info["response_model"], "measured");
    // Run again: nothing to do.
    let v = run_json(&args);
    assert_eq!(v["skipped_existing"], 3, "{v}");

    // A surrogate learns from the pairs.
    let cfg = p("s.toml");
    std::fs::write(
        &cfg,
        "[net]\nd_model = 16\nmsa_layers = 1\n[train]\nsteps = 2\nbatch = 4\nval_every = 2\nval_views = 4\nval_sampler_steps = 2\n",
    )
    .unwrap();
    let v = run_json(&[
        "train",
        "surrogate",
        "--data",
        imp.to_str().unwrap(),
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        p("run").to_str().unwrap(),
    ]);
    assert_eq!(v["steps"], 2);

    // Bad captures are named, and nothing is written.
    let first = &m.objects[0];
    let good = caps.join(&first.split).join(format!("{}.json", first.id));
    let text = std::fs::read_to_string(&good).unwrap();
    let bad_dir = p("bad");
    // A capture's text, with or without its mesh beside it: the error.
    let try_bad = |name: &str, text: &str, mesh: bool| -> String {
        let d = bad_dir.join(name);
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join("obj.json"), text).unwrap();
        if mesh {
            std::fs::copy(
                DatasetManifest::mesh_path(&src, &first.id),
                d.join("obj.ply"),
            )
            .unwrap();
        }
        let out = d.join("out");
        let e = run_err(&[
            "dataset",
            "import",
            "--captures",
            d.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(e.contains("obj.json"), "{name}: {e}");
        assert!(!out.join("dataset.toml").exists(), "{name}");
        e
    };
    let base: serde_json::Value = serde_json::from_str(&text).unwrap();
    let mut j = base.clone();
    j["raw"][2].as_array_mut().unwrap().pop();
    let e = try_bad("channels", &j.to_string(), true);
    assert!(
        e.contains("view 2") && e.contains("99 raw values for 100 channels"),
        "{e}"
    );
    let mut j = base.clone();
    j.as_object_mut().unwrap().remove("baseline");
    let e = try_bad("baseline", &j.to_string(), true);
    assert!(e.contains("'raw' needs 'baseline'"), "{e}");
    let mut j = base.clone();
    j["baseline"][7] = serde_json::json!(0.0);
    let e = try_bad("zero", &j.to_string(), true);
    assert!(e.contains("'baseline' channel 7 is 0"), "{e}");
    let nonfinite = text.replacen("\"raw\":[[", "\"raw\":[[1e999,", 1);
    let e = try_bad("nonfinite", &nonfinite, true);
    assert!(e.contains("every value must be finite"), "{e}");
    let e = try_bad("nomesh", &text, false);
    assert!(
        e.contains("no mesh of the object beside the capture"),
        "{e}"
    );
    let e = run_err(&[
        "dataset",
        "import",
        "--captures",
        caps.join(&first.split).to_str().unwrap(),
        "--sensor",
        "palm",
        "--out",
        p("palm").to_str().unwrap(),
    ]);
    assert!(e.contains("but this needs 'palm'"), "{e}");
}

#[test]
fn simulate_draws_from_the_bundled_surrogates() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = dir.path().join("ball.ply");
    write_mesh(&mesh, &icosphere(DVec3::ZERO, 0.03, 3)).unwrap();
    let models = concat!(env!("CARGO_MANIFEST_DIR"), "/../../models");
    let draw = |name: &str, extra: &[&str]| {
        let out = dir.path().join(format!("{name}.safetensors"));
        let mut args = vec![
            "simulate",
            "--mesh",
            mesh.to_str().unwrap(),
            "--views",
            "4",
            "--response",
            "surrogate",
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        run_json(&args);
        proximity3d_sim::ScanSet::read(&out).unwrap()
    };
    // The default: the one-step student, drawn in its own one step.
    let set = draw("default", &[]);
    let student = proximity3d_model::surrogate::Surrogate::load(
        &std::path::Path::new(models).join("surrogate-distilled"),
    )
    .unwrap();
    assert_eq!(student.file.sampler_steps, Some(1));
    assert_eq!(
        set.metadata["surrogate_weights_sha256"],
        student.file.weights_sha256
    );
    assert!(
        set.metadata["surrogate_sampler"].starts_with("ddim 1 step,"),
        "{:?}",
        set.metadata
    );
    assert!(set.fields.iter().flatten().all(|x| (0.0..=1.0).contains(x)));
    let g = set.prior_fields.as_ref().unwrap();
    // A ball 3 cm across in front of the dome is felt, as g feels it.
    assert!(set.fields.iter().flatten().any(|&x| x > 0.01));
    assert_eq!(g.len(), 4);
    // The pre-trained teacher at two steps, named.
    let teacher = format!("{models}/surrogate");
    let t = draw(
        "teacher",
        &["--surrogate", &teacher, "--sampler-steps", "2"],
    );
    assert!(t.metadata["surrogate_sampler"].starts_with("ddim 2 steps"));
    assert_eq!(t.prior_fields.as_ref(), Some(g));
    // The bundled student is the bundled teacher's.
    let teacher_file =
        proximity3d_model::surrogate::Surrogate::load(std::path::Path::new(&teacher))
            .unwrap()
            .file;
    assert_eq!(
        student.file.distilled_from.as_deref(),
        Some(teacher_file.weights_sha256.as_str())
    );
    // The stand-in pair: the fine-tune of the bundled teacher, and its student,
    // which draws as the stand-in reads: the floating object's fields, well
    // under the grounded object's that the pre-trained student learned.
    let load = |name: &str| {
        proximity3d_model::surrogate::Surrogate::load(&std::path::Path::new(models).join(name))
            .unwrap()
            .file
    };
    let (ft, ft_student) = (
        load("surrogate-standin"),
        load("surrogate-standin-distilled"),
    );
    assert_eq!(ft.trained_on, "bench-stand-in");
    assert_eq!(
        ft.finetuned_from.as_deref(),
        Some(teacher_file.weights_sha256.as_str())
    );
    assert_eq!(
        ft_student.distilled_from.as_deref(),
        Some(ft.weights_sha256.as_str())
    );
    let standin = format!("{models}/surrogate-standin-distilled");
    let st = draw("standin", &["--surrogate", &standin]);
    assert_eq!(st.prior_fields.as_ref(), Some(g));
    let sum = |s: &proximity3d_sim::ScanSet| s.fields.iter().flatten().sum::<f32>();
    let (felt, grounded) = (sum(&st), sum(&set));
    assert!(felt > 0.0 && felt < 0.5 * grounded, "{felt} {grounded}");
    // It is refused for another sensor, and for g made with other settings.
    let out = dir.path().join("refused.safetensors");
    let refused = |extra: &[&str]| {
        let mut args = vec![
            "simulate",
            "--mesh",
            mesh.to_str().unwrap(),
            "--views",
            "1",
            "--response",
            "surrogate",
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        run_err(&args)
    };
    let e = refused(&["--sensor", "palm"]);
    assert!(
        e.contains("--surrogate") && e.contains("trained for sensor hemisphere, not palm"),
        "{e}"
    );
    let e = refused(&["--d-max", "0.05"]);
    assert!(
        e.contains("d_max = 0.03 m") && e.contains("d_max = 0.05 m"),
        "{e}"
    );
    assert!(!out.exists());
}
