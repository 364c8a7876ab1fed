//! A capacitance readout's departures from an ideal one: the readout half of
//! the bench-sensor stand-in (docs/surrogate.md, "The bench-sensor stand-in"),
//! applied to the raw capacitances that physics gives. The other half, the
//! electrodes' fabrication spread, is in [`ElectrodeSettings`].
//!
//! Channel j's reading of view i, and its baseline capture, are
//!
//! r_ij = a_j (C̃_ij + κ Σ_{k ∈ N(j)} (C̃_ik − C0_k)) + o_j + n_ij,
//! b_j  = a_j C0_j + n̄_j,
//!
//! with a gain a_j and an offset o_j per channel (drawn once per sensor), κ the
//! crosstalk into each graph neighbour, n_ij ~ N(0, (σ C0_j)²) per reading and n̄_j
//! the same noise averaged over the baseline's frames. The offset is what is
//! left of the channel's parasitic capacitance after the baseline was taken
//! (drift between the baseline capture and the views). The field reported is
//! |r_ij − b_j| / C0°_j, at most 1, with C0° the designed sensor's baseline: the
//! normalisation is the sensor's calibration, one scale per channel, not each
//! channel's own capture, so a gain or a fabrication spread shows in the field.
//!
//! [`ElectrodeSettings`]: proximity3d_physics::electrodes::ElectrodeSettings

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::perturb::normal;

/// The readout's non-idealities (`[readout]` in a physics settings file).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Readout {
    /// Each channel's gain a_j, ×(1 ± gain) drawn uniformly once per sensor.
    pub gain: f64,
    /// Each channel's offset o_j, ± offset · C0_j drawn uniformly once per sensor.
    pub offset: f64,
    /// κ: the share of each graph neighbour's change a channel also reads.
    pub crosstalk: f64,
    /// σ: readout noise per reading, relative to the channel's C0.
    pub noise: f64,
    /// Frames averaged into the baseline capture (its noise is σ / √frames).
    pub baseline_frames: usize,
    /// Seed of the per-sensor draws (gain and offset). Each object's noise is
    /// drawn from its own seed and the view's index.
    pub seed: u64,
}

impl Default for Readout {
    /// The bench-sensor stand-in's readout (docs/surrogate.md gives the reasons):
    /// ±5 % gain, ±0.1 % C0 offset, 2 % crosstalk, 5·10⁻⁵ C0 noise, 64 baseline
    /// frames.
    fn default() -> Self {
        Readout {
            gain: 0.05,
            offset: 1e-3,
            crosstalk: 0.02,
            noise: 5e-5,
            baseline_frames: 64,
            seed: 0,
        }
    }
}

/// Why a readout can't be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("readout setting {name} = {value}: {reason}")]
pub struct ReadoutError {
    /// The setting.
    pub name: &'static str,
    /// Its value.
    pub value: String,
    /// Its range.
    pub reason: &'static str,
}

impl Readout {
    /// Refuses settings out of their ranges, naming the setting.
    pub fn validate(&self) -> Result<(), ReadoutError> {
        let check = |name, value: f64, max: f64, reason| {
            if value.is_finite() && (0.0..=max).contains(&value) {
                Ok(())
            } else {
                Err(ReadoutError {
                    name,
                    value: value.to_string(),
                    reason,
                })
            }
        };
        check("gain", self.gain, 0.5, "0 to 0.5 (a share of 1)")?;
        check("offset", self.offset, 0.1, "0 to 0.1 of C0")?;
        check("crosstalk", self.crosstalk, 0.25, "0 to 0.25 per neighbour")?;
        check("noise", self.noise, 0.1, "0 to 0.1 of C0")?;
        if self.baseline_frames == 0 {
            return Err(ReadoutError {
                name: "baseline_frames",
                value: "0".into(),
                reason: "at least one frame",
            });
        }
        Ok(())
    }
}

/// A readout made for one sensor: its channels' gains and offsets drawn.
#[derive(Debug, Clone)]
pub struct Channels {
    readout: Readout,
    gain: Vec<f64>,
    offset: Vec<f64>,
    neighbours: Vec<Vec<u32>>,
    /// C0_j of the sensor as built (F).
    baseline: Vec<f64>,
    /// C0°_j of the sensor as designed (F): the normalisation.
    nominal: Vec<f64>,
}

/// One object's readings: r per view and channel, the baseline capture b, and
/// the fields |r − b| / C0°.
#[derive(Debug, Clone, PartialEq)]
pub struct Readings {
    /// r_ij (F).
    pub readings: Vec<Vec<f64>>,
    /// b_j (F).
    pub baseline: Vec<f64>,
    /// The fields, in proximity units.
    pub fields: Vec<Vec<f32>>,
}

impl Channels {
    /// `readout` on a sensor whose channels have the graph `neighbours`, the
    /// baseline `baseline` as built and `nominal` as designed.
    pub fn new(
        readout: Readout,
        neighbours: Vec<Vec<u32>>,
        baseline: Vec<f64>,
        nominal: Vec<f64>,
    ) -> Result<Self, ReadoutError> {
        readout.validate()?;
        let n = baseline.len();
        if neighbours.len() != n || nominal.len() != n {
            return Err(ReadoutError {
                name: "channels",
                value: format!("{n}"),
                reason: "the neighbours, the baseline and the nominal baseline must have one entry per channel",
            });
        }
        let mut rng = ChaCha8Rng::seed_from_u64(readout.seed);
        let mut gain = Vec::with_capacity(n);
        let mut offset = Vec::with_capacity(n);
        for c0 in &baseline {
            gain.push(1.0 + readout.gain * rng.random_range(-1.0..=1.0));
            offset.push(readout.offset * c0 * rng.random_range(-1.0..=1.0));
        }
        Ok(Channels {
            readout,
            gain,
            offset,
            neighbours,
            baseline,
            nominal,
        })
    }

    /// The readings of one object's views of raw capacitances `c` (F), with the
    /// noise drawn from `key` (the object's seed) and each view's index.
    pub fn read(&self, c: &[Vec<f64>], key: u64) -> Readings {
        let r = &self.readout;
        let mut base_rng = ChaCha8Rng::seed_from_u64(key ^ 0xba5e_11e5);
        let frames = (r.baseline_frames as f64).sqrt();
        let baseline: Vec<f64> = self
            .baseline
            .iter()
            .zip(&self.gain)
            .map(|(c0, a)| a * c0 + r.noise * c0 * normal(&mut base_rng) / frames)
            .collect();
        let mut readings = Vec::with_capacity(c.len());
        let mut fields = Vec::with_capacity(c.len());
        for (i, view) in c.iter().enumerate() {
            let mut rng =
                ChaCha8Rng::seed_from_u64(key ^ (i as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15));
            let change: Vec<f64> = view
                .iter()
                .zip(&self.baseline)
                .map(|(c, c0)| c - c0)
                .collect();
            let reading: Vec<f64> = (0..view.len())
                .map(|j| {
                    let cross: f64 = self.neighbours[j].iter().map(|&k| change[k as usize]).sum();
                    let c0 = self.baseline[j];
                    self.gain[j] * (view[j] + r.crosstalk * cross)
                        + self.offset[j]
                        + r.noise * c0 * normal(&mut rng)
                })
                .collect();
            fields.push(
                reading
                    .iter()
                    .zip(&baseline)
                    .zip(&self.nominal)
                    .map(|((r, b), n)| ((r - b).abs() / n).min(1.0) as f32)
                    .collect(),
            );
            readings.push(reading);
        }
        Readings {
            readings,
            baseline,
            fields,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ideal() -> Readout {
        Readout {
            gain: 0.0,
            offset: 0.0,
            crosstalk: 0.0,
            noise: 0.0,
            baseline_frames: 1,
            seed: 0,
        }
    }

    fn ring(n: usize) -> Vec<Vec<u32>> {
        (0..n)
            .map(|j| vec![((j + n - 1) % n) as u32, ((j + 1) % n) as u32])
            .collect()
    }

    #[test]
    fn an_ideal_readout_gives_the_physics_field() {
        let c0 = vec![2e-13, 3e-13, 1e-13, 4e-13];
        let ch = Channels::new(ideal(), ring(4), c0.clone(), c0.clone()).unwrap();
        let view = vec![1.9e-13, 2.7e-13, 1e-13, 4.4e-13];
        let r = ch.read(std::slice::from_ref(&view), 7);
        for j in 0..4 {
            let want = ((view[j] - c0[j]).abs() / c0[j]) as f32;
            assert!((r.fields[0][j] - want).abs() < 1e-7, "{j}");
        }
        assert_eq!(r.baseline, c0);
    }

    #[test]
    fn gain_crosstalk_and_offset_follow_their_formula() {
        let c0 = vec![1e-13; 4];
        let nominal = vec![2e-13; 4];
        let readout = Readout {
            gain: 0.1,
            offset: 0.01,
            crosstalk: 0.1,
            ..ideal()
        };
        let ch = Channels::new(readout, ring(4), c0.clone(), nominal.clone()).unwrap();
        let view = vec![0.9e-13, 1e-13, 1e-13, 1e-13];
        let r = ch.read(std::slice::from_ref(&view), 0);
        // Channel 1 and 3 are channel 0's neighbours: they read κ of its change.
        for (j, n) in nominal.iter().enumerate() {
            let cross = if j == 1 || j == 3 {
                -0.1e-13 * 0.1
            } else {
                0.0
            };
            let change = if j == 0 { -0.1e-13 } else { 0.0 };
            let want = (ch.gain[j] * (change + cross) + ch.offset[j]).abs() / n;
            assert!((r.fields[0][j] as f64 - want).abs() < 1e-6, "{j}");
            assert!((ch.gain[j] - 1.0).abs() <= 0.1 && ch.offset[j].abs() <= 0.01e-13);
        }
        // The gains differ between channels (drawn, not all equal).
        assert!(ch.gain.windows(2).any(|w| w[0] != w[1]));
    }

    #[test]
    fn noise_has_its_spread_and_is_the_same_for_the_same_key() {
        let c0 = vec![1e-13; 50];
        let readout = Readout {
            noise: 1e-3,
            baseline_frames: 100,
            ..ideal()
        };
        let ch = Channels::new(readout, ring(50), c0.clone(), c0.clone()).unwrap();
        let views = vec![c0.clone(); 200];
        let r = ch.read(&views, 3);
        let d: Vec<f64> = r
            .readings
            .iter()
            .flatten()
            .zip(c0.iter().cycle())
            .map(|(r, c)| (r - c) / c)
            .collect();
        let sd = (d.iter().map(|x| x * x).sum::<f64>() / d.len() as f64).sqrt();
        assert!((sd - 1e-3).abs() < 0.05e-3, "{sd}");
        let b: Vec<f64> = r.baseline.iter().map(|b| (b - 1e-13) / 1e-13).collect();
        let sb = (b.iter().map(|x| x * x).sum::<f64>() / b.len() as f64).sqrt();
        assert!(sb < 3e-4, "the baseline averages its frames: {sb}");
        assert_eq!(ch.read(&views, 3), r);
        assert_ne!(ch.read(&views, 4), r);
        // A view's noise does not depend on the views after it.
        assert_eq!(ch.read(&views[..10], 3).readings[..], r.readings[..10]);
    }

    #[test]
    fn settings_out_of_range_are_named() {
        let e = Readout {
            crosstalk: 0.5,
            ..Readout::default()
        }
        .validate()
        .unwrap_err();
        assert_eq!(e.name, "crosstalk");
        let e = Readout {
            noise: f64::NAN,
            ..Readout::default()
        }
        .validate()
        .unwrap_err();
        assert_eq!(e.name, "noise");
    }
}
