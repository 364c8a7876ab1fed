//! The evaluation metrics of docs/metrics.md, exactly as defined there.
//!
//! Both meshes are first normalised by the ground truth's transform (TouchSDF:
//! centre its bounding box, scale by half its largest extent, so its longest side
//! spans [-1, 1]). Then `points` are sampled on each surface by area, seeded.

pub mod emd;

use glam::DVec3;
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;
use serde::Serialize;

use crate::bvh::MeshBvh;
use crate::mesh::{Similarity, TriMesh};
use crate::sampling::sample_surface;

/// What the metrics are computed with.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct MetricOptions {
    /// Points sampled on each surface for the Chamfer, surface-error, F-score and
    /// Hausdorff figures.
    pub points: usize,
    /// Points per cloud for the exact EMD: the first of the samples above, so at
    /// most `points` (and at most [`MAX_EMD_POINTS`]).
    pub emd_points: usize,
    /// Seed of the surface sampling.
    pub seed: u64,
    /// The F-score threshold as a fraction of the ground truth's longest side
    /// (1 % by default: 0.02 in the [-1, 1] normalisation).
    pub fscore_fraction: f64,
}

impl Default for MetricOptions {
    fn default() -> Self {
        MetricOptions {
            points: 4096,
            emd_points: 2048,
            seed: 0,
            fscore_fraction: 0.01,
        }
    }
}

/// The farthest a prediction may reach in the ground truth's [-1, 1]
/// normalisation before the pair is taken to be in different units.
pub const MAX_PREDICTION_REACH: f64 = 1e6;

/// The largest EMD cloud: the exact assignment works on a dense n × n matrix of
/// f64 costs, 2 GiB at this size.
pub const MAX_EMD_POINTS: usize = 16_384;

impl MetricOptions {
    /// Checks the options: positive point counts, an EMD cloud no larger than
    /// the sampled one nor than [`MAX_EMD_POINTS`], and a positive, finite F-score
    /// fraction.
    pub fn validate(&self) -> Result<(), MetricError> {
        let bad = |s: String| Err(MetricError::Options(s));
        if self.points == 0 || self.emd_points == 0 {
            return bad("point counts must be positive".into());
        }
        if self.emd_points > self.points {
            return bad(format!(
                "the EMD takes at most the {} sampled points, not {}",
                self.points, self.emd_points
            ));
        }
        if self.emd_points > MAX_EMD_POINTS {
            return bad(format!(
                "the exact EMD takes at most {MAX_EMD_POINTS} points per cloud (its cost matrix \
                 grows as the square), not {}",
                self.emd_points
            ));
        }
        if !(self.fscore_fraction.is_finite() && self.fscore_fraction > 0.0) {
            return bad(format!(
                "the F-score fraction must be a positive number, not {}",
                self.fscore_fraction
            ));
        }
        Ok(())
    }
}

/// The figures of docs/metrics.md, in the ground truth's [-1, 1] normalisation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, serde::Deserialize)]
pub struct Metrics {
    /// Chamfer-L2²: mean squared nearest-neighbour distance, both directions summed.
    pub cd_l2: f64,
    /// Chamfer-L1: the same with plain distances.
    pub cd_l1: f64,
    /// Exact EMD: the mean matched distance of the optimal one-to-one assignment.
    pub emd: f64,
    /// Average surface error: the mean of the two directions' mean
    /// point-to-triangle distances.
    pub surface_error: f64,
    /// F-score at `fscore_threshold`, from point-to-triangle distances.
    pub fscore: f64,
    /// Hausdorff distance: the largest point-to-triangle distance either way.
    pub hausdorff: f64,
    /// |area(pred) − area(gt)| / area(gt), in percent.
    pub area_error: f64,
    /// The F-score's distance threshold, in the [-1, 1] normalisation.
    pub fscore_threshold: f64,
    /// Points sampled on each surface.
    pub points: usize,
    /// Points per cloud for the EMD.
    pub emd_points: usize,
    /// Connected components of the prediction (faces sharing a vertex).
    /// Absent in results written before it existed: 0.
    #[serde(default)]
    pub components: usize,
    /// The share of the prediction's area in its largest component (1 for one
    /// piece). Absent in older results: 0.
    #[serde(default)]
    pub largest_component: f64,
}

/// The prediction's components and the share of its area in the largest.
fn pieces(m: &TriMesh) -> (usize, f64) {
    let (label, n) = m.components();
    let mut area = vec![0f64; n];
    for (f, &l) in label.iter().enumerate() {
        area[l as usize] += m.face_area(f);
    }
    let total: f64 = area.iter().sum();
    let largest = area.iter().copied().fold(0.0, f64::max);
    (n, if total > 0.0 { largest / total } else { 0.0 })
}

/// Why the metrics could not be computed.
#[derive(Debug, thiserror::Error)]
pub enum MetricError {
    /// A mesh with no area to sample (`ground-truth` or `predicted`).
    #[error("the {0} mesh has no area to sample")]
    NoArea(&'static str),
    /// The ground truth's bounding box has no extent to normalise by.
    #[error("the ground truth's bounding box is degenerate")]
    DegenerateGroundTruth,
    /// The prediction reaches this far in the ground truth's [-1, 1]
    /// normalisation: the two meshes are not in the same units.
    #[error("the predicted mesh reaches {0:.3e} in the ground truth's [-1, 1] normalisation: the two meshes are not in the same units (or the ground truth is too small to measure against)")]
    Scale(f64),
    /// The options are out of range.
    #[error("invalid options: {0}")]
    Options(String),
}

/// TouchSDF's normalisation of a ground truth: bbox centre to the origin, half the
/// largest extent to 1.
pub fn eval_normalization(gt: &TriMesh) -> Result<Similarity, MetricError> {
    let t = gt
        .normalization(2.0)
        .map_err(|_| MetricError::DegenerateGroundTruth)?;
    Ok(t)
}

/// What [`evaluate_detailed`] computed the metrics from, in the evaluation frame.
#[derive(Debug, Clone)]
pub struct EvalSamples {
    /// The prediction, normalised.
    pub pred_mesh: TriMesh,
    /// The ground truth, normalised.
    pub gt_mesh: TriMesh,
    /// Samples on the prediction.
    pub pred_points: Vec<DVec3>,
    /// Samples on the ground truth.
    pub gt_points: Vec<DVec3>,
    /// The prediction's EMD cloud.
    pub pred_emd_points: Vec<DVec3>,
    /// The ground truth's EMD cloud.
    pub gt_emd_points: Vec<DVec3>,
}

/// Computes every metric of `pred` against `gt` (both in the same frame).
pub fn evaluate(
    pred: &TriMesh,
    gt: &TriMesh,
    opts: &MetricOptions,
) -> Result<Metrics, MetricError> {
    evaluate_detailed(pred, gt, opts).map(|(m, _)| m)
}

/// [`evaluate`], also returning the normalised meshes and the samples (for
/// cross-checks and pictures).
pub fn evaluate_detailed(
    pred: &TriMesh,
    gt: &TriMesh,
    opts: &MetricOptions,
) -> Result<(Metrics, EvalSamples), MetricError> {
    opts.validate()?;
    let t = eval_normalization(gt)?;
    let (mut p, mut g) = (pred.clone(), gt.clone());
    p.transform(&t);
    g.transform(&t);
    // A prediction far larger than the ground truth, in its normalisation, is
    // one in other units (or a ground truth too small to normalise by).
    let reach = p.bbox().min.abs().max(p.bbox().max.abs()).max_element();
    if !(reach.is_finite() && reach < MAX_PREDICTION_REACH) {
        return Err(MetricError::Scale(reach));
    }
    let (components, largest_component) = pieces(&p);
    let (ap, ag) = (p.area(), g.area());
    if ag.is_nan() || ag <= 0.0 {
        return Err(MetricError::NoArea("ground-truth"));
    }
    if ap.is_nan() || ap <= 0.0 {
        return Err(MetricError::NoArea("predicted"));
    }
    let sp = sample_surface(&p, opts.points, seed_for(opts.seed, 1));
    let sg = sample_surface(&g, opts.points, seed_for(opts.seed, 2));
    let (cd_l2, cd_l1) = chamfer(&sp.points, &sg.points);
    let bp = MeshBvh::new(p);
    let bg = MeshBvh::new(g);
    let d_pg = bg.distances(&sp.points);
    let d_gp = bp.distances(&sg.points);
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let surface_error = 0.5 * (mean(&d_pg) + mean(&d_gp));
    let tau = opts.fscore_fraction * 2.0;
    let frac = |v: &[f64]| v.iter().filter(|&&d| d <= tau).count() as f64 / v.len() as f64;
    let (precision, recall) = (frac(&d_pg), frac(&d_gp));
    let fscore = if precision + recall > 0.0 {
        2.0 * precision * recall / (precision + recall)
    } else {
        0.0
    };
    let hausdorff = d_pg.iter().chain(&d_gp).fold(0.0f64, |a, &b| a.max(b));
    // The EMD's clouds are the first of the samples (`validate` keeps them fewer).
    let (ep, eg) = (
        sp.points[..opts.emd_points].to_vec(),
        sg.points[..opts.emd_points].to_vec(),
    );
    let emd = emd::emd(&to_arrays(&ep), &to_arrays(&eg));
    let metrics = Metrics {
        cd_l2,
        cd_l1,
        emd,
        surface_error,
        fscore,
        hausdorff,
        area_error: 100.0 * (ap - ag).abs() / ag,
        fscore_threshold: tau,
        points: opts.points,
        emd_points: opts.emd_points,
        components,
        largest_component,
    };
    let samples = EvalSamples {
        pred_points: sp.points,
        gt_points: sg.points,
        pred_emd_points: ep,
        gt_emd_points: eg,
        pred_mesh: bp.mesh().clone(),
        gt_mesh: bg.mesh().clone(),
    };
    Ok((metrics, samples))
}

/// The sampling floor of docs/metrics.md: the ground truth against an independent
/// resampling of itself, with the same options.
pub fn sampling_floor(gt: &TriMesh, opts: &MetricOptions) -> Result<Metrics, MetricError> {
    let other = MetricOptions {
        seed: opts.seed.wrapping_add(0x0F10_0A5E),
        ..*opts
    };
    // Same mesh on both sides; only the pred-side seeds differ from evaluate's.
    let mut m = evaluate(gt, gt, &other)?;
    m.area_error = 0.0;
    Ok(m)
}

fn seed_for(seed: u64, stream: u64) -> u64 {
    seed.wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(stream)
}

fn to_arrays(p: &[DVec3]) -> Vec<[f64; 3]> {
    p.iter().map(|v| v.to_array()).collect()
}

/// One direction of nearest-neighbour distances (squared), from `a` to `b`.
pub fn nearest_squared(a: &[DVec3], b: &[DVec3]) -> Vec<f64> {
    let bt: Vec<[f64; 3]> = to_arrays(b);
    let tree: ImmutableKdTree<f64, 3> = ImmutableKdTree::new_from_slice(&bt);
    a.par_iter()
        .map(|p| tree.nearest_one::<SquaredEuclidean>(&p.to_array()).distance)
        .collect()
}

/// (CD-L2², CD-L1) between two clouds, each direction's mean summed.
pub fn chamfer(a: &[DVec3], b: &[DVec3]) -> (f64, f64) {
    let ab = nearest_squared(a, b);
    let ba = nearest_squared(b, a);
    let m2 = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let m1 = |v: &[f64]| v.iter().map(|x| x.sqrt()).sum::<f64>() / v.len() as f64;
    (m2(&ab) + m2(&ba), m1(&ab) + m1(&ba))
}
