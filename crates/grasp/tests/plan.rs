//! The planner and the judge: boxes, spheres, a collision, objects too wide,
//! execution consistent with planning, and bad meshes.

use glam::DVec3;
use proximity3d_geometry::procedural::{generate_nth, mesh_sdf, ProceduralOptions};
use proximity3d_geometry::sdf::Sdf;
use proximity3d_geometry::TriMesh;
use proximity3d_grasp::{
    judge, plan, GraspError, GraspFrame, GraspObject, Gripper, Outcome, PlanOptions,
};

fn cuboid(x: f64, y: f64, z: f64) -> GraspObject {
    let h = DVec3::new(x, y, z) / 2.0;
    GraspObject::new("box", TriMesh::cuboid(-h, h)).unwrap()
}

#[test]
fn a_box_is_grasped_across_opposite_faces_in_force_closure() {
    let object = cuboid(0.05, 0.04, 0.03);
    let g = Gripper::default();
    let opts = PlanOptions {
        robust: 6,
        ..PlanOptions::default()
    };
    let (grasps, report) = plan(&object, &g, &opts).unwrap();
    assert!(grasps.len() >= 5, "{report:?}");
    for gr in &grasps {
        assert!(gr.force_closure && gr.epsilon >= g.min_epsilon, "{gr:?}");
        // Across a pair of opposite faces: the axis near a box axis, the width that
        // box side, the contacts on opposite faces.
        let a = DVec3::from(gr.axis).abs();
        let k = if a.x > a.y && a.x > a.z {
            0
        } else if a.y > a.z {
            1
        } else {
            2
        };
        assert!(a[k] > g.cone_cos(), "{gr:?}");
        let side = [0.05, 0.04, 0.03][k];
        // The jaw opening at first touch: the side, plus what a slightly tilted pad
        // leaves.
        assert!((gr.width - side).abs() < 0.002, "{gr:?}");
        let (c0, c1) = (DVec3::from(gr.contacts[0]), DVec3::from(gr.contacts[1]));
        assert!((c0[k] - side / 2.0).abs() < 1e-6 || (c0[k] + side / 2.0).abs() < 1e-6);
        assert!((c0[k] + c1[k]).abs() < 1e-6, "{c0} {c1}");
    }
    // Best first: by robust ε in the pool, then by ε.
    let pooled = grasps
        .iter()
        .take_while(|x| x.robust_epsilon.is_some())
        .count();
    assert!(pooled > 0);
    assert!(grasps[pooled..].iter().all(|x| x.robust_epsilon.is_none()));
    assert!(grasps[..pooled]
        .windows(2)
        .all(|w| w[0].robust_epsilon >= w[1].robust_epsilon));
    assert!(grasps[pooled..]
        .windows(2)
        .all(|w| w[0].epsilon >= w[1].epsilon));
    // Seeded: the same plan twice.
    assert_eq!(plan(&object, &g, &opts).unwrap().0, grasps);
    // Without the robust ranking: by ε alone, and none has a robust ε.
    let plain = plan(&object, &g, &PlanOptions::default()).unwrap().0;
    assert!(plain.iter().all(|x| x.robust_epsilon.is_none()));
    assert!(plain.windows(2).all(|w| w[0].epsilon >= w[1].epsilon));
}

#[test]
fn the_robust_epsilon_is_the_mean_epsilon_around_the_frame() {
    let object = cuboid(0.05, 0.04, 0.03);
    let g = Gripper::default();
    let at = |shift: f64, tilt: f64| {
        let opts = PlanOptions {
            robust: 6,
            robust_shift: shift,
            robust_tilt: tilt,
            ..PlanOptions::default()
        };
        plan(&object, &g, &opts).unwrap().0
    };
    // Copies that do not move are the frame itself.
    for gr in at(0.0, 0.0).iter().filter(|x| x.robust_epsilon.is_some()) {
        assert!(
            (gr.robust_epsilon.unwrap() - gr.epsilon).abs() < 1e-12,
            "{gr:?}"
        );
    }
    // Tilted past the friction cone's half-angle (26.6° at μ = 0.5), most
    // copies slip: the robust ε falls well below ε.
    let tilted: Vec<_> = at(0.005, 40.0)
        .into_iter()
        .filter(|x| x.robust_epsilon.is_some())
        .collect();
    assert!(!tilted.is_empty());
    let mean = |f: &dyn Fn(&proximity3d_grasp::Grasp) -> f64| {
        tilted.iter().map(f).sum::<f64>() / tilted.len() as f64
    };
    let (robust, plain) = (mean(&|x| x.robust_epsilon.unwrap()), mean(&|x| x.epsilon));
    assert!(robust < 0.8 * plain, "{robust} against {plain}");
}

#[test]
fn deformed_copies_are_smooth_seeded_and_sized_by_sigma() {
    use proximity3d_grasp::deform::deformed_copies;
    let ball = GraspObject::new("ball", mesh_sdf(&Sdf::Sphere { r: 1.0 }, 40, 0.06)).unwrap();
    let sigma = 0.001;
    let copies = deformed_copies(&ball, 3, sigma, 5).unwrap();
    assert_eq!(copies.len(), 3);
    let c = ball.center_of_mass;
    let mut spreads = Vec::new();
    for copy in &copies {
        assert_eq!(copy.mesh().faces, ball.mesh().faces);
        // On a sphere the displacement along the normal is the change of radius.
        let d: Vec<f64> = copy
            .mesh()
            .vertices
            .iter()
            .zip(&ball.mesh().vertices)
            .map(|(a, b)| a.distance(c) - b.distance(c))
            .collect();
        let rms = (d.iter().map(|x| x * x).sum::<f64>() / d.len() as f64).sqrt();
        spreads.push(rms);
        // Smooth: neighbouring vertices move alike (an edge is ~1.5 mm here, the
        // waves' lengths 3–12 cm; independent noise of the same σ would differ
        // by ~1.4σ between neighbours).
        for f in &copy.mesh().faces {
            let (a, b) = (d[f[0] as usize], d[f[1] as usize]);
            assert!((a - b).abs() < 0.6 * sigma, "{a} against {b}");
        }
    }
    let mean = spreads.iter().sum::<f64>() / spreads.len() as f64;
    assert!(mean > 0.3 * sigma && mean < 2.0 * sigma, "{spreads:?}");
    // Seeded, and different from one copy to the next.
    let again = deformed_copies(&ball, 3, sigma, 5).unwrap();
    assert_eq!(again[1].mesh().vertices, copies[1].mesh().vertices);
    assert_ne!(copies[0].mesh().vertices, copies[1].mesh().vertices);
    // σ = 0 leaves the mesh as it is.
    let still = deformed_copies(&ball, 1, 0.0, 5).unwrap();
    assert_eq!(still[0].mesh().vertices, ball.mesh().vertices);
}

#[test]
fn shape_copies_rank_the_pool_by_the_mean_epsilon_over_them() {
    let object = cuboid(0.05, 0.04, 0.03);
    let g = Gripper::default();
    let at = |sigma: f64| {
        let opts = PlanOptions {
            shape_copies: 4,
            shape_sigma: sigma,
            ..PlanOptions::default()
        };
        plan(&object, &g, &opts).unwrap().0
    };
    // Undeformed copies are the proxy itself: the robust ε is ε.
    let same = at(0.0);
    assert!(same.iter().any(|x| x.robust_epsilon.is_some()));
    for gr in same.iter().filter(|x| x.robust_epsilon.is_some()) {
        assert!(
            (gr.robust_epsilon.unwrap() - gr.epsilon).abs() < 1e-12,
            "{gr:?}"
        );
    }
    // Copies bent by 3 mm are not the box: some grasps fail or weaken on them.
    let bent = at(0.003);
    let pooled: Vec<_> = bent.iter().filter(|x| x.robust_epsilon.is_some()).collect();
    assert!(!pooled.is_empty());
    assert!(pooled
        .windows(2)
        .all(|w| w[0].robust_epsilon >= w[1].robust_epsilon));
    assert!(
        pooled
            .iter()
            .any(|x| x.robust_epsilon.unwrap() < x.epsilon - 1e-9),
        "{pooled:?}"
    );
    // A σ that is not a length is refused by name.
    let bad = PlanOptions {
        shape_copies: 1,
        shape_sigma: f64::NAN,
        ..PlanOptions::default()
    };
    let e = plan(&object, &g, &bad).unwrap_err().to_string();
    assert!(e.contains("shape_sigma"), "{e}");
}

#[test]
fn a_sphere_needs_friction() {
    let ball = mesh_sdf(&Sdf::Sphere { r: 1.0 }, 40, 0.06);
    let object = GraspObject::new("ball", ball).unwrap();
    let slippery = Gripper {
        friction: 0.0,
        ..Gripper::default()
    };
    let (none, report) = plan(&object, &slippery, &PlanOptions::default()).unwrap();
    assert!(none.is_empty(), "{none:?}");
    assert!(report.candidates > 0, "{report:?}");
    let (some, _) = plan(&object, &Gripper::default(), &PlanOptions::default()).unwrap();
    assert!(!some.is_empty());
    // The pads touch where the normal is along the axis: contacts opposite
    // through the centre, about 60 mm apart.
    for gr in &some {
        let (c0, c1) = (DVec3::from(gr.contacts[0]), DVec3::from(gr.contacts[1]));
        assert!(
            (c0 + c1).length() < 0.003 && (gr.width - 0.06).abs() < 0.003,
            "{gr:?}"
        );
    }
}

#[test]
fn the_palm_hitting_the_object_is_a_collision() {
    let object = cuboid(0.06, 0.06, 0.1);
    let g = Gripper::default();
    let at = |z: f64| GraspFrame {
        center: DVec3::new(0.0, 0.0, z),
        axis: DVec3::X,
        approach: DVec3::Z,
    };
    // From below with the jaws at mid-height the palm (60 − 19 = 41 mm behind the
    // centre) is inside the block, whose bottom is 50 mm down.
    assert_eq!(
        judge(&object, &at(0.0), &g).unwrap().outcome,
        Outcome::Collision
    );
    // Low enough that the palm stays under the cube: a grasp.
    let low = judge(&object, &at(-0.015), &g).unwrap();
    assert_eq!(low.outcome, Outcome::Success, "{low:?}");
    // A block wider than the open jaw (85 mm) along the axis: a finger lands on it.
    let wide = cuboid(0.1, 0.03, 0.03);
    assert_eq!(
        judge(&wide, &at(0.0), &g).unwrap().outcome,
        Outcome::Collision
    );
    // Beside the object: nothing between the jaws.
    let away = GraspFrame {
        center: DVec3::new(0.0, 0.2, 0.0),
        ..at(0.0)
    };
    assert_eq!(
        judge(&object, &away, &g).unwrap().outcome,
        Outcome::NoContact
    );
}

#[test]
fn an_object_wider_than_the_opening_everywhere_has_no_grasp() {
    let (grasps, report) = plan(
        &cuboid(0.1, 0.1, 0.1),
        &Gripper::default(),
        &PlanOptions::default(),
    )
    .unwrap();
    assert!(grasps.is_empty(), "{grasps:?}");
    assert_eq!(report.pairs, 0, "{report:?}");
}

#[test]
fn grasps_planned_on_the_truth_succeed_when_executed_on_it() {
    let opts = ProceduralOptions {
        resolution: 48,
        size: 0.08,
        rotate: true,
    };
    let fine = ProceduralOptions {
        resolution: 72,
        ..opts
    };
    let g = Gripper::default();
    let (mut planned, mut held, mut held_fine) = (0, 0, 0);
    for index in 0..8 {
        let (family, mesh) = generate_nth(11, index, &opts);
        let truth = GraspObject::new("truth", mesh).unwrap();
        // The same shape meshed finer: the judge must not hinge on tessellation.
        let remeshed = GraspObject::new("fine", generate_nth(11, index, &fine).1).unwrap();
        let (grasps, report) = plan(&truth, &g, &PlanOptions::default()).unwrap();
        println!("{family:?}: {} grasps, {report:?}", grasps.len());
        for gr in &grasps {
            planned += 1;
            let j = judge(&truth, &gr.frame(), &g).unwrap();
            held += (j.outcome == Outcome::Success) as usize;
            let e = j.epsilon.unwrap_or(0.0);
            assert!((e - gr.epsilon).abs() < 1e-9, "{e} against {}", gr.epsilon);
            let f = judge(&remeshed, &gr.frame(), &g).unwrap();
            held_fine += (f.outcome == Outcome::Success) as usize;
        }
    }
    println!("{held} and {held_fine} of {planned}");
    assert!(planned >= 40, "{planned}");
    assert!(held as f64 >= 0.95 * planned as f64, "{held} of {planned}");
    assert!(
        held_fine as f64 >= 0.8 * planned as f64,
        "{held_fine} of {planned}"
    );
}

#[test]
fn bad_meshes_are_refused_with_their_name() {
    let mut open = TriMesh::cuboid(DVec3::ZERO, DVec3::ONE * 0.03);
    open.faces.pop();
    let e = GraspObject::new("open.obj", open).err().unwrap();
    assert!(matches!(e, GraspError::Mesh { .. }), "{e}");
    assert!(
        e.to_string().contains("open.obj") && e.to_string().contains("boundary"),
        "{e}"
    );
    let mut nan = TriMesh::cuboid(DVec3::ZERO, DVec3::ONE * 0.03);
    nan.vertices[3].y = f64::NAN;
    let e = GraspObject::new("nan.ply", nan).err().unwrap().to_string();
    assert!(e.contains("nan.ply") && e.contains("vertex 3"), "{e}");
    let bad = Gripper {
        max_opening: -1.0,
        ..Gripper::default()
    };
    let e = plan(&cuboid(0.03, 0.03, 0.03), &bad, &PlanOptions::default()).unwrap_err();
    assert!(e.to_string().contains("max_opening"), "{e}");
}

#[test]
fn outcome_names_are_their_serialised_names() {
    use Outcome::*;
    for o in [
        Success, Collision, NoContact, OffPad, Slips, NoClosure, Weak,
    ] {
        assert_eq!(serde_json::to_value(o).unwrap(), o.name());
    }
}
