//! `cargo run --release -p grasp-bench -- [CANDIDATES] [FILE...]`
//!
//! The grasp planner's time per object (the target: ≤ 0.5 s for 100 candidates on
//! 2 cores): 12 procedural shapes (80 mm, 96³ marching cubes, about 20k–50k
//! triangles) and any mesh files given (scaled to 100 mm). Per object, the set-up
//! (checks, ray tree, collision shape) and the plan (sampling, judging, ranking) are
//! timed apart, and the plan also with the robust ranking (`robust = 6`, off by
//! default), to show what its perturbed copies cost. Prints a JSON line per object,
//! then the means.

use std::time::Instant;

use anyhow::Result;
use proximity3d_geometry::procedural::{generate_nth, ProceduralOptions};
use proximity3d_geometry::read_mesh;
use proximity3d_grasp::{plan, GraspObject, Gripper, PlanOptions};

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let candidates: usize = args.first().map(|a| a.parse()).transpose()?.unwrap_or(100);
    let mut meshes = Vec::new();
    let opts = ProceduralOptions {
        resolution: 96,
        size: 0.08,
        rotate: true,
    };
    for i in 0..12 {
        let (family, mesh) = generate_nth(5, i, &opts);
        meshes.push((format!("{family:?}"), mesh));
    }
    for f in args.iter().skip(1) {
        let mut m = read_mesh(f)?;
        m.normalize(0.1)?;
        meshes.push((f.clone(), m));
    }
    let g = Gripper::default();
    let po = PlanOptions {
        candidates,
        ..PlanOptions::default()
    };
    let robust = PlanOptions { robust: 6, ..po };
    let (mut setup_sum, mut plan_sum, mut robust_sum) = (0.0, 0.0, 0.0);
    for (name, mesh) in &meshes {
        let faces = mesh.faces.len();
        let t = Instant::now();
        let object = GraspObject::new(name, mesh.clone())?;
        let setup = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let (grasps, report) = plan(&object, &g, &po)?;
        let planning = t.elapsed().as_secs_f64();
        let t = Instant::now();
        plan(&object, &g, &robust)?;
        let ranked = t.elapsed().as_secs_f64();
        setup_sum += setup;
        plan_sum += planning;
        robust_sum += ranked;
        println!(
            "{}",
            serde_json::json!({"object": name, "faces": faces, "setup_s": setup,
                "plan_s": planning, "plan_s_robust": ranked,
                "candidates": report.candidates, "grasps": grasps.len()})
        );
    }
    let n = meshes.len() as f64;
    println!(
        "{}",
        serde_json::json!({"objects": meshes.len(), "candidates": candidates,
            "threads": std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
            "setup_s_mean": setup_sum / n, "plan_s_mean": plan_sum / n,
            "plan_s_robust_mean": robust_sum / n,
            "total_s_mean": (setup_sum + plan_sum) / n})
    );
    Ok(())
}
