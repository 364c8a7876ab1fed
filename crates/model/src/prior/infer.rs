//! Decoding a latent into distances at arbitrary points, and into a mesh.

use burn::prelude::*;
use glam::DVec3;
use proximity3d_geometry::isosurface::ScalarField;
use proximity3d_geometry::TriMesh;

use super::batch::QueryGeometry;
use super::net::{BatchTensors, ShapeDecoder};
use super::query_mlp::QueryMlp;
use crate::extract::extract_in_support;
use crate::grid::LatentGrid;

/// One decoded object: its dense cell features, ready for queries.
pub struct DecodedShape<'a> {
    /// The decoder of the prior.
    pub decoder: &'a ShapeDecoder,
    /// [1, cells, F].
    pub dense: Tensor<3>,
    /// The cell half of the first query layer, [1, cells, H] (computed once).
    pub hidden: Tensor<3>,
    /// The same query MLP on the host, fused (what `distances` runs).
    pub mlp: QueryMlp,
    /// The latent grid.
    pub grid: LatentGrid,
    /// Cells where the surface may be (A* grown by one cell).
    pub support: Vec<bool>,
    /// The device of the tensors.
    pub device: Device,
}

/// Queries per decoder call.
const CHUNK: usize = 8192;

impl<'a> DecodedShape<'a> {
    /// A decoded object from its dense cell features [1, cells, F] and support.
    pub fn new(
        decoder: &'a ShapeDecoder,
        dense: Tensor<3>,
        grid: LatentGrid,
        support: Vec<bool>,
        device: Device,
    ) -> Self {
        let hidden = decoder.cell_hidden(dense.clone());
        DecodedShape {
            decoder,
            mlp: QueryMlp::new(decoder, hidden.clone()),
            hidden,
            dense,
            grid,
            support,
            device,
        }
    }

    /// The decoded truncated signed distance at `points`.
    pub fn distances(&self, points: &[DVec3]) -> Vec<f64> {
        self.mlp.distances(&self.grid, points)
    }

    /// [`Self::distances`] through burn's tensor ops (the reference the fused
    /// path is tested against).
    pub fn distances_reference(&self, points: &[DVec3]) -> Vec<f64> {
        let mut out = Vec::with_capacity(points.len());
        for chunk in points.chunks(CHUNK) {
            let q = QueryGeometry::new(&self.grid, chunk);
            let n = chunk.len();
            let t = BatchTensors::queries_only(&q, n, &self.device);
            let d = self.decoder.query_from_cells(self.hidden.clone(), &t);
            let v = crate::host::host_f32(d.into_data());
            out.extend(v.into_iter().map(|x| x as f64));
        }
        out
    }

    /// Marching cubes on the decoded distance inside the latent's support.
    pub fn mesh(&self, resolution: usize) -> TriMesh {
        self.mesh_counted(resolution).0
    }

    /// [`Self::mesh`] and the number of decoder queries it took.
    pub fn mesh_counted(&self, resolution: usize) -> (TriMesh, usize) {
        // The decoder's distance is learned, not exact: allow it to change up to
        // 1.5× as fast as a true distance in the refinement test (the closing
        // step keeps the mesh watertight where it changes faster).
        extract_in_support(self, &self.grid, &self.support, resolution, 1.5)
    }
}

impl ScalarField for DecodedShape<'_> {
    fn eval(&self, points: &[DVec3], out: &mut [f64]) {
        out.copy_from_slice(&self.distances(points));
    }
}
