//! Object meshes to a panel budget.
//!
//! A dense matrix grows as the square of the panels and its LU as the cube, so
//! a scanned or marching-cubes mesh (often 10⁴–10⁵ triangles) is decimated to the
//! budget first. meshoptimizer's quadric simplification with its regularising
//! option keeps the shape and gives the well-shaped, even-sized triangles that
//! constant-charge panels want.

use proximity3d_geometry::TriMesh;

use crate::conductor::{is_sliver, open_edges, slivers};
use crate::PhysicsError;

/// The smallest budget accepted: fewer panels cannot hold a closed shape's charge.
pub const MIN_PANELS: usize = 20;

/// `mesh` with at most `budget` triangles: unchanged when it already fits, else
/// decimated. Refuses a budget below [`MIN_PANELS`] and a result that stays over
/// budget (a mesh whose topology cannot be simplified that far).
///
/// Edge collapses can pinch a closed surface: two sheets brought together along an
/// edge, or a face folded onto its neighbour (49 of the 308 corpus meshes at 2,000
/// panels). So when the input is a closed manifold, each result is checked and the
/// simplification retried at smaller targets, then without regularisation, until
/// one stays a closed manifold; folded face pairs (the same three corners) are
/// dropped first, as they cancel. Failing that, the first result that still bounds a
/// volume (pinched edges of four panels, see [`Conductor::closed`]) is taken. If none
/// does, the error says so. A zero-area panel (three corners in a line, which
/// the solve refuses) is removed by flipping its longest edge; a result that
/// still has one is never taken, and an input that fits the budget but keeps one
/// is decimated until it has none.
///
/// [`Conductor::closed`]: crate::conductor::Conductor::closed
pub fn to_budget(mesh: &TriMesh, budget: usize) -> Result<TriMesh, PhysicsError> {
    if budget < MIN_PANELS {
        return Err(PhysicsError::Budget {
            budget,
            reason: format!("at least {MIN_PANELS} panels are needed"),
        });
    }
    let fits = mesh.faces.len() <= budget;
    if fits {
        let mut out = mesh.clone();
        if slivers(&out) > 0 {
            flip_slivers(&mut out);
        }
        if slivers(&out) == 0 {
            return Ok(out);
        }
    }
    // A mesh that fits but has zero-area faces is decimated a little: collapsing a
    // sliver's short edge costs no quadric error, so those edges go first.
    let start = if fits { mesh.faces.len() - 1 } else { budget };
    let manifold_in = is_manifold(mesh);
    let mut pinched = None;
    let indices: Vec<u32> = mesh.faces.iter().flatten().copied().collect();
    let positions: Vec<[f32; 3]> = mesh
        .vertices
        .iter()
        .map(|v| v.as_vec3().to_array())
        .collect();
    let mut smallest = usize::MAX;
    let mut thin = 0;
    for options in [
        meshopt::SimplifyOptions::Regularize,
        meshopt::SimplifyOptions::None,
    ] {
        for fraction in [1.0, 0.95, 0.9, 0.85, 0.8, 0.7] {
            let target = ((start as f64 * fraction) as usize).max(MIN_PANELS);
            // Target error 1: any shape error is allowed, the count is what matters.
            let kept =
                meshopt::simplify_decoder(&indices, &positions, 3 * target, 1.0, options, None);
            let mut out = TriMesh {
                vertices: mesh.vertices.clone(),
                faces: kept.chunks_exact(3).map(|f| [f[0], f[1], f[2]]).collect(),
            };
            drop_folded_pairs(&mut out);
            if slivers(&out) > 0 {
                flip_slivers(&mut out);
            }
            smallest = smallest.min(out.faces.len());
            if out.faces.len() > budget + budget / 20 {
                // Over budget: smaller targets will not do better.
                break;
            }
            if slivers(&out) > 0 {
                // A collapse left three corners in a line: a panel the solve refuses.
                thin += 1;
                continue;
            }
            if !manifold_in || is_manifold(&out) {
                out.remove_unreferenced_vertices();
                return Ok(out);
            }
            if pinched.is_none() && open_edges(&out) == (0, 0) {
                pinched = Some(out);
            }
        }
    }
    if let Some(mut out) = pinched {
        out.remove_unreferenced_vertices();
        return Ok(out);
    }
    let reason = if smallest > budget + budget / 20 {
        format!(
            "the mesh ({} triangles) simplifies to no fewer than {smallest}",
            mesh.faces.len()
        )
    } else if thin > 0 {
        format!(
            "every decimation of the mesh ({} triangles) to this budget either leaves \
             a zero-area panel ({thin} tries) or opens the closed surface; try a larger budget",
            mesh.faces.len()
        )
    } else {
        format!(
            "every decimation of the mesh ({} triangles) to this budget opens the \
             closed surface (an edge shared by an odd number of panels); try a larger budget",
            mesh.faces.len()
        )
    };
    Err(PhysicsError::Budget { budget, reason })
}

fn is_manifold(mesh: &TriMesh) -> bool {
    let r = mesh.report();
    r.boundary_edges == 0 && r.non_manifold_edges == 0
}

/// Removes pairs of faces on the same three corners (a face folded back onto its
/// neighbour): the pair encloses nothing, and coincident panels would make the
/// matrix singular.
fn drop_folded_pairs(mesh: &mut TriMesh) {
    let mut seen: std::collections::HashMap<[u32; 3], usize> = Default::default();
    let mut drop = vec![false; mesh.faces.len()];
    for (i, f) in mesh.faces.iter().enumerate() {
        let mut key = *f;
        key.sort_unstable();
        match seen.remove(&key) {
            Some(j) => {
                drop[i] = true;
                drop[j] = true;
            }
            None => {
                seen.insert(key, i);
            }
        }
    }
    let mut keep = drop.iter().map(|d| !d);
    mesh.faces.retain(|_| keep.next().unwrap_or(true));
}

/// Flips the longest edge of every zero-area face (three corners in a line):
/// the sliver (u, v, m), with m between u and v, and its neighbour (v, u, w)
/// across u–v become (m, u, w) and (w, v, m). The surface and its closedness
/// are unchanged; a flip that would duplicate an existing edge m–w is skipped.
/// Repeats while a flip helps (a new face can be a sliver if w is in line too).
fn flip_slivers(mesh: &mut TriMesh) {
    use std::collections::{HashMap, HashSet};
    let scale = mesh.bbox().extent().length().max(f64::MIN_POSITIVE);
    for _ in 0..8 {
        let mut by_edge: HashMap<(u32, u32), usize> = HashMap::new();
        let mut edges: HashSet<(u32, u32)> = HashSet::new();
        for (i, f) in mesh.faces.iter().enumerate() {
            for k in 0..3 {
                let (a, b) = (f[k], f[(k + 1) % 3]);
                by_edge.insert((a, b), i);
                edges.insert((a.min(b), a.max(b)));
            }
        }
        let mut touched = vec![false; mesh.faces.len()];
        let mut flipped = 0;
        for i in 0..mesh.faces.len() {
            if touched[i] || !is_sliver(mesh.face_area(i), scale) {
                continue;
            }
            let f = mesh.faces[i];
            let len = |k: usize| {
                let (a, b) = (f[k] as usize, f[(k + 1) % 3] as usize);
                (mesh.vertices[a] - mesh.vertices[b]).length_squared()
            };
            let k = (0..3)
                .max_by(|&x, &y| len(x).total_cmp(&len(y)))
                .unwrap_or(0);
            let (u, v, m) = (f[k], f[(k + 1) % 3], f[(k + 2) % 3]);
            let Some(&j) = by_edge.get(&(v, u)) else {
                continue;
            };
            if touched[j] || j == i {
                continue;
            }
            let g = mesh.faces[j];
            let Some(w) = g.iter().copied().find(|&x| x != u && x != v) else {
                continue;
            };
            if w == m || edges.contains(&(m.min(w), m.max(w))) {
                continue;
            }
            mesh.faces[i] = [m, u, w];
            mesh.faces[j] = [w, v, m];
            edges.insert((m.min(w), m.max(w)));
            touched[i] = true;
            touched[j] = true;
            flipped += 1;
        }
        if flipped == 0 {
            break;
        }
    }
}
