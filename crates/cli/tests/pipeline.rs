//! The training and evaluation commands on a tiny setting: one dataset, one
//! tiny prior and one tiny reconstructor, made once for every test here.

mod common;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use common::{run, run_err, run_json, run_ok, s};

/// The dataset, the prior run and the reconstructor run, made once.
struct Fixture {
    _dir: tempfile::TempDir,
    ds: PathBuf,
    prior: PathBuf,
    recon: PathBuf,
    /// The prior's training summary, and that of the same command run again.
    prior_summary: serde_json::Value,
    prior_rerun: serde_json::Value,
    /// The reconstructor's training summary.
    recon_summary: serde_json::Value,
}

fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let ds = dir.path().join("ds");
        run_ok(&[
            "dataset",
            "build",
            "--procedural",
            "4",
            "--views",
            "2",
            "--resolution",
            "32",
            "--out",
            s(&ds),
        ]);
        let prior = dir.path().join("prior");
        let cfg = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/tiny_prior.toml");
        let train = || {
            run_json(&[
                "train",
                "prior",
                "--data",
                s(&ds),
                "--out",
                s(&prior),
                "--config",
                cfg,
            ])
        };
        let prior_summary = train();
        // Run again: it finds the finished checkpoint (the reconstructor is
        // trained against what this leaves).
        let prior_rerun = train();
        let recon = dir.path().join("recon");
        let rcfg = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/tiny_recon.toml");
        let recon_summary = run_json(&[
            "train",
            "recon",
            "--data",
            s(&ds),
            "--prior",
            s(&prior),
            "--config",
            rcfg,
            "--out",
            s(&recon),
        ]);
        Fixture {
            _dir: dir,
            ds,
            prior,
            recon,
            prior_summary,
            prior_rerun,
            recon_summary,
        }
    })
}

/// One object of the dataset: its mesh (the scans beside it).
fn object_mesh(f: &Fixture) -> PathBuf {
    std::fs::read_dir(f.ds.join("objects"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().unwrap() == "ply")
        .min()
        .unwrap()
}

fn files_exist(dir: &Path, files: &[&str]) {
    for f in files {
        assert!(dir.join(f).exists(), "{}: {f}", dir.display());
    }
}

#[test]
fn train_prior_writes_its_run_and_a_rerun_finds_it_finished() {
    let f = fixture();
    assert_eq!(f.prior_summary["steps"], 12);
    files_exist(
        &f.prior,
        &[
            "model.toml",
            "weights.safetensors",
            "loss.png",
            "config.toml",
            "checkpoint/state.json",
        ],
    );
    // The rerun found the finished run: the same steps, and the same weights
    // (their bytes are the same for the same values).
    assert_eq!(f.prior_rerun["steps"], 12);
    assert_eq!(
        f.prior_rerun["final_train_loss"],
        f.prior_summary["final_train_loss"]
    );
}

#[test]
fn a_run_folder_of_other_settings_is_refused() {
    let f = fixture();
    let other = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/tiny_prior.toml");
    let e = run_err(&[
        "train",
        "prior",
        "--data",
        s(&f.ds),
        "--out",
        s(&f.prior),
        "--config",
        other,
        "--steps",
        "13",
    ]);
    assert!(e.contains("other settings"), "{e}");
}

#[test]
fn prior_roundtrip_encode_and_decode() {
    let f = fixture();
    let d = tempfile::tempdir().unwrap();
    let mesh = object_mesh(f);
    let out = d.path().join("rt.ply");
    let v = run_json(&[
        "prior",
        "roundtrip",
        "--mesh",
        s(&mesh),
        "--model",
        s(&f.prior),
        "--out",
        s(&out),
        "--resolution",
        "32",
    ]);
    assert!(v["faces"].as_u64().unwrap() > 0);
    let z = d.path().join("z.safetensors");
    run_ok(&[
        "prior",
        "encode",
        "--mesh",
        s(&mesh),
        "--model",
        s(&f.prior),
        "--out",
        s(&z),
        "--refine",
        "10",
    ]);
    let dec = d.path().join("dec.ply");
    run_ok(&[
        "prior",
        "decode",
        "--latent",
        s(&z),
        "--model",
        s(&f.prior),
        "--out",
        s(&dec),
        "--resolution",
        "32",
    ]);
    assert!(std::fs::metadata(dec).unwrap().len() > 0);
}

#[test]
fn prior_eval_scores_round_trips_beside_the_oracle_with_a_gallery() {
    let f = fixture();
    let d = tempfile::tempdir().unwrap();
    let pe = d.path().join("prior-eval");
    let v = run_json(&[
        "prior",
        "eval",
        s(&object_mesh(f)),
        "--procedural",
        "1",
        "--model",
        s(&f.prior),
        "--resolution",
        "32",
        "--gallery",
        "2",
        "--out",
        s(&pe),
    ]);
    // The default refinement ran.
    assert_eq!(v["refine"]["steps"], 100);
    let sets = v["sets"].as_array().unwrap();
    assert_eq!(sets.len(), 2);
    assert_eq!(sets[0]["objects"], 1);
    assert!(sets[0]["mean_oracle_cd_l2"].as_f64().unwrap() > 0.0);
    files_exist(&pe, &["roundtrip.csv", "summary.json", "gallery.png"]);
    let csv = std::fs::read_to_string(pe.join("roundtrip.csv")).unwrap();
    assert_eq!(csv.lines().count(), 3, "{csv}");
    let oracle = run_json(&["prior", "oracle", s(&object_mesh(f)), "--resolution", "32"]);
    assert_eq!(oracle["meshes"], 1);
    assert!(oracle["mean_cd_l2"].as_f64().unwrap() > 0.0);
}

#[test]
fn train_recon_then_reconstruct_and_refuse_what_does_not_fit() {
    let f = fixture();
    assert_eq!(f.recon_summary["steps"], 6);
    files_exist(
        &f.recon,
        &[
            "model.toml",
            "weights.safetensors",
            "sensor.json",
            "loss.png",
            "checkpoint/state.json",
        ],
    );
    let d = tempfile::tempdir().unwrap();
    let scans = object_mesh(f).with_extension("safetensors");
    let out = d.path().join("rec.ply");
    let args = |prior: &str, views: &str| {
        run(&[
            "reconstruct",
            "--scans",
            s(&scans),
            "--model",
            s(&f.recon),
            "--prior",
            prior,
            "--views",
            views,
            "--out",
            s(&out),
            "--resolution",
            "32",
            "--json",
        ])
    };
    let o = args(s(&f.prior), "2");
    let err = String::from_utf8_lossy(&o.stderr);
    if o.status.success() {
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        assert_eq!(v["views"], 2);
        assert!(std::fs::metadata(&out).unwrap().len() > 0);
    } else {
        // Six steps may leave every cell empty: that must be said, not panicked.
        assert!(err.contains("no occupied cell"), "{err}");
    }
    let o = args(s(&f.prior), "9");
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--views 9"));
    let other = concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/prior");
    let o = args(other, "2");
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("predicts latents of the prior") && err.contains("latent space"),
        "{err}"
    );
    assert!(!err.contains("panicked"));
    // The hull needs no model.
    let hull = d.path().join("hull.ply");
    run_ok(&[
        "reconstruct",
        "--scans",
        s(&scans),
        "--baseline",
        "hull",
        "--resolution",
        "32",
        "--out",
        s(&hull),
    ]);
    assert!(std::fs::metadata(&hull).unwrap().len() > 0);

    // A run's best weights so far (the checkpoint's, as this run has no val
    // split) export as a model folder, without training: here the finished
    // run's, so the same weights as its own model.
    let rcfg = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/tiny_recon.toml");
    let export = |run: &Path, to: &Path| -> Vec<String> {
        [
            "train",
            "recon",
            "--data",
            s(&f.ds),
            "--prior",
            s(&f.prior),
            "--config",
            rcfg,
            "--out",
            s(run),
            "--export",
            s(to),
        ]
        .iter()
        .map(|x| x.to_string())
        .collect()
    };
    let snap = d.path().join("snap");
    let a = export(&f.recon, &snap);
    let v = run_json(&a.iter().map(String::as_str).collect::<Vec<_>>());
    let best = f.recon_summary["best_step"].as_u64().unwrap_or(6);
    assert_eq!(
        (v["step"].as_u64(), v["of"].as_u64()),
        (Some(best), Some(6))
    );
    let (got, own) = (
        proximity3d_model::recon::Reconstructor::load(&snap).unwrap(),
        proximity3d_model::recon::Reconstructor::load(&f.recon).unwrap(),
    );
    assert_eq!(got.file.weights_sha256, own.file.weights_sha256);
    assert_eq!(got.file.training.steps as u64, best);
    // Both record the run's training time, not the export's.
    let (tg, to) = (got.file.training.seconds, own.file.training.seconds);
    assert!(tg > 0.0 && tg <= to, "{tg} {to}");
    let a = export(&d.path().join("never"), &snap);
    let e = run_err(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(e.contains("no checkpoint to export from"), "{e}");

    // A new run can start from the trained model (for another sensor, in use):
    // its model names the source, and the source must suit the prior.
    let from = |prior: &str, out: &Path| {
        let out = s(out).to_string();
        let data = s(&f.ds).to_string();
        let a = [
            "train",
            "recon",
            "--data",
            &data,
            "--prior",
            prior,
            "--config",
            rcfg,
            "--steps",
            "2",
            "--init-from",
            s(&f.recon),
            "--out",
            &out,
        ];
        a.iter().map(|x| x.to_string()).collect::<Vec<_>>()
    };
    let tuned = d.path().join("tuned");
    let a = from(s(&f.prior), &tuned);
    run_json(&a.iter().map(String::as_str).collect::<Vec<_>>());
    let t = proximity3d_model::recon::Reconstructor::load(&tuned).unwrap();
    assert_eq!(
        t.file.initialised_from.as_deref(),
        Some(own.file.weights_sha256.as_str())
    );
    assert_eq!(t.file.net, own.file.net);
    let a = from(other, &d.path().join("tuned2"));
    let e = run_err(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(
        e.contains("--init-from") && e.contains("another prior"),
        "{e}"
    );
}

#[test]
fn train_recon_can_map_other_fields_into_the_priors_units_first() {
    let f = fixture();
    let d = tempfile::tempdir().unwrap();
    // Fields drawn by the bundled surrogate, with g kept beside them.
    let sur = d.path().join("sur");
    run_ok(&[
        "dataset",
        "build",
        "--procedural",
        "4",
        "--views",
        "2",
        "--resolution",
        "32",
        "--response",
        "surrogate",
        "--out",
        s(&sur),
    ]);
    let rcfg = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/tiny_recon.toml");
    let train = |out: &Path, calibrate_on: Option<&Path>| {
        let mut a = vec![
            "train",
            "recon",
            "--data",
            s(&sur),
            "--prior",
            s(&f.prior),
            "--config",
            rcfg,
            "--steps",
            "2",
            "--out",
            s(out),
        ];
        if let Some(c) = calibrate_on {
            a.extend(["--calibrate-on", s(c)]);
        }
        a.iter().map(|x| x.to_string()).collect::<Vec<_>>()
    };
    let go = |a: Vec<String>| run_json(&a.iter().map(String::as_str).collect::<Vec<_>>());
    let fail = |a: Vec<String>| run_err(&a.iter().map(String::as_str).collect::<Vec<_>>());
    let (cal, raw) = (d.path().join("cal"), d.path().join("raw"));
    go(train(&cal, Some(&sur)));
    go(train(&raw, None));
    let load = |p: &Path| {
        proximity3d_model::recon::Reconstructor::load(p)
            .unwrap()
            .file
    };
    let (c, r) = (load(&cal), load(&raw));
    // The model and the run record the calibration; it changed what was learned.
    let rec = c
        .calibrated_on
        .as_ref()
        .expect("the calibration is recorded");
    assert_eq!(rec.dataset, std::fs::canonicalize(&sur).unwrap());
    assert_eq!(rec.sha256.len(), 64);
    assert!(r.calibrated_on.is_none());
    assert_ne!(
        c.weights_sha256, r.weights_sha256,
        "the map changed no field"
    );
    let config = std::fs::read_to_string(cal.join("config.toml")).unwrap();
    assert!(config.contains(&rec.sha256), "{config}");
    // Going on without it would mix units in one run, and is refused.
    let e = fail(train(&cal, None));
    assert!(e.contains("other settings"), "{e}");
    // The prior's own fields have nothing to map.
    let e = fail(train(&d.path().join("bad"), Some(&f.ds)));
    assert!(e.contains("--calibrate-on") && e.contains("prior"), "{e}");
}

fn eval(f: &Fixture, report: &Path, extra: &[&str]) -> serde_json::Value {
    let mut a = vec![
        "eval",
        "--prior",
        s(&f.prior),
        "--data",
        s(&f.ds),
        "--split",
        "train",
        "--views",
        "1,2",
        "--limit",
        "2",
        "--resolution",
        "32",
        "--hull-resolution",
        "32",
        "--points",
        "512",
        "--emd-points",
        "128",
        "--out",
        s(report),
    ];
    a.extend_from_slice(extra);
    run_json(&a)
}

#[test]
fn eval_writes_the_table_results_and_galleries_and_a_rerun_reuses_them() {
    let f = fixture();
    let d = tempfile::tempdir().unwrap();
    let report = d.path().join("eval");
    let with = ["--model", s(&f.recon), "--baseline", "hull"];
    let first = eval(f, &report, &with);
    assert_eq!(first["objects"], 2);
    // msa, msa+refine and the hull, at two view counts, on two objects.
    assert_eq!(first["computed"], 12, "{first}");
    assert_eq!(first["rows"].as_array().unwrap().len(), 6);
    assert!(first["rows"]
        .as_array()
        .unwrap()
        .iter()
        .any(|r| r["method"] == "msa+refine"));
    files_exist(
        &report,
        &["report.md", "table.md", "results.csv", "summary.json"],
    );
    let csv = std::fs::read_to_string(report.join("results.csv")).unwrap();
    assert_eq!(csv.lines().count(), 13);
    assert!(csv.contains("hull,2,"));
    let md = std::fs::read_to_string(report.join("report.md")).unwrap();
    assert!(
        md.contains("| proximity hull") && md.contains("train split"),
        "{md}"
    );
    // The hull's gallery (the network's may be empty after six steps).
    assert!(md.contains("gallery_hull_v2.png"), "{md}");
    files_exist(&report, &["gallery_hull_v2.png"]);
    let again = eval(f, &report, &with);
    assert_eq!(again["reused"], 12);
    assert_eq!(again["computed"], 0);
    assert_eq!(again["rows"], first["rows"]);
    // --refine 0: the network alone, from the cache.
    let alone = eval(f, &report, &[&with[..], &["--refine", "0"]].concat());
    assert_eq!(
        (alone["reused"].clone(), alone["computed"].clone()),
        (8.into(), 0.into())
    );
}

#[test]
fn eval_of_the_hull_alone_and_of_a_missing_split() {
    let f = fixture();
    let d = tempfile::tempdir().unwrap();
    let v = eval(f, &d.path().join("hull"), &["--baseline", "hull"]);
    assert_eq!(v["computed"], 4, "{v}");
    // Perturbed scans (gain, noise, dead channels, pose error) are other inputs:
    // computed afresh, with other figures.
    let p = eval(
        f,
        &d.path().join("hull"),
        &["--baseline", "hull", "--perturbed"],
    );
    assert_eq!(p["computed"], 4, "{p}");
    assert_ne!(p["rows"], v["rows"]);
    // A refinement config with a misspelt field is refused.
    let bad = d.path().join("refine.toml");
    std::fs::write(&bad, "anchr = 0.1\n").unwrap();
    let e = run_err(&[
        "eval",
        "--model",
        s(&f.recon),
        "--refine-config",
        s(&bad),
        "--data",
        s(&f.ds),
        "--out",
        s(&d.path().join("y")),
    ]);
    assert!(
        e.contains("not a refinement config") && e.contains("anchr"),
        "{e}"
    );
    let e = run_err(&[
        "eval",
        "--baseline",
        "hull",
        "--data",
        s(&f.ds),
        "--split",
        "nope",
        "--out",
        s(&d.path().join("x")),
    ]);
    assert!(e.contains("no 'nope' split"), "{e}");
}

#[test]
fn render_draws_scans_meshes_and_sensors() {
    let f = fixture();
    let d = tempfile::tempdir().unwrap();
    let mesh = object_mesh(f);
    let scans = mesh.with_extension("safetensors");
    let png = |name: &str| d.path().join(name);
    run_ok(&[
        "render",
        "scans",
        s(&scans),
        "--mesh",
        s(&mesh),
        "--out",
        s(&png("scans.png")),
    ]);
    run_ok(&[
        "render",
        "scans",
        s(&scans),
        "--mesh",
        s(&mesh),
        "--view",
        "1",
        "--out",
        s(&png("view.png")),
    ]);
    run_ok(&[
        "render",
        "mesh",
        s(&mesh),
        "--out",
        s(&png("mesh.png")),
        "--width",
        "200",
        "--height",
        "160",
    ]);
    run_ok(&["sensor", "render", "palm", "--out", s(&png("palm.png"))]);
    for name in ["scans.png", "view.png", "mesh.png", "palm.png"] {
        let b = std::fs::read(png(name)).unwrap();
        assert_eq!(&b[1..4], b"PNG", "{name}");
    }
    // The PNG's own header: 200 × 160.
    let b = std::fs::read(png("mesh.png")).unwrap();
    assert_eq!(u32::from_be_bytes(b[16..20].try_into().unwrap()), 200);
    assert_eq!(u32::from_be_bytes(b[20..24].try_into().unwrap()), 160);
    // Bad requests: a view past the scans, a sensor the scans were not made
    // with, a size out of range.
    let e = run_err(&[
        "render",
        "scans",
        s(&scans),
        "--mesh",
        s(&mesh),
        "--view",
        "7",
        "--out",
        s(&png("x.png")),
    ]);
    assert!(e.contains("7"), "{e}");
    let e = run_err(&[
        "render",
        "scans",
        s(&scans),
        "--mesh",
        s(&mesh),
        "--sensor",
        "palm",
        "--out",
        s(&png("x.png")),
    ]);
    assert!(e.contains("palm") && e.contains(s(&scans)), "{e}");
    let e = run_err(&[
        "render",
        "mesh",
        s(&mesh),
        "--out",
        s(&png("x.png")),
        "--width",
        "10",
    ]);
    assert!(e.contains("--width"), "{e}");
}

#[test]
fn grasp_eval_plans_on_every_proxy_executes_on_the_truth_and_reuses_its_results() {
    let f = fixture();
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("grasp");
    let args = [
        "grasp",
        "eval",
        "--model",
        s(&f.recon),
        "--prior",
        s(&f.prior),
        "--data",
        s(&f.ds),
        "--split",
        "train",
        "--views",
        "2",
        "--limit",
        "3",
        "--resolution",
        "32",
        "--refine",
        "0",
        "--candidates",
        "40",
        "--top",
        "3",
        "--gallery",
        "2",
        "--out",
        s(&out),
    ];
    let summary = run_json(&args);
    let rows = &summary["all"];
    // Over the objects the truth has a grasp on, the truth holds every time.
    let truth = &summary["graspable"][4];
    assert_eq!(truth["proxy"], "truth");
    if truth["objects"].as_u64().unwrap() > 0 {
        assert_eq!(truth["success"], 1.0, "{truth}");
    }
    let names: Vec<&str> = rows
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["proxy"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["reconstruction", "hull", "obb", "aabb", "truth"]);
    for r in rows.as_array().unwrap() {
        assert_eq!(r["objects"], 3, "{r}");
        let (lo, hi) = (
            r["ci95"][0].as_f64().unwrap(),
            r["ci95"][1].as_f64().unwrap(),
        );
        let m = r["success"].as_f64().unwrap();
        assert!(lo <= m + 1e-12 && m <= hi + 1e-12, "{r}");
    }
    files_exist(
        &out,
        &["table.md", "summary.json", "grasps.csv", "grasps.png"],
    );
    // Grasps planned on the truth hold on it: the judge is the planner's.
    let csv = std::fs::read_to_string(out.join("grasps.csv")).unwrap();
    let truth: Vec<&str> = csv
        .lines()
        .filter(|l| l.split(',').nth(1) == Some("truth"))
        .collect();
    assert!(!truth.is_empty());
    for l in &truth {
        let outcome = l.split(',').nth(4).unwrap();
        assert!(outcome == "success" || outcome == "no grasp", "{l}");
    }
    // A rerun reuses every object and says the same.
    let t = std::time::Instant::now();
    assert_eq!(run_json(&args), summary);
    println!("rerun in {:.2} s", t.elapsed().as_secs_f64());
    // Without the per-object results, the reconstructions are reused from
    // proxies/ and every grasp is planned again: the same grasps and outcomes.
    std::fs::remove_dir_all(out.join("results")).unwrap();
    let stamps = std::fs::read_dir(out.join("proxies"))
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .path()
                .join("reconstruction.key")
                .exists()
        })
        .count();
    assert!(stamps > 0);
    run_json(&args);
    assert_eq!(
        std::fs::read_to_string(out.join("grasps.csv")).unwrap(),
        csv
    );
    // The reconstruction is kept as reconstructed beside the smoothed proxy.
    for e in std::fs::read_dir(out.join("proxies")).unwrap() {
        let p = e.unwrap().path();
        if p.join("reconstruction.key").exists() {
            assert!(p.join("reconstruction.raw.ply").exists(), "{}", p.display());
        }
    }

    // With the shake test: a grasp holds only if it first succeeded.
    let shaken = d.path().join("shaken");
    let mut with = args.to_vec();
    let n = with.len();
    with[n - 1] = s(&shaken);
    with.push("--shake");
    let summary = run_json(&with);
    for r in summary["all"].as_array().unwrap() {
        let (held, ok) = (r["held"].as_f64().unwrap(), r["success"].as_f64().unwrap());
        assert!((0.0..=ok + 1e-12).contains(&held), "{r}");
    }
    let table = std::fs::read_to_string(shaken.join("table.md")).unwrap();
    assert!(table.contains("held in the shake"), "{table}");
    let csv = std::fs::read_to_string(shaken.join("grasps.csv")).unwrap();
    assert!(csv.lines().next().unwrap().ends_with(",held"));
    for l in csv.lines().skip(1) {
        let cols: Vec<&str> = l.split(',').collect();
        if cols[4] != "success" && cols[2] != "0" {
            assert_eq!(cols[16], "false", "{l}");
        }
    }
    // Bad settings are refused by name.
    let bad = d.path().join("shake.toml");
    std::fs::write(&bad, "grip_force = -1.0\n").unwrap();
    with.pop();
    with.extend(["--shake-config", s(&bad)]);
    let e = run_err(&with);
    assert!(
        e.contains("shake.toml") && e.contains("shake.grip_force"),
        "{e}"
    );
}
