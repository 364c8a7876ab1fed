//! Saving and loading a network's weights (safetensors, through burn-store).

use std::path::Path;

use burn::module::Module;
use burn::store::{ModuleSnapshot, SafetensorsStore};

/// A weights file that could not be written or loaded.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    /// The file could not be written, or does not hold the model's tensors.
    #[error("{path}: {reason}")]
    Weights {
        /// The weights file.
        path: String,
        /// What is wrong.
        reason: String,
    },
}

/// The SHA-256 of a file's bytes, as lower-case hex: the `weights_sha256` that
/// every model.toml records for its weights.
pub fn sha256_file(path: &Path) -> std::io::Result<String> {
    use sha2::Digest;
    Ok(format!("{:x}", sha2::Sha256::digest(std::fs::read(path)?)))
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
    let bytes = std::fs::read(&tmp).map_err(|e| err(e.to_string()));
    let _ = std::fs::remove_file(&tmp);
    let canonical = canonical_header(&bytes?).map_err(err)?;
    proximity3d_geometry::io::atomic_write(path, &canonical).map_err(|e| err(e.to_string()))
}

/// The same safetensors file with its JSON header's keys sorted. burn-store
/// writes the header's metadata from a `HashMap`, so the same weights came out
/// as different bytes (and a different `weights_sha256`) from run to run.
fn canonical_header(bytes: &[u8]) -> Result<Vec<u8>, String> {
    let bad = || "not a safetensors file".to_string();
    let n = bytes
        .get(..8)
        .and_then(|b| b.try_into().ok())
        .map(u64::from_le_bytes)
        .ok_or_else(bad)? as usize;
    let header = bytes.get(8..8usize.saturating_add(n)).ok_or_else(bad)?;
    // serde_json's Map keeps its keys sorted (no preserve_order feature).
    let value: serde_json::Value = serde_json::from_slice(header).map_err(|e| e.to_string())?;
    let mut h = serde_json::to_vec(&value).map_err(|e| e.to_string())?;
    while h.len() % 8 != 0 {
        h.push(b' ');
    }
    let mut out = Vec::with_capacity(8 + h.len() + bytes.len() - 8 - n);
    out.extend_from_slice(&(h.len() as u64).to_le_bytes());
    out.extend_from_slice(&h);
    out.extend_from_slice(&bytes[8 + n..]);
    Ok(out)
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
