//! Training samples for the shape prior: dense surface samples with normals (the
//! encoder's input and A*), and signed-distance samples near the surface and in
//! the latent's support (the decoder's regression targets), truncated.

use glam::DVec3;
use proximity3d_geometry::{sample_surface, MeshBvh, TriMesh};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::grid::{CellState, LatentGrid};

/// How many SDF samples of which kinds an object gets.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SampleConfig {
    /// Surface samples (encoder input, active cells).
    pub surface: usize,
    /// Query points offset from the surface along a Gaussian of each σ (m).
    pub near: usize,
    /// The two σ (m), alternating over the near queries.
    #[serde(deserialize_with = "two_sigmas")]
    pub sigmas: [f64; 2],
    /// Query points uniform over the support cells.
    pub uniform: usize,
    /// Distances are clipped to ±`truncation` (m).
    pub truncation: f64,
}

impl Default for SampleConfig {
    fn default() -> Self {
        SampleConfig {
            surface: 8192,
            near: 8192,
            sigmas: [0.001, 0.005],
            uniform: 4096,
            truncation: 0.0175,
        }
    }
}

/// Reads `sigmas` as exactly two positive lengths: serde's fixed-size arrays would
/// take the first two of a longer list and drop the rest without a word.
fn two_sigmas<'de, D: serde::Deserializer<'de>>(d: D) -> Result<[f64; 2], D::Error> {
    use serde::de::Error;
    let v = Vec::<f64>::deserialize(d)?;
    let [a, b] = v[..] else {
        return Err(D::Error::custom(format!(
            "sigmas takes exactly 2 values (σ of the near queries, m), not {}",
            v.len()
        )));
    };
    if !(a > 0.0 && b > 0.0 && a.is_finite() && b.is_finite()) {
        return Err(D::Error::custom(format!(
            "sigmas must be positive lengths in m, not [{a}, {b}]"
        )));
    }
    Ok([a, b])
}

/// One object's samples for the prior.
#[derive(Debug, Clone)]
pub struct PriorSamples {
    /// Surface points (the encoder's input).
    pub surface_points: Vec<DVec3>,
    /// Their face normals.
    pub surface_normals: Vec<DVec3>,
    /// Query points of the SDF.
    pub query_points: Vec<DVec3>,
    /// Truncated signed distance at each query point (negative inside).
    pub sdf: Vec<f64>,
    /// Which cells are in A*.
    pub active: Vec<bool>,
    /// Every cell's state.
    pub state: Vec<CellState>,
}

/// An object that can't be sampled.
#[derive(Debug, thiserror::Error)]
pub enum SampleError {
    /// The object does not fit the workspace (its side, its reach).
    #[error("the object does not fit the {0} m workspace (its bounding box reaches {1:.4} m from the centre)")]
    OutsideWorkspace(f64, f64),
    /// The mesh has no area.
    #[error("the mesh has no surface area to sample (every face is degenerate)")]
    NoSurface,
}

/// Samples one object (object frame, inside the workspace).
pub fn prior_samples(
    mesh: &TriMesh,
    grid: &LatentGrid,
    cfg: &SampleConfig,
    seed: u64,
) -> Result<PriorSamples, SampleError> {
    if !grid.contains_all(&mesh.vertices) {
        let b = mesh.bbox();
        let reach = b.min.abs().max(b.max.abs()).max_element();
        return Err(SampleError::OutsideWorkspace(grid.workspace, reach));
    }
    let s = sample_surface(mesh, cfg.surface.max(cfg.near), seed);
    if s.points.is_empty() {
        return Err(SampleError::NoSurface);
    }
    let active = grid.active_cells(&s.points);
    let state = grid.classify(&active);
    let support = grid.support(&active);
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x05A3_D1E5);
    let mut q = Vec::with_capacity(cfg.near + cfg.uniform);
    for i in 0..cfg.near {
        let sigma = cfg.sigmas[i % 2];
        // Box–Muller for the normal offset.
        let (u1, u2): (f64, f64) = (rng.random::<f64>().max(1e-300), rng.random());
        let g = (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
        let k = i % s.points.len();
        q.push(s.points[k] + s.normals[k] * (g * sigma));
    }
    let cells: Vec<usize> = (0..grid.cells()).filter(|&l| support[l]).collect();
    for _ in 0..cfg.uniform {
        let l = cells[rng.random_range(0..cells.len())];
        let off = DVec3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        q.push(grid.centre(l) + off * (0.5 * grid.cell_size()));
    }
    let bvh = MeshBvh::new(mesh.clone());
    let sdf = bvh
        .signed_distances(&q)
        .into_iter()
        .map(|d| d.clamp(-cfg.truncation, cfg.truncation))
        .collect();
    Ok(PriorSamples {
        surface_points: s.points[..cfg.surface].to_vec(),
        surface_normals: s.normals[..cfg.surface].to_vec(),
        query_points: q,
        sdf,
        active,
        state,
    })
}

#[cfg(test)]
mod tests {
    use super::SampleConfig;

    fn parse(sigmas: &str) -> Result<SampleConfig, toml::de::Error> {
        toml::from_str(&format!(
            "surface = 8\nnear = 8\nsigmas = {sigmas}\nuniform = 8\ntruncation = 0.0175\n"
        ))
    }

    #[test]
    fn a_mesh_without_area_is_an_error_not_a_panic() {
        use glam::DVec3;
        // Three collinear points: a face of zero area.
        let m = proximity3d_geometry::TriMesh {
            vertices: vec![DVec3::ZERO, DVec3::X * 0.01, DVec3::X * 0.02],
            faces: vec![[0, 1, 2]],
        };
        let r = super::prior_samples(
            &m,
            &crate::LatentGrid::default(),
            &SampleConfig::default(),
            0,
        );
        assert!(matches!(r, Err(super::SampleError::NoSurface)));
    }

    #[test]
    fn sigmas_take_exactly_two_positive_lengths() {
        assert_eq!(parse("[0.001, 0.005]").unwrap().sigmas, [0.001, 0.005]);
        let three = parse("[0.0005, 0.001, 0.005]").unwrap_err().to_string();
        assert!(three.contains("exactly 2 values"), "{three}");
        let negative = parse("[0.001, -0.005]").unwrap_err().to_string();
        assert!(negative.contains("positive"), "{negative}");
    }
}
