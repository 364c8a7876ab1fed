//! The encoder and decoder networks of the shape prior.

use burn::module::{Module, Param};
use burn::nn::transformer::{
    TransformerEncoder, TransformerEncoderConfig, TransformerEncoderInput,
};
use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::{relu, tanh};

use super::batch::{PriorBatch, QueryGeometry, POS_DIM};

/// Sizes of the shape prior.
#[derive(Config, Debug, PartialEq)]
pub struct PriorNetConfig {
    /// Width of the cell tokens in both transformers.
    #[config(default = 128)]
    pub d_model: usize,
    /// Attention heads.
    #[config(default = 4)]
    pub heads: usize,
    /// Transformer layers of the encoder.
    #[config(default = 2)]
    pub encoder_layers: usize,
    /// Transformer layers of the decoder.
    #[config(default = 2)]
    pub decoder_layers: usize,
    /// Features per active cell of the latent (32, docs/prior.md).
    #[config(default = 32)]
    pub latent: usize,
    /// Width of the dense per-cell features the queries read.
    #[config(default = 64)]
    pub feature: usize,
    /// Hidden width of the encoder's point MLP.
    #[config(default = 64)]
    pub point_hidden: usize,
    /// Hidden width of the decoder's query MLP.
    #[config(default = 128)]
    pub query_hidden: usize,
    /// Fourier bands of the query's local coordinates.
    #[config(default = 4)]
    pub fourier: usize,
    /// The decoder's output is τ · tanh(·): distances truncated at τ (m).
    #[config(default = 0.0175)]
    pub truncation: f64,
}

/// Surface samples → per-cell mean and log-variance.
#[derive(Module, Debug)]
pub struct ShapeEncoder {
    point1: Linear,
    point2: Linear,
    token_in: Linear,
    transformer: TransformerEncoder,
    mean: Linear,
    logvar: Linear,
}

/// Latent → dense cell features → truncated signed distance at queries.
#[derive(Module, Debug)]
pub struct ShapeDecoder {
    latent_in: Linear,
    transformer: TransformerEncoder,
    feature_out: Linear,
    /// The learned "empty" embeddings of cells outside and inside the surface.
    empty_outside: Param<Tensor<1>>,
    empty_inside: Param<Tensor<1>>,
    query1: Linear,
    query2: Linear,
    query3: Linear,
    fourier: usize,
    truncation: f64,
}

/// Encoder and decoder together (the decoder is what a reconstructor targets).
#[derive(Module, Debug)]
pub struct ShapePrior {
    /// Surface samples → latent (training only).
    pub encoder: ShapeEncoder,
    /// Latent → truncated SDF (frozen afterwards).
    pub decoder: ShapeDecoder,
}

fn transformer(c: &PriorNetConfig, layers: usize, device: &Device) -> TransformerEncoder {
    TransformerEncoderConfig::new(c.d_model, 2 * c.d_model, c.heads, layers)
        .with_dropout(0.0)
        .with_norm_first(true)
        .init(device)
}

impl PriorNetConfig {
    /// A network of these sizes with fresh, seeded weights.
    pub fn init(&self, device: &Device) -> ShapePrior {
        let q_in = self.feature + 3 + 6 * self.fourier;
        ShapePrior {
            encoder: ShapeEncoder {
                point1: LinearConfig::new(6, self.point_hidden).init(device),
                point2: LinearConfig::new(self.point_hidden, self.point_hidden).init(device),
                token_in: LinearConfig::new(self.point_hidden + POS_DIM, self.d_model).init(device),
                transformer: transformer(self, self.encoder_layers, device),
                mean: LinearConfig::new(self.d_model, self.latent).init(device),
                logvar: LinearConfig::new(self.d_model, self.latent).init(device),
            },
            decoder: ShapeDecoder {
                latent_in: LinearConfig::new(self.latent + POS_DIM, self.d_model).init(device),
                transformer: transformer(self, self.decoder_layers, device),
                feature_out: LinearConfig::new(self.d_model, self.feature).init(device),
                empty_outside: Param::from_tensor(Tensor::zeros([self.feature], device)),
                empty_inside: Param::from_tensor(Tensor::zeros([self.feature], device)),
                query1: LinearConfig::new(q_in, self.query_hidden).init(device),
                query2: LinearConfig::new(self.query_hidden, self.query_hidden).init(device),
                query3: LinearConfig::new(self.query_hidden, 1).init(device),
                fourier: self.fourier,
                truncation: self.truncation,
            },
        }
    }
}

/// The batch's arrays as tensors on a device.
pub struct BatchTensors {
    /// [B, P, 6]: each point's offset in its cell and its normal.
    pub point_input: Tensor<3>,
    /// [B, A, P]: the mean-pooling of points into their cells.
    pub pool: Tensor<3>,
    /// [B, A, pos]: each token's cell-position encoding.
    pub token_pos: Tensor<3>,
    /// [B, A]: true for padding tokens.
    pub pad: Tensor<2, Bool>,
    /// [B, 512, A]: the placement of tokens in the dense grid.
    pub place: Tensor<3>,
    /// [B, 512, 1]: 1 for empty cells outside.
    pub empty_outside: Tensor<3>,
    /// [B, 512, 1]: 1 for empty cells inside.
    pub empty_inside: Tensor<3>,
    /// [B, Q·8]: each query's corner cells.
    pub corner: Tensor<2, Int>,
    /// [B, Q, 8]: their trilinear weights.
    pub corner_weight: Tensor<3>,
    /// [B, Q·8, 3]: the query in each corner cell's local coordinates.
    pub corner_local: Tensor<3>,
    /// [B, Q]: the truncated SDF targets.
    pub target: Tensor<2>,
    /// [B, Q]: the loss weight of each query.
    pub weight: Tensor<2>,
}

impl BatchTensors {
    /// The batch's arrays on `device`.
    pub fn new(b: &PriorBatch, device: &Device) -> Self {
        let (bs, np, a, q) = (b.batch, b.points, b.tokens, b.queries);
        let cells = b.empty_outside.len() / bs.max(1);
        let f3 = |v: &[f32], s: [usize; 3]| {
            Tensor::<3>::from_data(TensorData::new(v.to_vec(), s), device)
        };
        let has_target = b.target.len() == bs * q;
        BatchTensors {
            point_input: f3(&b.point_input, [bs, np, 6]),
            pool: f3(&b.pool, [bs, a, np]),
            token_pos: f3(&b.token_pos, [bs, a, POS_DIM]),
            pad: Tensor::<2, Bool>::from_data(TensorData::new(b.pad.clone(), [bs, a]), device),
            place: f3(&b.place, [bs, cells, a]),
            empty_outside: f3(&b.empty_outside, [bs, cells, 1]),
            empty_inside: f3(&b.empty_inside, [bs, cells, 1]),
            corner: Tensor::<2, Int>::from_data(
                TensorData::new(b.query.corner.clone(), [bs, q * 8]),
                device,
            ),
            corner_weight: f3(&b.query.weight, [bs, q, 8]),
            corner_local: f3(&b.query.local, [bs, q * 8, 3]),
            target: Tensor::<2>::from_data(
                TensorData::new(
                    if has_target {
                        b.target.clone()
                    } else {
                        vec![0.0; bs * q]
                    },
                    [bs, q],
                ),
                device,
            ),
            weight: Tensor::<2>::from_data(
                TensorData::new(
                    if has_target {
                        b.weight.clone()
                    } else {
                        vec![1.0; bs * q]
                    },
                    [bs, q],
                ),
                device,
            ),
        }
    }
}

impl ShapeEncoder {
    /// Features per latent cell.
    pub fn latent_width(&self) -> usize {
        self.mean.weight.dims()[1]
    }

    /// (μ, log σ²) per token: [B, A, latent] each.
    pub fn forward(&self, t: &BatchTensors) -> (Tensor<3>, Tensor<3>) {
        let x = relu(self.point1.forward(t.point_input.clone()));
        let x = relu(self.point2.forward(x));
        let pooled = t.pool.clone().matmul(x);
        let tok = self
            .token_in
            .forward(Tensor::cat(vec![pooled, t.token_pos.clone()], 2));
        let tok = self
            .transformer
            .forward(TransformerEncoderInput::new(tok).mask_pad(t.pad.clone()));
        (self.mean.forward(tok.clone()), self.logvar.forward(tok))
    }
}

impl ShapeDecoder {
    /// Dense per-cell features [B, cells, F] from the latent z [B, A, latent].
    pub fn cell_features(&self, z: Tensor<3>, t: &BatchTensors) -> Tensor<3> {
        let h = self
            .latent_in
            .forward(Tensor::cat(vec![z, t.token_pos.clone()], 2));
        let h = self
            .transformer
            .forward(TransformerEncoderInput::new(h).mask_pad(t.pad.clone()));
        let f = self.feature_out.forward(h);
        let dense = t.place.clone().matmul(f);
        let out = self.empty_outside.val().unsqueeze_dims::<3>(&[0, 1]);
        let inn = self.empty_inside.val().unsqueeze_dims::<3>(&[0, 1]);
        dense + t.empty_outside.clone() * out + t.empty_inside.clone() * inn
    }

    /// The truncated signed distance at the batch's queries: [B, Q].
    pub fn query(&self, dense: Tensor<3>, t: &impl QueryInputs) -> Tensor<2> {
        self.query_from_cells(self.cell_hidden(dense), t)
    }

    /// The cell-feature half of the first query layer, once per cell:
    /// [B, cells, F] → [B, cells, H]. The first layer acts on [feature, local], so
    /// W·[g; l] = W_g·g + W_l·l, and W_g·g needs no repeating for the 8 corners
    /// of every query.
    pub fn cell_hidden(&self, dense: Tensor<3>) -> Tensor<3> {
        let f = dense.dims()[2];
        let [_, h] = self.query1.weight.dims();
        let wf = self.query1.weight.val().slice([0..f, 0..h]);
        burn::tensor::module::linear(dense, wf, None)
    }

    /// The distances from the per-cell first-layer terms of [`Self::cell_hidden`].
    pub fn query_from_cells(&self, cell_hidden: Tensor<3>, t: &impl QueryInputs) -> Tensor<2> {
        let (corner, corner_weight, corner_local) = t.query_inputs();
        let [b, q8] = corner.dims();
        let [q_in, h] = self.query1.weight.dims();
        let f = q_in - 3 - 6 * self.fourier;
        // One row select over the flattened batch (much faster than a gather of
        // the same rows on flex): row b · cells + corner.
        let cells = cell_hidden.dims()[1];
        let offset = Tensor::<1, Int>::arange(0..b as i64, &corner.device())
            .mul_scalar(cells as i64)
            .unsqueeze_dim::<2>(1);
        let rows = (corner + offset).reshape([b * q8]);
        let g = cell_hidden
            .reshape([b * cells, h])
            .select(0, rows)
            .reshape([b, q8, h]);
        let local = corner_local;
        let mut parts = vec![local.clone()];
        for k in 0..self.fourier {
            let s = local
                .clone()
                .mul_scalar(std::f64::consts::PI * (1u32 << k) as f64 / 4.0);
            parts.push(s.clone().sin());
            parts.push(s.cos());
        }
        let wl = self.query1.weight.val().slice([f..q_in, 0..h]);
        let bias = self.query1.bias.as_ref().map(|b| b.val());
        let l = burn::tensor::module::linear(Tensor::cat(parts, 2), wl, bias);
        let x = relu(g + l);
        let x = relu(self.query2.forward(x));
        let raw = self.query3.forward(x).reshape([b, q8 / 8, 8]);
        let s = tanh(raw).mul_scalar(self.truncation);
        (s * corner_weight).sum_dim(2).reshape([b, q8 / 8])
    }

    /// τ, the truncation of the decoded distance (m).
    pub fn truncation(&self) -> f64 {
        self.truncation
    }

    /// The query MLP's weights, the first layer's local-coordinate half only.
    pub fn query_weights(&self) -> QueryWeights {
        let [q_in, h] = self.query1.weight.dims();
        let f = q_in - 3 - 6 * self.fourier;
        let device = self.query1.weight.device();
        let bias = |b: &Option<Param<Tensor<1>>>, n: usize| {
            b.as_ref()
                .map_or_else(|| Tensor::zeros([n], &device), |b| b.val())
        };
        QueryWeights {
            w1: self.query1.weight.val().slice([f..q_in, 0..h]),
            b1: bias(&self.query1.bias, h),
            w2: self.query2.weight.val(),
            b2: bias(&self.query2.bias, h),
            w3: self.query3.weight.val(),
            b3: bias(&self.query3.bias, 1),
            fourier: self.fourier,
            truncation: self.truncation,
        }
    }

    /// The learned embedding of empty cells outside.
    pub fn empty_outside_param(&self) -> &Param<Tensor<1>> {
        &self.empty_outside
    }
}

impl BatchTensors {
    /// Query tensors alone (one object), for decoding.
    pub fn queries_only(q: &QueryGeometry, n: usize, device: &Device) -> QueryTensors {
        QueryTensors {
            corner: Tensor::<2, Int>::from_data(
                TensorData::new(q.corner.clone(), [1, n * 8]),
                device,
            ),
            corner_weight: Tensor::<3>::from_data(
                TensorData::new(q.weight.clone(), [1, n, 8]),
                device,
            ),
            corner_local: Tensor::<3>::from_data(
                TensorData::new(q.local.clone(), [1, n * 8, 3]),
                device,
            ),
        }
    }
}

/// The query part of [`BatchTensors`].
pub struct QueryTensors {
    /// [1, Q·8]: each query's corner cells.
    pub corner: Tensor<2, Int>,
    /// [1, Q, 8]: their trilinear weights.
    pub corner_weight: Tensor<3>,
    /// [1, Q·8, 3]: the query in each corner cell's local coordinates.
    pub corner_local: Tensor<3>,
}

/// The query MLP's parameters (see [`ShapeDecoder::query_weights`]).
pub struct QueryWeights {
    /// First layer, local-coordinate half.
    pub w1: Tensor<2>,
    /// First layer's bias.
    pub b1: Tensor<1>,
    /// Second layer.
    pub w2: Tensor<2>,
    /// Second layer's bias.
    pub b2: Tensor<1>,
    /// Output layer.
    pub w3: Tensor<2>,
    /// Output layer's bias.
    pub b3: Tensor<1>,
    /// Fourier bands of the local coordinates.
    pub fourier: usize,
    /// τ (m).
    pub truncation: f64,
}

/// Whatever carries query geometry as tensors (a training batch, or queries alone).
pub trait QueryInputs {
    /// (corner cells [B, Q·8], weights [B, Q, 8], local coordinates [B, Q·8, 3]).
    fn query_inputs(&self) -> (Tensor<2, Int>, Tensor<3>, Tensor<3>);
}

impl QueryInputs for BatchTensors {
    fn query_inputs(&self) -> (Tensor<2, Int>, Tensor<3>, Tensor<3>) {
        (
            self.corner.clone(),
            self.corner_weight.clone(),
            self.corner_local.clone(),
        )
    }
}

impl QueryInputs for QueryTensors {
    fn query_inputs(&self) -> (Tensor<2, Int>, Tensor<3>, Tensor<3>) {
        (
            self.corner.clone(),
            self.corner_weight.clone(),
            self.corner_local.clone(),
        )
    }
}

/// The loss terms of one step.
pub struct PriorLoss {
    /// The loss minimised.
    pub total: Tensor<1>,
    /// The weighted L1 of the truncated SDF, in units of τ.
    pub sdf: Tensor<1>,
    /// The KL term.
    pub kl: Tensor<1>,
}

impl ShapePrior {
    /// A copy with the outside embedding replaced (finite-difference checks).
    pub fn with_empty_outside(mut self, v: Tensor<1>) -> Self {
        self.decoder.empty_outside = Param::from_tensor(v);
        self
    }

    /// Weighted L1 on the truncated SDF (in units of τ) plus `kl_weight` · KL.
    /// `eps` [B, A, latent] is the reparameterisation noise (zeros: use the mean).
    pub fn loss(&self, t: &BatchTensors, eps: Tensor<3>, kl_weight: f64) -> PriorLoss {
        self.loss_frozen(t, eps, kl_weight, false)
    }

    /// [`ShapePrior::loss`], with the encoder's outputs detached when `freeze_encoder`
    /// (a decoder fine-tune: the encoder, and so the latent space, stays as it was).
    pub fn loss_frozen(
        &self,
        t: &BatchTensors,
        eps: Tensor<3>,
        kl_weight: f64,
        freeze_encoder: bool,
    ) -> PriorLoss {
        let (mu, logvar) = self.encoder.forward(t);
        let (mu, logvar) = if freeze_encoder {
            (mu.detach(), logvar.detach())
        } else {
            (mu, logvar)
        };
        let logvar = logvar.clamp(-10.0, 4.0);
        let z = mu.clone() + eps * logvar.clone().mul_scalar(0.5).exp();
        let dense = self.decoder.cell_features(z, t);
        let pred = self.decoder.query(dense, t);
        let tau = self.decoder.truncation;
        let sdf = ((pred - t.target.clone()).abs() * t.weight.clone())
            .mean()
            .div_scalar(tau);
        // KL(N(μ, σ²) ‖ N(0, 1)) over the real tokens.
        let keep = t.pad.clone().bool_not().float().unsqueeze_dim::<3>(2);
        let kl_el = (logvar.clone().exp() + mu.powf_scalar(2.0) - logvar - 1.0).mul_scalar(0.5)
            * keep.clone();
        let kl = kl_el.sum().div_scalar(
            (keep.sum().into_scalar::<f32>() as f64).max(1.0) * self.encoder.latent_width() as f64,
        );
        PriorLoss {
            total: sdf.clone() + kl.clone().mul_scalar(kl_weight),
            sdf,
            kl,
        }
    }

    /// The latent (the mean) and the decoded distances at the batch's queries.
    pub fn roundtrip(&self, t: &BatchTensors) -> (Tensor<3>, Tensor<2>) {
        let (mu, _) = self.encoder.forward(t);
        let dense = self.decoder.cell_features(mu.clone(), t);
        (mu, self.decoder.query(dense, t))
    }
}
