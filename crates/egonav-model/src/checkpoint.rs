//! Checkpoints: a safetensors file of named tensors plus a JSON manifest (configuration, step,
//! the tensor file's size and FNV-1a checksum), both written atomically (temporary file, fsync,
//! rename, fsync of the folder). A truncated or altered file is refused with an error naming it.
//!
//! Layout of a checkpoint `NAME` in a folder: `NAME.safetensors` and `NAME.json`.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use candle_core::{Device, Tensor};
use serde::{Deserialize, Serialize};

/// Checkpoint errors; every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// Reading or writing failed.
    #[error("checkpoint file {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The file is not what its manifest says (truncated, altered or not a checkpoint).
    #[error("checkpoint file {path} is corrupted: {reason}")]
    Corrupted {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A tensor operation failed while collecting or restoring tensors.
    #[error("checkpoint {path}: {source}")]
    Tensor {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: candle_core::Error,
    },
}

/// The JSON half of a checkpoint.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Manifest {
    /// Format version (1).
    pub version: u32,
    /// What was trained (`diffusion`, `vae`, `video`).
    pub kind: String,
    /// Optimiser steps done.
    pub step: u64,
    /// Size of the safetensors file in bytes.
    pub tensor_bytes: u64,
    /// FNV-1a 64 of the safetensors file.
    pub tensor_fnv1a: String,
    /// Model and training configuration, as the trainer wrote it.
    pub config: serde_json::Value,
}

impl From<egonav_fsio::WriteError> for CheckpointError {
    fn from(e: egonav_fsio::WriteError) -> Self {
        Self::Io { path: e.path, source: e.source }
    }
}

/// Paths of checkpoint `name` in `dir`: (tensors, manifest).
pub fn paths(dir: &Path, name: &str) -> (PathBuf, PathBuf) {
    (dir.join(format!("{name}.safetensors")), dir.join(format!("{name}.json")))
}

/// Saves `tensors` and a manifest as checkpoint `name` in `dir` (tensors first, so a manifest
/// never points at a missing file).
pub fn save(
    dir: &Path,
    name: &str,
    kind: &str,
    step: u64,
    config: serde_json::Value,
    tensors: &HashMap<String, Tensor>,
) -> Result<Manifest, CheckpointError> {
    let (tpath, mpath) = paths(dir, name);
    std::fs::create_dir_all(dir).map_err(|source| CheckpointError::Io { path: dir.to_path_buf(), source })?;
    let mut sorted: Vec<(&String, &Tensor)> = tensors.iter().collect();
    sorted.sort_by(|a, b| a.0.cmp(b.0));
    let bytes = safetensors::serialize(sorted, None).map_err(|e| CheckpointError::Corrupted {
        path: tpath.clone(),
        reason: format!("serialising: {e}"),
    })?;
    egonav_fsio::write_atomic(&tpath, &bytes)?;
    let manifest = Manifest {
        version: 1,
        kind: kind.into(),
        step,
        tensor_bytes: bytes.len() as u64,
        tensor_fnv1a: format!("{:016x}", egonav_core::hash::fnv1a(&bytes)),
        config,
    };
    let json = serde_json::to_vec_pretty(&manifest)
        .map_err(|e| CheckpointError::Corrupted { path: mpath.clone(), reason: e.to_string() })?;
    egonav_fsio::write_atomic(&mpath, &json)?;
    Ok(manifest)
}

/// Loads checkpoint `name` from `dir`, checking size and checksum against the manifest.
pub fn load(
    dir: &Path,
    name: &str,
    device: &Device,
) -> Result<(Manifest, HashMap<String, Tensor>), CheckpointError> {
    let (tpath, mpath) = paths(dir, name);
    let mtext =
        std::fs::read(&mpath).map_err(|source| CheckpointError::Io { path: mpath.clone(), source })?;
    let manifest = parse_manifest(&mtext, &mpath)?;
    let bytes =
        std::fs::read(&tpath).map_err(|source| CheckpointError::Io { path: tpath.clone(), source })?;
    let tensors = parse_tensors(&manifest, &bytes, &tpath, device)?;
    Ok((manifest, tensors))
}

/// Parses a checkpoint manifest (`NAME.json`); `path` names it in errors.
pub fn parse_manifest(bytes: &[u8], path: &Path) -> Result<Manifest, CheckpointError> {
    serde_json::from_slice(bytes).map_err(|e| CheckpointError::Corrupted {
        path: path.to_path_buf(),
        reason: format!("bad manifest: {e}"),
    })
}

/// Checks a tensor file's bytes (`NAME.safetensors`, read from `path`) against its manifest's size
/// and checksum and reads its tensors onto `device`.
pub fn parse_tensors(
    manifest: &Manifest,
    bytes: &[u8],
    path: &Path,
    device: &Device,
) -> Result<HashMap<String, Tensor>, CheckpointError> {
    if bytes.len() as u64 != manifest.tensor_bytes {
        return Err(CheckpointError::Corrupted {
            path: path.to_path_buf(),
            reason: format!("{} bytes, manifest says {}", bytes.len(), manifest.tensor_bytes),
        });
    }
    let sum = format!("{:016x}", egonav_core::hash::fnv1a(bytes));
    if sum != manifest.tensor_fnv1a {
        return Err(CheckpointError::Corrupted {
            path: path.to_path_buf(),
            reason: format!("checksum {sum}, manifest says {}", manifest.tensor_fnv1a),
        });
    }
    candle_core::safetensors::load_buffer(bytes, device)
        .map_err(|e| CheckpointError::Corrupted { path: path.to_path_buf(), reason: e.to_string() })
}

/// The checkpoint names `prefix-NNNNNNNN` in `dir`, highest step last.
pub fn list(dir: &Path, prefix: &str) -> Vec<(u64, String)> {
    let mut out = Vec::new();
    if let Ok(entries) = std::fs::read_dir(dir) {
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().to_string();
            if let Some(stem) = name.strip_suffix(".json")
                && let Some(num) = stem.strip_prefix(&format!("{prefix}-"))
                && let Ok(step) = num.parse::<u64>()
            {
                out.push((step, stem.to_string()));
            }
        }
    }
    out.sort();
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_corruption_is_refused_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let dev = Device::Cpu;
        let mut t = HashMap::new();
        t.insert("a.weight".to_string(), Tensor::new(&[1f32, 2.0, 3.0], &dev).unwrap());
        t.insert("b".to_string(), Tensor::new(&[[4f32], [5.0]], &dev).unwrap());
        let m = save(dir.path(), "ckpt-00000010", "test", 10, serde_json::json!({"x": 1}), &t).unwrap();
        assert_eq!(m.step, 10);
        let (m2, t2) = load(dir.path(), "ckpt-00000010", &dev).unwrap();
        assert_eq!(m2.config["x"], 1);
        assert_eq!(t2["a.weight"].to_vec1::<f32>().unwrap(), vec![1.0, 2.0, 3.0]);
        assert_eq!(list(dir.path(), "ckpt"), vec![(10, "ckpt-00000010".to_string())]);
        assert!(!dir.path().join("ckpt-00000010.safetensors.tmp").exists());

        let (tpath, _) = paths(dir.path(), "ckpt-00000010");
        let bytes = std::fs::read(&tpath).unwrap();
        // Truncated.
        std::fs::write(&tpath, &bytes[..bytes.len() - 3]).unwrap();
        let err = load(dir.path(), "ckpt-00000010", &dev).unwrap_err().to_string();
        assert!(err.contains("ckpt-00000010.safetensors") && err.contains("corrupted"), "{err}");
        // Same length, one byte flipped.
        let mut flipped = bytes.clone();
        let last = flipped.len() - 1;
        flipped[last] ^= 0x55;
        std::fs::write(&tpath, &flipped).unwrap();
        let err = load(dir.path(), "ckpt-00000010", &dev).unwrap_err().to_string();
        assert!(err.contains("checksum") && err.contains("ckpt-00000010.safetensors"), "{err}");
        // Missing manifest.
        std::fs::remove_file(dir.path().join("ckpt-00000010.json")).unwrap();
        let err = load(dir.path(), "ckpt-00000010", &dev).unwrap_err().to_string();
        assert!(err.contains("ckpt-00000010.json"), "{err}");
    }
}
