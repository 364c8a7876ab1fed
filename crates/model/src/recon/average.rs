//! A weight-space average of reconstructors trained from one start (a "model
//! soup", Wortsman et al. 2022; WiSE-FT when one member is the other's
//! fine-tune): θ = Σ w_i θ_i with Σ w_i = 1.
//!
//! Members must share the network's settings, the latent grid, the sensor, the
//! prior's latent space and the field units. They may have been trained on
//! different data, so their `feature_scale` (the network predicts
//! (f − mean) / std per latent channel) can differ: each member's output head
//! is first rewritten into the first member's scale, so every member predicts
//! the same raw features as before, and the average is of like with like. The
//! result keeps the first member's `model.toml`, scales included, and records
//! the members in `averaged_from`.
//!
//! Written here, on the safetensors files, because the average is a loop over
//! named f32 tensors; burn's module mappers visit one module at a time.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::model::{ferr, ReconError, ReconModelFile, Reconstructor};

/// The output head's tensors: column 0 is the occupancy logit, columns
/// 1..=latent the standardised features (`ReconNet::forward`).
const HEAD: [&str; 2] = ["psi_cell.weight", "psi_cell.bias"];

/// One member of an averaged model, as `model.toml` records it.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct AveragedMember {
    /// SHA-256 of the member's weights.
    pub weights_sha256: String,
    /// Its weight w_i (the weights sum to 1).
    pub weight: f64,
    /// The command that trained it.
    pub command: String,
}

/// What [`average`] wrote.
#[derive(Debug, Clone, Serialize)]
pub struct AverageReport {
    /// The averaged model's folder.
    pub out: PathBuf,
    /// Its members, in order.
    pub members: Vec<AveragedMember>,
    /// SHA-256 of the averaged weights.
    pub weights_sha256: String,
    /// The largest difference between a member's input standardisation and
    /// the first member's, in units of the first's σ (0 when the members read
    /// unstandardised fields). The average reads fields standardised as the
    /// first member does; a per-channel mean cannot be folded into the shared
    /// response embedding, so a large value here means the members disagree
    /// on their inputs.
    pub input_scale_shift: f64,
}

fn mismatch(dir: &Path, what: &str) -> ReconError {
    ReconError::Mismatch(format!(
        "{}: {what} differs from the first model's; only models trained from one start can be averaged",
        dir.display()
    ))
}

struct Weights {
    names: Vec<String>,
    shapes: Vec<Vec<usize>>,
    data: Vec<Vec<f64>>,
    metadata: BTreeMap<String, String>,
}

fn read_weights(path: &Path) -> Result<Weights, ReconError> {
    let bytes = std::fs::read(path).map_err(|e| ferr(path, e))?;
    let st = safetensors::SafeTensors::deserialize(&bytes).map_err(|e| ferr(path, e))?;
    let (_, header) = safetensors::SafeTensors::read_metadata(&bytes).map_err(|e| ferr(path, e))?;
    let metadata = header
        .metadata()
        .clone()
        .unwrap_or_default()
        .into_iter()
        .collect();
    let mut names: Vec<String> = st.names().into_iter().map(str::to_string).collect();
    names.sort();
    let (mut shapes, mut data) = (Vec::new(), Vec::new());
    for n in &names {
        let t = st.tensor(n).map_err(|e| ferr(path, e))?;
        if t.dtype() != safetensors::Dtype::F32 {
            return Err(ferr(
                path,
                format!("tensor '{n}' is {:?}, not F32", t.dtype()),
            ));
        }
        shapes.push(t.shape().to_vec());
        data.push(
            t.data()
                .chunks_exact(4)
                .map(|c| f64::from(f32::from_le_bytes([c[0], c[1], c[2], c[3]])))
                .collect(),
        );
    }
    Ok(Weights {
        names,
        shapes,
        data,
        metadata,
    })
}

/// Rewrites the output head of `w` (trained with feature scale `from`) so that
/// it predicts the same raw features in scale `to`:
/// x_to = (x_from · σ_from + μ_from − μ_to) / σ_to.
fn rescale_head(
    w: &mut Weights,
    from: &super::FeatureScale,
    to: &super::FeatureScale,
    path: &Path,
) -> Result<(), ReconError> {
    let latent = to.mean.len();
    let find = |n: &str| {
        w.names
            .iter()
            .position(|m| m == n)
            .ok_or_else(|| ferr(path, format!("tensor '{n}' is missing")))
    };
    let (wi, bi) = (find(HEAD[0])?, find(HEAD[1])?);
    let cols = latent + 1;
    if w.shapes[bi] != [cols] || w.shapes[wi].get(1) != Some(&cols) {
        return Err(ferr(
            path,
            format!("the output head is not {cols} wide (occupancy and {latent} features)"),
        ));
    }
    let ratio: Vec<f64> = (0..latent)
        .map(|c| f64::from(from.std[c]) / f64::from(to.std[c]))
        .collect();
    // burn stores a linear layer's weight as [inputs × outputs].
    for row in w.data[wi].chunks_exact_mut(cols) {
        for c in 0..latent {
            row[c + 1] *= ratio[c];
        }
    }
    let b = &mut w.data[bi];
    for c in 0..latent {
        b[c + 1] = (b[c + 1] * f64::from(from.std[c]) + f64::from(from.mean[c])
            - f64::from(to.mean[c]))
            / f64::from(to.std[c]);
    }
    Ok(())
}

/// Averages the reconstructors in `members` (folders, with their weights w_i;
/// the weights are normalised to sum to 1) into a model folder `out`.
pub fn average(members: &[(PathBuf, f64)], out: &Path) -> Result<AverageReport, ReconError> {
    if members.len() < 2 {
        return Err(ReconError::Mismatch(
            "averaging needs at least two models".into(),
        ));
    }
    if let Some((d, w)) = members.iter().find(|(_, w)| !(w.is_finite() && *w >= 0.0)) {
        return Err(ReconError::Mismatch(format!(
            "{}: the weight {w} is not a finite number ≥ 0",
            d.display()
        )));
    }
    let total: f64 = members.iter().map(|(_, w)| w).sum();
    if total <= 0.0 {
        return Err(ReconError::Mismatch("the weights sum to 0".into()));
    }
    let models = members
        .iter()
        .map(|(d, _)| Reconstructor::load(d))
        .collect::<Result<Vec<_>, _>>()?;
    let first = &models[0].file;
    let mut shift = 0.0f64;
    for ((dir, _), m) in members.iter().zip(&models).skip(1) {
        let f = &m.file;
        if f.net != first.net {
            return Err(mismatch(dir, "the network's settings ([net])"));
        }
        if f.grid != first.grid {
            return Err(mismatch(dir, "the latent grid"));
        }
        if f.sensor != first.sensor {
            return Err(mismatch(dir, "the sensor"));
        }
        let space = |f: &ReconModelFile| {
            f.prior_latent_space
                .clone()
                .unwrap_or_else(|| f.prior_sha256.clone())
        };
        if space(f) != space(first) {
            return Err(mismatch(dir, "the prior's latent space"));
        }
        if f.field_units != first.field_units {
            return Err(mismatch(dir, "the field units"));
        }
        if let (Some(a), Some(b)) = (&first.input_scale, &f.input_scale) {
            let s = f64::from(a.std);
            let means = a
                .mean
                .iter()
                .zip(&b.mean)
                .map(|(x, y)| (f64::from(*x) - f64::from(*y)).abs() / s);
            shift = means
                .chain([(f64::from(a.std) - f64::from(b.std)).abs() / s])
                .fold(shift, f64::max);
        }
    }
    let mut sum: Option<Weights> = None;
    for ((dir, w), m) in members.iter().zip(&models) {
        let path = dir.join("weights.safetensors");
        let mut t = read_weights(&path)?;
        rescale_head(&mut t, &m.file.feature_scale, &first.feature_scale, &path)?;
        let w = w / total;
        match &mut sum {
            None => {
                t.data.iter_mut().flatten().for_each(|x| *x *= w);
                sum = Some(t);
            }
            Some(s) => {
                if s.names != t.names || s.shapes != t.shapes {
                    return Err(mismatch(dir, "the set of weight tensors"));
                }
                for (a, b) in s.data.iter_mut().flatten().zip(t.data.iter().flatten()) {
                    *a += w * b;
                }
            }
        }
    }
    let sum = sum.expect("at least two members");
    let bytes: Vec<Vec<u8>> = sum
        .data
        .iter()
        .map(|d| d.iter().flat_map(|x| (*x as f32).to_le_bytes()).collect())
        .collect();
    let tensors: Vec<(&str, Vec<usize>, &[u8])> = sum
        .names
        .iter()
        .zip(&sum.shapes)
        .zip(&bytes)
        .map(|((n, s), b)| (n.as_str(), s.clone(), b.as_slice()))
        .collect();
    let encoded = proximity3d_sim::scan_set::encode_safetensors(&tensors, &sum.metadata)
        .map_err(|e| ferr(out, e))?;
    std::fs::create_dir_all(out).map_err(|e| ferr(out, e))?;
    let wpath = out.join("weights.safetensors");
    proximity3d_geometry::io::atomic_write(&wpath, &encoded).map_err(|e| ferr(&wpath, e))?;
    let averaged: Vec<AveragedMember> = members
        .iter()
        .zip(&models)
        .map(|((_, w), m)| AveragedMember {
            weights_sha256: m.file.weights_sha256.clone(),
            weight: w / total,
            command: m.file.training.command.clone(),
        })
        .collect();
    let mut file = first.clone();
    file.weights_sha256 = super::model::sha256_file(&wpath)?;
    file.averaged_from = Some(averaged.clone());
    models[0]
        .sensor
        .write(&out.join("sensor.json"))
        .map_err(|e| ferr(out, e))?;
    let text = toml::to_string(&file).map_err(|e| ferr(out, e))?;
    let mt = out.join("model.toml");
    proximity3d_geometry::io::atomic_write(&mt, text.as_bytes()).map_err(|e| ferr(&mt, e))?;
    // The folder must load as a model of its own.
    Reconstructor::load(out)?;
    Ok(AverageReport {
        out: out.into(),
        members: averaged,
        weights_sha256: file.weights_sha256,
        input_scale_shift: shift,
    })
}
