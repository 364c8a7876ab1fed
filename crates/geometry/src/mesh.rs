//! The triangle-mesh type, its checks, topology report and normalisation.

use std::collections::HashMap;

use glam::DVec3;
use serde::Serialize;

use crate::aabb::Aabb;
use crate::error::MeshError;

/// An indexed triangle mesh in metres (or in whatever unit its source used,
/// until it is normalised). Faces wind counter-clockwise seen from outside.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TriMesh {
    /// Vertex positions (metres unless a file says otherwise).
    pub vertices: Vec<DVec3>,
    /// Triangles as vertex indices, counter-clockwise seen from outside.
    pub faces: Vec<[u32; 3]>,
}

/// A similarity transform `x' = scale · x + translation`, as applied by
/// [`TriMesh::normalize`] and the evaluation normalisation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Similarity {
    /// The uniform scale.
    pub scale: f64,
    /// The translation, applied after the scale.
    pub translation: [f64; 3],
}

impl Similarity {
    /// The transform that changes nothing.
    pub const IDENTITY: Similarity = Similarity {
        scale: 1.0,
        translation: [0.0; 3],
    };

    /// s · p + t.
    pub fn apply(&self, p: DVec3) -> DVec3 {
        p * self.scale + DVec3::from(self.translation)
    }

    /// The transform that undoes this one.
    pub fn inverse(&self) -> Similarity {
        let t = DVec3::from(self.translation);
        Similarity {
            scale: 1.0 / self.scale,
            translation: (-t / self.scale).to_array(),
        }
    }
}

/// Topology and orientation of a mesh, as `mesh info` prints it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MeshReport {
    /// Vertices.
    pub vertices: usize,
    /// Faces.
    pub faces: usize,
    /// Every edge is shared by exactly two faces that traverse it in opposite directions.
    pub watertight: bool,
    /// Edges used by one face only.
    pub boundary_edges: usize,
    /// Edges used by three or more faces.
    pub non_manifold_edges: usize,
    /// Edges whose two faces traverse it in the same direction.
    pub inconsistent_edges: usize,
    /// Connected components (faces sharing a vertex).
    pub components: usize,
    /// Signed volume Σ det(v0, v1, v2) / 6; positive for an outward-wound closed mesh.
    pub signed_volume: f64,
    /// Surface area.
    pub area: f64,
    /// The bounding box's lowest corner.
    pub bbox_min: [f64; 3],
    /// The bounding box's highest corner.
    pub bbox_max: [f64; 3],
    /// Faces of zero area.
    pub degenerate_faces: usize,
}

impl TriMesh {
    /// Builds a mesh and checks it: indices in range, coordinates finite, not empty.
    pub fn new(vertices: Vec<DVec3>, faces: Vec<[u32; 3]>) -> Result<Self, MeshError> {
        let m = TriMesh { vertices, faces };
        m.validate()?;
        Ok(m)
    }

    /// Checks indices and coordinates; the first problem found is returned.
    pub fn validate(&self) -> Result<(), MeshError> {
        if self.faces.is_empty() {
            return Err(MeshError::Invalid("the mesh has no faces".into()));
        }
        if let Some(i) = self.vertices.iter().position(|v| !v.is_finite()) {
            return Err(MeshError::Invalid(format!(
                "vertex {i} has a non-finite coordinate {:?}",
                self.vertices[i]
            )));
        }
        let n = self.vertices.len() as u64;
        for (i, f) in self.faces.iter().enumerate() {
            if let Some(&bad) = f.iter().find(|&&v| v as u64 >= n) {
                return Err(MeshError::Invalid(format!(
                    "face {i} refers to vertex {bad}, but there are {n} vertices"
                )));
            }
        }
        Ok(())
    }

    /// The three corners of face `f`.
    pub fn triangle(&self, f: usize) -> [DVec3; 3] {
        let [a, b, c] = self.faces[f];
        [
            self.vertices[a as usize],
            self.vertices[b as usize],
            self.vertices[c as usize],
        ]
    }

    /// Unnormalised face normal (twice the area, outward for CCW winding).
    pub fn face_area_normal(&self, f: usize) -> DVec3 {
        let [a, b, c] = self.triangle(f);
        (b - a).cross(c - a)
    }

    /// The area of face `f`.
    pub fn face_area(&self, f: usize) -> f64 {
        0.5 * self.face_area_normal(f).length()
    }

    /// The total surface area.
    pub fn area(&self) -> f64 {
        (0..self.faces.len()).map(|f| self.face_area(f)).sum()
    }

    /// Σ det(v0, v1, v2) / 6, relative to the bounding-box centre for precision.
    pub fn signed_volume(&self) -> f64 {
        let c = self.bbox().center();
        self.faces
            .iter()
            .map(|&[a, b, d]| {
                let (a, b, d) = (
                    self.vertices[a as usize] - c,
                    self.vertices[b as usize] - c,
                    self.vertices[d as usize] - c,
                );
                a.dot(b.cross(d))
            })
            .sum::<f64>()
            / 6.0
    }

    /// The centroid of the enclosed volume (a closed mesh's centre of mass at uniform
    /// density): Σ (a + b + d + c)/4 · det over the tetrahedra to the bounding-box
    /// centre c, over Σ det. `None` when the volume is zero.
    pub fn volume_centroid(&self) -> Option<DVec3> {
        let c = self.bbox().center();
        let (mut moment, mut six_v) = (DVec3::ZERO, 0.0);
        for &[a, b, d] in &self.faces {
            let (a, b, d) = (
                self.vertices[a as usize] - c,
                self.vertices[b as usize] - c,
                self.vertices[d as usize] - c,
            );
            let det = a.dot(b.cross(d));
            moment += (a + b + d) * det / 4.0;
            six_v += det;
        }
        (six_v.abs() > 0.0 && moment.is_finite()).then(|| c + moment / six_v)
    }

    /// The bounding box.
    pub fn bbox(&self) -> Aabb {
        Aabb::from_points(&self.vertices)
    }

    /// Applies `x' = s·x + t` to every vertex.
    pub fn transform(&mut self, t: &Similarity) {
        for v in &mut self.vertices {
            *v = t.apply(*v);
        }
    }

    /// Applies a general affine map `x' = M·x + t`. Reverses the winding if det M < 0
    /// so that the mesh stays outward-wound.
    pub fn transform_affine(&mut self, m: glam::DMat3, t: DVec3) {
        for v in &mut self.vertices {
            *v = m * *v + t;
        }
        if m.determinant() < 0.0 {
            self.flip();
        }
    }

    /// Reverses every face's winding.
    pub fn flip(&mut self) {
        for f in &mut self.faces {
            f.swap(1, 2);
        }
    }

    /// ARCHITECTURE.md §2: centre the bounding box at the origin and scale so the longest
    /// side is `size`. Returns the transform applied.
    pub fn normalize(&mut self, size: f64) -> Result<Similarity, MeshError> {
        let t = self.normalization(size)?;
        self.transform(&t);
        Ok(t)
    }

    /// The transform [`normalize`](Self::normalize) would apply.
    pub fn normalization(&self, size: f64) -> Result<Similarity, MeshError> {
        let b = self.bbox();
        let ext = b.max_extent();
        if ext.is_nan() || ext <= 0.0 || !ext.is_finite() {
            return Err(MeshError::Invalid(format!(
                "cannot normalise a mesh whose bounding box has longest side {ext}"
            )));
        }
        let s = size / ext;
        Ok(Similarity {
            scale: s,
            translation: (-b.center() * s).to_array(),
        })
    }

    /// Merges vertices closer than `tol` (absolute), drops faces that collapse and
    /// vertices no face uses. Returns how many vertices were merged away.
    ///
    /// Hand-written: a grid hash over `tol`-sized cells is all this needs.
    pub fn merge_vertices(&mut self, tol: f64) -> usize {
        let n0 = self.vertices.len();
        let tol = tol.max(0.0);
        let mut remap = vec![u32::MAX; n0];
        let mut kept: Vec<DVec3> = Vec::with_capacity(n0);
        if tol == 0.0 {
            let mut map: HashMap<[u64; 3], u32> = HashMap::with_capacity(n0);
            for (i, v) in self.vertices.iter().enumerate() {
                // +0.0 and -0.0 are the same point.
                let key = [v.x + 0.0, v.y + 0.0, v.z + 0.0].map(f64::to_bits);
                let id = *map.entry(key).or_insert_with(|| {
                    kept.push(*v);
                    (kept.len() - 1) as u32
                });
                remap[i] = id;
            }
        } else {
            let cell = |v: DVec3| -> [i64; 3] { (v / tol).floor().to_array().map(|c| c as i64) };
            let mut grid: HashMap<[i64; 3], Vec<u32>> = HashMap::with_capacity(n0);
            for (i, v) in self.vertices.iter().enumerate() {
                let c = cell(*v);
                let mut found = None;
                'search: for dx in -1..=1 {
                    for dy in -1..=1 {
                        for dz in -1..=1 {
                            if let Some(list) = grid.get(&[c[0] + dx, c[1] + dy, c[2] + dz]) {
                                for &k in list {
                                    if kept[k as usize].distance_squared(*v) <= tol * tol {
                                        found = Some(k);
                                        break 'search;
                                    }
                                }
                            }
                        }
                    }
                }
                let id = found.unwrap_or_else(|| {
                    kept.push(*v);
                    let id = (kept.len() - 1) as u32;
                    grid.entry(c).or_default().push(id);
                    id
                });
                remap[i] = id;
            }
        }
        let merged = n0 - kept.len();
        self.vertices = kept;
        let mut faces = Vec::with_capacity(self.faces.len());
        for f in &self.faces {
            let g = f.map(|v| remap[v as usize]);
            if g[0] != g[1] && g[1] != g[2] && g[0] != g[2] {
                faces.push(g);
            }
        }
        self.faces = faces;
        self.remove_unreferenced_vertices();
        merged
    }

    /// Merges vertices within 1e-9 of the bounding-box diagonal: coincident up to
    /// the round-off of the file that stored them.
    pub fn merge_coincident(&mut self) -> usize {
        let diag = self.bbox().extent().length();
        self.merge_vertices(diag * 1e-9)
    }

    /// Drops vertices that no face refers to.
    pub fn remove_unreferenced_vertices(&mut self) {
        let mut used = vec![u32::MAX; self.vertices.len()];
        let mut verts = Vec::with_capacity(self.vertices.len());
        for f in &mut self.faces {
            for v in f.iter_mut() {
                let u = &mut used[*v as usize];
                if *u == u32::MAX {
                    *u = verts.len() as u32;
                    verts.push(self.vertices[*v as usize]);
                }
                *v = *u;
            }
        }
        self.vertices = verts;
    }

    /// Edge use counts and orientation consistency.
    pub fn report(&self) -> MeshReport {
        // Directed edge (a, b) -> number of faces using it in that direction.
        let mut directed: HashMap<(u32, u32), u32> = HashMap::with_capacity(self.faces.len() * 3);
        for f in &self.faces {
            for k in 0..3 {
                *directed.entry((f[k], f[(k + 1) % 3])).or_default() += 1;
            }
        }
        let (mut boundary, mut nonmanifold, mut inconsistent) = (0, 0, 0);
        for (&(a, b), &n_ab) in &directed {
            let n_ba = directed.get(&(b, a)).copied().unwrap_or(0);
            // Count each undirected edge once: from its smaller endpoint, or from the
            // only direction that exists.
            if n_ba > 0 && a > b {
                continue;
            }
            let total = n_ab + n_ba;
            match total {
                1 => boundary += 1,
                2 => {
                    if n_ab != 1 {
                        inconsistent += 1
                    }
                }
                _ => nonmanifold += 1,
            }
        }
        let b = self.bbox();
        MeshReport {
            vertices: self.vertices.len(),
            faces: self.faces.len(),
            watertight: boundary == 0 && nonmanifold == 0 && inconsistent == 0,
            boundary_edges: boundary,
            non_manifold_edges: nonmanifold,
            inconsistent_edges: inconsistent,
            components: self.components().1,
            signed_volume: self.signed_volume(),
            area: self.area(),
            bbox_min: b.min.to_array(),
            bbox_max: b.max.to_array(),
            degenerate_faces: (0..self.faces.len())
                .filter(|&f| self.face_area(f) == 0.0)
                .count(),
        }
    }

    /// Component label per face (faces sharing a vertex are connected) and the count.
    pub fn components(&self) -> (Vec<u32>, usize) {
        let mut parent: Vec<u32> = (0..self.vertices.len() as u32).collect();
        fn find(p: &mut [u32], mut x: u32) -> u32 {
            while p[x as usize] != x {
                p[x as usize] = p[p[x as usize] as usize];
                x = p[x as usize];
            }
            x
        }
        for f in &self.faces {
            let r0 = find(&mut parent, f[0]);
            for &v in &f[1..] {
                let r = find(&mut parent, v);
                if r != r0 {
                    parent[r as usize] = r0;
                }
            }
        }
        let mut label = HashMap::new();
        let labels = self
            .faces
            .iter()
            .map(|f| {
                let r = find(&mut parent, f[0]);
                let n = label.len() as u32;
                *label.entry(r).or_insert(n)
            })
            .collect();
        (labels, label.len())
    }

    /// The closed, outward-wound box between the corners `lo` and `hi` (8 vertices,
    /// 12 triangles; vertex i has hi's coordinate on axis k where bit k of i is set).
    pub fn cuboid(lo: DVec3, hi: DVec3) -> TriMesh {
        let vertices = (0..8)
            .map(|i| {
                DVec3::new(
                    if i & 1 == 1 { hi.x } else { lo.x },
                    if i & 2 == 2 { hi.y } else { lo.y },
                    if i & 4 == 4 { hi.z } else { lo.z },
                )
            })
            .collect();
        let faces = vec![
            [0, 2, 1],
            [1, 2, 3],
            [4, 5, 6],
            [5, 7, 6],
            [0, 1, 4],
            [1, 5, 4],
            [2, 6, 3],
            [3, 6, 7],
            [0, 4, 2],
            [2, 4, 6],
            [1, 3, 5],
            [3, 7, 5],
        ];
        TriMesh { vertices, faces }
    }

    /// Appends another mesh (no welding).
    pub fn append(&mut self, other: &TriMesh) {
        let off = self.vertices.len() as u32;
        self.vertices.extend_from_slice(&other.vertices);
        self.faces
            .extend(other.faces.iter().map(|f| f.map(|v| v + off)));
    }
}
