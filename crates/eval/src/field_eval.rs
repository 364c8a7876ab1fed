//! Response models' fields against reference fields at the same poses: the
//! layout of the paper's Table 2 (docs/surrogate.md, "Table 2").
//!
//! Each row is one way of predicting a view's field C from what is known
//! without measuring it: the geometric prior g with a per-channel linear
//! calibration, physics, or a surrogate's draw given g. Every row is scored on
//! the same views against the reference (for us the bench-sensor stand-in):
//! MAE and RMSE over all readings, and Pearson's and Spearman's correlation of
//! each view's field across the channels, averaged over the views.

use serde::Serialize;

use proximity3d_model::surrogate::data::SurrogateObject;
use proximity3d_model::surrogate::trainer::pearson;

/// How well predicted fields match the reference's.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FieldScores {
    /// Mean absolute error (proximity units).
    pub mae: f64,
    /// Root-mean-square error (proximity units).
    pub rmse: f64,
    /// Pearson's r of each view's field, averaged over the views.
    pub pearson: f64,
    /// Spearman's ρ of each view's field, averaged over the views.
    pub spearman: f64,
    /// Views scored.
    pub views: usize,
}

/// Scores `pred` against `truth`, view by view (each \[V\]\[N\]).
pub fn scores(pred: &[Vec<f32>], truth: &[Vec<f32>]) -> FieldScores {
    let (mut ae, mut se, mut count) = (0.0, 0.0, 0usize);
    let (mut r, mut rho) = (0.0, 0.0);
    for (p, t) in pred.iter().zip(truth) {
        for (a, b) in p.iter().zip(t) {
            let d = (a - b) as f64;
            ae += d.abs();
            se += d * d;
            count += 1;
        }
        r += pearson(p, t);
        rho += spearman(p, t);
    }
    let n = count.max(1) as f64;
    let v = pred.len().min(truth.len()).max(1) as f64;
    FieldScores {
        mae: ae / n,
        rmse: (se / n).sqrt(),
        pearson: r / v,
        spearman: rho / v,
        views: pred.len().min(truth.len()),
    }
}

/// Spearman's ρ: Pearson's r of the ranks, ties given their mean rank.
pub fn spearman(a: &[f32], b: &[f32]) -> f64 {
    pearson(&ranks(a), &ranks(b))
}

fn ranks(x: &[f32]) -> Vec<f32> {
    let mut order: Vec<usize> = (0..x.len()).collect();
    order.sort_by(|&i, &j| x[i].total_cmp(&x[j]));
    let mut out = vec![0f32; x.len()];
    let mut i = 0;
    while i < order.len() {
        let mut j = i;
        while j + 1 < order.len() && x[order[j + 1]] == x[order[i]] {
            j += 1;
        }
        let mean = (i + j) as f32 / 2.0;
        for &k in &order[i..=j] {
            out[k] = mean;
        }
        i = j + 1;
    }
    out
}

/// A per-channel linear calibration between the prior's fields g and measured
/// (or physics) fields C, the least-squares fit over training views. Fitted with
/// [`Calibration::fit`] it predicts C from g (y = C, x = g): the baseline a
/// surrogate has to beat. Fitted with [`Calibration::fit_to_prior`] it maps
/// measured fields into the prior's units (y = g, x = C), so a reconstructor
/// trained on g can read them.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Calibration {
    /// a_j in y_j ≈ a_j x_j + b_j.
    pub gain: Vec<f64>,
    /// b_j.
    pub offset: Vec<f64>,
}

impl Calibration {
    /// C_j ≈ a_j g_j + b_j over every view of `objects`. A channel whose g never
    /// varies gets a = 0 and b = its mean field.
    pub fn fit(objects: &[SurrogateObject]) -> Calibration {
        Self::fit_pairs(objects.iter().flat_map(|o| o.prior.iter().zip(&o.fields)))
    }

    /// g_j ≈ a_j C_j + b_j over every view of `objects`: the least-squares
    /// estimate of the prior's field from a measured one, channel by channel.
    pub fn fit_to_prior(objects: &[SurrogateObject]) -> Calibration {
        Self::fit_pairs(objects.iter().flat_map(|o| o.fields.iter().zip(&o.prior)))
    }

    /// y_j ≈ a_j x_j + b_j over the (x, y) views of `pairs`.
    fn fit_pairs<'a>(pairs: impl Iterator<Item = (&'a Vec<f32>, &'a Vec<f32>)>) -> Calibration {
        // Sums for each channel: count, Σx, Σy, Σx², Σxy.
        let mut s: Vec<[f64; 5]> = Vec::new();
        for (xs, ys) in pairs {
            if s.is_empty() {
                s = vec![[0f64; 5]; xs.len()];
            }
            for (t, (&x, &y)) in s.iter_mut().zip(xs.iter().zip(ys)) {
                let (x, y) = (x as f64, y as f64);
                t[0] += 1.0;
                t[1] += x;
                t[2] += y;
                t[3] += x * x;
                t[4] += x * y;
            }
        }
        let (mut gain, mut offset) = (Vec::with_capacity(s.len()), Vec::with_capacity(s.len()));
        for [k, sx, sy, sxx, sxy] in s {
            let k = k.max(1.0);
            let var = sxx / k - (sx / k).powi(2);
            let a = if var > 1e-12 {
                (sxy / k - sx / k * sy / k) / var
            } else {
                0.0
            };
            gain.push(a);
            offset.push(sy / k - a * sx / k);
        }
        Calibration { gain, offset }
    }

    /// SHA-256 of the coefficients (every a_j, then every b_j, as little-endian
    /// f64), as hex: what a run records of the calibration it trained with.
    pub fn sha256(&self) -> String {
        use sha2::Digest;
        let mut h = sha2::Sha256::new();
        for v in self.gain.iter().chain(&self.offset) {
            h.update(v.to_le_bytes());
        }
        format!("{:x}", h.finalize())
    }

    /// y for the fields `x` \[V\]\[N\], kept in [0, 1].
    pub fn apply(&self, x: &[Vec<f32>]) -> Vec<Vec<f32>> {
        x.iter()
            .map(|v| {
                v.iter()
                    .zip(self.gain.iter().zip(&self.offset))
                    .map(|(&x, (a, b))| (a * x as f64 + b).clamp(0.0, 1.0) as f32)
                    .collect()
            })
            .collect()
    }
}

/// The first object and view where `a` and `b` differ in their prior fields, or
/// none when every object's g is the same: the check that two datasets' fields
/// were taken at the same poses.
pub fn first_pose_mismatch(a: &[SurrogateObject], b: &[SurrogateObject]) -> Option<String> {
    if a.len() != b.len() {
        return Some(format!("{} objects against {}", a.len(), b.len()));
    }
    for (x, y) in a.iter().zip(b) {
        if x.name != y.name {
            return Some(format!("object {} against {}", x.name, y.name));
        }
        if x.prior.len() != y.prior.len() {
            return Some(format!(
                "{}: {} views against {}",
                x.name,
                x.prior.len(),
                y.prior.len()
            ));
        }
        if let Some(v) = (0..x.prior.len()).find(|&v| x.prior[v] != y.prior[v]) {
            return Some(format!("{}: view {v} has another prior field", x.name));
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scores_of_hand_computed_cases() {
        let truth = vec![vec![0.0, 0.1, 0.2, 0.3]];
        let same = scores(&truth, &truth);
        assert_eq!((same.mae, same.rmse), (0.0, 0.0));
        assert!((same.pearson - 1.0).abs() < 1e-9 && (same.spearman - 1.0).abs() < 1e-9);
        // Errors 0.1, −0.1, 0.1, −0.1: MAE = RMSE = 0.1.
        let pred = vec![vec![0.1, 0.0, 0.3, 0.2]];
        let s = scores(&pred, &truth);
        assert!((s.mae - 0.1).abs() < 1e-6 && (s.rmse - 0.1).abs() < 1e-6);
        // Ranks 1 0 3 2 against 0 1 2 3: ρ = 1 − 6 Σd² / (n(n² − 1)) = 1 − 24/60.
        assert!((s.spearman - 0.6).abs() < 1e-6, "{}", s.spearman);
        // A monotone but non-linear map keeps ρ = 1 and lowers r.
        let cubed = vec![truth[0].iter().map(|x| x * x * x).collect::<Vec<f32>>()];
        let c = scores(&cubed, &truth);
        assert!((c.spearman - 1.0).abs() < 1e-9 && c.pearson < 0.99);
    }

    #[test]
    fn ties_share_their_mean_rank() {
        assert_eq!(ranks(&[0.5, 0.1, 0.5, 0.2]), vec![2.5, 0.0, 2.5, 1.0]);
    }

    #[test]
    fn the_calibration_recovers_a_linear_map_per_channel() {
        let g: Vec<Vec<f32>> = (0..20)
            .map(|i| vec![i as f32 * 0.01, (i % 7) as f32 * 0.02, 0.3])
            .collect();
        let c: Vec<Vec<f32>> = g
            .iter()
            .map(|v| vec![2.0 * v[0] + 0.01, 0.5 * v[1], 0.05])
            .collect();
        let o = SurrogateObject {
            name: "o".into(),
            fields: c.clone(),
            prior: g.clone(),
        };
        let cal = Calibration::fit(std::slice::from_ref(&o));
        assert!((cal.gain[0] - 2.0).abs() < 1e-4 && (cal.offset[0] - 0.01).abs() < 1e-5);
        assert!((cal.gain[1] - 0.5).abs() < 1e-4 && cal.offset[1].abs() < 1e-5);
        // g constant on channel 2: the mean field.
        assert_eq!(cal.gain[2], 0.0);
        assert!((cal.offset[2] - 0.05).abs() < 1e-6);
        let s = scores(&cal.apply(&g), &c);
        assert!(s.rmse < 1e-5, "{}", s.rmse);
    }

    #[test]
    fn the_map_to_the_prior_inverts_an_exact_linear_response() {
        // C = 0.5 g + 0.1 on channel 0 and C = 2 g on channel 1: g = 2 C − 0.2 and
        // g = C / 2, which the fit of g on C recovers and applies (clamped at 0).
        let g: Vec<Vec<f32>> = (0..30)
            .map(|i| vec![(i % 10) as f32 * 0.05, (i % 6) as f32 * 0.08])
            .collect();
        let c: Vec<Vec<f32>> = g
            .iter()
            .map(|v| vec![0.5 * v[0] + 0.1, 2.0 * v[1]])
            .collect();
        let o = SurrogateObject {
            name: "o".into(),
            fields: c.clone(),
            prior: g.clone(),
        };
        let cal = Calibration::fit_to_prior(std::slice::from_ref(&o));
        assert!((cal.gain[0] - 2.0).abs() < 1e-4 && (cal.offset[0] + 0.2).abs() < 1e-4);
        assert!((cal.gain[1] - 0.5).abs() < 1e-4 && cal.offset[1].abs() < 1e-5);
        let back = cal.apply(&c);
        assert!(scores(&back, &g).rmse < 1e-5);
        // A reading below the fitted zero maps to 0, not a negative proximity.
        assert_eq!(cal.apply(&[vec![0.0, 0.0]])[0], vec![0.0, 0.0]);
    }
}
