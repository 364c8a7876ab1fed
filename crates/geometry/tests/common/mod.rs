#![allow(dead_code)]
use proximity3d_geometry::isosurface::{extract_sparse, Grid, SparseOptions};
use proximity3d_geometry::{DVec3, TriMesh};

/// A marching-cubes sphere of radius `r` at `res` cells over [-1.2r, 1.2r]³.
pub fn sphere(r: f64, res: usize) -> TriMesh {
    let f = move |p: DVec3| p.length() - r;
    let g = Grid::cube(DVec3::ZERO, 1.2 * r, res);
    extract_sparse(&f, &g, &SparseOptions::default()).0
}

/// The unit cube [0, 1]³ as 12 outward triangles.
pub fn unit_cube() -> TriMesh {
    let v: Vec<DVec3> = (0..8)
        .map(|c| DVec3::new((c & 1) as f64, ((c >> 1) & 1) as f64, ((c >> 2) & 1) as f64))
        .collect();
    let f = vec![
        [0, 2, 1],
        [1, 2, 3], // z = 0
        [4, 5, 6],
        [5, 7, 6], // z = 1
        [0, 1, 4],
        [1, 5, 4], // y = 0
        [2, 6, 3],
        [3, 6, 7], // y = 1
        [0, 4, 2],
        [2, 4, 6], // x = 0
        [1, 3, 5],
        [3, 7, 5], // x = 1
    ];
    TriMesh::new(v, f).unwrap()
}
