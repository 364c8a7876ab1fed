//! The Maxwell capacitance matrix by collocation.
//!
//! Unknowns are the panels' charges, uniform over each flat triangle; the potential
//! is matched at every panel's centroid. Collocation rather than Galerkin: one
//! surface integral per matrix entry instead of two, and the exact single integral
//! ([`crate::kernel::triangle_integral`]) handles the singular self terms, so the
//! near field needs no special double quadrature. Its matrix is slightly asymmetric;
//! the asymmetry is reported, and the capacitance matrix symmetrised.

use faer::prelude::*;
use faer::Mat;
use glam::DVec3;
use rayon::prelude::*;

use crate::conductor::Conductor;
use crate::kernel::{PanelGeometry, FAR_CENTROID};
use crate::{PhysicsError, EPSILON_0};

/// A Maxwell capacitance matrix: Q = C V for the conductors' charges Q and
/// potentials V.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Capacitance {
    /// C (F), row-major, symmetrised: positive diagonal, negative off-diagonal.
    pub matrix: Vec<Vec<f64>>,
    /// The collocation solution before symmetrising: column j is the charges with
    /// 1 V on conductor j (a driven electrode and the charges it induces).
    pub raw: Vec<Vec<f64>>,
    /// Panels of each conductor.
    pub panels: Vec<usize>,
    /// max |C_ij − C_ji| / max C_ii of the collocation solution, before symmetrising.
    pub asymmetry: f64,
    /// The largest relative residual ‖K q − v‖ / ‖v‖ of the solves.
    pub residual: f64,
}

/// The single-layer matrix K_ij = mean over panel j of 1/|x_i − r'| (1/m), x_i the
/// targets: the potential at x_i of unit charge on panel j is K_ij / (4π ε).
pub fn single_layer(targets: &[DVec3], sources: &[PanelGeometry]) -> Mat<f64> {
    let mut k = Mat::<f64>::zeros(targets.len(), sources.len());
    single_layer_into(&mut k, targets, sources);
    k
}

/// [`single_layer`] into `k`, reshaped as needed: a view reuses its buffers, because
/// allocating and zeroing a fresh 50 MB block costs more than filling it.
pub fn single_layer_into(k: &mut Mat<f64>, targets: &[DVec3], sources: &[PanelGeometry]) {
    single_layer_as(k, targets, sources, |x| x);
}

/// [`single_layer_into`] stored as `T` (f32 for the per-view coupling blocks, whose
/// products are bound by memory traffic).
pub fn single_layer_as<T: faer::traits::ComplexField + Copy + Send + Sync>(
    k: &mut Mat<T>,
    targets: &[DVec3],
    sources: &[PanelGeometry],
    conv: impl Fn(f64) -> T + Sync,
) {
    if k.nrows() != targets.len() || k.ncols() != sources.len() {
        *k = Mat::zeros(targets.len(), sources.len());
    }
    if targets.is_empty() {
        return;
    }
    // The targets as three coordinate arrays, so that the far-field pass below
    // vectorises.
    let (xs, ys, zs): (Vec<f64>, Vec<f64>, Vec<f64>) = (
        targets.iter().map(|p| p.x).collect(),
        targets.iter().map(|p| p.y).collect(),
        targets.iter().map(|p| p.z).collect(),
    );
    k.as_mut()
        .par_col_chunks_mut(1)
        .zip(sources.par_iter())
        .for_each(|(col, panel)| {
            let col = col
                .col_mut(0)
                .try_as_col_major_mut()
                .expect("a Mat's columns are contiguous")
                .as_slice_mut();
            let c = panel.centroid;
            // Every entry as a point charge first (most of a coupling block is far)…
            for (((k, x), y), z) in col.iter_mut().zip(&xs).zip(&ys).zip(&zs) {
                let (dx, dy, dz) = (x - c.x, y - c.y, z - c.z);
                *k = conv(1.0 / (dx * dx + dy * dy + dz * dz).sqrt());
            }
            // …then the near ones by their own rules.
            let far = FAR_CENTROID * panel.diameter;
            let far2 = far * far;
            for (i, k) in col.iter_mut().enumerate() {
                let (dx, dy, dz) = (xs[i] - c.x, ys[i] - c.y, zs[i] - c.z);
                if dx * dx + dy * dy + dz * dz <= far2 {
                    *k = conv(panel.mean_inverse_distance(targets[i]));
                }
            }
        });
}

/// The Maxwell capacitance matrix of `conductors` in a homogeneous medium of relative
/// permittivity `eps_r`. Checks nothing about the conductors' placement: see
/// [`crate::conductor::check_apart`].
pub fn maxwell(conductors: &[Conductor], eps_r: f64) -> Result<Capacitance, PhysicsError> {
    if !(eps_r.is_finite() && eps_r >= 1.0) {
        return Err(PhysicsError::Setting {
            name: "eps_r",
            value: format!("{eps_r}"),
            reason: "the relative permittivity must be finite and ≥ 1".into(),
        });
    }
    let (panels, owner) = crate::conductor::flatten(conductors);
    let targets: Vec<DVec3> = panels.iter().map(|p| p.centroid).collect();
    let k = single_layer(&targets, &panels);
    let n = conductors.len();
    // One right-hand side per conductor: 1 V on it, 0 V on the others.
    let v = Mat::from_fn(
        panels.len(),
        n,
        |i, j| if owner[i] == j { 1.0 } else { 0.0 },
    );
    let lu = k.partial_piv_lu();
    check_pivots(lu.U())?;
    let q = lu.solve(&v);
    let residual = relative_residual(&k, &q, &v)?;
    // C_ij = charge on i with 1 V on j, in units of 4π ε.
    let scale = 4.0 * std::f64::consts::PI * EPSILON_0 * eps_r;
    let mut raw = vec![vec![0.0; n]; n];
    for (p, &i) in owner.iter().enumerate() {
        for (j, c) in raw[i].iter_mut().enumerate() {
            *c += q[(p, j)] * scale;
        }
    }
    let diag = (0..n).map(|i| raw[i][i]).fold(0.0, f64::max);
    let mut asymmetry: f64 = 0.0;
    let mut matrix = raw.clone();
    for i in 0..n {
        for j in 0..n {
            asymmetry = asymmetry.max((raw[i][j] - raw[j][i]).abs() / diag);
            matrix[i][j] = 0.5 * (raw[i][j] + raw[j][i]);
        }
    }
    Ok(Capacitance {
        matrix,
        raw,
        panels: conductors.iter().map(|c| c.panels.len()).collect(),
        asymmetry,
        residual,
    })
}

/// Refuses a factorisation whose smallest pivot is negligible beside its largest
/// (coincident panels, or a conductor given twice): its solution would be noise.
pub(crate) fn check_pivots(u: MatRef<'_, f64>) -> Result<(), PhysicsError> {
    let d: Vec<f64> = (0..u.nrows()).map(|i| u[(i, i)].abs()).collect();
    let max = d.iter().copied().fold(0.0, f64::max);
    let (at, min) =
        d.iter().copied().enumerate().fold(
            (0, f64::INFINITY),
            |a, (i, x)| {
                if x < a.1 {
                    (i, x)
                } else {
                    a
                }
            },
        );
    if !(min.is_finite() && max.is_finite()) || min <= 1e-10 * max {
        return Err(PhysicsError::Singular {
            reason: format!("pivot {at} is {min:.3e} against a largest {max:.3e}"),
        });
    }
    Ok(())
}

/// ‖K q − v‖ / ‖v‖, column by column, refusing non-finite or large residuals.
pub(crate) fn relative_residual(
    k: &Mat<f64>,
    q: &Mat<f64>,
    v: &Mat<f64>,
) -> Result<f64, PhysicsError> {
    let r = k * q - v;
    let mut worst: f64 = 0.0;
    for j in 0..v.ncols() {
        let num = r.col(j).norm_l2();
        let den = v.col(j).norm_l2().max(f64::MIN_POSITIVE);
        worst = worst.max(num / den);
    }
    if !worst.is_finite() || worst > 1e-6 {
        return Err(PhysicsError::Singular {
            reason: format!("relative residual {worst:.3e} after LU"),
        });
    }
    Ok(worst)
}

impl Capacitance {
    /// The capacitance matrix of the other conductors when those in `floating` carry
    /// no net charge at an unknown potential: with Q_L = 0, V_L = −C_LL⁻¹ C_LF V_F, so
    /// C' = C_FF − C_FL C_LL⁻¹ C_LF (the Schur complement).
    pub fn with_floating(&self, floating: &[usize]) -> Result<Capacitance, PhysicsError> {
        let n = self.matrix.len();
        if let Some(&bad) = floating.iter().find(|&&f| f >= n) {
            return Err(PhysicsError::Setting {
                name: "floating",
                value: bad.to_string(),
                reason: format!("there are {n} conductors, numbered from 0"),
            });
        }
        let fixed: Vec<usize> = (0..n).filter(|i| !floating.contains(i)).collect();
        let lone: Vec<usize> = (0..n).filter(|i| floating.contains(i)).collect();
        let schur = |m: &[Vec<f64>]| -> Result<Vec<Vec<f64>>, PhysicsError> {
            let c = |rows: &[usize], cols: &[usize]| {
                Mat::from_fn(rows.len(), cols.len(), |i, j| m[rows[i]][cols[j]])
            };
            let c_ll = c(&lone, &lone);
            let c_lf = c(&lone, &fixed);
            let x = c_ll.partial_piv_lu().solve(&c_lf);
            relative_residual(&c_ll, &x, &c_lf)?;
            let reduced = c(&fixed, &fixed) - c(&fixed, &lone) * &x;
            Ok((0..fixed.len())
                .map(|i| (0..fixed.len()).map(|j| reduced[(i, j)]).collect())
                .collect())
        };
        Ok(Capacitance {
            matrix: schur(&self.matrix)?,
            raw: schur(&self.raw)?,
            panels: fixed.iter().map(|&i| self.panels[i]).collect(),
            asymmetry: self.asymmetry,
            residual: self.residual,
        })
    }
}
