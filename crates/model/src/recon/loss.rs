//! The reconstructor's loss (docs/recon.md): SoftIoU on the occupancy, L2 on the
//! features of the true active cells, and a one-way Chamfer-L1 through the frozen
//! decoder (its distance at ground-truth surface points), weighted (1, 1, 0.1).

use burn::prelude::*;
use burn::tensor::activation::sigmoid;
use serde::{Deserialize, Serialize};

use super::batch::ReconBatch;
use super::evidence::CellEvidence;
use super::net::{ReconNet, ReconOutput, SensorInputs, SensorTerms};
use crate::prior::net::{BatchTensors, ShapeDecoder};

/// λ_o, λ_f, λ_D.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
pub struct LossWeights {
    /// λ_o, the SoftIoU's weight.
    pub occupancy: f64,
    /// λ_f, the feature term's weight.
    pub feature: f64,
    /// λ_D, the decoder Chamfer term's weight.
    pub chamfer: f64,
    /// The units of the feature term. Absent in older files: standardised.
    #[serde(default)]
    pub feature_units: FeatureUnits,
}

impl LossWeights {
    /// The loss as a formula with its weights, for titles and logs: the terms
    /// with a zero weight are left out.
    pub fn describe(&self) -> String {
        let term = |w: f64, name: &str| {
            if w == 0.0 {
                None
            } else if w == 1.0 {
                Some(name.to_string())
            } else {
                Some(format!("{w} {name}"))
            }
        };
        let feature = match self.feature_units {
            FeatureUnits::Standardised => "feature L2 (standardised)",
            FeatureUnits::Raw => "feature L2 (raw, summed)",
        };
        let terms: Vec<String> = [
            term(self.occupancy, "SoftIoU"),
            term(self.feature, feature),
            term(self.chamfer, "Chamfer-L1"),
        ]
        .into_iter()
        .flatten()
        .collect();
        if terms.is_empty() {
            "no loss term".into()
        } else {
            terms.join(" + ")
        }
    }
}

/// How the feature term measures ‖f̂_ℓ − f*_ℓ‖².
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum FeatureUnits {
    /// In standardised units, averaged over the channels: every channel weighs
    /// the same, and the term is of the SoftIoU's order.
    #[default]
    Standardised,
    /// In the latent's raw units, summed over the channels (the reference
    /// code's): channel c weighs σ_c², and the term outweighs the SoftIoU by
    /// orders of magnitude, so the loss is mostly the latent's.
    Raw,
}

impl Default for LossWeights {
    fn default() -> Self {
        LossWeights {
            occupancy: 1.0,
            feature: 1.0,
            chamfer: 0.1,
            feature_units: FeatureUnits::Standardised,
        }
    }
}

/// A batch on a device.
pub struct ReconTensors {
    /// [B, V, N] fields C.
    pub fields: Tensor<3>,
    /// [B, V, 9] view poses ξ.
    pub xi: Tensor<3>,
    /// [B, 512] target occupancy s*.
    pub occupancy: Tensor<2>,
    /// [B, 512, 32] target features f*, scaled.
    pub features: Tensor<3>,
    /// [B, 512]: 1 on the active cells A*.
    pub feature_mask: Tensor<2>,
    /// μ and σ of the standardisation, [1, 1, L].
    pub feature_mean: Tensor<3>,
    /// [1, 1, 32] the features' standard deviations (to undo the scaling for the decoder).
    pub feature_std: Tensor<3>,
    /// The decoder's batch for the Chamfer term.
    pub prior: BatchTensors,
    /// The rows of the active cells' tokens in the decoder's batch.
    pub token_rows: Tensor<1, Int>,
    /// Tokens per object in the decoder's batch.
    pub tokens: usize,
    /// The cell evidence (the cpu config).
    pub evidence: Option<CellEvidence>,
}

impl ReconTensors {
    /// The batch's arrays on `device`.
    pub fn new(b: &ReconBatch, device: &Device) -> Self {
        let cells = b.occupancy.len() / b.batch.max(1);
        let width = b.features.len() / (b.batch * cells).max(1);
        let t3 = |v: &[f32], s: [usize; 3]| {
            Tensor::<3>::from_data(TensorData::new(v.to_vec(), s), device)
        };
        let t2 = |v: &[f32], s: [usize; 2]| {
            Tensor::<2>::from_data(TensorData::new(v.to_vec(), s), device)
        };
        ReconTensors {
            fields: t3(&b.fields, [b.batch, b.views, b.channels]),
            xi: t3(&b.xi, [b.batch, b.views, 9]),
            occupancy: t2(&b.occupancy, [b.batch, cells]),
            features: t3(&b.features, [b.batch, cells, width]),
            feature_mask: t2(&b.feature_mask, [b.batch, cells]),
            feature_mean: t3(&b.scale.mean, [1, 1, width]),
            feature_std: t3(&b.scale.std, [1, 1, width]),
            prior: BatchTensors::new(&b.prior, device),
            token_rows: Tensor::from_data(
                TensorData::new(b.token_rows.clone(), [b.token_rows.len()]),
                device,
            ),
            tokens: b.prior.tokens,
            evidence: b
                .evidence
                .as_ref()
                .map(|e| CellEvidence::new(e, b.batch, cells, device)),
        }
    }
}

/// The loss terms of one batch.
pub struct ReconLoss {
    /// The loss minimised.
    pub total: Tensor<1>,
    /// SoftIoU of the occupancy.
    pub occupancy: Tensor<1>,
    /// Feature L2 on the active cells.
    pub feature: Tensor<1>,
    /// One-way Chamfer-L1 through the frozen decoder.
    pub chamfer: Tensor<1>,
}

/// 1 − Σ ŝ s* / Σ (ŝ + s* − ŝ s*), averaged over the batch.
pub fn soft_iou(prob: Tensor<2>, target: Tensor<2>) -> Tensor<1> {
    let inter = (prob.clone() * target.clone()).sum_dim(1);
    let union = (prob.clone() + target.clone() - prob * target).sum_dim(1);
    (inter / union.add_scalar(1e-6))
        .neg()
        .add_scalar(1.0)
        .mean()
}

/// The feature term: the mean over the true active cells (`mask` [B, cells])
/// of ‖f̂_ℓ − f*_ℓ‖², with predictions and targets [B, cells, L] in
/// standardised units and `std` [1, 1, L] their scale: averaged over the
/// channels in those units, or summed over them in raw units ((f̂ − f*) σ).
pub fn feature_term(
    pred: Tensor<3>,
    target: Tensor<3>,
    mask: Tensor<2>,
    std: Tensor<3>,
    units: FeatureUnits,
) -> Tensor<1> {
    let [b, cells, _] = pred.dims();
    let delta = pred - target;
    let diff = match units {
        FeatureUnits::Standardised => delta.powf_scalar(2.0).mean_dim(2),
        FeatureUnits::Raw => (delta * std).powf_scalar(2.0).sum_dim(2),
    };
    (diff.reshape([b, cells]) * mask.clone())
        .sum()
        .div(mask.sum().add_scalar(1e-6))
}

impl ReconNet {
    /// The loss of a batch. `decoder` is the frozen prior's decoder (its
    /// parameters get no updates: only the reconstructor's are optimised).
    pub fn loss(
        &self,
        t: &ReconTensors,
        sensor: &SensorInputs,
        terms: &SensorTerms,
        decoder: &ShapeDecoder,
        w: &LossWeights,
    ) -> (ReconLoss, ReconOutput) {
        let out = self.forward(
            t.fields.clone(),
            t.xi.clone(),
            sensor,
            terms,
            t.evidence.as_ref(),
        );
        let occupancy = soft_iou(sigmoid(out.occupancy.clone()), t.occupancy.clone());
        // mean over ℓ ∈ A* of ‖f̂_ℓ − f*_ℓ‖²: in standardised units averaged over
        // the channels, or in raw units ((f̂ − f*) σ) summed over them.
        let [b, cells, width] = out.features.dims();
        let feature = feature_term(
            out.features.clone(),
            t.features.clone(),
            t.feature_mask.clone(),
            t.feature_std.clone(),
            w.feature_units,
        );
        // D(ẑ) on the true structure with the predicted features, at surface points:
        // |SDF| there is the distance from the ground truth to the decoded surface.
        let z = (out.features.clone() * t.feature_std.clone() + t.feature_mean.clone())
            .reshape([b * cells, width])
            .select(0, t.token_rows.clone())
            .reshape([b, t.tokens, width]);
        let dense = decoder.cell_features(z, &t.prior);
        let sdf = decoder.query(dense, &t.prior);
        // In units of half the object size (0.05 m), near TouchSDF's scale.
        let chamfer = sdf.abs().mean().div_scalar(0.05);
        let total = occupancy.clone().mul_scalar(w.occupancy)
            + feature.clone().mul_scalar(w.feature)
            + chamfer.clone().mul_scalar(w.chamfer);
        (
            ReconLoss {
                total,
                occupancy,
                feature,
                chamfer,
            },
            out,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn describe_names_the_weighted_terms_and_drops_the_zero_ones() {
        let w = LossWeights {
            occupancy: 1.0,
            feature: 1.0,
            chamfer: 0.0,
            feature_units: FeatureUnits::Raw,
        };
        assert_eq!(w.describe(), "SoftIoU + feature L2 (raw, summed)");
        let w = LossWeights {
            chamfer: 0.1,
            feature_units: FeatureUnits::Standardised,
            ..w
        };
        assert_eq!(
            w.describe(),
            "SoftIoU + feature L2 (standardised) + 0.1 Chamfer-L1"
        );
    }
}
