//! The surrogate's network ε_θ(C_t, g, t) (docs/surrogate.md): a Diffusion
//! Transformer over the N channel tokens of one view.
//!
//! Token j reads the noisy field value C_t,j, the geometric prior's value g_j (the
//! condition) and the site geometry χ_j (position and frame, in the sensor frame:
//! the field depends on the object's relation to the sensor, which g carries):
//!
//!   h_j = ψ_x(C_t,j) + ψ_g(g_j) + ψ_χ(χ_j).
//!
//! Then L blocks of Manifold Sensing Attention over the textile graph (the fused
//! neighbourhood attention of the reconstructor, with the relative-pose term m_jk),
//! optionally followed by blocks of global attention over all channels, each
//! conditioned on the diffusion step by adaLN-Zero (Peebles & Xie 2023): from
//! c = ψ_t(γ(t)), a zero-initialised linear map gives the shift, scale and gate of
//! the attention and of the feed-forward branch, so every block starts as the
//! identity. A final modulated norm and a zero-initialised head give ε̂_j.

use burn::module::{Module, Param};
use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::silu;

use crate::kernels::fused_available;
use crate::kernels::nbhd::neighbourhood_attention_packed;
use crate::recon::net::{by_rows, dense_attention, Mlp2, SensorInputs};

/// Sizes and switches of the surrogate network.
#[derive(Config, Debug, PartialEq)]
pub struct SurrogateNetConfig {
    /// d, the token width.
    #[config(default = 64)]
    pub d_model: usize,
    /// MSA blocks over the manifold graph.
    #[config(default = 4)]
    pub msa_layers: usize,
    /// Blocks of global attention over all channels after the MSA blocks (the
    /// long-range coupling experiment).
    #[config(default = 0)]
    pub global_layers: usize,
    /// The relative-pose term m_jk of MSA (without it: graph attention).
    #[config(default = true)]
    pub relative_pose: bool,
    /// Site positions are divided by this (m) to be of order one.
    #[config(default = 0.05)]
    pub position_scale: f64,
    /// T, the diffusion steps of the cosine schedule.
    #[config(default = 1000)]
    pub diffusion_steps: usize,
    /// Sinusoid frequencies of the step embedding γ(t).
    #[config(default = 32)]
    pub step_frequencies: usize,
    /// Predict v = √ᾱ ε − √(1 − ᾱ) x_0 instead of ε (Salimans & Ho 2022). At the
    /// first sampler steps ᾱ is near zero, where ε says almost nothing about x_0
    /// and v is x_0 itself (less its sign).
    #[config(default = false)]
    pub v_prediction: bool,
}

impl SurrogateNetConfig {
    /// The training objective as a formula, for titles and logs: what the
    /// network regresses, or the distilled student's one-step target.
    pub fn objective(&self, distilled: bool) -> &'static str {
        if distilled {
            "one-step ‖x̂₀ − x̂₀(teacher)‖² (distilled)"
        } else if self.v_prediction {
            "v-prediction ‖v − v̂‖²"
        } else {
            "noise prediction ‖ε − ε̂‖²"
        }
    }

    /// A network of this config with fresh, seeded weights.
    pub fn init(&self, device: &Device) -> SurrogateNet {
        let d = self.d_model;
        let block = |global: bool| DitBlock {
            modulation: zeros_linear(d, 6 * d, device),
            qkv: LinearConfig::new(d, 3 * d).init(device),
            psi_m: (!global && self.relative_pose).then(|| Mlp2::new(9, d, d, device)),
            ff: Mlp2::new(d, 4 * d, d, device),
            global,
        };
        SurrogateNet {
            psi_x: Mlp2::new(1, d, d, device),
            psi_g: Mlp2::new(1, d, d, device),
            psi_chi: Mlp2::new(9, d, d, device),
            psi_t: Mlp2::new(2 * self.step_frequencies, d, d, device),
            blocks: (0..self.msa_layers)
                .map(|_| block(false))
                .chain((0..self.global_layers).map(|_| block(true)))
                .collect(),
            final_modulation: zeros_linear(d, 2 * d, device),
            head: zeros_linear(d, 1, device),
            frequencies: self.step_frequencies,
            steps: self.diffusion_steps,
            v_prediction: self.v_prediction,
        }
    }
}

/// A Linear with zero weight and bias (adaLN-Zero's modulation and the head).
fn zeros_linear(i: usize, o: usize, device: &Device) -> Linear {
    let mut l = LinearConfig::new(i, o).init(device);
    // Fresh parameters (a mapped one would lose its gradient tracking).
    l.weight = Param::from_tensor(Tensor::zeros([i, o], device));
    l.bias = Some(Param::from_tensor(Tensor::zeros([o], device)));
    l
}

/// x normalised over its last axis, without a learned affine (adaLN supplies it).
fn plain_norm(x: Tensor<3>) -> Tensor<3> {
    let mean = x.clone().mean_dim(2);
    let centred = x - mean;
    let var = centred.clone().powi_scalar(2).mean_dim(2);
    centred / var.add_scalar(1e-6).sqrt()
}

/// x · (1 + scale) + shift, with scale and shift [BV, d] broadcast over the tokens.
fn modulate(x: Tensor<3>, shift: Tensor<2>, scale: Tensor<2>) -> Tensor<3> {
    x * scale.add_scalar(1.0).unsqueeze_dim::<3>(1) + shift.unsqueeze_dim::<3>(1)
}

/// One DiT block: adaLN-Zero attention (over the graph, or global), then an
/// adaLN-Zero feed-forward branch.
#[derive(Module, Debug)]
pub struct DitBlock {
    /// c → [shift₁, scale₁, gate₁, shift₂, scale₂, gate₂], zero-initialised.
    modulation: Linear,
    qkv: Linear,
    /// ψ_m of the relative pose δ_jk (MSA only).
    psi_m: Option<Mlp2>,
    ff: Mlp2,
    global: bool,
}

impl DitBlock {
    fn forward(&self, h: Tensor<3>, c: Tensor<2>, sensor: &SensorInputs) -> Tensor<3> {
        let [bv, n, d] = h.dims();
        let m6 = self.modulation.forward(silu(c)).reshape([bv, 6, d]);
        let part = |i: usize| m6.clone().slice([0..bv, i..i + 1, 0..d]).reshape([bv, d]);
        let x = modulate(plain_norm(h.clone()), part(0), part(1));
        let qkv = by_rows(&self.qkv, x);
        let m = self.psi_m.as_ref().map(|p| p.forward(sensor.delta.clone()));
        let att = if !self.global && fused_available(&h.device()) {
            let nb = &sensor.nbhd;
            let m = m.unwrap_or_else(|| Tensor::zeros([nb.n, nb.k, d], &h.device()));
            neighbourhood_attention_packed(qkv, m, nb, 1.0 / (d as f32).sqrt())
        } else {
            let q = qkv.clone().slice([0..bv, 0..n, 0..d]);
            let k = qkv.clone().slice([0..bv, 0..n, d..2 * d]);
            let v = qkv.slice([0..bv, 0..n, 2 * d..3 * d]);
            dense_attention(q, k, v, m.as_ref(), sensor, self.global)
        };
        let h = h + att * part(2).unsqueeze_dim::<3>(1);
        let x = modulate(plain_norm(h.clone()), part(3), part(4));
        h + self.ff.forward(x) * part(5).unsqueeze_dim::<3>(1)
    }
}

/// ε_θ(C_t, g, t).
#[derive(Module, Debug)]
pub struct SurrogateNet {
    /// ψ_x: the noisy field value.
    psi_x: Mlp2,
    /// ψ_g: the condition, the geometric prior's value.
    psi_g: Mlp2,
    /// ψ_χ: the site's position and frame.
    psi_chi: Mlp2,
    /// ψ_t: the diffusion step's embedding c.
    psi_t: Mlp2,
    blocks: Vec<DitBlock>,
    /// c → [shift, scale] of the final norm, zero-initialised.
    final_modulation: Linear,
    /// ε̂_j, zero-initialised.
    head: Linear,
    frequencies: usize,
    steps: usize,
    v_prediction: bool,
}

impl SurrogateNet {
    /// γ(t) for each view's step: [BV, 2F] sines and cosines of t / T at
    /// frequencies 1 … 1000^(…) (the transformer's geometric ladder).
    pub fn step_embedding(&self, t: &[usize], device: &Device) -> Tensor<2> {
        let f = self.frequencies;
        let mut v = Vec::with_capacity(t.len() * 2 * f);
        for &ti in t {
            let x = ti as f64;
            for k in 0..f {
                let w = (-(k as f64) / f as f64 * 1000f64.ln()).exp();
                v.push((x * w).sin() as f32);
            }
            for k in 0..f {
                let w = (-(k as f64) / f as f64 * 1000f64.ln()).exp();
                v.push((x * w).cos() as f32);
            }
        }
        Tensor::from_data(TensorData::new(v, [t.len(), 2 * f]), device)
    }

    /// T of the schedule it was trained with.
    pub fn diffusion_steps(&self) -> usize {
        self.steps
    }

    /// Whether the output is v (else ε).
    pub fn predicts_v(&self) -> bool {
        self.v_prediction
    }

    /// ε̂ [BV, N] from the noisy fields x_t [BV, N], the conditions g [BV, N]
    /// (both standardised) and the steps t (one per view).
    pub fn forward(
        &self,
        x_t: Tensor<2>,
        g: Tensor<2>,
        t: &[usize],
        sensor: &SensorInputs,
    ) -> Tensor<2> {
        let [bv, n] = x_t.dims();
        let device = x_t.device();
        let geo = self.psi_chi.forward(sensor.chi.clone()); // [N, d]
        let d = geo.dims()[1];
        let mut h = self.psi_x.forward(x_t.reshape([bv, n, 1]))
            + self.psi_g.forward(g.reshape([bv, n, 1]))
            + geo.unsqueeze_dim::<3>(0);
        let c = self.psi_t.forward(self.step_embedding(t, &device));
        for b in &self.blocks {
            h = b.forward(h, c.clone(), sensor);
        }
        let m2 = self.final_modulation.forward(silu(c)).reshape([bv, 2, d]);
        let shift = m2.clone().slice([0..bv, 0..1, 0..d]).reshape([bv, d]);
        let scale = m2.slice([0..bv, 1..2, 0..d]).reshape([bv, d]);
        let x = modulate(plain_norm(h), shift, scale);
        by_rows(&self.head, x).reshape([bv, n])
    }
}
