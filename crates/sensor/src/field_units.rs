//! The units of a scan's fields: how the numbers a network reads were made from
//! the sensor's readout (docs/sensing.md, "Field units").
//!
//! Two kinds exist. *Proximity* fields lie in \[0, 1\]: the geometric prior
//! simulates them, and measured capacitances become them by |C̃ − C₀| / scale.
//! *Standardised* fields are the reference code's: each raw channel becomes
//! (raw · multiplier + bias − mean_c) / std_c, unbounded. A model reads the
//! units it was trained on and no others, so scans and models record theirs.

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

/// How a scan's fields were made from the readout.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum FieldUnits {
    /// Proximity fields in \[0, 1\]: the geometric prior's, or measured
    /// |C̃ − C₀| / scale. Files that record no normalisation are in these.
    #[default]
    Proximity,
    /// The reference's standardisation, per site (in the manifold's site order):
    /// field_j = (raw_j · multiplier + bias − mean\[j\]) / std\[j\].
    Standardised {
        /// Gain applied to the raw readout first.
        multiplier: f64,
        /// Offset added after the gain.
        bias: f64,
        /// The mean taken off, per site.
        mean: Vec<f64>,
        /// The standard deviation divided by, per site.
        std: Vec<f64>,
    },
}

impl FieldUnits {
    /// A short name that is equal exactly when two normalisations are:
    /// `proximity`, or `standardised:` and the first 12 hex digits of a hash of
    /// its numbers.
    pub fn id(&self) -> String {
        match self {
            FieldUnits::Proximity => "proximity".into(),
            FieldUnits::Standardised {
                multiplier,
                bias,
                mean,
                std,
            } => {
                let mut h = Sha256::new();
                h.update(b"proximity3d-standardised-v1");
                h.update((mean.len() as u64).to_le_bytes());
                for x in [*multiplier, *bias].iter().chain(mean).chain(std) {
                    h.update(x.to_le_bytes());
                }
                let hex = format!("{:x}", h.finalize());
                format!("standardised:{}", &hex[..12])
            }
        }
    }

    /// What the units are, for messages.
    pub fn describe(&self) -> String {
        match self {
            FieldUnits::Proximity => "proximity fields in [0, 1]".into(),
            FieldUnits::Standardised { .. } => format!(
                "the reference's standardised units ({}: (raw · multiplier + bias − mean) / std)",
                self.id()
            ),
        }
    }

    /// The range every field must lie in, where the units bound it.
    pub fn range(&self) -> Option<(f32, f32)> {
        match self {
            FieldUnits::Proximity => Some((0.0, 1.0)),
            FieldUnits::Standardised { .. } => None,
        }
    }

    /// Checks the record against a sensor of `channels` sites: one mean and one
    /// positive standard deviation per site, finite numbers.
    pub fn validate(&self, channels: usize) -> Result<(), String> {
        let FieldUnits::Standardised {
            multiplier,
            bias,
            mean,
            std,
        } = self
        else {
            return Ok(());
        };
        for (what, v) in [("multiplier", multiplier), ("bias", bias)] {
            if !v.is_finite() {
                return Err(format!("field units: {what} {v} is not finite"));
            }
        }
        for (what, v) in [("mean", mean), ("std", std)] {
            if v.len() != channels {
                return Err(format!(
                    "field units: {what} has {} values for {channels} channels",
                    v.len()
                ));
            }
        }
        if let Some(j) = mean.iter().position(|x| !x.is_finite()) {
            return Err(format!("field units: mean[{j}] is not finite"));
        }
        if let Some(j) = std.iter().position(|x| !(x.is_finite() && *x > 0.0)) {
            return Err(format!("field units: std[{j}] must be positive"));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn standardised(bias: f64) -> FieldUnits {
        FieldUnits::Standardised {
            multiplier: -0.5,
            bias,
            mean: vec![0.1, 0.2],
            std: vec![1.0, 2.0],
        }
    }

    #[test]
    fn ids_tell_normalisations_apart() {
        assert_eq!(FieldUnits::Proximity.id(), "proximity");
        assert_eq!(standardised(0.0).id(), standardised(0.0).id());
        assert_ne!(standardised(0.0).id(), standardised(1e-9).id());
        assert!(standardised(0.0).id().starts_with("standardised:"));
    }

    #[test]
    fn records_round_trip_as_json_and_toml() {
        for n in [FieldUnits::Proximity, standardised(0.25)] {
            let j = serde_json::to_string(&n).unwrap();
            assert_eq!(serde_json::from_str::<FieldUnits>(&j).unwrap(), n);
            #[derive(Serialize, Deserialize)]
            struct W {
                n: FieldUnits,
            }
            let t = toml::to_string(&W { n: n.clone() }).unwrap();
            assert_eq!(toml::from_str::<W>(&t).unwrap().n, n);
        }
    }

    #[test]
    fn validation_names_the_bad_element() {
        assert!(standardised(0.0).validate(2).is_ok());
        assert!(standardised(0.0)
            .validate(3)
            .unwrap_err()
            .contains("2 values for 3 channels"));
        let bad = FieldUnits::Standardised {
            multiplier: 1.0,
            bias: 0.0,
            mean: vec![0.0, 0.0],
            std: vec![1.0, 0.0],
        };
        assert!(bad.validate(2).unwrap_err().contains("std[1]"));
        assert!(FieldUnits::Proximity.validate(7).is_ok());
    }
}
