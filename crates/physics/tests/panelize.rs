//! Panel meshes: decimation to a budget keeps closed surfaces closed, pinched
//! surfaces count as closed and give the capacitance of the touching limit, and
//! an odd edge is refused.

use glam::DVec3;
use proximity3d_geometry::procedural::{generate_nth, ProceduralOptions};
use proximity3d_physics::conductor::{open_edges, slivers, Conductor};
use proximity3d_physics::panelize::to_budget;
use proximity3d_physics::shapes::cube;
use proximity3d_physics::{maxwell, PhysicsError};

fn shifted(mut mesh: proximity3d_geometry::TriMesh, by: DVec3) -> proximity3d_geometry::TriMesh {
    for v in &mut mesh.vertices {
        *v += by;
    }
    mesh
}

#[test]
fn decimated_procedural_shapes_stay_closed_and_within_budget() {
    let opts = ProceduralOptions {
        resolution: 48,
        size: 0.08,
        rotate: true,
    };
    for index in 0..12 {
        let (family, mesh) = generate_nth(7, index, &opts);
        for budget in [60, 200, 700] {
            let out = to_budget(&mesh, budget).unwrap();
            assert_eq!(open_edges(&out), (0, 0), "{family:?} #{index} at {budget}");
            assert_eq!(slivers(&out), 0, "{family:?} #{index} at {budget}");
            assert!(
                out.faces.len() <= budget + budget / 20,
                "{}",
                out.faces.len()
            );
            assert!(
                out.faces.len() >= budget / 2,
                "{family:?}: {}",
                out.faces.len()
            );
            // Every vertex is used.
            let mut used = vec![false; out.vertices.len()];
            out.faces
                .iter()
                .flatten()
                .for_each(|&i| used[i as usize] = true);
            assert!(used.iter().all(|&u| u));
        }
    }
}

#[test]
fn a_pinched_surface_is_closed_and_its_capacitance_is_the_touching_limit() {
    // Two unit cubes sharing the edge x = y = 0.5: four panels meet along it.
    let a = cube(1.0, 6, false);
    let mut pinched = a.clone();
    pinched.append(&shifted(a.clone(), DVec3::new(1.0, 1.0, 0.0)));
    pinched.merge_coincident();
    let r = pinched.report();
    assert!(r.non_manifold_edges > 0 && r.boundary_edges == 0);
    assert_eq!(open_edges(&pinched), (0, 0));
    let one = maxwell(&[Conductor::closed("pinched", pinched, 0).unwrap()], 1.0).unwrap();
    // The same pair a hair apart, as two conductors at one potential: the sum of
    // their Maxwell matrix.
    let gap = 0.01;
    let b = shifted(a.clone(), DVec3::new(1.0 + gap, 1.0 + gap, 0.0));
    let two = maxwell(
        &[
            Conductor::closed("a", a.clone(), 0).unwrap(),
            Conductor::closed("b", b, 1).unwrap(),
        ],
        1.0,
    )
    .unwrap();
    let apart: f64 = two.matrix.iter().flatten().sum();
    let c = one.matrix[0][0];
    assert!((c - apart).abs() / apart < 0.01, "{c} against {apart}");
    // And between one cube and two far apart.
    let single = maxwell(&[Conductor::closed("a", a, 0).unwrap()], 1.0).unwrap();
    assert!(c > single.matrix[0][0] && c < 2.0 * single.matrix[0][0]);
}

#[test]
fn a_fin_on_a_closed_surface_is_refused_by_its_edges() {
    // A cube with one extra triangle standing on an edge: that edge has three
    // panels and the fin two boundary edges.
    let mut fin = cube(1.0, 2, false);
    let [p, q, _] = fin.faces[0];
    let tip = (fin.vertices[p as usize] + fin.vertices[q as usize]) / 2.0 + DVec3::splat(0.3);
    fin.vertices.push(tip);
    fin.faces.push([p, q, fin.vertices.len() as u32 - 1]);
    assert_eq!(open_edges(&fin), (2, 1));
    let e = Conductor::closed("fin.obj", fin.clone(), 2).unwrap_err();
    assert!(
        matches!(
            e,
            PhysicsError::NotClosed {
                conductor: 2,
                boundary: 2,
                non_manifold: 1,
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("fin.obj") && e.to_string().contains("odd"));
    // As a sheet it is accepted.
    assert!(Conductor::sheet("fin.obj", fin, 2).is_ok());
}

#[test]
fn a_t_junction_closed_by_a_sliver_is_flipped_until_every_panel_has_area() {
    // Split one edge (a, b) of a cube at its midpoint m on one side only, and close
    // the T-junction with the zero-area face (m, a, b), as CAD exports often do.
    let whole = cube(1.0, 4, false);
    let mut mesh = whole.clone();
    let [a, b, c] = mesh.faces[0];
    let m = mesh.vertices.len() as u32;
    mesh.vertices
        .push((mesh.vertices[a as usize] + mesh.vertices[b as usize]) / 2.0);
    mesh.faces[0] = [a, m, c];
    mesh.faces.push([m, b, c]);
    mesh.faces.push([m, a, b]);
    assert_eq!(open_edges(&mesh), (0, 0));
    assert_eq!(slivers(&mesh), 1);
    let e = Conductor::closed("t.obj", mesh.clone(), 0).unwrap_err();
    assert!(e.to_string().contains("zero area"), "{e}");

    // Within budget, yet not returned as it is: the sliver's long edge is
    // flipped, which keeps every face and the surface.
    let out = to_budget(&mesh, 10_000).unwrap();
    assert_eq!(slivers(&out), 0);
    assert_eq!(open_edges(&out), (0, 0));
    assert_eq!(out.faces.len(), mesh.faces.len());
    assert!((out.area() - whole.area()).abs() < 1e-12);
    let fixed = maxwell(&[Conductor::closed("t.obj", out, 0).unwrap()], 1.0).unwrap();
    let cube_c = maxwell(&[Conductor::closed("cube", whole, 0).unwrap()], 1.0).unwrap();
    let (x, y) = (fixed.matrix[0][0], cube_c.matrix[0][0]);
    assert!((x - y).abs() / y < 0.02, "{x} against {y}");
}
