//! Saving and loading a network's weights (safetensors, through burn-store).

use std::path::Path;

use burn::module::Module;
use burn::store::{ModuleSnapshot, SafetensorsStore};

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("{path}: {reason}")]
    Weights { path: String, reason: String },
}

/// Writes the weights atomically (a temporary file, then a rename over `path`).
pub fn save<M: Module>(model: &M, path: &Path) -> Result<(), StoreError> {
    let err = |e: String| StoreError::Weights {
        path: path.display().to_string(),
        reason: e,
    };
    proximity3d_geometry::io::remove_stale_temporaries(path);
    let tmp = proximity3d_geometry::io::temporary_path(path, std::process::id(), 0);
    let _ = std::fs::remove_file(&tmp);
    let mut store = SafetensorsStore::from_file(&tmp);
    model
        .save_into(&mut store)
        .map_err(|e| err(e.to_string()))?;
    std::fs::rename(&tmp, path).map_err(|e| err(e.to_string()))
}

/// Loads weights into `model`; every tensor must be present.
pub fn load_into<M: Module>(mut model: M, path: &Path) -> Result<M, StoreError> {
    let err = |reason: String| StoreError::Weights {
        path: path.display().to_string(),
        reason,
    };
    if !path.exists() {
        return Err(err("no such file".into()));
    }
    let mut store = SafetensorsStore::from_file(path);
    let r = model
        .load_from(&mut store)
        .map_err(|e| err(e.to_string()))?;
    if !r.missing.is_empty() {
        return Err(err(format!("missing tensors: {:?}", r.missing)));
    }
    Ok(model)
}
