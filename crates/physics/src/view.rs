//! Per-view solves by reuse: the electrodes' block depends on the sensor alone and the
//! object's on the object alone, so both are factored once and a view only builds
//! and applies the coupling between them.
//!
//! With K the single-layer matrix split into electrode (E) and object (O) panels, a
//! view solves, for every driven weft at once (one column each),
//!
//! ```text
//! [K_EE K_EO] [q_E]   [v_E]
//! [K_OE K_OO] [q_O] = [v_O]
//! ```
//!
//! with v_O = 0 for a grounded object, or v_O = V_f 1 with 1ᵀ q_O = 0 for a floating
//! one. Eliminating q_E = X − K_EE⁻¹ K_EO q_O, where X = K_EE⁻¹ v_E are the no-object
//! charges (the baseline, computed once per sensor), leaves a system for q_O alone,
//! preconditioned by the factored K_OO: y − T y = b with T = K_OO⁻¹ K_OE K_EE⁻¹ K_EO
//! (block Gauss–Seidel's iteration operator). GMRES solves it; the coupling of an
//! object a few millimetres from the strips is weak beside the blocks' own, so it
//! converges in a few iterations, and the count is reported.

use faer::linalg::solvers::DenseSolveCore;
use faer::prelude::*;
use faer::Mat;
use glam::{DMat3, DVec3};

use crate::conductor::Conductor;
use crate::electrodes::Electrodes;
use crate::kernel::PanelGeometry;
use crate::response::ObjectCase;
use crate::solve::{check_pivots, single_layer, single_layer_as};
use crate::{PhysicsError, EPSILON_0};

/// The most GMRES iterations before a view is refused as not converging.
pub const MAX_ITERATIONS: usize = 100;
/// A view stops when every weft's relative residual is below this (ΔC then agrees
/// with the dense solve to about 1e-5 of itself, the f32 blocks included;
/// tests/sensor.rs).
pub const TOLERANCE: f64 = 1e-6;

/// The sensor's factored electrode block and its no-object solution.
pub struct SensorSystem {
    /// The electrodes.
    pub electrodes: Electrodes,
    panels: Vec<PanelGeometry>,
    /// The panels' centroids, the coupling's collocation points.
    centroids: Vec<DVec3>,
    owner: Vec<usize>,
    /// K_EE⁻¹, explicit: applying it is a matrix product, several times faster than
    /// two triangular solves over a few columns.
    inverse: Mat<f32>,
    /// X = K_EE⁻¹ v_E: one column per weft, 1 V on it and 0 V elsewhere.
    baseline_charges: Mat<f64>,
    /// C0_j: each site's mutual capacitance with no object (F).
    pub baseline: Vec<f64>,
    scale: f64,
    /// The coupling blocks' buffers, K_EO and K_OE, reused from view to view.
    buffers: std::sync::Mutex<Vec<(Mat<f32>, Mat<f32>)>>,
}

/// An object's factored block, in its own frame.
pub struct ObjectSystem {
    panels: Vec<PanelGeometry>,
    /// K_OO⁻¹, explicit.
    inverse: Mat<f32>,
    /// K_OO⁻¹ 1 and its sum, for the floating constraint.
    ones: Mat<f64>,
    ones_sum: f64,
}

/// One view's result.
#[derive(Debug, Clone, serde::Serialize)]
pub struct View {
    /// C̃_j: each site's mutual capacitance with the object (F).
    pub sites: Vec<f64>,
    /// GMRES iterations taken (each one application of the coupling to all wefts).
    pub iterations: usize,
    /// The largest final relative residual over the wefts.
    pub residual: f64,
    /// Seconds spent building the coupling blocks.
    pub assemble_s: f64,
    /// Seconds spent solving.
    pub solve_s: f64,
}

impl SensorSystem {
    /// Factors the electrodes' block for permittivity `eps_r`.
    pub fn new(electrodes: Electrodes, eps_r: f64) -> Result<Self, PhysicsError> {
        let (panels, owner) = crate::conductor::flatten(&electrodes.conductors);
        let centroids: Vec<DVec3> = panels.iter().map(|p| p.centroid).collect();
        let k = single_layer(&centroids, &panels);
        let lu = k.partial_piv_lu();
        check_pivots(lu.U())?;
        let wefts = electrodes.wefts;
        let v = Mat::from_fn(
            panels.len(),
            wefts,
            |i, w| if owner[i] == w { 1.0 } else { 0.0 },
        );
        let baseline_charges = lu.solve(&v);
        let inverse = to_f32(&lu.inverse());
        let scale = 4.0 * std::f64::consts::PI * EPSILON_0 * eps_r;
        let mut s = SensorSystem {
            electrodes,
            panels,
            centroids,
            owner,
            inverse,
            baseline_charges,
            baseline: Vec::new(),
            scale,
            buffers: std::sync::Mutex::new(Vec::new()),
        };
        s.baseline = s.site_capacitances(&s.baseline_charges);
        Ok(s)
    }

    /// Electrode panels.
    pub fn panels(&self) -> usize {
        self.panels.len()
    }

    /// |C_{w(j), s(j)}| from the charges of every weft's drive.
    fn site_capacitances(&self, q: &Mat<f64>) -> Vec<f64> {
        let n = self.electrodes.conductors.len();
        // charge[w][c]: charge on conductor c with weft w driven.
        let mut charge = vec![vec![0.0; n]; self.electrodes.wefts];
        for (p, &c) in self.owner.iter().enumerate() {
            for (w, row) in charge.iter_mut().enumerate() {
                row[c] += q[(p, w)];
            }
        }
        let e = &self.electrodes;
        e.site_weft
            .iter()
            .zip(&e.site_warp)
            .map(|(&w, &s)| -charge[w][s] * self.scale)
            .collect()
    }

    /// The sites' capacitances with `object` placed by `rotation` and `translation`
    /// (object frame to sensor frame, p_s = R p_o + t).
    pub fn view(
        &self,
        object: &ObjectSystem,
        rotation: DMat3,
        translation: DVec3,
        case: ObjectCase,
    ) -> Result<View, PhysicsError> {
        let clock = std::time::Instant::now();
        let placed: Vec<PanelGeometry> = object
            .panels
            .iter()
            .map(|p| PanelGeometry::new(p.corners.map(|c| rotation * c + translation)))
            .collect();
        let o_centroids: Vec<DVec3> = placed.iter().map(|p| p.centroid).collect();
        let (mut k_eo, mut k_oe) = self
            .buffers
            .lock()
            .map(|mut b| b.pop())
            .ok()
            .flatten()
            .unwrap_or_else(|| (Mat::new(), Mat::new()));
        single_layer_as(&mut k_eo, &self.centroids, &placed, |x| x as f32);
        single_layer_as(&mut k_oe, &o_centroids, &self.panels, |x| x as f32);
        let assemble_s = clock.elapsed().as_secs_f64();
        // y = −q_O. The object's side of one sweep: K_OO⁻¹ r, projected onto
        // 1ᵀ q_O = 0 when the object floats (q_O = V_f K_OO⁻¹1 − K_OO⁻¹ r).
        let object_side = |r: Mat<f32>| {
            let mut y = to_f64(&(&object.inverse * r));
            if case == ObjectCase::Floating {
                for w in 0..y.ncols() {
                    let v_f = y.col(w).sum() / object.ones_sum;
                    for i in 0..y.nrows() {
                        y[(i, w)] -= v_f * object.ones[(i, 0)];
                    }
                }
            }
            y
        };
        let x = &self.baseline_charges;
        let b = object_side(&k_oe * to_f32(x));
        // (I − T) y = b with T y = object_side(K_OE K_EE⁻¹ K_EO y).
        let operator =
            |y: &Mat<f64>| y - object_side(&k_oe * (&self.inverse * (&k_eo * to_f32(y))));
        let (y, iterations, residual) = gmres(operator, &b, TOLERANCE, MAX_ITERATIONS)?;
        let q_e = x + to_f64(&(&self.inverse * (&k_eo * to_f32(&y))));
        if let Ok(mut b) = self.buffers.lock() {
            b.push((k_eo, k_oe));
        }
        let sites = self.site_capacitances(&q_e);
        check_physical(&sites, &self.baseline, case)?;
        Ok(View {
            sites,
            iterations,
            residual,
            assemble_s,
            solve_s: clock.elapsed().as_secs_f64() - assemble_s,
        })
    }
}

/// How far above C0 a grounded object's site may read before the solve is
/// called wrong: well above the solver's error (≈ 0.2 % of ΔC against FastCap2).
const GROUNDED_SLACK: f64 = 1e-3;

/// Refuses site capacitances no conductor could give: any at or below zero,
/// above C0 (1 + 10⁻³) with the object grounded (a grounded conductor only
/// shields, so each mutual capacitance drops), or above 2 C0 with it floating.
/// An ill-conditioned object system (thin sheets or strands whose panels nearly
/// touch) gives such values while its pivots still pass: two corpus objects read
/// from −470 C0 to 290 C0.
fn check_physical(sites: &[f64], baseline: &[f64], case: ObjectCase) -> Result<(), PhysicsError> {
    let most = match case {
        ObjectCase::Grounded => 1.0 + GROUNDED_SLACK,
        ObjectCase::Floating => 2.0,
    };
    for (j, (c, c0)) in sites.iter().zip(baseline).enumerate() {
        let r = c / c0;
        if !(r > 0.0 && r <= most) {
            return Err(PhysicsError::Singular {
                reason: format!(
                    "site {j} reads {r:.4} C0, outside (0, {most}] C0 for a {} object \
                     (thin parts whose panels nearly touch?)",
                    match case {
                        ObjectCase::Grounded => "grounded",
                        ObjectCase::Floating => "floating",
                    }
                ),
            });
        }
    }
    Ok(())
}

impl ObjectSystem {
    /// Factors `object`'s block (its own frame).
    pub fn new(object: &Conductor) -> Result<Self, PhysicsError> {
        let panels = object.panels.clone();
        let centroids: Vec<DVec3> = panels.iter().map(|p| p.centroid).collect();
        let k = single_layer(&centroids, &panels);
        let lu = k.partial_piv_lu();
        check_pivots(lu.U())?;
        let ones = lu.solve(Mat::<f64>::from_fn(panels.len(), 1, |_, _| 1.0));
        let ones_sum = ones.col(0).sum();
        let inverse = to_f32(&lu.inverse());
        Ok(ObjectSystem {
            panels,
            inverse,
            ones,
            ones_sum,
        })
    }

    /// Panels.
    pub fn panels(&self) -> usize {
        self.panels.len()
    }
}

/// Solves `operator(y) = b` for every column of `b` by GMRES from y = 0, the columns
/// in lockstep so that the operator is applied to all of them at once (one pass over
/// the coupling blocks per iteration). Without restarts: a view converges in far
/// fewer than `max_iterations` steps, and the basis stays small (steps × n × columns).
///
/// Hand-written: faer has CG, BiCGSTAB and LSMR but no GMRES, and the lockstep
/// application over columns is what makes it fast here.
fn gmres(
    operator: impl Fn(&Mat<f64>) -> Mat<f64>,
    b: &Mat<f64>,
    tol: f64,
    max_iterations: usize,
) -> Result<(Mat<f64>, usize, f64), PhysicsError> {
    let (n, cols) = (b.nrows(), b.ncols());
    let beta: Vec<f64> = (0..cols).map(|j| b.col(j).norm_l2()).collect();
    // Per column: the Krylov basis, the Hessenberg columns after Givens rotations,
    // the rotations, and the rotated right-hand side g.
    let mut basis: Vec<Mat<f64>> = vec![Mat::from_fn(n, cols, |i, j| {
        if beta[j] > 0.0 {
            b[(i, j)] / beta[j]
        } else {
            0.0
        }
    })];
    let mut h: Vec<Vec<Vec<f64>>> = vec![Vec::new(); cols];
    let mut rot: Vec<Vec<(f64, f64)>> = vec![Vec::new(); cols];
    let mut g: Vec<Vec<f64>> = beta.iter().map(|&be| vec![be]).collect();
    let mut done: Vec<bool> = beta.iter().map(|&be| be == 0.0).collect();
    let mut steps = vec![0usize; cols];
    let residual = |g: &[f64], be: f64| g.last().map_or(0.0, |r| r.abs()) / be;
    let mut k = 0;
    while done.iter().any(|d| !d) {
        if k == max_iterations {
            let worst = (0..cols)
                .filter(|&j| !done[j])
                .map(|j| residual(&g[j], beta[j]))
                .fold(0.0, f64::max);
            return Err(PhysicsError::Singular {
                reason: format!(
                    "a view did not converge in {max_iterations} iterations (residual {worst:.2e}); \
                     is the object touching the sensor?"
                ),
            });
        }
        let mut w = operator(&basis[k]);
        let active: Vec<usize> = (0..cols).filter(|&j| !done[j]).collect();
        for j in active {
            // Modified Gram–Schmidt against the column's basis.
            let mut hk = Vec::with_capacity(k + 2);
            for v in basis.iter() {
                let d: f64 = (0..n).map(|i| w[(i, j)] * v[(i, j)]).sum();
                for i in 0..n {
                    w[(i, j)] -= d * v[(i, j)];
                }
                hk.push(d);
            }
            let norm = w.col(j).norm_l2();
            hk.push(norm);
            for i in 0..n {
                w[(i, j)] = if norm > 0.0 { w[(i, j)] / norm } else { 0.0 };
            }
            // Apply the earlier rotations, then one that zeroes the new subdiagonal.
            for (i, &(c, s)) in rot[j].iter().enumerate() {
                let (a, bb) = (hk[i], hk[i + 1]);
                hk[i] = c * a + s * bb;
                hk[i + 1] = -s * a + c * bb;
            }
            let (a, bb) = (hk[k], hk[k + 1]);
            let r = a.hypot(bb);
            let (c, s) = if r > 0.0 { (a / r, bb / r) } else { (1.0, 0.0) };
            hk[k] = r;
            hk[k + 1] = 0.0;
            rot[j].push((c, s));
            let gk = g[j][k];
            g[j][k] = c * gk;
            g[j].push(-s * gk);
            h[j].push(hk);
            steps[j] = k + 1;
            let res = residual(&g[j], beta[j]);
            if !res.is_finite() {
                return Err(PhysicsError::Singular {
                    reason: "a view's residual is not finite".into(),
                });
            }
            if res < tol || norm == 0.0 {
                done[j] = true;
            }
        }
        basis.push(w);
        k += 1;
    }
    // y = V z with H z = g (upper triangular), per column.
    let mut y = Mat::<f64>::zeros(n, cols);
    let mut worst: f64 = 0.0;
    for j in 0..cols {
        let m = steps[j];
        let mut z = vec![0.0; m];
        for i in (0..m).rev() {
            let s: f64 = (i + 1..m).map(|l| h[j][l][i] * z[l]).sum();
            z[i] = (g[j][i] - s) / h[j][i][i];
        }
        for (l, zl) in z.iter().enumerate() {
            for i in 0..n {
                y[(i, j)] += zl * basis[l][(i, j)];
            }
        }
        if beta[j] > 0.0 {
            worst = worst.max(residual(&g[j], beta[j]));
        }
    }
    Ok((y, steps.iter().copied().max().unwrap_or(0), worst))
}

fn to_f32(m: &Mat<f64>) -> Mat<f32> {
    Mat::from_fn(m.nrows(), m.ncols(), |i, j| m[(i, j)] as f32)
}

fn to_f64(m: &Mat<f32>) -> Mat<f64> {
    Mat::from_fn(m.nrows(), m.ncols(), |i, j| m[(i, j)] as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn site_capacitances_no_conductor_could_give_are_refused() {
        let c0 = [2.0, 4.0];
        let ok = |sites: [f64; 2], case| check_physical(&sites, &c0, case).is_ok();
        assert!(ok([1.9, 3.0], ObjectCase::Grounded));
        assert!(ok([2.001, 4.0], ObjectCase::Grounded));
        assert!(!ok([2.01, 4.0], ObjectCase::Grounded));
        assert!(!ok([1.0, -0.1], ObjectCase::Grounded));
        assert!(!ok([1.0, f64::NAN], ObjectCase::Grounded));
        assert!(ok([3.0, 4.0], ObjectCase::Floating));
        assert!(!ok([4.5, 4.0], ObjectCase::Floating));
        let e = check_physical(&[1.0, -8.0], &c0, ObjectCase::Grounded).unwrap_err();
        assert!(e.to_string().contains("site 1 reads -2.0000 C0"), "{e}");
    }
}
