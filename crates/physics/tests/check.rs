//! Each row of `physics check` as a test (docs/physics.md), plus the floating
//! conductor, the input errors and determinism.

use glam::DVec3;
use proximity3d_geometry::TriMesh;
use proximity3d_physics::conductor::{check_apart, Conductor};
use proximity3d_physics::shapes::{cube, icosphere, plate};
use proximity3d_physics::{check, maxwell, PhysicsError, EPSILON_0};

fn assert_row(r: &check::CheckRow) {
    println!(
        "{} ({} panels): {:.6} against {:.6}, {:.3} %",
        r.case,
        r.panels,
        r.value,
        r.reference,
        100.0 * r.error
    );
    assert!(
        r.passed,
        "{}: {} against {} ({:.3} % > {:?})",
        r.case,
        r.value,
        r.reference,
        100.0 * r.error,
        r.tolerance
    );
}

#[test]
fn isolated_sphere_converges_to_4_pi_eps0_r() {
    let rows = check::sphere_rows(&check::SPHERE_LEVELS).unwrap();
    for r in &rows {
        assert_row(r);
    }
    // Flat panels inscribed in the sphere: the error falls about 4× per level.
    for w in rows.windows(2) {
        assert!(
            w[1].error < w[0].error / 3.0,
            "{} → {}",
            w[0].error,
            w[1].error
        );
        assert!(
            w[1].value < 1.0,
            "inscribed panels give less than the sphere"
        );
    }
}

#[test]
fn unit_cube() {
    assert_row(&check::cube_row(12).unwrap());
}

#[test]
fn unit_square_plate() {
    assert_row(&check::plate_row(24).unwrap());
}

#[test]
fn two_spheres_lekner() {
    for r in check::two_sphere_rows(3).unwrap() {
        assert_row(&r);
    }
}

#[test]
fn matrix_properties() {
    assert_row(&check::matrix_row().unwrap());
}

#[test]
fn floating_sphere_is_the_schur_complement() {
    let a = Conductor::closed("a", icosphere(DVec3::ZERO, 1.0, 3), 0).unwrap();
    let b = Conductor::closed("b", icosphere(DVec3::X * 3.0, 1.0, 3), 1).unwrap();
    let c = maxwell(&[a, b], 1.0).unwrap();
    let f = c.with_floating(&[1]).unwrap();
    assert_eq!(f.matrix.len(), 1);
    let unit = 4.0 * std::f64::consts::PI * EPSILON_0;
    // Lekner's C11 − C12²/C22 = 1.014221 · 4π ε₀ a.
    let want = 1.146_287 - 0.389_083f64.powi(2) / 1.146_287;
    let got = f.matrix[0][0] / unit;
    assert!((got - want).abs() / want < 0.01, "{got} against {want}");
    // A floating neighbour raises the capacitance over the isolated sphere's 1.
    assert!(got > 1.0 && got < c.matrix[0][0] / unit);
    assert!(c.with_floating(&[2]).is_err());
}

#[test]
fn permittivity_scales_linearly() {
    let s = || vec![Conductor::closed("s", icosphere(DVec3::ZERO, 0.01, 2), 0).unwrap()];
    let c1 = maxwell(&s(), 1.0).unwrap().matrix[0][0];
    let c3 = maxwell(&s(), 3.0).unwrap().matrix[0][0];
    assert!((c3 / c1 - 3.0).abs() < 1e-12);
    // A 1 cm sphere: about 1.11 pF.
    assert!((c1 - 1.1127e-12).abs() < 0.02e-12, "{c1}");
    assert!(maxwell(&s(), 0.5).is_err());
    assert!(maxwell(&s(), f64::NAN).is_err());
}

#[test]
fn bad_inputs_are_refused_with_their_element() {
    // Not closed: a sphere with one face removed.
    let mut open = icosphere(DVec3::ZERO, 1.0, 1);
    open.faces.pop();
    let e = Conductor::closed("open.ply", open, 4).unwrap_err();
    assert!(
        matches!(
            e,
            PhysicsError::NotClosed {
                conductor: 4,
                boundary: 3,
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("open.ply"));
    // A zero-area panel, named by its index.
    let mut flat = plate(1.0, 2, false);
    flat.faces[5] = [0, 0, 1];
    let e = Conductor::sheet("flat", flat, 0).unwrap_err();
    assert!(e.to_string().contains("panel 5"), "{e}");
    // A non-finite corner.
    let mut nan = plate(1.0, 2, false);
    nan.vertices[1].x = f64::NAN;
    assert!(Conductor::sheet("nan", nan, 0).is_err());
    // Empty.
    let empty = TriMesh {
        vertices: vec![],
        faces: vec![],
    };
    assert!(matches!(
        Conductor::sheet("e", empty, 0),
        Err(PhysicsError::Empty { .. })
    ));
    // Overlapping and touching conductors.
    let a = Conductor::closed("a", icosphere(DVec3::ZERO, 1.0, 2), 0).unwrap();
    let b = Conductor::closed("b", icosphere(DVec3::X * 1.5, 1.0, 2), 1).unwrap();
    let e = check_apart(&[a.clone(), b], 1e-6).unwrap_err();
    assert!(matches!(e, PhysicsError::Touching { .. }), "{e}");
    let inner = Conductor::closed("inner", icosphere(DVec3::ZERO, 0.5, 1), 1).unwrap();
    let e = check_apart(&[a.clone(), inner], 1e-6).unwrap_err();
    assert!(e.to_string().contains("inside"), "{e}");
    let far = Conductor::closed("far", icosphere(DVec3::X * 3.0, 1.0, 2), 1).unwrap();
    check_apart(&[a.clone(), far], 1e-6).unwrap();
    // The same surface twice: singular, refused rather than answered.
    let e = maxwell(&[a.clone(), a], 1.0).unwrap_err();
    assert!(matches!(e, PhysicsError::Singular { .. }), "{e}");
}

#[test]
fn same_numbers_at_one_and_two_threads() {
    let run = |threads| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let a = Conductor::closed("a", icosphere(DVec3::ZERO, 1.0, 3), 0).unwrap();
            let b = Conductor::closed("b", cube(1.0, 8, true), 1).unwrap();
            let b = Conductor {
                mesh: b.mesh.clone(),
                ..b
            };
            let mut m = b.mesh.clone();
            for v in &mut m.vertices {
                *v += DVec3::X * 2.5;
            }
            let b = Conductor::closed("b", m, 1).unwrap();
            maxwell(&[a, b], 1.0).unwrap().matrix
        })
    };
    assert_eq!(run(1), run(2));
}
