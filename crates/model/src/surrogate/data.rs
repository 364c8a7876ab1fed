//! The surrogate's training pairs: from a physics dataset, each view's field C
//! (the electrostatic |C̃ − C₀| / C₀) beside the geometric prior's field g at the
//! same pose, which the dataset keeps for exactly this.

use std::path::{Path, PathBuf};

use proximity3d_sensor::FieldUnits;
use proximity3d_sim::dataset::DatasetManifest;
use proximity3d_sim::physics::STAND_IN;
use proximity3d_sim::scan_set::ScanSet;
use rayon::prelude::*;

/// One object's views: fields and the prior's fields at the same poses.
#[derive(Debug, Clone)]
pub struct SurrogateObject {
    /// The object's id.
    pub name: String,
    /// C per view [V][N] (proximity units).
    pub fields: Vec<Vec<f32>>,
    /// g per view [V][N] (proximity units).
    pub prior: Vec<Vec<f32>>,
}

/// Training data that can't be used.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {reason}")]
pub struct DataError {
    /// The file or folder.
    pub path: PathBuf,
    /// What is wrong.
    pub reason: String,
}

fn derr(path: &Path, reason: impl std::fmt::Display) -> DataError {
    DataError {
        path: path.into(),
        reason: reason.to_string(),
    }
}

impl SurrogateObject {
    /// The pairs of one scans file, checked: proximity units, the prior's fields
    /// present, `channels` per view, every value finite.
    pub fn from_scans(
        name: &str,
        scans: ScanSet,
        channels: usize,
        path: &Path,
    ) -> Result<Self, DataError> {
        scans
            .check_field_units(&FieldUnits::Proximity)
            .map_err(|e| derr(path, e))?;
        let prior = scans.prior_fields.ok_or_else(|| {
            derr(
                path,
                format!(
                    "no prior fields beside its {} fields: the surrogate learns from \
                     datasets built with --response physics or made by dataset import",
                    scans.response_model
                ),
            )
        })?;
        if prior.len() != scans.fields.len() {
            return Err(derr(
                path,
                format!(
                    "{} views but {} prior fields",
                    scans.fields.len(),
                    prior.len()
                ),
            ));
        }
        for (i, (f, g)) in scans.fields.iter().zip(&prior).enumerate() {
            if f.len() != channels || g.len() != channels {
                return Err(derr(
                    path,
                    format!(
                        "view {i}: {} field and {} prior values, the sensor has {channels} channels",
                        f.len(),
                        g.len()
                    ),
                ));
            }
            if let Some(j) = f.iter().chain(g).position(|x| !x.is_finite()) {
                return Err(derr(path, format!("view {i}, value {j}: not finite")));
            }
        }
        Ok(SurrogateObject {
            name: name.to_string(),
            fields: scans.fields,
            prior,
        })
    }

    /// Views.
    pub fn len(&self) -> usize {
        self.fields.len()
    }

    /// Whether it has no views.
    pub fn is_empty(&self) -> bool {
        self.fields.is_empty()
    }
}

/// The objects of one split of a physics dataset. With `skip_missing`, objects
/// not built yet are left out (training while the dataset builds) and counted
/// in the second value; otherwise a missing one is an error.
pub fn load_split(
    dir: &Path,
    split: &str,
    skip_missing: bool,
) -> Result<(Vec<SurrogateObject>, usize), DataError> {
    let m = DatasetManifest::read(dir).map_err(|e| derr(dir, e))?;
    let physics = m.response_model == "physics" || m.response_model == STAND_IN;
    if !physics && m.imported.is_none() {
        return Err(derr(
            dir,
            format!(
                "its fields come from the {} model; the surrogate learns from a physics \
                 or bench-stand-in dataset (dataset build --response physics), or from \
                 measured captures (dataset import)",
                m.response_model
            ),
        ));
    }
    read_split(dir, &m, split, skip_missing)
}

/// The (C, g) pairs of one split of any dataset whose scans keep g beside C:
/// physics, the bench-sensor stand-in, imported captures, or fields a surrogate
/// drew (`--response surrogate`). A per-channel calibration into g's units is
/// fitted on such pairs (`--calibrate-on`). A dataset of the prior's own
/// fields has nothing to fit and is refused.
pub fn load_pairs(dir: &Path, split: &str) -> Result<Vec<SurrogateObject>, DataError> {
    let m = DatasetManifest::read(dir).map_err(|e| derr(dir, e))?;
    if m.physics.is_none() && m.learned.is_none() && m.imported.is_none() {
        return Err(derr(
            dir,
            format!(
                "its fields are the {} model's own g, so there is no field to map into \
                 g's units; give a dataset of other fields (physics, bench-stand-in, \
                 surrogate or imported captures)",
                m.response_model
            ),
        ));
    }
    read_split(dir, &m, split, false).map(|(objects, _)| objects)
}

/// The pairs of `split`'s objects, in the manifest's order.
fn read_split(
    dir: &Path,
    m: &DatasetManifest,
    split: &str,
    skip_missing: bool,
) -> Result<(Vec<SurrogateObject>, usize), DataError> {
    let plans = m.split(split);
    let loaded: Vec<Option<SurrogateObject>> = plans
        .par_iter()
        .map(|o| {
            let sp = DatasetManifest::scans_path(dir, &o.id);
            if skip_missing && !sp.exists() {
                return Ok(None);
            }
            let scans = ScanSet::read(&sp).map_err(|e| derr(&sp, e))?;
            SurrogateObject::from_scans(&o.id, scans, m.channels, &sp).map(Some)
        })
        .collect::<Result<_, _>>()?;
    let missing = loaded.iter().filter(|o| o.is_none()).count();
    Ok((loaded.into_iter().flatten().collect(), missing))
}
