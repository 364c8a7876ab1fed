//! Measurement-consistent refinement: the lattice against brute force, the
//! forward model against the simulator and its own finite differences, and a
//! refinement of the bundled network's latent on perturbed fields.

use glam::DVec3;
use proximity3d_geometry::metrics::{evaluate, MetricOptions};
use proximity3d_geometry::procedural::{generate, Family, ProceduralOptions};
use proximity3d_geometry::TriMesh;
use proximity3d_model::prior::model::Prior;
use proximity3d_model::recon::refine::{
    certified_free, channel_gains, misfit, refine, without_empty, LatticeForward, Measured, Misfit,
    RefineConfig, SdfLattice,
};
use proximity3d_model::recon::Reconstructor;
use proximity3d_sensor::{Pose, SensingManifold};
use proximity3d_sim::response::{GeometricPrior, GeometricPriorConfig, Scene};
use proximity3d_sim::scanner::{object_key, ScanConfig, Scanner};

/// A lattice holding the truncated SDF of a sphere of radius `r` at the origin.
fn sphere_lattice(res: usize, r: f64, tau: f64) -> SdfLattice {
    let n = res + 1;
    let h = 0.14 / res as f64;
    let origin = DVec3::splat(-0.07);
    let mut values = Vec::with_capacity(n * n * n);
    for c in 0..n {
        for b in 0..n {
            for a in 0..n {
                let p = origin + h * DVec3::new(a as f64, b as f64, c as f64);
                values.push(((p.length() - r).clamp(-tau, tau)) as f32);
            }
        }
    }
    SdfLattice::dense(n, h, origin, values)
}

#[test]
fn the_trilinear_sample_interpolates_the_vertices_and_its_gradient_is_the_derivative() {
    let lat = sphere_lattice(16, 0.04, 0.02);
    // At a vertex the sample is the vertex's value.
    let idx = 5 + 17 * (7 + 17 * 9);
    let s = lat.sample(lat.vertex(idx)).unwrap();
    assert!((s.value - lat.values[idx] as f64).abs() < 1e-6);
    // Inside a cell, the gradient is the central difference of the sample.
    let p = DVec3::new(0.013, -0.021, 0.027);
    let s = lat.sample(p).unwrap();
    let e = 1e-6;
    for k in 0..3 {
        let d = DVec3::from_array(std::array::from_fn(|i| if i == k { e } else { 0.0 }));
        let fd = (lat.sample(p + d).unwrap().value - lat.sample(p - d).unwrap().value) / (2.0 * e);
        assert!(
            (fd - s.grad[k]).abs() < 1e-4,
            "axis {k}: {fd} against {}",
            s.grad[k]
        );
    }
    assert!((s.weights.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    assert!(lat.sample(DVec3::splat(0.08)).is_none());
}

#[test]
fn the_lattice_forward_model_matches_the_simulator_on_a_sphere() {
    let (r, tau) = (0.035, 0.0175);
    let lat = sphere_lattice(96, r, tau);
    let mut mesh = generate(
        Family::Sphere,
        0,
        &ProceduralOptions {
            resolution: 96,
            ..Default::default()
        },
    );
    mesh.normalize(2.0 * r).unwrap();
    let scene = Scene::new(mesh);
    let sensor = SensingManifold::load("hemisphere").unwrap().0;
    // The dome looking at the sphere from 5–25 mm away, from two sides.
    let poses: Vec<Pose> = [0.012, 0.025]
        .iter()
        .map(|&gap| Pose::new(glam::DMat3::IDENTITY, DVec3::new(0.0, 0.0, -r - gap - 0.05)))
        .collect();
    let fwd = LatticeForward::new(&sensor, &poses, 256, 3, 0.03, tau);
    let sim = GeometricPrior::new(GeometricPriorConfig::default());
    let pred = fwd.fields(&lat);
    let mut worst = 0f64;
    let mut felt = 0;
    for (v, p) in poses.iter().enumerate() {
        let truth = sim.respond_serial(&scene, &sensor, p);
        for (a, b) in pred[v].iter().zip(&truth) {
            worst = worst.max((a - b).abs() as f64);
            felt += (*b > 0.01) as usize;
        }
    }
    assert!(felt > 10, "only {felt} sites felt the sphere");
    assert!(
        worst < 0.03,
        "lattice fields differ from the simulator's by up to {worst}"
    );
}

/// The misfit's lattice gradient against central differences, for `cfg` and
/// the measured field `measured` (one view).
fn check_misfit_gradient(cfg: &RefineConfig, measured: Vec<f32>) {
    let tau = 0.0175;
    let lat = sphere_lattice(32, 0.035, tau);
    let sensor = SensingManifold::load("hemisphere").unwrap().0;
    let poses = vec![Pose::new(
        glam::DMat3::IDENTITY,
        DVec3::new(0.0, 0.0, -0.035 - 0.015 - 0.05),
    )];
    let fwd = LatticeForward::new(&sensor, &poses, 16, 1, 0.03, tau);
    let measured = vec![measured];
    let free = vec![vec![false; sensor.len()]];
    let Misfit {
        fit: f0,
        lattice: grad,
        ..
    } = misfit(&fwd, &lat, &measured, &free, 1.0, cfg);
    // The vertices with the largest gradients, moved one at a time.
    let mut order: Vec<usize> = (0..grad.len()).filter(|&i| grad[i] != 0.0).collect();
    assert!(order.len() > 20, "{} vertices got a gradient", order.len());
    order.sort_by(|&a, &b| grad[b].abs().total_cmp(&grad[a].abs()));
    let mut checked = 0;
    for &i in order.iter().take(8) {
        let e = 1e-5;
        let mut up = sphere_lattice(32, 0.035, tau);
        up.values[i] += e as f32;
        let mut down = sphere_lattice(32, 0.035, tau);
        down.values[i] -= e as f32;
        let fu = misfit(&fwd, &up, &measured, &free, 1.0, cfg).fit;
        let fdn = misfit(&fwd, &down, &measured, &free, 1.0, cfg).fit;
        let fd = (fu - fdn) / (2.0 * e);
        assert!(
            (fd - grad[i]).abs() < 0.1 * grad[i].abs() + 1e-6,
            "vertex {i}: finite difference {fd} against {} (misfit {f0})",
            grad[i]
        );
        checked += 1;
    }
    assert_eq!(checked, 8);
}

#[test]
fn the_misfit_gradient_is_its_finite_difference() {
    let cfg = RefineConfig {
        huber: 10.0,
        hinge: 0.0,
        ..RefineConfig::default()
    };
    let n = SensingManifold::load("hemisphere").unwrap().0.len();
    check_misfit_gradient(&cfg, vec![0.2f32; n]);
}

#[test]
fn the_misfit_gradient_holds_with_fitted_gains() {
    // With the gains at the misfit's minimum, the shape's gradient is the
    // misfit's with the gains held: the finite differences refit them.
    let cfg = RefineConfig {
        huber: 10.0,
        hinge: 0.0,
        gains: true,
        gain_prior: 0.01,
        ..RefineConfig::default()
    };
    let n = SensingManifold::load("hemisphere").unwrap().0.len();
    let measured = (0..n).map(|j| 0.1 + 0.002 * (j % 50) as f32).collect();
    check_misfit_gradient(&cfg, measured);
}

#[test]
fn the_misfit_gradient_in_each_pose_is_its_finite_difference() {
    let tau = 0.0175;
    let lat = sphere_lattice(32, 0.035, tau);
    let sensor = SensingManifold::load("hemisphere").unwrap().0;
    let given = Pose::new(
        glam::DMat3::from_rotation_y(0.15),
        DVec3::new(0.004, -0.002, -0.035 - 0.013 - 0.05),
    );
    let measured = vec![(0..sensor.len())
        .map(|j| 0.1 + 0.002 * (j % 50) as f32)
        .collect::<Vec<f32>>()];
    let free = vec![vec![false; sensor.len()]];
    let cfg = RefineConfig {
        huber: 10.0,
        hinge: 0.0,
        ..RefineConfig::default()
    };
    let at = |p: Pose| {
        let fwd = LatticeForward::new(&sensor, &[p], 16, 1, 0.03, tau);
        misfit(&fwd, &lat, &measured, &free, 1.0, &cfg)
    };
    let grad = at(given).poses[0];
    assert!(
        grad.iter().any(|g| g.abs() > 1e-3),
        "no pose gradient: {grad:?}"
    );
    for d in 0..6 {
        let e = if d < 3 { 1e-5 } else { 1e-4 };
        let moved = |s: f64| {
            let mut v = [0.0; 3];
            v[d % 3] = s * e;
            let v = DVec3::from(v);
            if d < 3 {
                Pose::new(given.rotation, given.translation + v)
            } else {
                let turn = glam::DMat3::from_axis_angle(v.normalize(), v.length());
                Pose::new(turn * given.rotation, given.translation)
            }
        };
        let fd = (at(moved(1.0)).fit - at(moved(-1.0)).fit) / (2.0 * e);
        // Shifts (m) and turns (rad) have their own scales.
        let group = if d < 3 { &grad[..3] } else { &grad[3..] };
        let scale = group.iter().fold(0f64, |a, g| a.max(g.abs()));
        assert!(
            scale > 1e-4,
            "component {d}: no gradient in its group {grad:?}"
        );
        assert!(
            (fd - grad[d]).abs() < 0.1 * grad[d].abs() + 0.02 * scale,
            "pose component {d}: finite difference {fd} against {}",
            grad[d]
        );
    }
}

#[test]
fn fitted_gains_find_a_scaled_and_a_dead_channel() {
    let tau = 0.0175;
    let lat = sphere_lattice(32, 0.035, tau);
    let sensor = SensingManifold::load("hemisphere").unwrap().0;
    let poses: Vec<Pose> = (0..6)
        .map(|k| {
            let a = k as f64 * 0.3;
            Pose::new(
                glam::DMat3::from_rotation_x(0.2 * a),
                DVec3::new(0.004 * a, 0.0, -0.035 - 0.012 - 0.05),
            )
        })
        .collect();
    let fwd = LatticeForward::new(&sensor, &poses, 32, 1, 0.03, tau);
    let clean: Vec<Vec<f64>> = fwd
        .fields(&lat)
        .iter()
        .map(|v| v.iter().map(|&g| g as f64).collect())
        .collect();
    // The channel that feels most, read 20 % high; the next one dead.
    let felt: Vec<f64> = (0..sensor.len())
        .map(|j| clean.iter().map(|v| v[j]).sum())
        .collect();
    let mut order: Vec<usize> = (0..sensor.len()).collect();
    order.sort_by(|&a, &b| felt[b].total_cmp(&felt[a]));
    let (hot, dead) = (order[0], order[1]);
    assert!(
        felt[dead] > 0.5,
        "the sphere is barely felt ({})",
        felt[dead]
    );
    let measured: Vec<Vec<f32>> = clean
        .iter()
        .map(|v| {
            v.iter()
                .enumerate()
                .map(|(j, &g)| match j {
                    j if j == hot => 1.2 * g as f32,
                    j if j == dead => 0.0,
                    _ => g as f32,
                })
                .collect()
        })
        .collect();
    let cfg = RefineConfig {
        gains: true,
        gain_prior: 1e-4,
        ..RefineConfig::default()
    };
    let a = channel_gains(&clean, &measured, &cfg);
    assert!(
        (a[hot] - 1.2).abs() < 0.01,
        "gain {} for a 1.2 channel",
        a[hot]
    );
    assert!(a[dead] < 0.01, "gain {} for a dead channel", a[dead]);
    let others = (0..sensor.len()).filter(|&j| j != hot && j != dead);
    assert!(others.clone().all(|j| (a[j] - 1.0).abs() < 1e-6));
    let off = RefineConfig::default();
    assert!(channel_gains(&clean, &measured, &off)
        .iter()
        .all(|&g| g == 1.0));
}

#[test]
fn zero_readings_certify_free_space_unless_their_neighbours_felt_something() {
    let sensor = SensingManifold::load("hemisphere").unwrap().0;
    let mut field = vec![0.0f32; sensor.len()];
    // Site 55 and its four woven neighbours feel something; 44 is far away.
    for j in [45, 54, 56, 65] {
        field[j] = 0.3;
    }
    let free = certified_free(&sensor, &field);
    assert!(!free[55], "a dead channel amid felt ones certifies nothing");
    assert!(!free[45], "a felt site is not free");
    assert!(free[11], "a zero among zeros is free");
}

fn bundled(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../models")
        .join(name)
}

/// A capsule scanned by the bundled model's sensor with 64 views, and the
/// same fields perturbed as a real sensor would (gain spread, noise, dead
/// channels) with jittered poses.
fn scanned(sensor: &SensingManifold) -> (TriMesh, Vec<Pose>, Vec<Vec<f32>>) {
    let mut mesh = generate(
        Family::Capsule,
        4,
        &ProceduralOptions {
            resolution: 64,
            ..Default::default()
        },
    );
    mesh.normalize(0.10).unwrap();
    let gp = GeometricPrior::new(GeometricPriorConfig::default());
    let scanner = Scanner::new(&gp, sensor, ScanConfig::default());
    let views = scanner
        .scan(&Scene::new(mesh.clone()), 0, object_key(&mesh), 64)
        .unwrap();
    // Gain ×(1 ± 0.1) per channel, N(0, 0.01²) per reading, 2 % dead
    // channels, and the poses told to the refinement off by 1° and 1 mm.
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let n = sensor.len();
    let gain: Vec<f64> = (0..n).map(|_| 1.0 + rng.random_range(-0.1..0.1)).collect();
    let dead: Vec<bool> = (0..n).map(|_| rng.random::<f64>() < 0.02).collect();
    let mut normal = || {
        let (u, v): (f64, f64) = (rng.random::<f64>().max(1e-300), rng.random());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    };
    let fields = views
        .iter()
        .map(|v| {
            v.field
                .iter()
                .enumerate()
                .map(|(j, &g)| {
                    let x = g as f64 * gain[j] + 0.01 * normal();
                    if dead[j] {
                        0.0
                    } else {
                        x.clamp(0.0, 1.0) as f32
                    }
                })
                .collect()
        })
        .collect();
    let poses = views
        .iter()
        .map(|v| {
            let axis = DVec3::new(normal(), normal(), normal()).normalize();
            let turn = glam::DMat3::from_axis_angle(axis, 1f64.to_radians());
            let shift = DVec3::new(normal(), normal(), normal()).normalize() * 0.001;
            Pose::new(turn * v.pose.rotation, v.pose.translation + shift)
        })
        .collect();
    (mesh, poses, fields)
}

/// The bundled network's latent for the perturbed capsule scan, ready to be
/// refined.
struct Refinable {
    prior: Prior,
    model: Reconstructor,
    mesh: TriMesh,
    poses: Vec<Pose>,
    fields: Vec<Vec<f32>>,
    z: proximity3d_model::prior::model::Latent,
}

impl Refinable {
    fn new() -> Self {
        let prior = Prior::load(&bundled("prior")).unwrap();
        let model = Reconstructor::load(&bundled("recon-hemisphere-gnomonic")).unwrap();
        let (mesh, poses, fields) = scanned(&model.sensor);
        let scans = proximity3d_sim::scan_set::ScanSet::from_views(
            &model.sensor,
            "prior",
            poses.clone(),
            fields.clone(),
            Default::default(),
        );
        let views: Vec<usize> = (0..poses.len()).collect();
        let z = model.predict(&scans, &views).latent;
        Refinable {
            prior,
            model,
            mesh,
            poses,
            fields,
            z,
        }
    }

    /// The refined latent and its report, on `threads` threads.
    fn run(
        &self,
        cfg: &RefineConfig,
        threads: usize,
    ) -> (
        proximity3d_model::prior::model::Latent,
        proximity3d_model::recon::RefineReport,
    ) {
        let m = Measured {
            sensor: &self.model.sensor,
            poses: &self.poses,
            fields: &self.fields,
            scale: 1.0,
        };
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| {
                refine(
                    &self.prior,
                    &self.z,
                    &self.model.file.feature_scale.std,
                    &m,
                    cfg,
                    &mut |_, _| {},
                )
                .unwrap()
            })
    }
}

#[test]
fn refinement_lowers_the_misfit_and_the_chamfer_distance_and_is_deterministic() {
    let r = Refinable::new();
    let opts = MetricOptions::default();
    let before = evaluate(&r.prior.decode(&r.z, 96), &r.mesh, &opts)
        .unwrap()
        .cd_l2;
    let cfg = RefineConfig::default();
    let (zr, report) = r.run(&cfg, 2);
    let after = evaluate(&r.prior.decode(&zr, 96), &r.mesh, &opts)
        .unwrap()
        .cd_l2;
    eprintln!("refine: {report:?}; CD {before} → {after}");
    assert!(report.misfit[1] < 0.9 * report.misfit[0], "{report:?}");
    assert!(after < 0.85 * before, "CD {before} → {after}");
    // The same latent at one thread, and again.
    let (z1, _) = r.run(&cfg, 1);
    assert_eq!(z1.features, zr.features);
    assert_eq!(r.run(&cfg, 2).0.features, zr.features);
}

#[test]
fn refining_gains_and_poses_too_is_deterministic_and_stays_near_the_poses_given() {
    let r = Refinable::new();
    let cfg = RefineConfig {
        steps: 12,
        gains: true,
        pose_rotation: 1f64.to_radians(),
        pose_translation: 0.001,
        ..RefineConfig::default()
    };
    let (z2, report) = r.run(&cfg, 2);
    eprintln!("refine with gains and poses: {report:?}");
    assert!(report.misfit[1] < report.misfit[0], "{report:?}");
    let [turn, shift] = report.pose_correction;
    assert!(
        turn > 0.0 && shift > 0.0,
        "the poses did not move: {report:?}"
    );
    assert!(turn < 3.0 && shift < 3.0, "the poses ran off: {report:?}");
    let (z1, r1) = r.run(&cfg, 1);
    assert_eq!(z1.features, z2.features);
    assert_eq!(r1.pose_correction, report.pose_correction);
}

#[test]
fn a_scan_that_felt_nothing_is_refused_not_hallucinated() {
    let prior = Prior::load(&bundled("prior")).unwrap();
    let model = Reconstructor::load(&bundled("recon-hemisphere-gnomonic")).unwrap();
    let sensor = model.sensor.clone();
    let (_, poses, fields) = scanned(&sensor);
    let zeros = vec![vec![0.0f32; sensor.len()]; fields.len()];
    let scans = proximity3d_sim::scan_set::ScanSet::from_views(
        &sensor,
        "prior",
        poses,
        zeros,
        Default::default(),
    );
    let views: Vec<usize> = (0..scans.views()).collect();
    let e = model
        .reconstruct_refined(
            &scans,
            &views,
            &prior,
            64,
            &RefineConfig::default(),
            &mut |_, _| {},
        )
        .err()
        .expect("all-zero fields are refused")
        .to_string();
    assert!(e.contains("felt nothing"), "{e}");
}

#[test]
fn growing_adds_the_likely_empty_cells_at_the_boundary_with_their_predicted_features() {
    use proximity3d_model::prior::model::Latent;
    use proximity3d_model::recon::Prediction;
    use proximity3d_model::{CellState, LatentGrid};
    let grid = LatentGrid::default();
    let w = 2;
    let centre = grid.index(3, 3, 3);
    let mut occupancy = vec![0.0f32; grid.cells()];
    occupancy[centre] = 0.9;
    occupancy[grid.index(4, 3, 3)] = 0.4; // a face neighbour, likely
    occupancy[grid.index(2, 2, 2)] = 0.35; // a corner neighbour, likely
    occupancy[grid.index(2, 3, 3)] = 0.2; // a neighbour, unlikely
    occupancy[grid.index(6, 6, 6)] = 0.45; // likely, but far from the surface
    let pool: Vec<f32> = (0..grid.cells() * w).map(|i| i as f32).collect();
    let p = Prediction {
        latent: Latent::from_cells(grid, vec![centre], pool[centre * w..][..w].to_vec(), w),
        occupancy,
        pool: pool.clone(),
    };
    assert_eq!(
        p.grown(0.5).cells,
        vec![centre],
        "0.5 or more grows nothing"
    );
    let z = p.grown(0.3);
    let mut want = vec![grid.index(2, 2, 2), centre, grid.index(4, 3, 3)];
    want.sort();
    assert_eq!(z.cells, want);
    for (t, &l) in z.cells.iter().enumerate() {
        assert_eq!(&z.features[t * w..(t + 1) * w], &pool[l * w..(l + 1) * w]);
        assert_eq!(z.state[l], CellState::Active);
    }
    assert_eq!(z.state[grid.index(6, 6, 6)], CellState::Outside);
    assert_eq!(z.subset(&[1]).cells, vec![centre]);
}

#[test]
fn shrinking_drops_the_cells_the_surface_left_and_keeps_those_it_may_cross() {
    use proximity3d_model::prior::model::Latent;
    use proximity3d_model::LatentGrid;
    // A sphere of radius 30 mm on the 32-lattice (4.4 mm spacing, so the
    // margin L h √3 / 2 is 5.7 mm).
    let lat = sphere_lattice(32, 0.03, 0.01);
    let grid = LatentGrid::default();
    let crossed = grid.index(5, 4, 4); // x from 17.5 to 35 mm: the surface at 30
    let near = grid.index(6, 4, 4); // 5 mm off the surface: within the margin
    let far = grid.index(7, 7, 7); // empty
    let z = Latent::from_cells(grid, vec![crossed, near, far], vec![0.0; 3], 1);
    let s = without_empty(&z, &lat).expect("the far cell is empty");
    assert_eq!(s.cells, vec![crossed, near]);
    assert!(
        without_empty(&s, &lat).is_none(),
        "nothing more to drop: {:?}",
        s.cells
    );
}

#[test]
fn the_band_lets_the_rays_see_a_sheet_thinner_than_the_lattice() {
    // A 1 mm sheet at z = 2.3 mm, between two planes of the 32-lattice's
    // vertices (4.4 mm apart): every vertex reads positive, so the rays pass
    // through it. Split 4 times in the band (1.1 mm), a vertex lies in it.
    let (z0, half, tau) = (0.0023, 0.0005, 0.01);
    let sheet = |p: DVec3| ((p.z - z0).abs() - half).clamp(-tau, tau);
    let n = 33;
    let h = 0.14 / 32.0;
    let origin = DVec3::splat(-0.07);
    let mut values = Vec::new();
    for c in 0..n {
        for b in 0..n {
            for a in 0..n {
                values.push(sheet(origin + h * DVec3::new(a as f64, b as f64, c as f64)) as f32);
            }
        }
    }
    let coarse = SdfLattice::dense(n, h, origin, values);
    assert!(coarse.values.iter().all(|&v| v > 0.0));
    let mut fine = coarse.banded(4);
    assert_eq!(fine.n, 129);
    // Outside the band the finer lattice is the coarse one's interpolant.
    for p in [DVec3::new(0.01, 0.02, 0.03), DVec3::new(-0.03, 0.0, -0.02)] {
        let (a, b) = (
            coarse.sample(p).unwrap().value,
            fine.sample(p).unwrap().value,
        );
        assert!((a - b).abs() < 1e-6, "{a} against {b} at {p}");
    }
    // The band holds the cells near the sheet, and no cell far from it.
    let zs: Vec<f64> = fine.decoded.iter().map(|&i| fine.vertex(i).z).collect();
    assert!(!zs.is_empty());
    assert!(
        zs.iter().all(|z| (z - z0).abs() < 0.012),
        "{:?}",
        zs.iter().fold(0f64, |m, z| m.max((z - z0).abs()))
    );
    for &i in &fine.decoded.clone() {
        fine.values[i] = sheet(fine.vertex(i)) as f32;
    }
    let fwd = |lat: &SdfLattice| {
        let f = LatticeForward {
            sites: Vec::new(),
            directions: Vec::new(),
            d_max: 0.03,
            far: tau,
            centers: Vec::new(),
        };
        f.cast(lat, DVec3::new(0.001, 0.002, 0.02), DVec3::NEG_Z).t
    };
    assert_eq!(
        fwd(&coarse),
        0.03,
        "the coarse lattice cannot see the sheet"
    );
    let t = fwd(&fine);
    let want = 0.02 - (z0 + half);
    assert!((t - want).abs() < 0.001, "hit at {t}, the sheet at {want}");
}

#[test]
fn refining_on_the_band_with_resampled_rays_lowers_the_misfit_and_is_deterministic() {
    let r = Refinable::new();
    let cfg = RefineConfig {
        steps: 8,
        band: 2,
        ray_resample: true,
        ..RefineConfig::default()
    };
    let (z2, report) = r.run(&cfg, 2);
    eprintln!("refine on the band, rays resampled: {report:?}");
    assert!(report.misfit[1] < report.misfit[0], "{report:?}");
    assert_eq!(r.run(&cfg, 1).0.features, z2.features);
    let bad = RefineConfig { band: 0, ..cfg };
    let m = Measured {
        sensor: &r.model.sensor,
        poses: &r.poses,
        fields: &r.fields,
        scale: 1.0,
    };
    let e = refine(
        &r.prior,
        &r.z,
        &r.model.file.feature_scale.std,
        &m,
        &bad,
        &mut |_, _| {},
    );
    assert!(e.is_err_and(|e| e.to_string().contains("band = 0")));
}
