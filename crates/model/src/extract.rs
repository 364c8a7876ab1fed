//! Mesh extraction for the shape prior: sparse marching cubes over the
//! workspace, evaluated coarse to fine and only inside the latent's support, at
//! 128³ by default (1.1 mm voxels over 0.14 m) or 64³.

use glam::DVec3;
use proximity3d_geometry::isosurface::{extract_sparse_where, Grid, ScalarField, SparseOptions};
use proximity3d_geometry::{Aabb, MeshBvh, TriMesh};

use crate::grid::LatentGrid;

/// The default extraction resolution (voxels per workspace side).
pub const DEFAULT_RESOLUTION: usize = 128;

/// Extracts the zero set of `field` inside the support cells of `grid`.
/// `lipschitz` bounds |∇f| for the coarse-to-fine skip test (1 for a distance).
pub fn extract_in_support(
    field: &dyn ScalarField,
    grid: &LatentGrid,
    support: &[bool],
    resolution: usize,
    lipschitz: f64,
) -> (TriMesh, usize) {
    let g = Grid::cube(DVec3::ZERO, 0.5 * grid.workspace, resolution);
    let cs = grid.cell_size();
    let cells: Vec<Aabb> = (0..grid.cells())
        .filter(|&l| support[l])
        .map(|l| {
            let c = grid.centre(l);
            Aabb::new(c - DVec3::splat(0.5 * cs), c + DVec3::splat(0.5 * cs))
        })
        .collect();
    let keep = |b: &Aabb| {
        cells
            .iter()
            .any(|c| c.min.cmple(b.max).all() && c.max.cmpge(b.min).all())
    };
    extract_sparse_where(
        field,
        &g,
        &SparseOptions {
            block: 8,
            lipschitz,
        },
        &keep,
    )
}

/// The oracle: the true signed distance of `mesh` through the same extraction
/// (support from its own surface). No decoder can do better than this at the
/// given resolution.
pub fn oracle(mesh: &TriMesh, grid: &LatentGrid, resolution: usize) -> TriMesh {
    let s = proximity3d_geometry::sample_surface(mesh, 20_000, 0);
    let support = grid.support(&grid.active_cells(&s.points));
    let bvh = MeshBvh::new(mesh.clone());
    let field = |p: DVec3| bvh.signed_distance(p);
    extract_in_support(&field, grid, &support, resolution, 1.0).0
}
