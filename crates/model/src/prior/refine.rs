//! Latent refinement: the encoder's latent, fitted further to the mesh's own
//! signed distances through the frozen decoder (as DeepSDF infers a shape's
//! code). The encoder is one amortised guess for every shape; a few steps of
//! gradient descent on that one latent recover walls it thickens or drops,
//! without touching the decoder (so the latent space stays the prior's).

use burn::prelude::*;
use proximity3d_geometry::TriMesh;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::batch::PriorBatch;
use super::model::{Latent, ModelError, Prior};
use super::net::BatchTensors;
use super::trainer::TrainSettings;
use crate::samples::{prior_samples, PriorSamples, SampleConfig};
use crate::train::{learning_rate, TensorAdam};

/// How far to refine a latent.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
pub struct RefineOptions {
    /// Gradient steps (0: the encoder's latent as it is).
    pub steps: usize,
    /// Peak Adam step size, in latent units (cosine decay to 5 %).
    pub lr: f64,
    /// Near-surface queries drawn from the mesh (the uniform ones are a quarter of it).
    pub queries: usize,
    /// Queries per step, drawn afresh from those each step.
    pub batch: usize,
    /// Weight of ‖z − z₀‖² (mean over the latent's entries): keeps the latent
    /// near the encoder's, where the decoder and the reconstructors know it.
    pub anchor: f64,
    /// Seed of the queries.
    pub seed: u64,
}

impl Default for RefineOptions {
    fn default() -> Self {
        RefineOptions {
            steps: 100,
            lr: 0.05,
            queries: 32768,
            batch: 2048,
            anchor: 1e-3,
            seed: 0,
        }
    }
}

impl Prior {
    /// The latent of `mesh` (already in the object frame): the encoder's,
    /// refined for `opts.steps` steps.
    pub fn encode_refined(
        &self,
        mesh: &TriMesh,
        opts: &RefineOptions,
    ) -> Result<Latent, ModelError> {
        // Oriented once for both (the check builds a BVH of the mesh).
        let oriented = super::model::outward(mesh)?;
        let mesh = oriented.as_ref().unwrap_or(mesh);
        let z = self.encode_outward(mesh)?;
        self.refine_outward(mesh, &z, opts)
    }

    /// `z` fitted to the truncated signed distance of `mesh` by Adam on the
    /// latent alone: weighted L1 through the frozen decoder (the training loss)
    /// plus `anchor` · ‖z − z₀‖². The active cells and their states stay `z`'s.
    /// Deterministic: the queries and their order come from `opts.seed`.
    pub fn refine(
        &self,
        mesh: &TriMesh,
        z: &Latent,
        opts: &RefineOptions,
    ) -> Result<Latent, ModelError> {
        if opts.steps == 0 || z.cells.is_empty() {
            return Ok(z.clone());
        }
        let oriented = super::model::outward(mesh)?;
        self.refine_outward(oriented.as_ref().unwrap_or(mesh), z, opts)
    }

    /// [`Prior::refine`] of a mesh known to face outward.
    fn refine_outward(
        &self,
        mesh: &TriMesh,
        z: &Latent,
        opts: &RefineOptions,
    ) -> Result<Latent, ModelError> {
        if opts.steps == 0 || z.cells.is_empty() {
            return Ok(z.clone());
        }
        if z.grid != self.file.grid
            || z.width != self.file.net.latent
            || z.features.len() != z.cells.len() * z.width
            || z.state.len() != self.file.grid.cells()
        {
            return Err(ModelError::Input(format!(
                "latent refinement: the latent ({} cells × {} features, {} values, {} cell states) does not fit this prior ({} features per cell, {} cells)",
                z.cells.len(),
                z.width,
                z.features.len(),
                z.state.len(),
                self.file.net.latent,
                self.file.grid.cells()
            )));
        }
        let cfg = SampleConfig {
            near: opts.queries,
            uniform: opts.queries / 4,
            ..self.file.samples
        };
        let mut s = prior_samples(mesh, &self.file.grid, &cfg, opts.seed)
            .map_err(|e| ModelError::Input(e.to_string()))?;
        // The latent's own structure (the samples' is the same for the same
        // mesh, but a latent may come from elsewhere).
        s.active = vec![false; self.file.grid.cells()];
        for &c in &z.cells {
            s.active[c] = true;
        }
        s.state = z.state.clone();
        let n = s.query_points.len();
        let batch = opts.batch.clamp(1, n.max(1));
        let mut rng = ChaCha8Rng::seed_from_u64(opts.seed ^ 0x5EF1_4E00);
        let a = z.cells.len();
        let width = z.width;
        let z0 = Tensor::<3>::from_data(
            TensorData::new(z.features.clone(), [1, a, width]),
            &self.device,
        );
        let mut zt = z0.clone();
        let mut adam = TensorAdam::new(&z0);
        let tau = self.model.decoder.truncation();
        // The training loss's near-surface weighting (its defaults).
        let (near_weight, near_sigma) = {
            let t = TrainSettings::default();
            (t.near_weight as f32, t.near_sigma as f32)
        };
        for step in 0..opts.steps {
            let pick = rand::seq::index::sample(&mut rng, n, batch).into_vec();
            // The decoder reads no surface points: one placeholder keeps the
            // batch's encoder inputs small.
            let sub = PriorSamples {
                surface_points: s.surface_points.iter().take(1).copied().collect(),
                surface_normals: s.surface_normals.iter().take(1).copied().collect(),
                query_points: pick.iter().map(|&i| s.query_points[i]).collect(),
                sdf: pick.iter().map(|&i| s.sdf[i]).collect(),
                active: s.active.clone(),
                state: s.state.clone(),
            };
            let b = PriorBatch::new(&self.file.grid, &[&sub], near_weight, near_sigma);
            let t = BatchTensors::new(&b, &self.device);
            // Only the latent carries autodiff: the decoder's weights and the
            // batch are constants, so backward costs the latent's graph alone.
            let zg = zt.clone().autodiff().require_grad();
            let dense = self.model.decoder.cell_features(zg.clone(), &t);
            let pred = self.model.decoder.query(dense, &t);
            let fit = ((pred - t.target.clone()).abs() * t.weight.clone())
                .mean()
                .div_scalar(tau);
            let anchor = (zg.clone() - z0.clone())
                .powf_scalar(2.0)
                .mean()
                .mul_scalar(opts.anchor);
            let loss = fit + anchor;
            let grads = loss.backward();
            let g = zg
                .grad(&grads)
                .ok_or_else(|| ModelError::Input("latent refinement: no gradient".into()))?;
            let lr = learning_rate(step, opts.lr, 0, opts.steps, 0.05);
            zt = zt - adam.direction(g).mul_scalar(lr);
        }
        let features: Vec<f32> = zt
            .into_data()
            .convert::<f32>()
            .try_into_vec::<f32>()
            .map_err(|e| ModelError::Input(format!("{e:?}")))?;
        Ok(Latent {
            features,
            ..z.clone()
        })
    }
}
