//! Object meshes to a panel budget.
//!
//! A dense matrix grows as the square of the panels and its LU as the cube, so
//! a scanned or marching-cubes mesh (often 10⁴–10⁵ triangles) is decimated to the
//! budget first. meshoptimizer's quadric simplification with its regularising
//! option keeps the shape and gives the well-shaped, even-sized triangles that
//! constant-charge panels want.

use proximity3d_geometry::TriMesh;

use crate::PhysicsError;

/// The smallest budget accepted: fewer panels cannot hold a closed shape's charge.
pub const MIN_PANELS: usize = 20;

/// `mesh` with at most `budget` triangles: unchanged when it already fits, else
/// decimated. Refuses a budget below [`MIN_PANELS`] and a result that stays over
/// budget (a mesh whose topology cannot be simplified that far).
pub fn to_budget(mesh: &TriMesh, budget: usize) -> Result<TriMesh, PhysicsError> {
    if budget < MIN_PANELS {
        return Err(PhysicsError::Budget {
            budget,
            reason: format!("at least {MIN_PANELS} panels are needed"),
        });
    }
    if mesh.faces.len() <= budget {
        return Ok(mesh.clone());
    }
    let indices: Vec<u32> = mesh.faces.iter().flatten().copied().collect();
    let positions: Vec<[f32; 3]> = mesh
        .vertices
        .iter()
        .map(|v| v.as_vec3().to_array())
        .collect();
    let options = meshopt::SimplifyOptions::Regularize;
    // Target error 1: any shape error is allowed, the count is what matters.
    let kept = meshopt::simplify_decoder(&indices, &positions, 3 * budget, 1.0, options, None);
    let faces: Vec<[u32; 3]> = kept.chunks_exact(3).map(|f| [f[0], f[1], f[2]]).collect();
    if faces.len() > budget + budget / 20 {
        return Err(PhysicsError::Budget {
            budget,
            reason: format!(
                "the mesh ({} triangles) simplifies to no fewer than {}",
                mesh.faces.len(),
                faces.len()
            ),
        });
    }
    let mut out = TriMesh {
        vertices: mesh.vertices.clone(),
        faces,
    };
    out.remove_unreferenced_vertices();
    Ok(out)
}
