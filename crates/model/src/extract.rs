//! Mesh extraction for the shape prior: sparse marching cubes over the
//! workspace, evaluated coarse to fine and only inside the latent's support, at
//! 128³ by default (1.1 mm voxels over 0.14 m) or 64³.

use glam::DVec3;
use proximity3d_geometry::isosurface::{extract_refined, Grid, RefineOptions, ScalarField};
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
    let lo = -0.5 * grid.workspace;
    let n = grid.res;
    // A box is kept when any support cell it touches (closed boxes) is in the support.
    let span = |a: f64, b: f64| {
        let i0 = (((a - lo) / cs).floor() as i64 - 1).clamp(0, n as i64 - 1) as usize;
        let i1 = (((b - lo) / cs).floor() as i64 + 1).clamp(0, n as i64 - 1) as usize;
        (i0, i1)
    };
    let keep = |b: &Aabb| {
        let (x0, x1) = span(b.min.x, b.max.x);
        let (y0, y1) = span(b.min.y, b.max.y);
        let (z0, z1) = span(b.min.z, b.max.z);
        (z0..=z1).any(|k| {
            (y0..=y1).any(|j| {
                (x0..=x1).any(|i| {
                    let l = grid.index(i, j, k);
                    support[l] && {
                        let c = grid.centre(l);
                        let h = DVec3::splat(0.5 * cs);
                        (c - h).cmple(b.max).all() && (c + h).cmpge(b.min).all()
                    }
                })
            })
        })
    };
    // The coarsest lattice has two points per latent cell side (16³ for 8³ cells).
    let base = 2 * n;
    let mut levels = 0;
    while base << (levels + 1) <= resolution {
        levels += 1;
    }
    extract_refined(field, &g, &RefineOptions { levels, lipschitz }, &keep)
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
