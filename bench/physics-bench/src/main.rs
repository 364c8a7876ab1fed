//! `cargo run --release -p physics-bench -- [VIEWS] [PANELS] [DENSE_VIEWS]`
//!
//! One view of the hemisphere sensor (all sites, every weft driven) against a
//! procedural object decimated to PANELS panels: the per-sensor and per-object
//! factorisations once, then VIEWS views by reuse (block Gauss–Seidel on the factored
//! blocks), side by side with DENSE_VIEWS views solved densely from scratch, the
//! naive peer. Prints one JSON object.
//!
//! `cargo run --release -p physics-bench -- export DIR`: the meshes of the FastCap2
//! comparison (bench/physics_vs_fastcap.py), as OBJ files in metres.
//!
//! `cargo run --release -p physics-bench -- sanity OUT.png`: a grounded and a floating
//! 20 mm ball moved out along site normals of each preset, with the physics field
//! C and the prior's g of the nearest site and of a neighbour; a JSON line per
//! distance, and the plot (docs/physics.md).
//!
//! `cargo run --release -p physics-bench -- panels BUDGET FILE...`: each mesh (scaled
//! to 80 mm) decimated to BUDGET panels, with the topology of the result: a JSON
//! line per file and a count of those that stay closed.
//!
//! `cargo run --release -p physics-bench -- convergence`: C0 and ΔC of hemisphere
//! site 44 with a grounded 10 mm ball 5 and 10 mm off it, against the electrode
//! mesh (panels along and across a strip) and the ball's panels (docs/physics.md).

use std::time::Instant;

use anyhow::Result;
use glam::{DMat3, DVec3};
use proximity3d_geometry::procedural::{generate, Family, ProceduralOptions};
use proximity3d_physics::conductor::{open_edges, slivers, Conductor};
use proximity3d_physics::electrodes::{layout, ElectrodeSettings};
use proximity3d_physics::panelize::to_budget;
use proximity3d_physics::response::{site_capacitances, ObjectCase};
use proximity3d_physics::view::{ObjectSystem, SensorSystem};
use proximity3d_sensor::Preset;

fn main() -> Result<()> {
    if std::env::args().nth(1).as_deref() == Some("convergence") {
        return convergence();
    }
    if std::env::args().nth(1).as_deref() == Some("sanity") {
        let out = std::env::args()
            .nth(2)
            .unwrap_or_else(|| "bench/out/physics_distance.png".into());
        return sanity(std::path::Path::new(&out));
    }
    if std::env::args().nth(1).as_deref() == Some("panels") {
        return panels(&std::env::args().skip(2).collect::<Vec<_>>());
    }
    if std::env::args().nth(1).as_deref() == Some("export") {
        let dir = std::env::args()
            .nth(2)
            .unwrap_or_else(|| "bench/out/fastcap".into());
        return export(std::path::Path::new(&dir));
    }
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .map(|a| a.parse())
        .collect::<Result<_, _>>()?;
    let views = args.first().copied().unwrap_or(8);
    let budget = args.get(1).copied().unwrap_or(2000);
    let dense_views = args.get(2).copied().unwrap_or(1);
    let m = Preset::Hemisphere.build();
    let e = layout(&m, &ElectrodeSettings::default())?;
    let t = Instant::now();
    let sensor = SensorSystem::new(e.clone(), 1.0)?;
    let sensor_s = t.elapsed().as_secs_f64();
    // A 60 mm capsule-like procedural object, centred on its own origin.
    let opts = ProceduralOptions {
        size: 0.06,
        ..ProceduralOptions::default()
    };
    let mesh = generate(Family::RoundedBox, 3, &opts);
    let raw_faces = mesh.faces.len();
    let t = Instant::now();
    let mesh = to_budget(&mesh, budget)?;
    let ball = Conductor::closed("object", mesh, 0)?;
    let object = ObjectSystem::new(&ball)?;
    let object_s = t.elapsed().as_secs_f64();
    // Views: the object 4 to 20 mm above the apex region, turning.
    let apex = DVec3::Z * 0.05;
    let poses: Vec<(DMat3, DVec3)> = (0..views)
        .map(|i| {
            let f = i as f64 / views.max(1) as f64;
            let r = DMat3::from_rotation_z(2.0 * f) * DMat3::from_rotation_x(1.3 * f);
            let lowest = ball
                .mesh
                .vertices
                .iter()
                .map(|v| (r * *v).z)
                .fold(f64::INFINITY, f64::min);
            (
                r,
                apex + DVec3::new(0.004 * f, -0.003 * f, 0.004 + 0.016 * f - lowest),
            )
        })
        .collect();
    if std::env::var("MIX").is_ok() {
        use proximity3d_physics::kernel::{FAR_CENTROID, FAR_QUADRATURE};
        let (r, t0) = poses[0];
        let ep: Vec<_> = e
            .conductors
            .iter()
            .flat_map(|c| c.panels.iter().copied())
            .collect();
        let op: Vec<DVec3> = ball.panels.iter().map(|p| r * p.centroid + t0).collect();
        let mut mix = [0usize; 3];
        for p in &ep {
            for c in &op {
                let d = (*c - p.centroid).length() / p.diameter;
                mix[if d > FAR_CENTROID {
                    0
                } else if d > FAR_QUADRATURE {
                    1
                } else {
                    2
                }] += 1;
            }
        }
        let ed: f64 = ep.iter().map(|p| p.diameter).sum::<f64>() / ep.len() as f64;
        let od: f64 =
            ball.panels.iter().map(|p| p.diameter).sum::<f64>() / ball.panels.len() as f64;
        eprintln!(
            "K_OE centroid/3pt/exact {mix:?}; mean diameters electrode {ed:.4} object {od:.4}"
        );
        for _ in 0..3 {
            let t = Instant::now();
            let k = proximity3d_physics::solve::single_layer(&op, &ep);
            eprintln!(
                "single_layer {}x{}: {:.3} s",
                k.nrows(),
                k.ncols(),
                t.elapsed().as_secs_f64()
            );
            let t = Instant::now();
            let mut acc = 0.0;
            for p in &ep {
                for c in &op {
                    acc += 1.0 / (*c - p.centroid).length();
                }
            }
            eprintln!(
                "plain centroid loop, 1 thread: {:.3} s ({acc:.3e})",
                t.elapsed().as_secs_f64()
            );
            let t = Instant::now();
            let z = faer::Mat::<f64>::zeros(op.len(), ep.len());
            eprintln!("zeros: {:.3} s {}", t.elapsed().as_secs_f64(), z.nrows());
            let t = Instant::now();
            let mut sum = 0.0;
            for p in &ep {
                for c in &op {
                    sum += p.mean_inverse_distance(*c);
                }
            }
            eprintln!(
                "mean_inverse_distance loop, 1 thread: {:.3} s ({sum:.3e})",
                t.elapsed().as_secs_f64()
            );
        }
    }
    let mut per_view = Vec::new();
    let mut sweeps = Vec::new();
    let (mut assemble, mut sweep) = (Vec::new(), Vec::new());
    for &(r, t0) in &poses {
        let t = Instant::now();
        let v = sensor.view(&object, r, t0, ObjectCase::Grounded)?;
        per_view.push(t.elapsed().as_secs_f64());
        sweeps.push(v.iterations);
        assemble.push(v.assemble_s);
        sweep.push(v.solve_s);
    }
    let mut dense = Vec::new();
    for &(r, t0) in poses.iter().take(dense_views) {
        let mut placed = ball.mesh.clone();
        for v in &mut placed.vertices {
            *v = r * *v + t0;
        }
        let c = Conductor::closed("object", placed, 0)?;
        let t = Instant::now();
        site_capacitances(&e, Some(&c), ObjectCase::Grounded, 1.0)?;
        dense.push(t.elapsed().as_secs_f64());
    }
    let mean = |x: &[f64]| x.iter().sum::<f64>() / x.len().max(1) as f64;
    let out = serde_json::json!({
        "threads": std::thread::available_parallelism().map_or(1, |n| n.get()),
        "electrode_panels": sensor.panels(),
        "object_panels": object.panels(),
        "object_faces_before": raw_faces,
        "sites": m.len(),
        "sensor_setup_s": sensor_s,
        "object_setup_s": object_s,
        "views": views,
        "view_s_mean": mean(&per_view),
        "view_s": per_view,
        "iterations": sweeps,
        "assemble_s_mean": mean(&assemble),
        "solve_s_mean": mean(&sweep),
        "dense_view_s_mean": mean(&dense),
        "dense_over_reuse": mean(&dense) / mean(&per_view),
    });
    println!("{}", serde_json::to_string_pretty(&out)?);
    Ok(())
}

/// C0 and ΔC at site 44 against the meshes' refinement, one JSON line per row.
fn convergence() -> Result<()> {
    let m = Preset::Hemisphere.build();
    let j = 44;
    let n = m.frames[j].col(2);
    let radius = 0.01;
    let rows: Vec<(usize, usize, u32)> = vec![
        (2, 2, 3),
        (3, 2, 3),
        (4, 2, 3),
        (6, 2, 3),
        (8, 2, 3),
        (4, 3, 3),
        (4, 4, 3),
        (4, 2, 1),
        (4, 2, 2),
        (4, 2, 4),
    ];
    for (along, across, level) in rows {
        let s = ElectrodeSettings {
            along,
            across,
            ..ElectrodeSettings::default()
        };
        let sensor = SensorSystem::new(layout(&m, &s)?, 1.0)?;
        let ball = Conductor::closed(
            "ball",
            proximity3d_physics::shapes::icosphere(DVec3::ZERO, radius, level),
            0,
        )?;
        let object = ObjectSystem::new(&ball)?;
        let mut deltas = Vec::new();
        for gap in [0.005, 0.01] {
            let v = sensor.view(
                &object,
                DMat3::IDENTITY,
                m.sites[j] + n * (gap + radius),
                ObjectCase::Grounded,
            )?;
            deltas.push(sensor.baseline[j] - v.sites[j]);
        }
        println!(
            "{}",
            serde_json::json!({
                "along": along, "across": across, "ball_level": level,
                "electrode_panels": sensor.panels(), "ball_panels": object.panels(),
                "c0_pf": sensor.baseline[j] * 1e12,
                "delta_5mm_ff": deltas[0] * 1e15, "delta_10mm_ff": deltas[1] * 1e15,
            })
        );
    }
    Ok(())
}

/// A flat strip `length` × `width` centred on `centre`, along `along`, in the plane
/// with normal +z, `n_along` × 2 cells.
fn strip(
    centre: DVec3,
    along: DVec3,
    length: f64,
    width: f64,
    n_along: usize,
) -> proximity3d_geometry::TriMesh {
    let side = DVec3::Z.cross(along).normalize();
    let mut vertices = Vec::new();
    for i in 0..=n_along {
        let u = (i as f64 / n_along as f64 - 0.5) * length;
        for k in 0..=2 {
            let w = (k as f64 / 2.0 - 0.5) * width;
            vertices.push(centre + along * u + side * w);
        }
    }
    let mut faces = Vec::new();
    for i in 0..n_along as u32 {
        for k in 0..2u32 {
            let a = i * 3 + k;
            faces.push([a, a + 3, a + 4]);
            faces.push([a, a + 4, a + 1]);
        }
    }
    proximity3d_geometry::TriMesh { vertices, faces }
}

/// Writes the comparison's meshes: a unit plate, two crossing strips, hemisphere
/// site 44's weft and warp with a 10 mm ball 5, 10 and 20 mm off the site, and a
/// whole view (all 20 strips and the 2,000-panel procedural object of the timing
/// runs) for the speed comparison.
fn export(dir: &std::path::Path) -> Result<()> {
    use proximity3d_geometry::write_mesh;
    std::fs::create_dir_all(dir)?;
    write_mesh(
        dir.join("plate.obj"),
        &proximity3d_physics::shapes::plate(1.0, 24, true),
    )?;
    write_mesh(
        dir.join("strip_a.obj"),
        &strip(DVec3::ZERO, DVec3::X, 0.03, 0.0015, 40),
    )?;
    write_mesh(
        dir.join("strip_b.obj"),
        &strip(DVec3::Z * -0.0005, DVec3::Y, 0.03, 0.0015, 40),
    )?;
    let m = Preset::Hemisphere.build();
    let e = layout(&m, &ElectrodeSettings::default())?;
    let j = 44;
    write_mesh(
        dir.join("site_weft.obj"),
        &e.conductors[e.site_weft[j]].mesh,
    )?;
    write_mesh(
        dir.join("site_warp.obj"),
        &e.conductors[e.site_warp[j]].mesh,
    )?;
    let n = m.frames[j].col(2);
    for gap in [5, 10, 20] {
        let c = m.sites[j] + n * (gap as f64 * 1e-3 + 0.01);
        write_mesh(
            dir.join(format!("ball_{gap}mm.obj")),
            &proximity3d_physics::shapes::icosphere(c, 0.01, 3),
        )?;
    }
    for (i, c) in e.conductors.iter().enumerate() {
        write_mesh(dir.join(format!("view_strip_{i:02}.obj")), &c.mesh)?;
    }
    let opts = ProceduralOptions {
        size: 0.06,
        ..ProceduralOptions::default()
    };
    let mut object = to_budget(&generate(Family::RoundedBox, 3, &opts), 2000)?;
    let lowest = object
        .vertices
        .iter()
        .map(|v| v.z)
        .fold(f64::INFINITY, f64::min);
    for v in &mut object.vertices {
        *v += DVec3::Z * (0.05 + 0.008 - lowest);
    }
    write_mesh(dir.join("view_object.obj"), &object)?;
    println!(
        "{}",
        serde_json::json!({"dir": dir, "site": j, "wefts": e.wefts, "strips": e.conductors.len()})
    );
    Ok(())
}

/// Physics (grounded and floating) against the prior as a ball moves away from a
/// site of each preset.
fn sanity(out: &std::path::Path) -> Result<()> {
    use proximity3d_sim::physics::{PhysicsConfig, PhysicsModel};
    use proximity3d_sim::{GeometricPrior, GeometricPriorConfig, Scene};
    let prior = GeometricPrior::new(GeometricPriorConfig::default());
    let radius = 0.02;
    let ball = proximity3d_physics::shapes::icosphere(DVec3::ZERO, radius, 3);
    let scene = Scene::new(ball.clone());
    let gaps: Vec<f64> = (0..15).map(|i| 0.002 + 0.002 * i as f64).collect();
    let mut series: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
    for preset in [Preset::Hemisphere, Preset::Palm, Preset::Elbow] {
        let m = preset.build();
        let [_, nb] = m.grid.expect("presets are grids");
        // The middle site and its neighbour along the weft.
        let j = (m.grid.unwrap()[0] / 2) * nb + nb / 2;
        let k = j + 1;
        let mut curves = vec![Vec::new(); 5];
        for case in [ObjectCase::Grounded, ObjectCase::Floating] {
            let model = PhysicsModel::new(
                &m,
                PhysicsConfig {
                    object: case,
                    ..PhysicsConfig::default()
                },
            )?;
            // The ball centre on site j's normal; a pose maps sensor to object frame.
            let poses: Vec<proximity3d_sensor::Pose> = gaps
                .iter()
                .map(|&gap| proximity3d_sensor::Pose {
                    rotation: DMat3::IDENTITY,
                    translation: -(m.sites[j] + m.frames[j].col(2) * (gap + radius)),
                })
                .collect();
            // One call: the ball is decimated and factored once for every gap.
            let f = model.fields(&ball, &poses, 0, &|| {})?;
            for ((&gap, pose), c) in gaps.iter().zip(&poses).zip(&f.fields) {
                if case == ObjectCase::Grounded {
                    let g = prior.respond_serial(&scene, &m, pose);
                    curves[0].push((gap * 1e3, c[j] as f64));
                    curves[1].push((gap * 1e3, c[k] as f64));
                    curves[3].push((gap * 1e3, g[j] as f64));
                    curves[4].push((gap * 1e3, g[k] as f64));
                } else {
                    curves[2].push((gap * 1e3, c[j] as f64));
                }
                println!(
                    "{}",
                    serde_json::json!({"sensor": m.name, "case": format!("{case:?}"), "gap_mm": gap * 1e3,
                        "site": j, "c_site": c[j], "c_neighbour": c[k]})
                );
            }
        }
        let names = [
            "C, site (grounded)",
            "C, neighbour (grounded)",
            "C, site (floating)",
            "g, site",
            "g, neighbour",
        ];
        for (name, curve) in names.iter().zip(curves) {
            series.push((format!("{}|{name}", m.name), curve));
        }
    }
    // One panel per sensor.
    let panels: Vec<proximity3d_render::Canvas> = series
        .chunks(5)
        .map(|c| {
            let s: Vec<(&str, Vec<(f64, f64)>)> = c
                .iter()
                .map(|(n, v)| (n.split('|').nth(1).unwrap_or(n), v.clone()))
                .collect();
            let title = format!(
                "{}: fields against the gap to a 20 mm ball (mm)",
                c[0].0.split('|').next().unwrap_or("")
            );
            proximity3d_render::figures::loss_curve(&s, &title, 640, 420)
        })
        .collect();
    if let Some(dir) = out.parent() {
        std::fs::create_dir_all(dir)?;
    }
    proximity3d_render::figures::grid(&panels, 3).save_png(out)?;
    Ok(())
}

/// The `panels` mode: whether decimation to the budget keeps each mesh closed.
fn panels(args: &[String]) -> Result<()> {
    let budget: usize = args.first().map(|a| a.parse()).transpose()?.unwrap_or(2000);
    let (mut manifold, mut closed, mut thin, mut total) = (0, 0, 0, 0);
    for file in &args[1.min(args.len())..] {
        let mut mesh = proximity3d_geometry::io::read_mesh(file)?;
        mesh.normalize(0.08)?;
        let t = Instant::now();
        let out = to_budget(&mesh, budget);
        let seconds = t.elapsed().as_secs_f64();
        total += 1;
        let line = match out {
            Ok(m) => {
                let r = m.report();
                let is_manifold = r.boundary_edges == 0 && r.non_manifold_edges == 0;
                let is_closed = open_edges(&m) == (0, 0);
                thin += (slivers(&m) > 0) as usize;
                manifold += is_manifold as usize;
                closed += is_closed as usize;
                serde_json::json!({"file": file, "faces_in": mesh.faces.len(), "faces": r.faces,
                    "boundary": r.boundary_edges, "non_manifold": r.non_manifold_edges,
                    "slivers": slivers(&m),
                    "manifold": is_manifold, "closed": is_closed, "seconds": seconds})
            }
            Err(e) => serde_json::json!({"file": file, "error": e.to_string()}),
        };
        println!("{line}");
    }
    println!(
        "{}",
        serde_json::json!({"budget": budget, "manifold": manifold, "closed": closed,
            "with_slivers": thin, "total": total})
    );
    Ok(())
}
