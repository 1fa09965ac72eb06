//! The policy's parameters, from a safetensors file with the TorchScript module's names.

use std::path::{Path, PathBuf};

use safetensors::{Dtype, SafeTensors};

use crate::{ACTOR_HIDDEN_DIM, HIDDEN_DIM, JOINTS, OBSERVATION_DIM};

/// Why a weights file was refused: the file, and the tensor and what was wrong with it.
#[derive(Debug, thiserror::Error)]
pub enum WeightsError {
    /// The file could not be read.
    #[error("{}: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// Not a whole safetensors file (truncated, corrupted header).
    #[error("{}: not a valid safetensors file: {reason}", path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// What the parser said.
        reason: String,
    },
    /// A tensor the policy needs is absent.
    #[error("{}: tensor `{name}` is missing", path.display())]
    Missing {
        /// The file.
        path: PathBuf,
        /// The tensor.
        name: &'static str,
    },
    /// A tensor has the wrong element type or shape.
    #[error("{}: tensor `{name}` is {found}, expected F32 {expected:?}", path.display())]
    Shape {
        /// The file.
        path: PathBuf,
        /// The tensor.
        name: &'static str,
        /// Its element type and shape as found.
        found: String,
        /// The shape the policy needs.
        expected: Vec<usize>,
    },
    /// A parameter is NaN or infinite.
    #[error("{}: tensor `{name}` holds a non-finite value at index {index}", path.display())]
    NonFinite {
        /// The file.
        path: PathBuf,
        /// The tensor.
        name: &'static str,
        /// The flat index of the first bad value.
        index: usize,
    },
}

/// The LSTM and actor parameters, row-major as PyTorch stores them.
#[derive(Clone, Debug)]
pub struct PolicyWeights {
    /// `memory.weight_ih_l0`, [4·64, 47], gate blocks i, f, g, o.
    pub(crate) w_ih: Vec<f32>,
    /// `memory.weight_hh_l0`, [4·64, 64].
    pub(crate) w_hh: Vec<f32>,
    /// `memory.bias_ih_l0`, [4·64].
    pub(crate) b_ih: Vec<f32>,
    /// `memory.bias_hh_l0`, [4·64] (PyTorch adds both biases).
    pub(crate) b_hh: Vec<f32>,
    /// `actor.0.weight`, [32, 64].
    pub(crate) w1: Vec<f32>,
    /// `actor.0.bias`, [32].
    pub(crate) b1: Vec<f32>,
    /// `actor.2.weight`, [12, 32].
    pub(crate) w2: Vec<f32>,
    /// `actor.2.bias`, [12].
    pub(crate) b2: Vec<f32>,
}

/// Where the repository keeps Unitree's weights, relative to its root.
pub const SHIPPED_WEIGHTS: &str = "robots/g1/locomotion/motion.safetensors";
static SHIPPED_BYTES: &[u8] = include_bytes!("../../../robots/g1/locomotion/motion.safetensors");

impl PolicyWeights {
    /// Reads and checks a weights file.
    pub fn load(path: &Path) -> Result<Self, WeightsError> {
        let bytes =
            std::fs::read(path).map_err(|source| WeightsError::Read { path: path.to_path_buf(), source })?;
        Self::from_bytes(&bytes, path)
    }

    /// The weights shipped in the repository (`robots/g1/locomotion/motion.safetensors`, built
    /// into the binary, so it runs from anywhere).
    pub fn shipped() -> Result<Self, WeightsError> {
        Self::from_bytes(SHIPPED_BYTES, Path::new(SHIPPED_WEIGHTS))
    }

    /// Parses the bytes of a safetensors file; `origin` names it in errors.
    pub fn from_bytes(bytes: &[u8], origin: &Path) -> Result<Self, WeightsError> {
        let file = SafeTensors::deserialize(bytes)
            .map_err(|e| WeightsError::Format { path: origin.to_path_buf(), reason: e.to_string() })?;
        let gates = 4 * HIDDEN_DIM;
        let get = |name: &'static str, shape: &[usize]| read_f32(&file, origin, name, shape);
        Ok(Self {
            w_ih: get("memory.weight_ih_l0", &[gates, OBSERVATION_DIM])?,
            w_hh: get("memory.weight_hh_l0", &[gates, HIDDEN_DIM])?,
            b_ih: get("memory.bias_ih_l0", &[gates])?,
            b_hh: get("memory.bias_hh_l0", &[gates])?,
            w1: get("actor.0.weight", &[ACTOR_HIDDEN_DIM, HIDDEN_DIM])?,
            b1: get("actor.0.bias", &[ACTOR_HIDDEN_DIM])?,
            w2: get("actor.2.weight", &[JOINTS, ACTOR_HIDDEN_DIM])?,
            b2: get("actor.2.bias", &[JOINTS])?,
        })
    }
}

fn read_f32(
    file: &SafeTensors<'_>,
    origin: &Path,
    name: &'static str,
    shape: &[usize],
) -> Result<Vec<f32>, WeightsError> {
    let view = file.tensor(name).map_err(|_| WeightsError::Missing { path: origin.to_path_buf(), name })?;
    if view.dtype() != Dtype::F32 || view.shape() != shape {
        return Err(WeightsError::Shape {
            path: origin.to_path_buf(),
            name,
            found: format!("{:?} {:?}", view.dtype(), view.shape()),
            expected: shape.to_vec(),
        });
    }
    let values: Vec<f32> =
        view.data().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
    if let Some(index) = values.iter().position(|v| !v.is_finite()) {
        return Err(WeightsError::NonFinite { path: origin.to_path_buf(), name, index });
    }
    Ok(values)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, reason = "tests may panic")]

    use super::*;

    #[test]
    fn the_shipped_weights_load_and_a_truncated_copy_is_refused() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").join(SHIPPED_WEIGHTS);
        let bytes = std::fs::read(&path).unwrap();
        let w = PolicyWeights::from_bytes(&bytes, &path).unwrap();
        assert_eq!(w.w_ih.len(), 256 * 47);
        assert_eq!(w.b2.len(), 12);

        let cut = PolicyWeights::from_bytes(&bytes[..bytes.len() - 100], Path::new("cut.safetensors"));
        let msg = cut.unwrap_err().to_string();
        assert!(msg.starts_with("cut.safetensors: not a valid safetensors file"), "{msg}");

        let garbage = PolicyWeights::from_bytes(b"not a file at all", Path::new("g.safetensors"));
        assert!(matches!(garbage, Err(WeightsError::Format { .. })));
    }

    #[test]
    fn a_tensor_of_the_wrong_shape_or_missing_is_named() {
        use safetensors::tensor::TensorView;
        let data = vec![0u8; 4 * 3];
        let view = TensorView::new(Dtype::F32, vec![3], &data).unwrap();
        let bytes = safetensors::serialize([("memory.weight_ih_l0", view)], None).unwrap();
        let err = PolicyWeights::from_bytes(&bytes, Path::new("w.safetensors")).unwrap_err().to_string();
        assert_eq!(err, "w.safetensors: tensor `memory.weight_ih_l0` is F32 [3], expected F32 [256, 47]");

        let view = TensorView::new(Dtype::F32, vec![3], &data).unwrap();
        let bytes = safetensors::serialize([("other", view)], None).unwrap();
        let err = PolicyWeights::from_bytes(&bytes, Path::new("w.safetensors")).unwrap_err().to_string();
        assert_eq!(err, "w.safetensors: tensor `memory.weight_ih_l0` is missing");
    }
}
