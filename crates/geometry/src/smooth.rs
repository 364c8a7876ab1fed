//! Taubin λ|μ smoothing (Taubin 1995, "A signal processing approach to fair
//! surface design"): a low-pass filter on vertex positions that, unlike plain
//! Laplacian smoothing, does not shrink the surface.
//!
//! Hand-written: the crates that smooth meshes each bring their own mesh type
//! and a large dependency tree for what is a few lines over the edge graph.

use glam::DVec3;

use crate::TriMesh;

/// Taubin's settings: `iterations` passes, each a shrinking step of `lambda`
/// along the umbrella Laplacian and an inflating step of `mu` (negative, with
/// |μ| slightly above λ). The defaults are Taubin's (and trimesh's and VCG's):
/// λ = 0.5, μ = −0.53, whose pass band ends at k_PB = 1/λ + 1/μ ≈ 0.113.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Taubin {
    /// Passes (each one λ step and one μ step); 0 leaves the mesh as it is.
    pub iterations: usize,
    /// The shrinking factor, in (0, 1).
    pub lambda: f64,
    /// The inflating factor, negative, with −μ > λ.
    pub mu: f64,
}

impl Default for Taubin {
    fn default() -> Self {
        Taubin {
            iterations: 10,
            lambda: 0.5,
            mu: -0.53,
        }
    }
}

impl Taubin {
    /// `iterations` passes at Taubin's λ and μ.
    pub fn passes(iterations: usize) -> Self {
        Taubin {
            iterations,
            ..Default::default()
        }
    }
}

impl TriMesh {
    /// Smooths the vertex positions in place with Taubin's λ|μ filter over the
    /// edge graph (uniform umbrella weights). The faces are untouched. A vertex
    /// that no edge reaches stays where it is.
    pub fn taubin_smooth(&mut self, t: &Taubin) {
        if t.iterations == 0 || self.vertices.is_empty() {
            return;
        }
        let neighbours = self.vertex_neighbours();
        let mut next = self.vertices.clone();
        let mut step = |v: &mut Vec<DVec3>, factor: f64| {
            for (i, ring) in neighbours.iter().enumerate() {
                if ring.is_empty() {
                    continue;
                }
                let mean = ring.iter().map(|&j| v[j as usize]).sum::<DVec3>() / ring.len() as f64;
                next[i] = v[i] + factor * (mean - v[i]);
            }
            v.copy_from_slice(&next);
        };
        for _ in 0..t.iterations {
            step(&mut self.vertices, t.lambda);
            step(&mut self.vertices, t.mu);
        }
    }

    /// Each vertex's edge neighbours, sorted and without repeats (faces with an
    /// index out of range are left out).
    pub fn vertex_neighbours(&self) -> Vec<Vec<u32>> {
        let mut ring: Vec<Vec<u32>> = vec![Vec::new(); self.vertices.len()];
        let n = self.vertices.len() as u32;
        for f in self.faces.iter().filter(|f| f.iter().all(|&v| v < n)) {
            for k in 0..3 {
                let (a, b) = (f[k], f[(k + 1) % 3]);
                if a != b {
                    ring[a as usize].push(b);
                    ring[b as usize].push(a);
                }
            }
        }
        for r in &mut ring {
            r.sort_unstable();
            r.dedup();
        }
        ring
    }
}
