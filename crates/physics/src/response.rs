//! The sensor's readout: each site's mutual capacitance between its weft and its
//! warp, with and without an object (docs/physics.md).

use serde::Serialize;

use crate::conductor::{check_apart, Conductor};
use crate::electrodes::Electrodes;
use crate::{maxwell, PhysicsError};

/// How the object is held.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ObjectCase {
    /// At 0 V: a part held by a grounded robot or fixture.
    #[default]
    Grounded,
    /// No net charge, at whatever potential the field gives it.
    Floating,
}

/// Each site's mutual capacitance |C_{w(j), s(j)}| (F).
#[derive(Debug, Clone, Serialize)]
pub struct SiteCapacitances {
    /// One per site.
    pub sites: Vec<f64>,
    /// Panels solved (electrodes and object).
    pub panels: usize,
    /// The Maxwell matrix's collocation asymmetry.
    pub asymmetry: f64,
}

/// The sites' mutual capacitances with `object` (in the sensor frame, m) near the
/// electrodes, or with none. One dense solve of the whole system: the reference that
/// the per-view solver is checked against.
pub fn site_capacitances(
    electrodes: &Electrodes,
    object: Option<&Conductor>,
    case: ObjectCase,
    eps_r: f64,
) -> Result<SiteCapacitances, PhysicsError> {
    let mut conductors = electrodes.conductors.clone();
    if let Some(o) = object {
        conductors.push(o.clone());
        let scale = o.mesh.bbox().extent().length();
        check_apart(&conductors, 1e-6 * scale)?;
    }
    let full = maxwell(&conductors, eps_r)?;
    let c = match (object, case) {
        (Some(_), ObjectCase::Floating) => full.with_floating(&[conductors.len() - 1])?,
        // A grounded object's row and column are simply not read: the electrodes'
        // block of the full matrix is already the one with the object at 0 V.
        _ => full,
    };
    let sites = electrodes
        .site_weft
        .iter()
        .zip(&electrodes.site_warp)
        // The readout drives the weft and integrates the warp's charge: the raw
        // collocation entry of that drive (it and its transpose differ by the
        // collocation asymmetry, ~0.3 % of a mutual term).
        .map(|(&w, &s)| -c.raw[s][w])
        .collect();
    Ok(SiteCapacitances {
        sites,
        panels: c.panels.iter().sum(),
        asymmetry: c.asymmetry,
    })
}
