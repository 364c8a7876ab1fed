//! Running the binary in tests: one call per command line, with the checks every
//! test makes (success or a clean failure, never a panic).

#![allow(dead_code)]

use std::path::Path;
use std::process::{Command, Output};

/// The binary under test.
pub fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_proximity3d"))
}

/// Runs `args`; the raw output.
pub fn run(args: &[&str]) -> Output {
    bin().args(args).output().unwrap()
}

/// Runs `args`, which must succeed; its stdout.
pub fn run_ok(args: &[&str]) -> String {
    let out = run(args);
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

/// Runs `args` with `--json`, which must succeed and print one JSON object.
pub fn run_json(args: &[&str]) -> serde_json::Value {
    let mut a = args.to_vec();
    a.push("--json");
    let out = run_ok(&a);
    serde_json::from_str(&out).unwrap_or_else(|e| panic!("{args:?}: {e}: {out}"))
}

/// Runs `args`, which must fail cleanly (exit 1 or 2, no panic, nothing on
/// stdout); its stderr.
pub fn run_err(args: &[&str]) -> String {
    let out = run(args);
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(
        matches!(out.status.code(), Some(1 | 2)),
        "{args:?} should fail: {:?} {err}",
        out.status
    );
    assert!(!err.contains("panicked"), "{args:?}: {err}");
    assert!(out.stdout.is_empty(), "{args:?} printed on stdout");
    err
}

/// A path as the &str the command lines take.
pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Two seeded procedural shapes in `dir` (closed, outward-wound): their files.
pub fn shapes(dir: &Path) -> (String, String) {
    let v = run_json(&[
        "shapes",
        "generate",
        "--count",
        "2",
        "--seed",
        "5",
        "--resolution",
        "32",
        "--out",
        s(dir),
    ]);
    let f = |i: usize| v["shapes"][i]["file"].as_str().unwrap().to_string();
    assert_eq!(v["shapes"][0]["watertight"], true);
    (f(0), f(1))
}

/// Writes an OBJ of `vertices` and 1-based `faces` to `dir/name`.
pub fn obj(dir: &Path, name: &str, vertices: &[[f64; 3]], faces: &[[usize; 3]]) -> String {
    let mut t = String::new();
    for v in vertices {
        t += &format!("v {} {} {}\n", v[0], v[1], v[2]);
    }
    for f in faces {
        t += &format!("f {} {} {}\n", f[0], f[1], f[2]);
    }
    let p = dir.join(name);
    std::fs::write(&p, t).unwrap();
    p.to_str().unwrap().to_string()
}
