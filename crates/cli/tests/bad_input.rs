//! Bad input and unbounded requests get a clear error (or a warning) before any
//! long work, and never a panic, a hang or a silent wrong answer.

mod common;

use common::{obj, run, run_err, run_json, run_ok, s, shapes};

#[test]
fn the_prior_refuses_meshes_with_no_inside() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("o.ply");
    let line = obj(
        d.path(),
        "line.obj",
        &[[0., 0., 0.], [1., 0., 0.], [2., 0., 0.]],
        &[[1, 2, 3]],
    );
    let tri = obj(
        d.path(),
        "tri.obj",
        &[[0., 0., 0.], [1., 0., 0.], [0., 1., 0.]],
        &[[1, 2, 3]],
    );
    let plane = obj(
        d.path(),
        "plane.obj",
        &[[-1., -1., 0.], [1., -1., 0.], [1., 1., 0.], [-1., 1., 0.]],
        &[[1, 2, 3], [1, 3, 4]],
    );
    for (mesh, want) in [
        (&line, "no surface area"),
        (&tri, "encloses no volume"),
        (&plane, "encloses no volume"),
    ] {
        for refine in ["0", "5"] {
            let e = run_err(&[
                "prior",
                "roundtrip",
                "--mesh",
                mesh,
                "--out",
                s(&out),
                "--refine",
                refine,
            ]);
            assert!(e.contains(want) && e.contains(mesh.as_str()), "{mesh}: {e}");
        }
        let z = d.path().join("z.safetensors");
        let e = run_err(&[
            "prior",
            "encode",
            "--mesh",
            mesh,
            "--out",
            s(&z),
            "--refine",
            "0",
        ]);
        assert!(e.contains(want), "{e}");
        let e = run_err(&[
            "prior",
            "eval",
            mesh,
            "--refine",
            "0",
            "--out",
            s(&d.path().join("ev")),
        ]);
        assert!(
            e.contains(want) && e.contains("line.obj") == (mesh == &line),
            "{e}"
        );
        assert!(!out.exists());
    }
}

#[test]
fn an_inside_out_mesh_round_trips_as_the_outward_one_does() {
    let d = tempfile::tempdir().unwrap();
    let (a, _) = shapes(d.path());
    let outward = d.path().join("a.obj");
    run_ok(&["mesh", "convert", &a, s(&outward)]);
    // The same faces wound the other way.
    let text: String = std::fs::read_to_string(&outward)
        .unwrap()
        .lines()
        .map(|l| match l.split_whitespace().collect::<Vec<_>>()[..] {
            ["f", x, y, z] => format!("f {x} {z} {y}\n"),
            _ => format!("{l}\n"),
        })
        .collect();
    let inward = d.path().join("inward.obj");
    std::fs::write(&inward, text).unwrap();
    let info = run_json(&["mesh", "info", s(&inward)]);
    assert!(info["signed_volume"].as_f64().unwrap() < 0.0);
    let rt = |mesh: &std::path::Path, out: &str| {
        let p = d.path().join(out);
        run_ok(&[
            "prior",
            "roundtrip",
            "--mesh",
            s(mesh),
            "--out",
            s(&p),
            "--refine",
            "3",
            "--resolution",
            "48",
        ]);
        std::fs::read(p).unwrap()
    };
    assert_eq!(rt(&inward, "in.ply"), rt(&outward, "out.ply"));
}

#[test]
fn metric_options_past_their_bounds_are_refused() {
    let d = tempfile::tempdir().unwrap();
    let (a, b) = shapes(d.path());
    let cases: [(&[&str], &str); 3] = [
        (
            &["--points", "16", "--emd-points", "100000"],
            "at most the 16 sampled points",
        ),
        (
            &["--points", "40000", "--emd-points", "20000"],
            "at most 16384 points",
        ),
        (&["--fscore-fraction", "NaN"], "F-score fraction"),
    ];
    for (extra, want) in cases {
        let e = run_err(&[&["metrics", "--pred", &a, "--gt", &b][..], extra].concat());
        assert!(e.contains(want), "{extra:?}: {e}");
    }
}

#[test]
fn hull_settings_out_of_range_are_refused_before_any_work() {
    let d = tempfile::tempdir().unwrap();
    let cases = [
        ("--hull-zero", "-0.1", "not negative"),
        ("--hull-zero", "NaN", "not negative"),
        ("--hull-zero", "inf", "not negative"),
        ("--hull-margin", "-0.001", "not negative"),
        ("--hull-margin", "NaN", "not negative"),
    ];
    for (flag, bad, want) in cases {
        let e = run_err(&[
            "eval",
            "--data",
            s(&d.path().join("no-such-dataset")),
            "--baseline",
            "hull",
            &format!("{flag}={bad}"),
            "--out",
            s(&d.path().join("out")),
        ]);
        assert!(e.contains(flag) && e.contains(want), "{flag} {bad}: {e}");
    }
    assert!(!d.path().join("out").exists());
}

#[test]
fn thread_counts_are_bounded_by_the_cores() {
    for n in ["0", "100000"] {
        let e = run_err(&["--threads", n, "shapes", "list"]);
        assert!(e.contains("--threads") && e.contains("per core"), "{e}");
    }
    run_ok(&["--threads", "3", "shapes", "list"]);
}

#[test]
fn impossible_scans_and_bad_outputs_are_refused_before_any_work() {
    let d = tempfile::tempdir().unwrap();
    let (a, _) = shapes(d.path());
    let scans = d.path().join("x.safetensors");
    let t = std::time::Instant::now();
    let e = run_err(&[
        "simulate",
        "--mesh",
        &a,
        "--views",
        "4",
        "--clearance",
        "10",
        "--out",
        s(&scans),
    ]);
    assert!(
        e.contains("clearance") && e.contains("no view can be valid"),
        "{e}"
    );
    assert!(t.elapsed().as_secs() < 10, "took {:?}", t.elapsed());
    let e = run_err(&[
        "simulate",
        "--mesh",
        &a,
        "--views",
        "4",
        "--out",
        s(&d.path().join("x.xyz")),
    ]);
    assert!(e.contains(".safetensors, .json"), "{e}");
    let png = d.path().join("missing/x.png");
    let e = run_err(&[
        "simulate",
        "--mesh",
        &a,
        "--views",
        "4",
        "--out",
        s(&scans),
        "--png",
        s(&png),
    ]);
    assert!(e.contains("--png") && e.contains("does not exist"), "{e}");
    assert!(!scans.exists(), "the scans were written before the failure");
    let e = run_err(&[
        "sensor",
        "export",
        "hemisphere",
        "--out",
        s(&d.path().join("h.yaml")),
    ]);
    assert!(e.contains(".json, .toml"), "{e}");
    let e = run_err(&[
        "reconstruct",
        "--scans",
        s(&scans),
        "--out",
        s(&d.path().join("r.stl")),
    ]);
    assert!(e.contains("--out") && e.contains(".ply"), "{e}");
}

#[test]
fn a_failed_demo_leaves_no_folder() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("demo");
    let e = run_err(&[
        "demo",
        "--mesh",
        s(&d.path().join("nope.obj")),
        "--out",
        s(&out),
    ]);
    assert!(e.contains("nope.obj"), "{e}");
    assert!(!out.exists());
}

#[test]
fn an_os_error_is_said_once() {
    let e = run_err(&["mesh", "info", "nope.ply"]);
    assert_eq!(e.matches("os error 2").count(), 1, "{e}");
}

#[test]
fn manifold_files_with_runaway_or_non_finite_values_are_refused() {
    let d = tempfile::tempdir().unwrap();
    let h = d.path().join("h.json");
    run_ok(&["sensor", "export", "hemisphere", "--out", s(&h)]);
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&h).unwrap()).unwrap();
    v["sites"][7][0] = serde_json::json!(1e30);
    std::fs::write(&h, v.to_string()).unwrap();
    let e = run_err(&["sensor", "info", s(&h)]);
    assert!(e.contains("sites[7]") && e.contains("wrong units"), "{e}");
    // A body vertex far away is refused the same way.
    let h2 = d.path().join("h2.json");
    run_ok(&["sensor", "export", "hemisphere", "--out", s(&h2)]);
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&h2).unwrap()).unwrap();
    v["surface"]["vertices"][3][2] = serde_json::json!(-1e30);
    std::fs::write(&h2, v.to_string()).unwrap();
    let e = run_err(&["sensor", "info", s(&h2)]);
    assert!(
        e.contains("surface vertex 3") && e.contains("wrong units"),
        "{e}"
    );
    let t = d.path().join("h.toml");
    run_ok(&["sensor", "export", "hemisphere", "--out", s(&t)]);
    let text = std::fs::read_to_string(&t).unwrap();
    // The first coordinate of the first site becomes nan.
    let i = text.find("sites = [[").unwrap() + "sites = [[".len();
    let j = i + text[i..].find(',').unwrap();
    std::fs::write(&t, format!("{}nan{}", &text[..i], &text[j..])).unwrap();
    let e = run_err(&["sensor", "info", s(&t)]);
    assert!(
        e.contains("sites[0][0]") && e.contains("not a finite number"),
        "{e}"
    );
}

#[test]
fn suspect_scans_are_warned_about_and_too_many_views_refused() {
    let d = tempfile::tempdir().unwrap();
    let (a, _) = shapes(d.path());
    // 1,100 poses, the first inside the object, the rest far from it.
    let mut poses = vec![
        serde_json::json!({"rotation": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "translation": [0, 0, -0.05]}),
    ];
    for i in 0..1099 {
        poses.push(serde_json::json!({"rotation": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "translation": [0.001 * i as f64, 0, 1.0]}));
    }
    let pj = d.path().join("poses.json");
    std::fs::write(&pj, serde_json::Value::from(poses).to_string()).unwrap();
    let scans = d.path().join("s.safetensors");
    let out = run(&[
        "simulate",
        "--mesh",
        &a,
        "--poses",
        s(&pj),
        // The layout the bundled reconstructor was trained on.
        "--sensor",
        "hemisphere-gnomonic",
        "--out",
        s(&scans),
        "--no-normalize",
    ]);
    assert!(out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("pose 0 puts") && err.contains("inside the object"),
        "{err}"
    );
    assert!(!err.contains("pose 1 puts"), "{err}");
    let rec = d.path().join("r.ply");
    let e = run_err(&["reconstruct", "--scans", s(&scans), "--out", s(&rec)]);
    assert!(e.contains("at most 1024"), "{e}");
    // Eight views: fewer than the bundled model was trained on.
    let out = run(&[
        "reconstruct",
        "--scans",
        s(&scans),
        "--views",
        "8",
        "--out",
        s(&rec),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("trained on 16 to 96 views"), "{err}");
}

#[test]
fn a_ground_truth_in_other_units_is_said_to_be_so_not_blamed_on_the_prediction() {
    let d = tempfile::tempdir().unwrap();
    let (a, _) = shapes(d.path());
    // A closed tetrahedron 1e-200 m across.
    let tiny = obj(
        d.path(),
        "tiny.obj",
        &[
            [0., 0., 0.],
            [1e-200, 0., 0.],
            [0., 1e-200, 0.],
            [0., 0., 1e-200],
        ],
        &[[1, 3, 2], [1, 2, 4], [1, 4, 3], [2, 3, 4]],
    );
    let e = run_err(&["metrics", "--pred", &a, "--gt", &tiny]);
    assert!(
        e.contains("not in the same units") && !e.contains("predicted mesh has no area"),
        "{e}"
    );
}

#[test]
fn the_oracle_names_the_file_it_could_not_use() {
    let d = tempfile::tempdir().unwrap();
    let (a, _) = shapes(d.path());
    let bad = obj(
        d.path(),
        "flat.obj",
        &[[0., 0., 0.], [1., 0., 0.], [2., 0., 0.]],
        &[[1, 2, 3]],
    );
    let e = run_err(&["prior", "oracle", &a, &bad, "--resolution", "32"]);
    assert!(e.contains("flat.obj"), "{e}");
}

#[test]
fn output_into_a_closed_pipe_ends_quietly() {
    use std::io::Read;
    use std::process::Stdio;
    let mut child = common::bin()
        .args(["sensor", "info", "hemisphere", "--json"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The reader goes away before the program writes.
    drop(child.stdout.take());
    let mut err = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    let status = child.wait().unwrap();
    assert!(!err.contains("panicked"), "{err}");
    assert_ne!(status.code(), Some(101), "{err}");
}

#[test]
fn a_bad_procedural_train_request_is_refused_by_name() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("ds");
    for (bad, want) in [
        ("plate:3", "unknown shape family 'plate'"),
        ("thin_part", "FAMILY:COUNT"),
        ("thin_part:-1", "not a whole number"),
        ("thin_part:0", "the count is 0"),
    ] {
        let e = run_err(&[
            "dataset",
            "build",
            "--procedural-train",
            bad,
            "--views",
            "2",
            "--out",
            s(&out),
        ]);
        assert!(
            e.contains("--procedural-train") && e.contains(want),
            "{bad}: {e}"
        );
    }
    assert!(!out.exists());
}
