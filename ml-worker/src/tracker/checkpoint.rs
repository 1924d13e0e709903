//! Strict loading of official EfficientTAM and SAM 2.1 weights, converted key for key from the official
//! `.pt` (`torch.load(path)["model"]`) to safetensors by `python/tools/convert-tracker-checkpoint`.

use std::path::Path;

use tch::{TchError, Tensor, nn};

use crate::state_dict::{StateDictError, load_strict};

/// Weights that do not fit the network.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// Keys the network has and the file lacks, or the file has and the network lacks.
    #[error(
        "checkpoint does not match the tracker network: missing keys {missing:?}, unexpected keys {unexpected:?}"
    )]
    Keys {
        /// In the network, not in the file (sorted).
        missing: Vec<String>,
        /// In the file, not in the network (sorted).
        unexpected: Vec<String>,
    },
    /// A key whose tensor has another shape.
    #[error("{key}: the checkpoint has shape {found:?}, the network expects {expected:?}")]
    Shape {
        /// The key.
        key: String,
        /// The network's shape.
        expected: Vec<i64>,
        /// The file's shape.
        found: Vec<i64>,
    },
    /// The file could not be read, or libtorch failed.
    #[error("reading {path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// libtorch's error.
        source: TchError,
    },
    /// libtorch failed while copying.
    #[error("libtorch: {0}")]
    Torch(#[from] TchError),
}

impl From<StateDictError> for CheckpointError {
    fn from(e: StateDictError) -> Self {
        match e {
            StateDictError::Keys {
                missing,
                unexpected,
            } => Self::Keys {
                missing,
                unexpected,
            },
            StateDictError::Shape {
                key,
                expected,
                found,
            } => Self::Shape {
                key,
                expected,
                found,
            },
            StateDictError::Torch(e) => Self::Torch(e),
        }
    }
}

/// Copies `tensors` into the variables of `vs`, strictly (as `load_state_dict(strict=True)`,
/// through the shared [`load_strict`]): every variable present with its shape, no other key;
/// nothing is copied unless all match; tensors are cast to the variables' kinds.
pub fn load_tensors(
    vs: &nn::VarStore,
    tensors: Vec<(String, Tensor)>,
) -> Result<(), CheckpointError> {
    Ok(load_strict(vs, tensors)?)
}

/// Reads a safetensors file and loads it strictly into `vs`.
pub fn load_safetensors(vs: &nn::VarStore, path: &Path) -> Result<(), CheckpointError> {
    let tensors = Tensor::read_safetensors(path).map_err(|source| CheckpointError::Read {
        path: path.display().to_string(),
        source,
    })?;
    load_tensors(vs, tensors)
}
