//! Cell evidence: where the posed channels say the surface is, cell by cell.
//!
//! The geometric prior of docs/sensing.md is, for a plane at distance h along the
//! normal, g = (1 − h/d_max)². Inverting it, a channel that reads C ≥ τ felt a
//! surface about ĥ = d_max (1 − √C) along its normal: the *felt point*
//! p_ij = R̄_i x_j + b_i + ĥ R̄_i n_j. The segment before it (or the whole reach
//! d_max of a channel that reads zero) is free space. Each cell ℓ of the latent
//! grid then gets the mean channel feature h_ij of the felt points inside it and
//! the counts of felt and free samples (docs/recon.md: this gives the 512 cell
//! queries a direct, local view of the evidence, which the network otherwise has
//! to learn to route through 8 shape tokens; without it the `cpu` model was still
//! predicting the mean shape after 1,200 steps).

use burn::prelude::*;
use burn::tensor::IndexingUpdateOp;
use proximity3d_sensor::{Pose, SensingManifold};
use serde::{Deserialize, Serialize};

use crate::grid::LatentGrid;

/// τ and d_max of the evidence.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
pub struct EvidenceOptions {
    /// A channel at or above this response felt the surface.
    pub threshold: f64,
    /// The sensing range d_max (m) of docs/sensing.md.
    pub d_max: f64,
}

impl Default for EvidenceOptions {
    fn default() -> Self {
        EvidenceOptions {
            threshold: 0.03,
            d_max: 0.03,
        }
    }
}

/// Free-space samples along each channel's reach, as fractions of it.
const FREE_AT: [f64; 3] = [0.25, 0.5, 0.75];

/// The evidence of a batch on the host.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct EvidenceHost {
    /// Row (b·V + i)·N + j of each felt channel in the flattened [B·V·N] channels.
    pub src: Vec<i64>,
    /// Row b·cells + ℓ of the cell holding its felt point.
    pub dst: Vec<i64>,
    /// 1 / max(1, felt points) per cell row: [B·cells].
    pub inv: Vec<f32>,
    /// [B·cells, 2]: ln(1 + felt points) and ln(1 + free samples), divided by 4.
    pub counts: Vec<f32>,
}

/// The felt points and free samples of `b` scan sets of V views each:
/// `fields` [B·V·N] and `poses` [B·V], sensor frame → object frame.
pub fn cell_evidence(
    sensor: &SensingManifold,
    grid: &LatentGrid,
    fields: &[f32],
    poses: &[Pose],
    b: usize,
    opts: &EvidenceOptions,
) -> EvidenceHost {
    let n = sensor.len();
    let cells = grid.cells();
    let v = poses.len() / b.max(1);
    let mut felt = vec![0u32; b * cells];
    let mut free = vec![0u32; b * cells];
    let (mut src, mut dst) = (Vec::new(), Vec::new());
    for bi in 0..b {
        for vi in 0..v {
            let p = &poses[bi * v + vi];
            for j in 0..n {
                let row = (bi * v + vi) * n + j;
                let c = fields.get(row).copied().unwrap_or(0.0) as f64;
                let x = p.rotation * sensor.sites[j] + p.translation;
                let normal = p.rotation * sensor.frames[j].z_axis;
                let reach = if c >= opts.threshold {
                    let h = proximity3d_sim::felt::felt_height(c, opts.d_max);
                    if let Some(l) = grid.cell_of(x + normal * h) {
                        src.push(row as i64);
                        dst.push((bi * cells + l) as i64);
                        felt[bi * cells + l] += 1;
                    }
                    h
                } else {
                    opts.d_max
                };
                for t in FREE_AT {
                    if let Some(l) = grid.cell_of(x + normal * (t * reach)) {
                        free[bi * cells + l] += 1;
                    }
                }
            }
        }
    }
    let squash = |c: u32| (c as f32).ln_1p() / 4.0;
    EvidenceHost {
        src,
        dst,
        inv: felt.iter().map(|&c| 1.0 / c.max(1) as f32).collect(),
        counts: felt
            .iter()
            .zip(&free)
            .flat_map(|(&f, &e)| [squash(f), squash(e)])
            .collect(),
    }
}

/// The evidence on a device.
#[derive(Debug, Clone)]
pub struct CellEvidence {
    /// (felt point, cell) pairs: the felt point's row.
    pub src: Tensor<1, Int>,
    /// (felt point, cell) pairs: the cell's row.
    pub dst: Tensor<1, Int>,
    /// [B·cells, 1].
    pub inv: Tensor<2>,
    /// [B, cells, 2].
    pub counts: Tensor<3>,
}

impl CellEvidence {
    /// The evidence of `b` objects as tensors on `device`.
    pub fn new(h: &EvidenceHost, b: usize, cells: usize, device: &Device) -> Self {
        let int =
            |v: &[i64]| Tensor::<1, Int>::from_data(TensorData::new(v.to_vec(), [v.len()]), device);
        CellEvidence {
            src: int(&h.src),
            dst: int(&h.dst),
            inv: Tensor::from_data(TensorData::new(h.inv.clone(), [b * cells, 1]), device),
            counts: Tensor::from_data(TensorData::new(h.counts.clone(), [b, cells, 2]), device),
        }
    }

    /// e_ℓ = [mean of h over the felt points in ℓ, counts]: [B, cells, d + 2]
    /// from the channel features h [B·V, N, d].
    pub fn pool(&self, h: Tensor<3>) -> Tensor<3> {
        let [bv, n, d] = h.dims();
        let [b, cells, _] = self.counts.dims();
        let zeros = Tensor::<2>::zeros([b * cells, d], &h.device());
        let mean = if self.src.dims()[0] == 0 {
            zeros
        } else {
            let felt = h.reshape([bv * n, d]).select(0, self.src.clone());
            zeros.select_assign(0, self.dst.clone(), felt, IndexingUpdateOp::Add) * self.inv.clone()
        };
        Tensor::cat(vec![mean.reshape([b, cells, d]), self.counts.clone()], 2)
    }
}
