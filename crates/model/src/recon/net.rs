//! The reconstructor of docs/recon.md: channel features, Manifold Sensing Attention
//! over the textile graph, learned-query view pooling, a fusion transformer with
//! shape and register tokens, and 512 cell queries that give the occupancy and the
//! 32 latent features of every cell.

use burn::module::{Module, Param};
use burn::nn::attention::{MhaInput, MultiHeadAttention, MultiHeadAttentionConfig};
use burn::nn::transformer::{
    TransformerEncoder, TransformerEncoderConfig, TransformerEncoderInput,
};
use burn::nn::{LayerNorm, LayerNormConfig, Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::{relu, softmax};
use proximity3d_sensor::{rho, SensingManifold};

use super::evidence::{CellEvidence, EvidenceOptions};
use crate::grid::LatentGrid;
use crate::kernels::fused_available;
use crate::kernels::nbhd::{neighbourhood_attention_packed, Neighbourhood};
use crate::prior::batch::{cell_position, POS_DIM};

/// How channels exchange information within a view (the ablation switch, §8.8).
#[derive(Config, Debug, PartialEq, Copy)]
pub enum Aggregation {
    /// Manifold Sensing Attention: graph neighbourhood + relative-pose embedding m_jk.
    Msa,
    /// Graph attention over the same neighbourhood, without m_jk.
    Gat,
    /// Plain self-attention across all channels, no graph.
    Full,
}

impl Aggregation {
    /// The switch's value in configs and tables.
    pub fn name(&self) -> &'static str {
        match self {
            Aggregation::Msa => "msa",
            Aggregation::Gat => "gat",
            Aggregation::Full => "full",
        }
    }

    /// The aggregation of a name (`msa`, `gat`, `full`).
    pub fn parse(s: &str) -> Option<Aggregation> {
        match s {
            "msa" => Some(Aggregation::Msa),
            "gat" => Some(Aggregation::Gat),
            "full" => Some(Aggregation::Full),
            _ => None,
        }
    }
}

/// The frame of the site geometry χ that the channel features see (§8.1).
#[derive(Config, Debug, PartialEq, Copy)]
pub enum SiteFrame {
    /// χ_j = [x_j, ρ(R_j)] in the sensor's frame: the same for every view.
    Sensor,
    /// χ_ij = [R̄_i x_j + b_i, ρ(R̄_i R_j)]: where site j is in the workspace at view i.
    /// The view's pooled token then already speaks of workspace positions, which the
    /// network would otherwise have to learn to rotate by ξ_i (docs/recon.md: it
    /// learns several times faster).
    World,
}

/// Sizes of the reconstructor.
#[derive(Config, Debug, PartialEq)]
pub struct ReconNetConfig {
    /// d, the token width everywhere (384 in the paper).
    #[config(default = 384)]
    pub d_model: usize,
    /// Attention heads.
    #[config(default = 6)]
    pub heads: usize,
    /// MSA layers.
    #[config(default = 2)]
    pub msa_layers: usize,
    /// Fusion transformer layers.
    #[config(default = 6)]
    pub fusion_layers: usize,
    /// Cell decoder blocks.
    #[config(default = 4)]
    pub cell_layers: usize,
    /// Learned shape tokens S.
    #[config(default = 8)]
    pub shape_tokens: usize,
    /// Register tokens in front of the views.
    #[config(default = 4)]
    pub register_tokens: usize,
    /// Cells of the latent grid (8³).
    #[config(default = 512)]
    pub cells: usize,
    /// Features per cell (32, the shape prior's latent width).
    #[config(default = 32)]
    pub latent: usize,
    /// Fourier bands of γ(ξ_i).
    #[config(default = 6)]
    pub fourier: usize,
    /// Positions are divided by this (m) to be of order one.
    #[config(default = 0.05)]
    pub position_scale: f64,
    /// How channels exchange information (the ablation switch).
    #[config(default = "Aggregation::Msa")]
    pub aggregation: Aggregation,
    /// The frame of the site descriptors χ.
    #[config(default = "SiteFrame::World")]
    pub site_frame: SiteFrame,
    /// Cell evidence (`evidence.rs`): each cell query also reads the mean channel
    /// feature of the felt points inside it and the felt and free counts.
    #[config(default = true)]
    pub evidence: bool,
    /// τ: the response at which a channel counts as felt.
    #[config(default = 0.03)]
    pub evidence_threshold: f64,
    /// d_max (m) of docs/sensing.md, to place the felt points.
    #[config(default = 0.03)]
    pub d_max: f64,
    /// Cells talk to each other: each cell block self-attends over the 512
    /// cells before it reads the shape tokens (the reference code's decoder).
    /// Without it, neighbouring cells predict their features independently.
    #[config(default = false)]
    pub cell_self_attention: bool,
    /// A final LayerNorm and a linear projection on the shape tokens S before
    /// the cells read them (the reference code's).
    #[config(default = false)]
    pub shape_projection: bool,
    /// Post-norm fusion layers with a ReLU feed-forward (the reference code's);
    /// otherwise pre-norm with GELU.
    #[config(default = false)]
    pub fusion_post_norm: bool,
    /// The fields are standardised per channel before the network reads them,
    /// (C_j − μ_j) / σ with the training fields' statistics (the reference
    /// code's; recorded in model.toml as `input_scale`).
    #[config(default = false)]
    pub standardise_inputs: bool,
}

/// Deserialises a `[net]` table in which fields added after it was written may
/// be missing: they take [`ReconNetConfig::new`]'s defaults, the behaviour
/// before they existed (burn's `Config` derive gives serde no defaults).
pub fn net_config_with_defaults<'de, D>(d: D) -> Result<ReconNetConfig, D::Error>
where
    D: serde::Deserializer<'de>,
{
    use serde::de::Error;
    use serde::Deserialize;
    let given = toml::Value::deserialize(d)?;
    let mut base = toml::Value::try_from(ReconNetConfig::new()).map_err(D::Error::custom)?;
    match (&mut base, given) {
        (toml::Value::Table(b), toml::Value::Table(g)) => b.extend(g),
        _ => return Err(D::Error::custom("[net] must be a table")),
    }
    base.try_into().map_err(D::Error::custom)
}

impl ReconNetConfig {
    /// The paper's network as published (d = 384; sites in the sensor
    /// frame, no cell evidence).
    pub fn paper() -> Self {
        ReconNetConfig::new()
            .with_site_frame(SiteFrame::Sensor)
            .with_evidence(false)
    }

    /// A size that trains on two CPU cores in about an hour, with the two
    /// additions that let it learn in that time (docs/recon.md).
    pub fn cpu() -> Self {
        ReconNetConfig::new()
            .with_d_model(64)
            .with_heads(4)
            .with_fusion_layers(4)
            .with_cell_layers(2)
    }

    /// τ and d_max of the cell evidence.
    pub fn evidence_options(&self) -> EvidenceOptions {
        EvidenceOptions {
            threshold: self.evidence_threshold,
            d_max: self.d_max,
        }
    }

    /// A network of this config with fresh, seeded weights.
    pub fn init(&self, device: &Device) -> ReconNet {
        let d = self.d_model;
        let ln = || LayerNormConfig::new(d).init(device);
        ReconNet {
            psi_c: Mlp2::new(1, d, d, device),
            psi_g: Mlp2::new(9, d, d, device),
            channel: (0..self.msa_layers)
                .map(|_| ChannelAttention {
                    norm: ln(),
                    wq: LinearConfig::new(d, d).init(device),
                    wk: LinearConfig::new(d, d).init(device),
                    wv: LinearConfig::new(d, d).init(device),
                    psi_m: (self.aggregation == Aggregation::Msa)
                        .then(|| Mlp2::new(9, d, d, device)),
                })
                .collect(),
            psi_s: Mlp2::new(9, d, d, device),
            pool: QueryPool::new(2 * d, d, self.heads, device),
            psi_t: Mlp2::new(d + fourier_width(self.fourier), d, d, device),
            tokens: param([1, self.shape_tokens + self.register_tokens, d], device),
            fusion: TransformerEncoderConfig::new(d, 4 * d, self.heads, self.fusion_layers)
                .with_dropout(0.0)
                .with_norm_first(!self.fusion_post_norm)
                .with_activation(if self.fusion_post_norm {
                    burn::nn::activation::ActivationConfig::Relu
                } else {
                    burn::nn::activation::ActivationConfig::Gelu
                })
                .init(device),
            shape_norm: self.shape_projection.then(ln),
            shape_proj: self
                .shape_projection
                .then(|| LinearConfig::new(d, d).init(device)),
            cell_queries: param([1, self.cells, d], device),
            cell_pos: LinearConfig::new(POS_DIM, d).init(device),
            psi_e: self.evidence.then(|| Mlp2::new(d + 2, d, d, device)),
            cell: (0..self.cell_layers)
                .map(|_| CrossBlock {
                    self_norm: self.cell_self_attention.then(ln),
                    self_attn: self.cell_self_attention.then(|| mha(d, self.heads, device)),
                    norm1: ln(),
                    attn: mha(d, self.heads, device),
                    norm2: ln(),
                    ff: Mlp2::new(d, 4 * d, d, device),
                })
                .collect(),
            cell_norm: ln(),
            psi_cell: occupancy_head(d, self.latent, device),
            shape_tokens: self.shape_tokens,
            fourier: self.fourier,
            full: self.aggregation == Aggregation::Full,
            world: self.site_frame == SiteFrame::World,
        }
    }
}

/// The sensor's side of the network, on a device: built once per sensor.
#[derive(Clone, Debug)]
pub struct SensorInputs {
    /// χ_j = [x_j / scale, ρ(R_j)]: [N, 9].
    pub chi: Tensor<2>,
    /// N(j) (j itself first) flattened: [N · K], padded with j.
    pub neighbours: Tensor<1, Int>,
    /// Padding of N(j): [1, N, K] (true = not a neighbour).
    pub pad: Tensor<3, Bool>,
    /// δ_jk = [R_jᵀ(x_k − x_j) / scale, ρ(R_jᵀ R_k)]: [N, K, 9].
    pub delta: Tensor<3>,
    /// Places slot k of N(j) at column n(j, k): [N, N, K] one-hot (padding: 0).
    pub place: Tensor<3>,
    /// 0 on the neighbourhood (and the site itself), −10⁹ elsewhere: [1, N, N].
    pub bias: Tensor<3>,
    /// N(j) on the host, for the fused attention.
    pub nbhd: Neighbourhood,
}

impl SensorInputs {
    /// From a manifold: positions divided by `scale` (m).
    pub fn new(m: &SensingManifold, scale: f64, device: &Device) -> Self {
        let n = m.len();
        let nb = m.neighbours();
        let k = 1 + nb.iter().map(Vec::len).max().unwrap_or(0);
        let mut idx = Vec::with_capacity(n * k);
        let mut place = vec![0f32; n * n * k];
        let mut bias = vec![-1.0e9f32; n * n];
        let mut pad = Vec::with_capacity(n * k);
        let mut delta = Vec::with_capacity(n * k * 9);
        let mut slots = Vec::with_capacity(n * k);
        for (j, nbj) in nb.iter().enumerate() {
            let rj = m.frames[j];
            let list: Vec<usize> = std::iter::once(j)
                .chain(nbj.iter().map(|&x| x as usize))
                .collect();
            for slot in 0..k {
                let kk = list.get(slot).copied();
                let other = kk.unwrap_or(j);
                idx.push(other as i64);
                pad.push(kk.is_none());
                slots.push(kk.map(|c| c as u32));
                if kk.is_some() {
                    place[(j * n + other) * k + slot] = 1.0;
                    bias[j * n + other] = 0.0;
                }
                let x = rj.transpose() * (m.sites[other] - m.sites[j]) / scale;
                let r = rho(&(rj.transpose() * m.frames[other]));
                delta.extend([x.x, x.y, x.z, r[0], r[1], r[2], r[3], r[4], r[5]].map(|v| v as f32));
            }
        }
        let chi: Vec<f32> = (0..n)
            .flat_map(|j| {
                let mut c = m.chi(j);
                for v in &mut c[..3] {
                    *v /= scale;
                }
                c.map(|v| v as f32)
            })
            .collect();
        SensorInputs {
            chi: Tensor::from_data(TensorData::new(chi, [n, 9]), device),
            neighbours: Tensor::from_data(TensorData::new(idx, [n * k]), device),
            pad: Tensor::from_data(TensorData::new(pad, [1, n, k]), device),
            delta: Tensor::from_data(TensorData::new(delta, [n, k, 9]), device),
            place: Tensor::from_data(TensorData::new(place, [n, n, k]), device),
            bias: Tensor::from_data(TensorData::new(bias, [1, n, n]), device),
            nbhd: Neighbourhood {
                n,
                k,
                idx: slots.into(),
            },
        }
    }
}

/// The sensor-only terms of the network, computed once per batch (not per view).
#[derive(Clone, Debug)]
pub struct SensorTerms {
    /// In the sensor frame: ψ_g(χ_j) [N, d] and relu(W₁ χ_j), the hidden layer of
    /// s_j = ψ_s(χ_j) [N, d] (Φ applies the output layer after pooling). `None`
    /// in the world frame, where they depend on each view's pose.
    pub site: Option<(Tensor<2>, Tensor<2>)>,
    /// m_jk = ψ_m(δ_jk) per attention layer: [N, K, d] (MSA only).
    pub m: Vec<Option<Tensor<3>>>,
}

/// χ_ij = [R̄_i x_j + b_i, R̄_i r1_j, R̄_i r2_j]: the sites' geometry χ [N, 9]
/// (position / scale, the frame's first two columns) carried by each view's pose
/// ξ_i = [b_i / scale, ρ(R̄_i)] [B, V, 9], as [B·V, N, 9]. R̄_i is rebuilt from ρ
/// with its third column c₁ × c₂ (ρ of a rotation is exactly orthonormal).
pub fn posed_sites(chi: &Tensor<2>, xi: Tensor<3>) -> Tensor<3> {
    let [b, v, _] = xi.dims();
    let [n, _] = chi.dims();
    let bv = b * v;
    let xi = xi.reshape([bv, 9]);
    let col = |k: usize| xi.clone().slice([0..bv, 3 + 3 * k..6 + 3 * k]);
    let (c1, c2) = (col(0), col(1));
    let c3 = c1.clone().cross(c2.clone(), 1);
    // Rows of R̄ᵀ are the columns of R̄: y = x R̄ᵀ for row vectors x.
    let rt = Tensor::stack::<3>(vec![c1, c2, c3], 1); // [BV, 3, 3]
    let rows = chi.clone().reshape([1, 3 * n, 3]).expand([bv, 3 * n, 3]);
    let turned = rows.matmul(rt).reshape([bv, n, 9]);
    let shift = Tensor::cat(
        vec![
            xi.slice([0..bv, 0..3]),
            Tensor::zeros([bv, 6], &chi.device()),
        ],
        1,
    );
    turned + shift.unsqueeze_dim::<3>(1)
}

/// Rows from which a two-layer MLP runs fused on flex (below, burn's ops are as fast).
const FUSED_MLP_ROWS: usize = 4096;

/// The widest layer the tile-fused ops (`mlp::mlp2`, `norm::norm_linear`) are used
/// for. They pay where the passes over memory dominate (the cpu config's d = 64:
/// its step went from 1.22× to 0.95× PyTorch's); at d = 384 burn's one big product
/// with gemm's AVX-512 kernels is faster than the tiles through matrixmultiply
/// (the paper config's step went from 1.01× to 1.15× with them, measured).
const FUSED_MAX_WIDTH: usize = 128;

/// A 2-layer MLP, ψ(x) = W₂ relu(W₁ x).
#[derive(Module, Debug)]
pub struct Mlp2 {
    a: Linear,
    b: Linear,
}

impl Mlp2 {
    /// ψ: i → h → o, with burn's default initialisation.
    pub fn new(i: usize, h: usize, o: usize, device: &Device) -> Self {
        Mlp2 {
            a: LinearConfig::new(i, h).init(device),
            b: LinearConfig::new(h, o).init(device),
        }
    }

    /// ψ(x) on the last axis.
    pub fn forward<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        let mut dims = x.dims();
        let rows = dims[..D - 1].iter().product::<usize>();
        if let (Some(b1), Some(b2), true) = (
            &self.a.bias,
            &self.b.bias,
            rows >= FUSED_MLP_ROWS
                && self.a.weight.dims()[1] <= FUSED_MAX_WIDTH
                && fused_available(&x.device()),
        ) {
            // One fused pass per tile of rows (`kernels/mlp.rs`).
            let y = crate::kernels::mlp::mlp2(
                x.reshape([rows, dims[D - 1]]),
                self.a.weight.val(),
                b1.val(),
                self.b.weight.val(),
                b2.val(),
            );
            dims[D - 1] = y.dims()[1];
            return y.reshape(dims);
        }
        by_rows(&self.b, self.hidden(x))
    }

    /// relu(W₁ x), the hidden layer.
    pub fn hidden<const D: usize>(&self, x: Tensor<D>) -> Tensor<D> {
        relu(by_rows(&self.a, x))
    }

    /// W₂, the output layer.
    pub fn output_layer(&self) -> &Linear {
        &self.b
    }
}

/// `layer` applied to x [.., d_in] as one [rows, d_in] product. burn's autodiff
/// takes a Linear on a 3-D input as a batched product and forms its weight gradient
/// per batch before summing: measured 2.5× slower backward than this at
/// [512 · 100, 384] → 1,152 (`examples/op_profile.rs`), 1.2× at d = 64.
pub fn by_rows<const D: usize>(layer: &Linear, x: Tensor<D>) -> Tensor<D> {
    let mut dims = x.dims();
    let d_in = dims[D - 1];
    let rows = dims[..D - 1].iter().product::<usize>();
    let y = layer.forward(x.reshape([rows, d_in]));
    dims[D - 1] = y.dims()[1];
    y.reshape(dims)
}

/// One layer of channel attention within each view (MSA, GAT or full).
#[derive(Module, Debug)]
pub struct ChannelAttention {
    norm: LayerNorm,
    wq: Linear,
    wk: Linear,
    wv: Linear,
    /// ψ_m (MSA only).
    psi_m: Option<Mlp2>,
}

impl ChannelAttention {
    /// h [BV, N, d] → h + attention. `m` is m_jk [N, K, d] for MSA.
    ///
    /// MSA and GAT run the fused neighbourhood attention of `nbhd` on flex (K of
    /// the N channels per site, with its own backward pass), and the dense masked
    /// form elsewhere; `full` attends over all channels densely.
    fn forward(
        &self,
        h: Tensor<3>,
        sensor: &SensorInputs,
        m: Option<&Tensor<3>>,
        full: bool,
    ) -> Tensor<3> {
        let fused = !full && fused_available(&h.device());
        if !fused {
            let x = crate::kernels::norm::layer_norm(&self.norm, h.clone());
            let (q, k, v) = (
                by_rows(&self.wq, x.clone()),
                by_rows(&self.wk, x.clone()),
                by_rows(&self.wv, x),
            );
            return h + dense_attention(q, k, v, m, sensor, full);
        }
        // [q | k | v] from one product with the three weights side by side.
        let [bv, n, d] = h.dims();
        let w = Tensor::cat(
            vec![
                self.wq.weight.val(),
                self.wk.weight.val(),
                self.wv.weight.val(),
            ],
            1,
        );
        let bias = |l: &Linear| {
            l.bias
                .as_ref()
                .map_or_else(|| Tensor::zeros([d], &h.device()), |b| b.val())
        };
        let b = Tensor::cat(vec![bias(&self.wq), bias(&self.wk), bias(&self.wv)], 0);
        let rows = h.clone().reshape([bv * n, d]);
        let qkv = match &self.norm.beta {
            // Narrow layers: the norm and the product in one tiled pass.
            Some(beta) if d <= FUSED_MAX_WIDTH => {
                crate::kernels::norm::norm_linear(rows, self.norm.gamma.val(), beta.val(), w, b)
            }
            // Wide ones: the fused norm, then one [rows, d] · [d, 3d] product.
            _ => burn::tensor::module::linear(
                crate::kernels::norm::layer_norm(&self.norm, rows),
                w,
                Some(b),
            ),
        }
        .reshape([bv, n, 3 * d]);
        let nb = &sensor.nbhd;
        let m = m
            .cloned()
            .unwrap_or_else(|| Tensor::zeros([nb.n, nb.k, d], &qkv.device()));
        let out = neighbourhood_attention_packed(qkv, m, nb, 1.0 / (d as f32).sqrt());
        h + out
    }
}

/// The channel attention Σ_k a_ijk (W_V h_ik + m_jk) in its dense form, for any
/// backend: q, k, v [BV, N, d], m_jk [N, K, d] (MSA) → [BV, N, d].
///
/// Computed over the N × N channel pairs with matrix products: the scores
/// q_j·k_k' for all pairs, m_jk placed at the neighbours' columns, and the
/// non-neighbours masked out before the softmax (their weight is exactly zero;
/// `full` keeps them all). The formula of docs/recon.md without materialising the
/// [BV, N, K, d] gathers, which made the layer memory-bound (4–5× slower).
pub fn dense_attention(
    q: Tensor<3>,
    k: Tensor<3>,
    v: Tensor<3>,
    m: Option<&Tensor<3>>,
    sensor: &SensorInputs,
    full: bool,
) -> Tensor<3> {
    let [bv, n, d] = q.dims();
    let scale = 1.0 / (d as f64).sqrt();
    // (W_Q h_ij)ᵀ(W_K h_ik): [BV, N, N]
    let mut scores = q.clone().matmul(k.swap_dims(1, 2));
    // m_jk on the dense pairs: M [N, N, d] (zero off the neighbourhood).
    let dense_m = m.map(|m| sensor.place.clone().matmul(m.clone()));
    if let Some(mm) = &dense_m {
        // (W_Q h_ij)ᵀ m_jk, one product per site j.
        let qm = q.swap_dims(0, 1).matmul(mm.clone().swap_dims(1, 2));
        scores = scores + qm.swap_dims(0, 1);
    }
    let mut scores = scores.mul_scalar(scale);
    if !full {
        scores = scores + sensor.bias.clone();
    }
    let a = softmax(scores, 2);
    // Σ_k a_ijk (W_V h_ik + m_jk)
    let mut out = a.clone().matmul(v);
    if let Some(mm) = dense_m {
        out = out + a.swap_dims(0, 1).matmul(mm).swap_dims(0, 1);
    }
    debug_assert_eq!(out.dims(), [bv, n, d]);
    out
}

/// Φ: learned-query attention pooling over a view's channels (multi-head).
///
/// u = W_o · concat_h Σ_j a_hj W_v^h x_j + b,  a_hj = softmax_j(q_h · W_k^h x_j / √d_h),
/// x_j = W_in [h_j; s_j] + b_in. With one query per head the products fold: the
/// scores are [h_j; s_j] · (W_in W_k^h q_h) and the values W_v^h W_in applied to
/// the pooled [h; s], so no projected [B·V, N, d] tensor is ever formed (the same
/// function as a multi-head attention layer with a learned query, at a fraction of
/// its cost; the key's bias would shift every score of a head alike, so it has none).
#[derive(Module, Debug)]
pub struct QueryPool {
    input: Linear,
    /// q_h, one learned query per head: [heads, d_h].
    query: Param<Tensor<2>>,
    key: Linear,
    value: Linear,
    output: Linear,
    heads: usize,
}

impl QueryPool {
    fn new(d_in: usize, d: usize, heads: usize, device: &Device) -> Self {
        QueryPool {
            input: LinearConfig::new(d_in, d).init(device),
            query: Param::from_tensor(Tensor::random(
                [heads, d / heads],
                burn::tensor::Distribution::Normal(0.0, 1.0),
                device,
            )),
            key: LinearConfig::new(d, d).with_bias(false).init(device),
            value: LinearConfig::new(d, d).init(device),
            output: LinearConfig::new(d, d).init(device),
            heads,
        }
    }

    /// W_in W_k^h q_h per head: [d_in, heads] (the scores are x_j · this / √d_h).
    fn key_query(&self) -> Tensor<2> {
        let [_, d] = self.input.weight.dims();
        let (heads, dh) = (self.heads, d / self.heads);
        let wk = self.key.weight.val().reshape([d, heads, dh]);
        let kq = (wk * self.query.val().unsqueeze_dim::<3>(0))
            .sum_dim(2)
            .reshape([d, heads]);
        self.input.weight.val().matmul(kq)
    }

    /// The output from the pooled inputs Σ_j a_hj x_j [B·V, heads, d_in].
    fn output_of_pooled(&self, pooled: Tensor<3>) -> Tensor<2> {
        let [bv, _, d_in] = pooled.dims();
        let [_, d] = self.input.weight.dims();
        let (heads, dh) = (self.heads, d / self.heads);
        // W_v^h W_in per head: [heads, d_in, d_h], and the folded bias.
        let w_eff = self
            .input
            .weight
            .val()
            .matmul(self.value.weight.val())
            .reshape([d_in, heads, dh])
            .swap_dims(0, 1);
        let mut b_eff = self
            .input
            .bias
            .as_ref()
            .map(|b| {
                b.val()
                    .unsqueeze_dim::<2>(0)
                    .matmul(self.value.weight.val())
                    .reshape([d])
            })
            .unwrap_or_else(|| Tensor::zeros([d], &self.query.val().device()));
        if let Some(bv_) = &self.value.bias {
            b_eff = b_eff + bv_.val();
        }
        let v = pooled.swap_dims(0, 1).matmul(w_eff); // [heads, BV, d_h]
        let v = v.swap_dims(0, 1).reshape([bv, d]) + b_eff.unsqueeze_dim::<2>(0);
        self.output.forward(v)
    }

    /// [B·V, N, d_in] → [B·V, d].
    pub fn forward(&self, hs: Tensor<3>) -> Tensor<2> {
        let [bv, n, d_in] = hs.dims();
        let [_, d] = self.input.weight.dims();
        let heads = self.heads;
        let scores = burn::tensor::module::linear(
            hs.clone().reshape([bv * n, d_in]),
            self.key_query(),
            None,
        )
        .reshape([bv, n, heads])
        .div_scalar(((d / heads) as f64).sqrt());
        let a = softmax(scores, 1); // [BV, N, heads]
        self.output_of_pooled(a.swap_dims(1, 2).matmul(hs))
    }

    /// `forward([h; s])` with s = `second`(r) [B·V, N, d_s] given by its input r: the
    /// output layer of s moves past the pooling (Σ_j a_hj = 1), so it runs on
    /// [B·V, heads] rows instead of [B·V, N], and [h; s] is never concatenated.
    pub fn forward_split(&self, h: Tensor<3>, r: Tensor<3>, second: &Linear) -> Tensor<2> {
        let [bv, n, dh_in] = h.dims();
        let dr = r.dims()[2];
        let [_, d] = self.input.weight.dims();
        let heads = self.heads;
        let kq = self.key_query();
        let ds = kq.dims()[0] - dh_in;
        let (k_h, k_s) = (
            kq.clone().slice([0..dh_in, 0..heads]),
            kq.slice([dh_in..dh_in + ds, 0..heads]),
        );
        // s · k_s = r · (W₂ k_s) + b₂ · k_s.
        let k_r = second.weight.val().matmul(k_s.clone());
        let b_r = second
            .bias
            .as_ref()
            .map(|b| b.val().unsqueeze_dim::<2>(0).matmul(k_s).reshape([heads]));
        let rows = |t: Tensor<3>, w: usize| t.reshape([bv * n, w]);
        let scores = burn::tensor::module::linear(rows(h.clone(), dh_in), k_h, None)
            + burn::tensor::module::linear(rows(r.clone(), dr), k_r, b_r);
        let scores = scores
            .reshape([bv, n, heads])
            .div_scalar(((d / heads) as f64).sqrt());
        let at = softmax(scores, 1).swap_dims(1, 2); // [BV, heads, N]
        let pooled_h = at.clone().matmul(h);
        let pooled_s = by_rows(second, at.matmul(r));
        self.output_of_pooled(Tensor::cat(vec![pooled_h, pooled_s], 2))
    }

    /// The same function computed the long way (projected keys and values for
    /// every channel), to test the folded form against.
    pub fn forward_unfolded(&self, hs: Tensor<3>) -> Tensor<2> {
        let [bv, n, _] = hs.dims();
        let [_, d] = self.input.weight.dims();
        let (heads, dh) = (self.heads, d / self.heads);
        let x = self.input.forward(hs);
        let k = self.key.forward(x.clone()).reshape([bv, n, heads, dh]);
        let v = self.value.forward(x).reshape([bv, n, heads, dh]);
        let q = self.query.val().unsqueeze_dims::<4>(&[0, 1]);
        let scores = (k * q).sum_dim(3).div_scalar((dh as f64).sqrt()); // [BV, N, heads, 1]
        let a = softmax(scores, 1);
        let u = (a * v).sum_dim(1).reshape([bv, d]);
        self.output.forward(u)
    }
}

/// Pre-norm cell block: with cell self-attention the cells first attend to
/// each other, then the cell queries read the shape tokens S, then an FFN.
#[derive(Module, Debug)]
pub struct CrossBlock {
    self_norm: Option<LayerNorm>,
    self_attn: Option<MultiHeadAttention>,
    norm1: LayerNorm,
    attn: MultiHeadAttention,
    norm2: LayerNorm,
    ff: Mlp2,
}

impl CrossBlock {
    fn forward(&self, x: Tensor<3>, s: Tensor<3>) -> Tensor<3> {
        let x = match (&self.self_norm, &self.self_attn) {
            (Some(norm), Some(attn)) => {
                let y = norm.forward(x.clone());
                x + attn.forward(MhaInput::self_attn(y)).context
            }
            _ => x,
        };
        let y = self.norm1.forward(x.clone());
        let x = x + self.attn.forward(MhaInput::new(y, s.clone(), s)).context;
        let y = self.norm2.forward(x.clone());
        x + self.ff.forward(y)
    }
}

/// The network.
#[derive(Module, Debug)]
pub struct ReconNet {
    /// ψ_c: the channel response.
    psi_c: Mlp2,
    /// ψ_g: the channel's site and frame.
    psi_g: Mlp2,
    channel: Vec<ChannelAttention>,
    /// ψ_s: the site embedding for pooling.
    psi_s: Mlp2,
    /// Φ, the view pooling.
    pub pool: QueryPool,
    /// ψ_T: view token from [u_i, γ(ξ_i)].
    psi_t: Mlp2,
    tokens: Param<Tensor<3>>,
    fusion: TransformerEncoder,
    /// The final norm and projection of the shape tokens (`shape_projection`).
    shape_norm: Option<LayerNorm>,
    shape_proj: Option<Linear>,
    cell_queries: Param<Tensor<3>>,
    /// The cell centre's sinusoidal encoding, added to its learned query so that
    /// the 512 queries differ from the first step.
    cell_pos: Linear,
    /// ψ_e: the cell evidence [mean felt h, counts] added to the cell query.
    psi_e: Option<Mlp2>,
    cell: Vec<CrossBlock>,
    cell_norm: LayerNorm,
    /// ψ_cell: occupancy logit and 32 features.
    psi_cell: Linear,
    shape_tokens: usize,
    fourier: usize,
    /// Aggregation::Full (MSA and GAT differ by ψ_m alone).
    full: bool,
    /// SiteFrame::World.
    world: bool,
}

/// What the network says per cell.
pub struct ReconOutput {
    /// Occupancy logits [B, cells] (ŝ = sigmoid).
    pub occupancy: Tensor<2>,
    /// f̂: [B, cells, latent].
    pub features: Tensor<3>,
}

impl ReconNet {
    /// The aggregation it was built with.
    pub fn aggregation(&self) -> Aggregation {
        if self.full {
            Aggregation::Full
        } else if self.channel.iter().any(|c| c.psi_m.is_some()) {
            Aggregation::Msa
        } else {
            Aggregation::Gat
        }
    }

    /// ψ_g(χ) and the hidden layer of ψ_s(χ) on site descriptors χ [.., 9].
    fn site_mlps<const D: usize>(&self, chi: Tensor<D>) -> (Tensor<D>, Tensor<D>) {
        (self.psi_g.forward(chi.clone()), self.psi_s.hidden(chi))
    }

    /// The sensor-only terms ψ_g(χ), ψ_s(χ) and m_jk: once per batch.
    pub fn sensor_terms(&self, s: &SensorInputs) -> SensorTerms {
        SensorTerms {
            site: (!self.world).then(|| self.site_mlps(s.chi.clone())),
            m: self
                .channel
                .iter()
                .map(|c| c.psi_m.as_ref().map(|p| p.forward(s.delta.clone())))
                .collect(),
        }
    }

    /// The site terms (ψ_g(χ) and ψ_s's hidden layer) each view sees: [B·V, N, d] twice. In the
    /// sensor frame they are the same for all views (computed once per batch).
    fn site_terms(
        &self,
        xi: Tensor<3>,
        sensor: &SensorInputs,
        terms: &SensorTerms,
        n: usize,
    ) -> (Tensor<3>, Tensor<3>) {
        let [b, v, _] = xi.dims();
        if !self.world {
            let (g, s) = terms
                .site
                .clone()
                .unwrap_or_else(|| self.site_mlps(sensor.chi.clone()));
            let d = g.dims()[1];
            let e = |t: Tensor<2>| t.unsqueeze_dim::<3>(0).expand([b * v, n, d]);
            return (e(g), e(s));
        }
        self.site_mlps(posed_sites(&sensor.chi, xi))
    }

    /// The channel features h_ij [B·V, N, d] after the first `layers` attention
    /// layers (h_ij = ψ_c(C_ij) + ψ_g(χ_ij) before any).
    pub fn channels(
        &self,
        fields: Tensor<3>,
        xi: Tensor<3>,
        sensor: &SensorInputs,
        terms: &SensorTerms,
        layers: usize,
    ) -> Tensor<3> {
        self.channels_with(fields, xi, sensor, terms, layers).0
    }

    /// `channels` and the hidden layer of the pooling's site term ψ_s(χ).
    fn channels_with(
        &self,
        fields: Tensor<3>,
        xi: Tensor<3>,
        sensor: &SensorInputs,
        terms: &SensorTerms,
        layers: usize,
    ) -> (Tensor<3>, Tensor<3>) {
        let [b, v, n] = fields.dims();
        let (g, s) = self.site_terms(xi, sensor, terms, n);
        let c = fields.reshape([b * v, n, 1]);
        let mut h = self.psi_c.forward(c) + g;
        for (layer, m) in self.channel.iter().zip(&terms.m).take(layers) {
            h = layer.forward(h, sensor, m.as_ref(), self.full);
        }
        (h, s)
    }

    /// γ(ξ) for ξ [B, V, 9].
    fn gamma(&self, xi: Tensor<3>) -> Tensor<3> {
        let mut parts = vec![xi.clone()];
        for k in 0..self.fourier {
            let s = xi
                .clone()
                .mul_scalar(std::f64::consts::PI * (1u32 << k) as f64);
            parts.push(s.clone().sin());
            parts.push(s.cos());
        }
        Tensor::cat(parts, 2)
    }

    /// Fields C [B, V, N] and view poses ξ_i = [b_i / scale, ρ(R̄_i)] [B, V, 9] →
    /// per-cell occupancy and features.
    pub fn forward(
        &self,
        fields: Tensor<3>,
        xi: Tensor<3>,
        sensor: &SensorInputs,
        terms: &SensorTerms,
        evidence: Option<&CellEvidence>,
    ) -> ReconOutput {
        let [b, v, _] = fields.dims();
        let device = fields.device();
        let (h, s) = self.channels_with(fields, xi.clone(), sensor, terms, self.channel.len());
        let d = h.dims()[2];
        // e_ℓ from the felt points (before h is consumed by the pooling).
        let e = match (&self.psi_e, evidence) {
            (Some(psi), Some(ev)) => Some(psi.forward(ev.pool(h.clone()))),
            _ => None,
        };
        // u_i = Φ({[h_ij, s_j]}_j): one learned query attends over the channels.
        let u = self
            .pool
            .forward_split(h, s, self.psi_s.output_layer())
            .reshape([b, v, d]);
        // ũ_i = ψ_T([u_i, γ(ξ_i)]), after the shape and register tokens.
        let views = self.psi_t.forward(Tensor::cat(vec![u, self.gamma(xi)], 2));
        let lead = self.tokens.val().dims()[1];
        let tok = Tensor::cat(vec![self.tokens.val().expand([b, lead, d]), views], 1);
        let out = self.fusion.forward(TransformerEncoderInput::new(tok));
        let mut shape = out.slice([0..b, 0..self.shape_tokens, 0..d]);
        if let (Some(norm), Some(proj)) = (&self.shape_norm, &self.shape_proj) {
            shape = proj.forward(norm.forward(shape));
        }
        // 512 cell queries cross-attend to S.
        let cells = self.cell_queries.val().dims()[1];
        let pos = self.cell_pos.forward(cell_positions(cells, &device));
        let mut x = (self.cell_queries.val() + pos).expand([b, cells, d]);
        if let Some(e) = e {
            x = x + e;
        }
        self.decode_cells(x, shape)
    }

    /// The cell decoder: cell queries x [B, cells, d] (with their positions and
    /// evidence) read the shape tokens S [B, S, d] through the cell blocks, and
    /// each cell gives its occupancy logit and features.
    pub fn decode_cells(&self, mut x: Tensor<3>, shape: Tensor<3>) -> ReconOutput {
        let [b, cells, _] = x.dims();
        for blk in &self.cell {
            x = blk.forward(x, shape.clone());
        }
        let y = self.psi_cell.forward(self.cell_norm.forward(x));
        let latent = y.dims()[2] - 1;
        ReconOutput {
            occupancy: y.clone().slice([0..b, 0..cells, 0..1]).reshape([b, cells]),
            features: y.slice([0..b, 0..cells, 1..1 + latent]),
        }
    }
}

fn mha(d: usize, heads: usize, device: &Device) -> MultiHeadAttention {
    MultiHeadAttentionConfig::new(d, heads)
        .with_dropout(0.0)
        .init(device)
}

fn param(shape: [usize; 3], device: &Device) -> Param<Tensor<3>> {
    Param::from_tensor(Tensor::random(
        shape,
        burn::tensor::Distribution::Normal(0.0, 0.02),
        device,
    ))
}

/// ψ_cell with its occupancy bias at the log-odds of a typical occupancy (about 15 %
/// of the cells are active), so that SoftIoU starts from a sensible prior instead of
/// ŝ = 0.5 everywhere.
fn occupancy_head(d: usize, latent: usize, device: &Device) -> Linear {
    let mut lin = LinearConfig::new(d, 1 + latent).init(device);
    if let Some(b) = &lin.bias {
        let mut v = crate::host::host_f32(b.val().into_data());
        v[0] = (0.15f32 / 0.85).ln();
        lin.bias = Some(Param::from_tensor(Tensor::from_data(
            TensorData::new(v, [1 + latent]),
            device,
        )));
    }
    lin
}

/// The 3D sinusoidal encodings of the cells of the cube grid with `cells` cells:
/// [1, cells, POS_DIM].
fn cell_positions(cells: usize, device: &Device) -> Tensor<3> {
    let res = (cells as f64).cbrt().round() as usize;
    let g = LatentGrid {
        res,
        ..LatentGrid::default()
    };
    let v: Vec<f32> = (0..cells).flat_map(|l| cell_position(&g, l)).collect();
    Tensor::from_data(TensorData::new(v, [1, cells, POS_DIM]), device)
}

/// Width of γ(ξ): ξ itself and a sine and cosine per band.
pub fn fourier_width(bands: usize) -> usize {
    9 * (1 + 2 * bands)
}
