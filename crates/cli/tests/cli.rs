//! The binary as users and scripts call it (the README's command line, docs/formats.md).

mod common;

use std::path::Path;

use common::{bin, run_err, run_json, run_ok, shapes};

#[test]
fn metrics_json_has_the_contract_keys() {
    let d = tempfile::tempdir().unwrap();
    let (a, b) = shapes(d.path());
    let out = run_ok(&[
        "metrics",
        "--pred",
        &a,
        "--gt",
        &b,
        "--points",
        "1024",
        "--emd-points",
        "512",
        "--json",
    ]);
    let v: serde_json::Value = serde_json::from_str(&out).expect("stdout is one JSON object");
    for k in [
        "cd_l2",
        "cd_l1",
        "emd",
        "surface_error",
        "fscore",
        "hausdorff",
        "area_error",
    ] {
        assert!(v[k].as_f64().is_some(), "missing {k} in {out}");
    }
    assert_eq!(v["points"], 1024);
    // The same mesh on both sides: no surface error.
    let out = run_ok(&[
        "metrics",
        "--pred",
        &a,
        "--gt",
        &a,
        "--points",
        "512",
        "--emd-points",
        "256",
        "--json",
        "--floor",
    ]);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert!(v["surface_error"].as_f64().unwrap() < 1e-9);
    assert!(v["floor"]["emd"].as_f64().unwrap() > 0.0);
}

#[test]
fn mesh_info_and_convert() {
    let d = tempfile::tempdir().unwrap();
    let (a, _) = shapes(d.path());
    let glb = d.path().join("x.glb");
    let obj = d.path().join("x.obj");
    run_ok(&["mesh", "convert", &a, glb.to_str().unwrap()]);
    run_ok(&[
        "mesh",
        "convert",
        &a,
        obj.to_str().unwrap(),
        "--normalize",
        "0.2",
    ]);
    let v: serde_json::Value =
        serde_json::from_str(&run_ok(&["mesh", "info", obj.to_str().unwrap(), "--json"])).unwrap();
    assert_eq!(v["watertight"], true);
    assert_eq!(v["components"], 1);
    assert!(v["signed_volume"].as_f64().unwrap() > 0.0);
    let ext = v["bbox_max"][0].as_f64().unwrap() - v["bbox_min"][0].as_f64().unwrap();
    assert!(ext <= 0.2 + 1e-6);
}

#[test]
fn bad_input_gets_a_clear_error_and_no_panic() {
    let d = tempfile::tempdir().unwrap();
    let bad = d.path().join("bad.obj");
    std::fs::write(&bad, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n").unwrap();
    let out = bin()
        .args(["mesh", "info", bad.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad.obj") && err.contains("line 4"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(out.stdout.is_empty());
    let out = bin()
        .args([
            "metrics",
            "--pred",
            "nope.ply",
            "--gt",
            bad.to_str().unwrap(),
            "--json",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("nope.ply"));
    // An extraction resolution out of range is refused before anything loads.
    for cmd in [
        &["demo"][..],
        &["prior", "roundtrip", "--mesh", "m.obj", "--out", "o.ply"],
    ] {
        let out = bin()
            .args(cmd)
            .args(["--resolution", "4"])
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{cmd:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains("--resolution") && err.contains("16..=512"),
            "{err}"
        );
    }
}

#[test]
fn help_explains_every_command() {
    for args in [
        vec!["--help"],
        vec!["metrics", "--help"],
        vec!["mesh", "convert", "--help"],
        vec!["shapes", "generate", "--help"],
    ] {
        let out = run_ok(&args);
        assert!(out.contains("Usage"), "{args:?}");
    }
    let v: serde_json::Value =
        serde_json::from_str(&run_ok(&["shapes", "list", "--json"])).unwrap();
    assert_eq!(v["families"].as_array().unwrap().len(), 15);
}

#[test]
fn simulate_writes_scans_mesh_and_picture() {
    let d = tempfile::tempdir().unwrap();
    let (a, _) = shapes(d.path());
    let out = d.path().join("s.safetensors");
    let gt = d.path().join("gt.ply");
    let png = d.path().join("s.png");
    let j = run_ok(&[
        "simulate",
        "--mesh",
        &a,
        "--views",
        "6",
        "--seed",
        "2",
        "--out",
        out.to_str().unwrap(),
        "--save-mesh",
        gt.to_str().unwrap(),
        "--png",
        png.to_str().unwrap(),
        "--json",
    ]);
    let v: serde_json::Value = serde_json::from_str(&j).unwrap();
    assert_eq!(v["views"], 6);
    assert_eq!(v["channels"], 100);
    assert!(v["max_response"].as_f64().unwrap() >= 0.05);
    assert!(std::fs::read(&png).unwrap().starts_with(b"\x89PNG"));
    // The same poses, given as a file, give the same fields; the saved mesh is
    // in the poses' frame, so --no-normalize on it agrees too.
    let scans = proximity3d_sim::ScanSet::read(&out).unwrap();
    let poses: Vec<_> = scans.poses.iter().map(|p| p.to_json()).collect();
    let pj = d.path().join("poses.json");
    std::fs::write(&pj, serde_json::to_string(&poses).unwrap()).unwrap();
    let out2 = d.path().join("s2.json");
    run_ok(&[
        "simulate",
        "--mesh",
        gt.to_str().unwrap(),
        "--no-normalize",
        "--poses",
        pj.to_str().unwrap(),
        "--out",
        out2.to_str().unwrap(),
    ]);
    let again = proximity3d_sim::ScanSet::read(&out2).unwrap();
    for (x, y) in scans.fields.iter().zip(&again.fields) {
        for (p, q) in x.iter().zip(y) {
            assert!((p - q).abs() < 1e-3, "{p} vs {q}");
        }
    }
    // Deterministic: the same seed gives the same file.
    let out3 = d.path().join("s3.safetensors");
    run_ok(&[
        "simulate",
        "--mesh",
        &a,
        "--views",
        "6",
        "--seed",
        "2",
        "--out",
        out3.to_str().unwrap(),
    ]);
    assert!(
        std::fs::read(&out).unwrap() == std::fs::read(&out3).unwrap(),
        "same seed, same bytes"
    );
}

#[test]
fn sensor_commands() {
    let d = tempfile::tempdir().unwrap();
    let v: serde_json::Value =
        serde_json::from_str(&run_ok(&["sensor", "info", "palm", "--json"])).unwrap();
    assert_eq!(v["channels"], 100);
    assert_eq!(v["surface_watertight"], true);
    let f = d.path().join("elbow.toml");
    run_ok(&["sensor", "export", "elbow", "--out", f.to_str().unwrap()]);
    let v2: serde_json::Value =
        serde_json::from_str(&run_ok(&["sensor", "info", f.to_str().unwrap(), "--json"])).unwrap();
    let v3: serde_json::Value =
        serde_json::from_str(&run_ok(&["sensor", "info", "elbow", "--json"])).unwrap();
    assert_eq!(v2["hash"], v3["hash"]);
    let png = d.path().join("s.png");
    run_ok(&[
        "sensor",
        "render",
        f.to_str().unwrap(),
        "--out",
        png.to_str().unwrap(),
    ]);
    assert!(std::fs::read(&png).unwrap().starts_with(b"\x89PNG"));
    let bad = d.path().join("bad.json");
    std::fs::write(&bad, r#"{"name": "b", "sites": [[0,0,0],[0,0,0]], "normals": [[0,0,1],[0,0,1]], "warp": [[1,0,0],[1,0,0]]}"#).unwrap();
    let out = bin()
        .args(["sensor", "info", bad.to_str().unwrap()])
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && e.contains("sites[1]") && e.contains("duplicates"),
        "{e}"
    );
}

fn dir_bytes(d: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    for sub in [d.to_path_buf(), d.join("objects")] {
        let Ok(rd) = std::fs::read_dir(&sub) else {
            continue;
        };
        for e in rd {
            let p = e.unwrap().path();
            if p.is_file() {
                out.push((
                    p.strip_prefix(d).unwrap().display().to_string(),
                    std::fs::read(&p).unwrap(),
                ));
            }
        }
    }
    out.sort();
    out
}

const DS: &[&str] = &[
    "dataset",
    "build",
    "--procedural",
    "6",
    "--views",
    "8",
    "--resolution",
    "32",
    "--seed",
    "4",
];

#[test]
fn dataset_build_resumes_after_kill_and_shards_agree() {
    let d = tempfile::tempdir().unwrap();
    let full = d.path().join("full");
    run_ok(&[DS, &["--out", full.to_str().unwrap()]].concat());
    let want = dir_bytes(&full);
    assert_eq!(
        want.len(),
        2 + 3 * 6,
        "dataset.toml, sensor.json and three files per object (scans, mesh, content record)"
    );
    // Killed with SIGKILL part-way, then run again: the same bytes.
    let resumed = d.path().join("resumed");
    let mut child = bin()
        .args([DS, &["--out", resumed.to_str().unwrap()]].concat())
        .spawn()
        .unwrap();
    let t = std::time::Instant::now();
    while std::fs::read_dir(resumed.join("objects"))
        .map(|r| r.count())
        .unwrap_or(0)
        < 3
        && t.elapsed().as_secs() < 60
    {
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    run_ok(&[DS, &["--out", resumed.to_str().unwrap()]].concat());
    assert!(
        dir_bytes(&resumed) == want,
        "a resumed build gives the same files"
    );
    // Two shards into one folder make the same dataset.
    let sharded = d.path().join("sharded");
    run_ok(&[DS, &["--out", sharded.to_str().unwrap(), "--shard", "1/2"]].concat());
    run_ok(&[DS, &["--out", sharded.to_str().unwrap(), "--shard", "0/2"]].concat());
    assert!(dir_bytes(&sharded) == want, "shards give the same files");
    // Info and verify.
    let v: serde_json::Value = serde_json::from_str(&run_ok(&[
        "dataset",
        "info",
        full.to_str().unwrap(),
        "--json",
    ]))
    .unwrap();
    assert_eq!(v["objects"], 6);
    assert_eq!(v["built"], 6);
    run_ok(&["dataset", "verify", full.to_str().unwrap()]);
    // A subset by id globs verifies, with the rest left out.
    let sub = d.path().join("sub");
    let v = run_json(&[
        "dataset",
        "subset",
        "--data",
        full.to_str().unwrap(),
        "--out",
        sub.to_str().unwrap(),
        "--drop",
        "proc_0000[0-1]_*",
    ]);
    assert_eq!(
        (&v["objects"], &v["left_out"]),
        (&4.into(), &2.into()),
        "{v}"
    );
    let n = |s: &serde_json::Value| s["objects"].as_u64().unwrap();
    let splits = v["splits"].as_array().unwrap();
    assert_eq!(splits.iter().map(n).sum::<u64>(), 4, "{v}");
    run_ok(&["dataset", "verify", sub.to_str().unwrap()]);
    let e = run_err(&[
        "dataset",
        "subset",
        "--data",
        full.to_str().unwrap(),
        "--out",
        d.path().join("none").to_str().unwrap(),
        "--keep",
        "nothing_*",
    ]);
    assert!(e.contains("keeps none of its 6 objects"), "{e}");
    // Other settings in the same folder are refused.
    let out = bin()
        .args([
            "dataset",
            "build",
            "--procedural",
            "6",
            "--views",
            "9",
            "--resolution",
            "32",
            "--seed",
            "4",
            "--out",
            full.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(
        !out.status.success() && String::from_utf8_lossy(&out.stderr).contains("other settings")
    );
    // A damaged object is named by verify.
    let obj = std::fs::read_dir(full.join("objects"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().unwrap() == "safetensors")
        .unwrap();
    let bytes = std::fs::read(&obj).unwrap();
    std::fs::write(&obj, &bytes[..bytes.len() / 2]).unwrap();
    let out = bin()
        .args(["dataset", "verify", full.to_str().unwrap(), "--json"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let stem = obj.file_stem().unwrap().to_str().unwrap();
    assert_eq!(v["problems"][0]["id"], stem);
}

#[test]
fn demo_runs_end_to_end_in_a_small_setting() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("demo");
    let v: serde_json::Value = serde_json::from_str(&run_ok(&[
        "demo",
        "--views",
        "8",
        "--resolution",
        "32",
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]))
    .unwrap();
    assert_eq!(v["views"], 8);
    assert!(v["hull"]["cd_l2"].as_f64().unwrap() > 0.0);
    // The bundled reconstructor (models/recon-hemisphere) reconstructs.
    assert!(v["reconstruction"]["cd_l2"].as_f64().unwrap() > 0.0, "{v}");
    assert!(
        v["model"].as_str().unwrap().ends_with("recon-hemisphere"),
        "{v}"
    );
    for f in [
        "reconstruction.ply",
        "reconstruction.glb",
        "scans.safetensors",
        "object.ply",
        "hull.ply",
        "object.png",
        "views.png",
        "fields.png",
        "compare.png",
        "metrics.json",
        "network.ply",
    ] {
        assert!(out.join(f).exists(), "{f}");
    }
    // The default refines the network's latent, and says what it did.
    assert!(v["network"]["cd_l2"].as_f64().unwrap() > 0.0, "{v}");
    assert_eq!(
        v["refine"]["steps"],
        proximity3d_model::recon::RefineConfig::default().steps,
        "{v}"
    );
    // reconstruct refines as many steps as asked, and --refine 0 not at all.
    let scans = out.join("scans.safetensors");
    let rec = |steps: &str| {
        run_json(&[
            "reconstruct",
            "--scans",
            scans.to_str().unwrap(),
            "--refine",
            steps,
            "--resolution",
            "32",
            "--out",
            d.path().join("r.ply").to_str().unwrap(),
        ])
    };
    let r = rec("3");
    assert_eq!(r["refine"]["steps"], 3, "{r}");
    assert_eq!(r["model"], v["model"], "{r}");
    let m = &r["refine"]["misfit"];
    assert!(m[1].as_f64().unwrap() <= m[0].as_f64().unwrap(), "{r}");
    assert!(rec("0").get("refine").is_none());
}

#[test]
fn demo_and_reconstruct_find_the_palms_bundled_reconstructor() {
    finds_its_bundled_reconstructor("palm");
}

#[test]
fn demo_and_reconstruct_find_the_elbows_bundled_reconstructor() {
    finds_its_bundled_reconstructor("elbow");
}

/// `demo --sensor SENSOR` reconstructs with `models/recon-SENSOR`, and
/// `reconstruct` finds the same model from the scans' sensor.
fn finds_its_bundled_reconstructor(sensor: &str) {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("demo");
    let v = run_json(&[
        "demo",
        "--sensor",
        sensor,
        "--views",
        "8",
        "--resolution",
        "32",
        "--refine",
        "0",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(v["sensor"], sensor);
    let model = format!("recon-{sensor}");
    assert!(v["model"].as_str().unwrap().ends_with(&model), "{v}");
    assert!(v["reconstruction"]["cd_l2"].as_f64().unwrap() > 0.0, "{v}");
    // reconstruct finds it from the scans' sensor.
    let r = run_json(&[
        "reconstruct",
        "--scans",
        out.join("scans.safetensors").to_str().unwrap(),
        "--refine",
        "0",
        "--resolution",
        "32",
        "--out",
        d.path().join("r.ply").to_str().unwrap(),
    ]);
    assert!(r["model"].as_str().unwrap().ends_with(&model), "{r}");
    assert!(r["faces"].as_u64().unwrap() > 0, "{r}");
}

#[test]
fn reference_sensor_files_import_export_and_work_as_sensors() {
    let d = tempfile::tempdir().unwrap();
    let p = |n: &str| d.path().join(n).to_str().unwrap().to_string();
    run_ok(&[
        "sensor",
        "export",
        "palm",
        "--reference",
        "--out",
        &p("ref.json"),
    ]);
    let text = std::fs::read_to_string(p("ref.json")).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(v["schema_version"], 1);
    assert_eq!(v["neighbors"].as_array().unwrap().len(), 100);
    let j: serde_json::Value = serde_json::from_str(&run_ok(&[
        "sensor",
        "import",
        &p("ref.json"),
        "--out",
        &p("ours.toml"),
        "--json",
    ]))
    .unwrap();
    assert_eq!(j["channels"], 100);
    assert_eq!(j["response_order_is_site_order"], true);
    run_ok(&["sensor", "info", &p("ours.toml")]);
    // The reference file itself works wherever a sensor is taken.
    let (a, _) = shapes(d.path());
    run_ok(&[
        "simulate",
        "--mesh",
        &a,
        "--sensor",
        &p("ref.json"),
        "--views",
        "2",
        "--out",
        &p("s.safetensors"),
    ]);
    let out = bin()
        .args([
            "sensor",
            "export",
            "palm",
            "--reference",
            "--out",
            &p("ref.toml"),
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
}

#[test]
fn hardware_readouts_import_in_the_references_units_and_proximity_tools_refuse_them() {
    let d = tempfile::tempdir().unwrap();
    let p = |n: &str| d.path().join(n).to_str().unwrap().to_string();
    run_ok(&[
        "sensor",
        "export",
        "palm",
        "--reference",
        "--out",
        &p("Palm.json"),
    ]);
    let indices: Vec<String> = (0..100).map(|k| k.to_string()).collect();
    std::fs::write(
        p("Palm.toml"),
        format!(
            "manifold = \"Palm.json\"\nraw_response_shape = [10, 10]\nactive_response_indices = [{}]\nresponse_multiplier = -0.04\nresponse_bias = -0.13\nresponse_mean = -0.2\nresponse_std = 0.007\n",
            indices.join(", ")
        ),
    )
    .unwrap();
    let pose = serde_json::json!({"rotation": [[1,0,0],[0,1,0],[0,0,1]], "translation": [0,0,0.1]});
    let readout: Vec<Vec<f64>> = (0..2)
        .map(|i| {
            (0..100)
                .map(|k| 2.0 + 0.01 * (k * (i + 1)) as f64)
                .collect()
        })
        .collect();
    let raw = serde_json::json!({
        "format": "proximity3d-scans", "version": 1, "response_model": "measured",
        "units": "m", "poses": [pose.clone(), pose], "readout": readout,
    });
    std::fs::write(p("raw.json"), raw.to_string()).unwrap();
    let j = run_json(&[
        "scans",
        "import",
        &p("raw.json"),
        "--sensor",
        &p("Palm.toml"),
        "--out",
        &p("s.safetensors"),
    ]);
    let units = j["field_units"].as_str().unwrap().to_string();
    assert!(units.starts_with("standardised:"), "{j}");
    assert_eq!(j["views"], 2);
    // (raw · −0.04 − 0.13 + 0.2) / 0.007: largest for the smallest readout
    // (2.0, view 0 channel 0), smallest for the largest (3.98, view 1 channel 99).
    let close = |a: &serde_json::Value, b: f64| (a.as_f64().unwrap() - b).abs() < 1e-3;
    assert!(close(&j["field_max"], (2.0 * -0.04 + 0.07) / 0.007), "{j}");
    assert!(close(&j["field_min"], (3.98 * -0.04 + 0.07) / 0.007), "{j}");
    let info = run_json(&["scans", "info", &p("s.safetensors")]);
    assert_eq!(info["field_units"], units.as_str());
    assert_eq!(info["field_min"], j["field_min"]);
    // The hull carves by proximity fields, and says so.
    let e = run_err(&[
        "reconstruct",
        "--scans",
        &p("s.safetensors"),
        "--baseline",
        "hull",
        "--sensor",
        &p("Palm.toml"),
        "--out",
        &p("h.ply"),
    ]);
    assert!(e.contains("standardised") && e.contains("carves"), "{e}");
    // Without the config the readout is refused with what to do.
    let e = run_err(&["scans", "info", &p("raw.json")]);
    assert!(e.contains("scans import"), "{e}");
    let e = run_err(&[
        "scans",
        "import",
        &p("raw.json"),
        "--sensor",
        &p("Palm.json"),
        "--out",
        &p("t.safetensors"),
    ]);
    assert!(e.contains(".toml"), "{e}");
    // Simulated scans are proximity fields.
    let (a, _) = shapes(d.path());
    run_ok(&[
        "simulate",
        "--mesh",
        &a,
        "--views",
        "2",
        "--out",
        &p("sim.safetensors"),
    ]);
    let info = run_json(&["scans", "info", &p("sim.safetensors")]);
    assert_eq!(info["field_units"], "proximity");
    assert!(info["field_max"].as_f64().unwrap() <= 1.0);
    // A folder of such captures, each with its mesh, imports as a dataset in the
    // reference's units, which the surrogate (proximity units) refuses.
    let caps = d.path().join("caps");
    std::fs::create_dir_all(&caps).unwrap();
    std::fs::copy(p("raw.json"), caps.join("obj.json")).unwrap();
    std::fs::copy(&a, caps.join("obj.ply")).unwrap();
    let v = run_json(&[
        "dataset",
        "import",
        "--captures",
        caps.to_str().unwrap(),
        "--sensor",
        &p("Palm.toml"),
        "--out",
        &p("imported"),
    ]);
    assert_eq!(v["built"], 1, "{v}");
    let info = run_json(&["dataset", "info", &p("imported")]);
    assert_eq!(info["imported"]["normalisation"], "standardised", "{info}");
    assert_eq!(info["imported"]["sensor_config"], p("Palm.toml").as_str());
    run_json(&["dataset", "verify", &p("imported")]);
    let e = run_err(&[
        "train",
        "surrogate",
        "--data",
        &p("imported"),
        "--out",
        &p("run"),
    ]);
    assert!(e.contains("standardised"), "{e}");
}

#[test]
fn demo_takes_a_sensor_and_render_grid_draws_the_comparison() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("demo");
    // A sensor of the user's own, with no bundled reconstructor: the hull alone,
    // and the note says for which sensor.
    let file = d.path().join("my-palm.json");
    run_ok(&["sensor", "export", "palm", "--out", file.to_str().unwrap()]);
    let mut m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
    m["name"] = "my-palm".into();
    std::fs::write(&file, m.to_string()).unwrap();
    let v = run_json(&[
        "demo",
        "--sensor",
        file.to_str().unwrap(),
        "--views",
        "8",
        "--resolution",
        "32",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(v["sensor"], "my-palm");
    assert!(v["reconstruction"].is_null(), "{v}");
    assert!(
        v["reconstruction_note"]
            .as_str()
            .unwrap()
            .contains("'my-palm'"),
        "{v}"
    );
    let o = |f: &str| out.join(f).to_str().unwrap().to_string();
    let png = d.path().join("grid.png");
    run_ok(&[
        "render",
        "grid",
        "--row",
        &format!("{}=object,{}=hull", o("object.ply"), o("hull.ply")),
        "--row",
        &o("hull.ply"),
        "--size",
        "120",
        "--out",
        png.to_str().unwrap(),
    ]);
    let img = std::fs::read(&png).unwrap();
    assert_eq!(&img[1..4], b"PNG");
    // Width and height from the IHDR chunk: two columns, two rows.
    let be = |b: &[u8]| u32::from_be_bytes([b[0], b[1], b[2], b[3]]);
    assert_eq!((be(&img[16..20]), be(&img[20..24])), (240, 240));
    let e = run_err(&[
        "render",
        "grid",
        "--row",
        &format!("{},missing.ply", o("object.ply")),
        "--out",
        png.to_str().unwrap(),
    ]);
    assert!(e.contains("missing.ply") && e.contains("--row 1"), "{e}");
}

/// `train average`: the bundled reconstructor averaged with itself is itself,
/// and loads as a model with its members recorded; a weight count that does not
/// match the folders is refused.
#[test]
fn train_average_of_a_model_with_itself_is_the_model() {
    let d = tempfile::tempdir().unwrap();
    let m = concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/recon-hemisphere");
    let out = d.path().join("avg");
    let v = run_json(&[
        "train",
        "average",
        "--model",
        m,
        "--model",
        m,
        "--weights",
        "1,3",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(v["members"].as_array().unwrap().len(), 2, "{v}");
    assert_eq!(v["members"][1]["weight"], 0.75, "{v}");
    assert_eq!(v["input_scale_shift"], 0.0, "{v}");
    let bytes = |p: &Path| {
        let b = std::fs::read(p).unwrap();
        let st = safetensors::SafeTensors::deserialize(&b).unwrap();
        let mut t: Vec<(String, Vec<u8>)> = st
            .tensors()
            .into_iter()
            .map(|(n, x)| (n, x.data().to_vec()))
            .collect();
        t.sort();
        t
    };
    assert_eq!(
        bytes(&Path::new(m).join("weights.safetensors")),
        bytes(&out.join("weights.safetensors"))
    );
    let toml = std::fs::read_to_string(out.join("model.toml")).unwrap();
    assert!(toml.contains("[[averaged_from]]"), "{toml}");
    let e = run_err(&[
        "train",
        "average",
        "--model",
        m,
        "--model",
        m,
        "--weights",
        "1",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(e.contains("--weights has 1 values for 2"), "{e}");
}
