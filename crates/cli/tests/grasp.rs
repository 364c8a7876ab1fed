//! `proximity3d grasp plan`: the JSON of a plan in the mesh's units, "no grasp" as
//! a result, the picture, and bad meshes and settings refused by name.

mod common;
use common::{run_err, run_json, run_ok, s};
use glam::DVec3;
use proximity3d_geometry::{write_mesh, TriMesh};

fn block(dir: &std::path::Path, name: &str, half: DVec3) -> String {
    let p = dir.join(name);
    write_mesh(&p, &TriMesh::cuboid(-half, half)).unwrap();
    s(&p).to_string()
}

#[test]
fn a_plan_in_json_is_in_the_mesh_units() {
    let dir = tempfile::tempdir().unwrap();
    // A 50 × 40 × 30 mm block written in millimetres.
    let mm = block(dir.path(), "block_mm.ply", DVec3::new(25.0, 20.0, 15.0));
    let png = dir.path().join("plan.png");
    let v = run_json(&[
        "grasp",
        "plan",
        "--mesh",
        &mm,
        "--units",
        "mm",
        "--top",
        "3",
        "--png",
        s(&png),
    ]);
    let grasps = v["grasps"].as_array().unwrap();
    assert_eq!(grasps.len(), 3, "{v}");
    for g in grasps {
        for key in [
            "center",
            "axis",
            "approach",
            "contacts",
            "epsilon",
            "width",
            "force_closure",
        ] {
            assert!(!g[key].is_null(), "{key} missing in {g}");
        }
        assert_eq!(g["force_closure"], true);
        // Across a pair of faces: 30, 40 or 50 mm, in millimetres.
        let w = g["width"].as_f64().unwrap();
        assert!(
            [30.0, 40.0, 50.0].iter().any(|s| (w - s).abs() < 2.0),
            "{w}"
        );
        let axis: Vec<f64> = g["axis"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        assert!((axis.iter().map(|a| a * a).sum::<f64>() - 1.0).abs() < 1e-9);
    }
    let e: Vec<f64> = grasps
        .iter()
        .map(|g| g["epsilon"].as_f64().unwrap())
        .collect();
    assert!(e.windows(2).all(|w| w[0] >= w[1]), "{e:?}");
    assert_eq!(v["metres_per_unit"], 0.001);
    assert!(std::fs::metadata(&png).unwrap().len() > 1000);
    // The same block in metres plans the same grasps, scaled.
    let m = block(dir.path(), "block_m.ply", DVec3::new(0.025, 0.02, 0.015));
    let vm = run_json(&["grasp", "plan", "--mesh", &m, "--top", "3"]);
    let wm = vm["grasps"][0]["width"].as_f64().unwrap();
    let wmm = grasps[0]["width"].as_f64().unwrap();
    assert!((wm * 1000.0 - wmm).abs() < 1e-3, "{wm} m against {wmm} mm");
}

#[test]
fn smoothing_lets_the_planner_past_a_bumpy_surface() {
    use proximity3d_geometry::isosurface::{extract_sparse, Grid, SparseOptions};
    // A 50 × 40 × 30 mm block meshed on a 1.5 mm grid, every vertex then moved
    // by up to ±0.75 mm along each axis: a reconstruction's bumps.
    let half = DVec3::new(0.025, 0.02, 0.015);
    let sdf = move |p: DVec3| {
        let q = p.abs() - half;
        q.max(DVec3::ZERO).length() + q.max_element().min(0.0)
    };
    let grid = Grid::cube(DVec3::ZERO, 0.03, 40);
    let (mut mesh, _) = extract_sparse(&sdf, &grid, &SparseOptions::default());
    // A fixed pseudo-random sequence in [-1, 1) (an LCG: no rand crate here).
    let mut state = 3u64;
    let mut draw = || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    };
    for v in &mut mesh.vertices {
        *v += DVec3::new(draw(), draw(), draw()) * 0.00075;
    }
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bumpy.ply");
    write_mesh(&p, &mesh).unwrap();
    let count = |smooth: &str| {
        let v = run_json(&["grasp", "plan", "--mesh", s(&p), "--smooth", smooth]);
        v["grasps"].as_array().unwrap().len()
    };
    let (raw, smoothed) = (count("0"), count("10"));
    println!("{raw} grasps as it is, {smoothed} smoothed");
    assert!(smoothed > raw, "{raw} grasps as it is, {smoothed} smoothed");
}

#[test]
fn an_object_too_wide_for_the_jaws_has_no_grasp() {
    let dir = tempfile::tempdir().unwrap();
    let big = block(dir.path(), "big.ply", DVec3::splat(0.06));
    let v = run_json(&["grasp", "plan", "--mesh", &big]);
    assert_eq!(v["grasps"], serde_json::json!([]));
    let text = run_ok(&["grasp", "plan", "--mesh", &big]);
    assert!(text.contains("no grasp"), "{text}");
}

#[test]
fn bad_meshes_and_settings_are_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let mut open = TriMesh::cuboid(DVec3::ZERO, DVec3::splat(0.03));
    open.faces.pop();
    let p = dir.path().join("open.ply");
    write_mesh(&p, &open).unwrap();
    let e = run_err(&["grasp", "plan", "--mesh", s(&p)]);
    assert!(
        e.contains("open.ply") && e.contains("not a closed surface"),
        "{e}"
    );
    let ok = block(dir.path(), "ok.ply", DVec3::splat(0.02));
    let e = run_err(&["grasp", "plan", "--mesh", &ok, "--units", "inch"]);
    assert!(e.contains("--units inch"), "{e}");
    let toml = dir.path().join("gripper.toml");
    std::fs::write(&toml, "friction = -0.5\n").unwrap();
    let e = run_err(&["grasp", "plan", "--mesh", &ok, "--gripper", s(&toml)]);
    assert!(e.contains("gripper.toml") && e.contains("friction"), "{e}");
    std::fs::write(&toml, "fricton = 0.5\n").unwrap();
    let e = run_err(&["grasp", "plan", "--mesh", &ok, "--gripper", s(&toml)]);
    assert!(e.contains("fricton"), "{e}");
}
