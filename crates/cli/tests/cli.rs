//! The binary as users and scripts call it (DESIGN §11).

use std::path::Path;
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_proximity3d"))
}

fn run_ok(args: &[&str]) -> String {
    let out = bin().args(args).output().unwrap();
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

fn shapes(dir: &Path) -> (String, String) {
    let out = run_ok(&[
        "shapes",
        "generate",
        "--count",
        "2",
        "--seed",
        "5",
        "--resolution",
        "32",
        "--out",
        dir.to_str().unwrap(),
        "--json",
    ]);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let f = |i: usize| v["shapes"][i]["file"].as_str().unwrap().to_string();
    assert_eq!(v["shapes"][0]["watertight"], true);
    (f(0), f(1))
}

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
