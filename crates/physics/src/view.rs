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
//! one. It iterates block Gauss–Seidel on the factored diagonal blocks:
//! q_O ← K_OO⁻¹ (v_O − K_OE q_E), then q_E ← X − K_EE⁻¹ K_EO q_O, where X = K_EE⁻¹ v_E
//! are the no-object charges (the baseline, computed once per sensor). The coupling
//! of an object a few millimetres from the strips is weak beside the blocks' own,
//! so it converges in a few sweeps; the count is reported.

use faer::linalg::solvers::PartialPivLu;
use faer::prelude::*;
use faer::Mat;
use glam::{DMat3, DVec3};

use crate::conductor::Conductor;
use crate::electrodes::Electrodes;
use crate::kernel::PanelGeometry;
use crate::response::ObjectCase;
use crate::solve::{check_pivots, single_layer};
use crate::{PhysicsError, EPSILON_0};

/// The most sweeps before a view is refused as not converging.
pub const MAX_SWEEPS: usize = 200;
/// A view stops when a sweep changes the weft charges by less than this, relative to
/// the baseline charges (ΔC is then good to about 1e-6 of itself; tests/sensor.rs).
pub const TOLERANCE: f64 = 1e-8;

/// The sensor's factored electrode block and its no-object solution.
pub struct SensorSystem {
    /// The electrodes.
    pub electrodes: Electrodes,
    panels: Vec<PanelGeometry>,
    owner: Vec<usize>,
    lu: PartialPivLu<f64>,
    /// X = K_EE⁻¹ v_E: one column per weft, 1 V on it and 0 V elsewhere.
    baseline_charges: Mat<f64>,
    /// C0_j: each site's mutual capacitance with no object (F).
    pub baseline: Vec<f64>,
    scale: f64,
}

/// An object's factored block, in its own frame.
pub struct ObjectSystem {
    panels: Vec<PanelGeometry>,
    lu: PartialPivLu<f64>,
    /// K_OO⁻¹ 1 and its sum, for the floating constraint.
    ones: Mat<f64>,
    ones_sum: f64,
}

/// One view's result.
#[derive(Debug, Clone, serde::Serialize)]
pub struct View {
    /// C̃_j: each site's mutual capacitance with the object (F).
    pub sites: Vec<f64>,
    /// Block Gauss–Seidel sweeps taken.
    pub sweeps: usize,
    /// Relative change of the last sweep.
    pub change: f64,
}

impl SensorSystem {
    /// Factors the electrodes' block for permittivity `eps_r`.
    pub fn new(electrodes: Electrodes, eps_r: f64) -> Result<Self, PhysicsError> {
        let panels: Vec<PanelGeometry> = electrodes
            .conductors
            .iter()
            .flat_map(|c| c.panels.iter().copied())
            .collect();
        let owner: Vec<usize> = electrodes
            .conductors
            .iter()
            .enumerate()
            .flat_map(|(i, c)| std::iter::repeat_n(i, c.panels.len()))
            .collect();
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
        let scale = 4.0 * std::f64::consts::PI * EPSILON_0 * eps_r;
        let mut s = SensorSystem {
            electrodes,
            panels,
            owner,
            lu,
            baseline_charges,
            baseline: Vec::new(),
            scale,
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
        let placed: Vec<PanelGeometry> = object
            .panels
            .iter()
            .map(|p| PanelGeometry::new(p.corners.map(|c| rotation * c + translation)))
            .collect();
        let e_centroids: Vec<DVec3> = self.panels.iter().map(|p| p.centroid).collect();
        let o_centroids: Vec<DVec3> = placed.iter().map(|p| p.centroid).collect();
        let k_eo = single_layer(&e_centroids, &placed);
        let k_oe = single_layer(&o_centroids, &self.panels);
        let x = &self.baseline_charges;
        let x_norm = x.norm_l2();
        let mut q_e = x.clone();
        let (mut sweeps, mut change) = (0, f64::INFINITY);
        while change > TOLERANCE {
            if sweeps == MAX_SWEEPS {
                return Err(PhysicsError::Singular {
                    reason: format!(
                        "the view did not converge in {MAX_SWEEPS} sweeps (change {change:.2e}); \
                         is the object touching the sensor?"
                    ),
                });
            }
            let r = &k_oe * &q_e;
            let mut q_o = object.lu.solve(&r);
            if case == ObjectCase::Floating {
                // V_f per column from 1ᵀ q_O = 0: q_O = V_f K_OO⁻¹1 − K_OO⁻¹ r.
                for w in 0..q_o.ncols() {
                    let v_f = q_o.col(w).sum() / object.ones_sum;
                    for i in 0..q_o.nrows() {
                        q_o[(i, w)] -= v_f * object.ones[(i, 0)];
                    }
                }
            }
            // q_O solved for +r; the object's charge is its negative.
            let next = x + self.lu.solve(&k_eo * &q_o);
            change = (&next - &q_e).norm_l2() / x_norm;
            if !change.is_finite() {
                return Err(PhysicsError::Singular {
                    reason: "a view's charges are not finite".into(),
                });
            }
            q_e = next;
            sweeps += 1;
        }
        Ok(View {
            sites: self.site_capacitances(&q_e),
            sweeps,
            change,
        })
    }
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
        Ok(ObjectSystem {
            panels,
            lu,
            ones,
            ones_sum,
        })
    }

    /// Panels.
    pub fn panels(&self) -> usize {
        self.panels.len()
    }
}
