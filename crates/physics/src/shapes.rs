//! Meshes of the analytic validation cases: spheres, cubes and square plates.

use std::collections::HashMap;

use glam::DVec3;
use proximity3d_geometry::TriMesh;

/// A sphere of `radius` about `centre`: the icosahedron subdivided `level` times
/// (20·4^level flat panels), its vertices on the sphere.
pub fn icosphere(centre: DVec3, radius: f64, level: u32) -> TriMesh {
    let t = (1.0 + 5f64.sqrt()) / 2.0;
    let mut vertices: Vec<DVec3> = [
        (-1.0, t, 0.0),
        (1.0, t, 0.0),
        (-1.0, -t, 0.0),
        (1.0, -t, 0.0),
        (0.0, -1.0, t),
        (0.0, 1.0, t),
        (0.0, -1.0, -t),
        (0.0, 1.0, -t),
        (t, 0.0, -1.0),
        (t, 0.0, 1.0),
        (-t, 0.0, -1.0),
        (-t, 0.0, 1.0),
    ]
    .iter()
    .map(|&(x, y, z)| DVec3::new(x, y, z).normalize())
    .collect();
    let mut faces: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..level {
        let mut mid: HashMap<(u32, u32), u32> = HashMap::new();
        let mut midpoint = |a: u32, b: u32, v: &mut Vec<DVec3>| {
            *mid.entry((a.min(b), a.max(b))).or_insert_with(|| {
                v.push(((v[a as usize] + v[b as usize]) / 2.0).normalize());
                (v.len() - 1) as u32
            })
        };
        let mut next = Vec::with_capacity(faces.len() * 4);
        for [a, b, c] in faces {
            let ab = midpoint(a, b, &mut vertices);
            let bc = midpoint(b, c, &mut vertices);
            let ca = midpoint(c, a, &mut vertices);
            next.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        faces = next;
    }
    let vertices = vertices.into_iter().map(|v| centre + radius * v).collect();
    TriMesh { vertices, faces }
}

/// Node positions 0..=n on [0, 1], uniform or cosine-graded (dense at both ends,
/// where the charge density of an edge or a corner is singular).
fn nodes(n: usize, graded: bool) -> Vec<f64> {
    (0..=n)
        .map(|k| {
            let s = k as f64 / n as f64;
            if graded {
                0.5 * (1.0 - (std::f64::consts::PI * s).cos())
            } else {
                s
            }
        })
        .collect()
}

/// A square grid of `n × n` cells over the square `origin + [0,1]² · (u, v)`, two
/// triangles a cell, turning counter-clockwise about u × v.
fn grid(origin: DVec3, u: DVec3, v: DVec3, n: usize, graded: bool) -> TriMesh {
    let s = nodes(n, graded);
    let mut vertices = Vec::with_capacity((n + 1) * (n + 1));
    for &b in &s {
        for &a in &s {
            vertices.push(origin + a * u + b * v);
        }
    }
    let id = |i: usize, j: usize| (j * (n + 1) + i) as u32;
    let mut faces = Vec::with_capacity(2 * n * n);
    for j in 0..n {
        for i in 0..n {
            // Alternate the diagonal so the mesh has the square's symmetry.
            if (i + j) % 2 == 0 {
                faces.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
                faces.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
            } else {
                faces.push([id(i, j), id(i + 1, j), id(i, j + 1)]);
                faces.push([id(i + 1, j), id(i + 1, j + 1), id(i, j + 1)]);
            }
        }
    }
    TriMesh { vertices, faces }
}

/// A square plate of side `side` in the z = 0 plane, centred on the origin, as a
/// zero-thickness sheet of `n × n` cells (2n² panels).
pub fn plate(side: f64, n: usize, graded: bool) -> TriMesh {
    let h = side / 2.0;
    grid(
        DVec3::new(-h, -h, 0.0),
        DVec3::X * side,
        DVec3::Y * side,
        n,
        graded,
    )
}

/// A closed cube of side `side` centred on the origin, each face `n × n` cells
/// (12n² panels), outward-facing.
pub fn cube(side: f64, n: usize, graded: bool) -> TriMesh {
    let h = side / 2.0;
    let mut mesh = TriMesh {
        vertices: Vec::new(),
        faces: Vec::new(),
    };
    for axis in 0..3 {
        for sign in [-1.0, 1.0] {
            let normal = DVec3::AXES[axis] * sign;
            let u = DVec3::AXES[(axis + 1) % 3] * side;
            let v = DVec3::AXES[(axis + 2) % 3] * side;
            let (u, v) = if sign > 0.0 { (u, v) } else { (v, u) };
            let origin = normal * h - (u + v) / 2.0;
            mesh.append(&grid(origin, u, v, n, graded));
        }
    }
    mesh.merge_vertices(1e-9 * side);
    mesh
}
