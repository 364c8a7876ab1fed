//! Force closure and the Ferrari–Canny ε against hand-computed cases.

use glam::DVec3;
use proximity3d_grasp::{ferrari_canny, wrenches, Contact, Gripper, Wrench};

/// ±e_i: the cross-polytope, whose facets x·s = 1 (s ∈ {±1}⁶) lie 1/√6 from the origin.
fn cross_polytope(scale: f64, shift: f64) -> Vec<Wrench> {
    let mut w = Vec::new();
    for i in 0..6 {
        for s in [-1.0, 1.0] {
            let mut x = [shift; 6];
            x[i] += s * scale;
            w.push(x);
        }
    }
    w
}

#[test]
fn epsilon_of_the_cross_polytope_is_one_over_root_six() {
    let e = ferrari_canny(&cross_polytope(1.0, 0.0)).unwrap().unwrap();
    assert!((e - 1.0 / 6f64.sqrt()).abs() < 1e-12, "{e}");
    let e2 = ferrari_canny(&cross_polytope(2.0, 0.0)).unwrap().unwrap();
    assert!((e2 - 2.0 / 6f64.sqrt()).abs() < 1e-12, "{e2}");
    // Shifted so that a facet passes through the origin, then beyond it.
    assert_eq!(
        ferrari_canny(&cross_polytope(1.0, -1.0 / 6.0)).unwrap(),
        None
    );
    assert_eq!(ferrari_canny(&cross_polytope(1.0, -0.3)).unwrap(), None);
    // A shift inside keeps closure, with the nearest facet closer.
    let e3 = ferrari_canny(&cross_polytope(1.0, 0.05)).unwrap().unwrap();
    assert!(
        (e3 - (1.0 - 6.0 * 0.05) / 6f64.sqrt()).abs() < 1e-12,
        "{e3}"
    );
}

#[test]
fn too_few_or_flat_wrench_sets_have_no_closure() {
    let mut flat = cross_polytope(1.0, 0.0);
    for x in &mut flat {
        x[5] = 0.0;
    }
    assert_eq!(ferrari_canny(&flat).unwrap(), None);
    assert_eq!(ferrari_canny(&cross_polytope(1.0, 0.0)[..6]).unwrap(), None);
    let mut nan = cross_polytope(1.0, 0.0);
    nan[3][2] = f64::NAN;
    assert!(ferrari_canny(&nan).is_err());
}

fn grasp(contacts: &[Contact], mu: f64, radius: f64) -> Option<f64> {
    let g = Gripper {
        friction: mu,
        ..Gripper::default()
    };
    let w = wrenches(
        contacts,
        DVec3::ZERO,
        g.friction,
        g.cone_edges,
        g.patch_radius,
        radius,
    )
    .unwrap();
    ferrari_canny(&w).unwrap()
}

#[test]
fn a_sphere_is_held_with_friction_and_never_without() {
    let r = 0.03;
    let pinch = [
        Contact {
            point: DVec3::X * r,
            normal: -DVec3::X,
        },
        Contact {
            point: -DVec3::X * r,
            normal: DVec3::X,
        },
    ];
    assert_eq!(grasp(&pinch, 0.0, r), None);
    let e = grasp(&pinch, 0.5, r).expect("μ = 0.5 holds a sphere");
    assert!(e > 0.0);
    // More friction, a better grasp.
    assert!(grasp(&pinch, 0.8, r).unwrap() > e);
}

#[test]
fn a_box_is_held_across_opposite_faces_not_across_adjacent_ones() {
    let h = 0.02;
    for offset in [DVec3::ZERO, DVec3::new(0.0, 0.008, -0.005)] {
        let across = [
            Contact {
                point: DVec3::X * h + offset,
                normal: -DVec3::X,
            },
            Contact {
                point: -DVec3::X * h + offset,
                normal: DVec3::X,
            },
        ];
        assert!(
            grasp(&across, 0.5, h * 3f64.sqrt()).is_some(),
            "offset {offset}"
        );
    }
    // Normals 90° apart, beyond the friction cones' 2·atan(0.5) = 53°.
    let adjacent = [
        Contact {
            point: DVec3::X * h,
            normal: -DVec3::X,
        },
        Contact {
            point: DVec3::Y * h,
            normal: -DVec3::Y,
        },
    ];
    assert_eq!(grasp(&adjacent, 0.5, h * 3f64.sqrt()), None);
}

#[test]
fn bad_contacts_are_named() {
    let c = [Contact {
        point: DVec3::ZERO,
        normal: DVec3::ZERO,
    }];
    let e = wrenches(&c, DVec3::ZERO, 0.5, 8, 0.005, 0.05)
        .unwrap_err()
        .to_string();
    assert!(e.contains("contacts[0].normal"), "{e}");
    assert!(wrenches(&[], DVec3::ZERO, -1.0, 8, 0.005, 0.05).is_err());
    assert!(wrenches(&[], DVec3::ZERO, 0.5, 2, 0.005, 0.05).is_err());
    assert!(wrenches(&[], DVec3::ZERO, 0.5, 8, 0.005, 0.0).is_err());
}

#[test]
fn the_order_of_the_wrenches_does_not_matter() {
    let r = 0.03;
    let pinch = [
        Contact {
            point: DVec3::new(r, 0.004, 0.0),
            normal: -DVec3::X,
        },
        Contact {
            point: DVec3::new(-r, 0.004, 0.0),
            normal: DVec3::X,
        },
    ];
    let mut w = wrenches(&pinch, DVec3::ZERO, 0.5, 8, 0.005, r).unwrap();
    let a = ferrari_canny(&w).unwrap().unwrap();
    w.reverse();
    let b = ferrari_canny(&w).unwrap().unwrap();
    assert!((a - b).abs() < 1e-12 * a, "{a} against {b}");
}

/// ε by brute force for points in general position: every 6-subset's hyperplane
/// n·x = 1 that has all points on the origin's side is a facet, at 1/|n|; one
/// with all points beyond it separates the origin.
fn brute_epsilon(w: &[Wrench]) -> Option<f64> {
    use nalgebra::{Matrix6, Vector6};
    let n = w.len();
    let mut eps = f64::INFINITY;
    let mut s: Vec<usize> = (0..6).collect();
    loop {
        let a = Matrix6::from_fn(|r, c| w[s[r]][c]);
        if let Some(normal) = a.lu().solve(&Vector6::repeat(1.0)) {
            let side: Vec<f64> = w
                .iter()
                .map(|x| normal.dot(&Vector6::from_row_slice(x)))
                .collect();
            if side.iter().all(|&d| d <= 1.0 + 1e-9) {
                eps = eps.min(1.0 / normal.norm());
            } else if side.iter().all(|&d| d >= 1.0 - 1e-9) {
                return None;
            }
        }
        let mut i = 6;
        loop {
            if i == 0 {
                return eps.is_finite().then_some(eps);
            }
            i -= 1;
            if s[i] < n - 6 + i {
                s[i] += 1;
                for j in i + 1..6 {
                    s[j] = s[j - 1] + 1;
                }
                break;
            }
        }
    }
}

#[test]
fn epsilon_matches_brute_force_on_random_wrench_sets() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let (mut inside, mut outside) = (0, 0);
    for _ in 0..40 {
        let shift: f64 = rng.random_range(-0.6..0.6);
        let w: Vec<Wrench> = (0..13)
            .map(|_| {
                std::array::from_fn(|k| {
                    rng.random_range(-1.0..1.0) + if k == 0 { shift } else { 0.0 }
                })
            })
            .collect();
        let got = ferrari_canny(&w).unwrap();
        let want = brute_epsilon(&w);
        match (got, want) {
            (Some(a), Some(b)) => {
                assert!((a - b).abs() < 1e-9, "{a} against {b}");
                inside += 1;
            }
            (None, None) => outside += 1,
            _ => panic!("qhull {got:?}, brute force {want:?}"),
        }
    }
    // Both outcomes are exercised.
    assert!(
        inside >= 5 && outside >= 5,
        "{inside} inside, {outside} outside"
    );
}
