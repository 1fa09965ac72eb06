//! Shipped model directories and the frozen parts they are made of.
//!
//! Layout of a model directory (`models/<name>/`):
//!
//! ```text
//! model.json                      format "egonav-model", version 1, name, parts, sampler defaults
//! diffusion/diffusion-NNNNNNNN.{json,safetensors}   UNet + condition adapters (inference weights)
//! vae/vae-NNNNNNNN.{json,safetensors}               VM encoder, when the model uses the VM
//! video/video-NNNNNNNN.{json,safetensors}           conv video backbone, when it uses that one
//! video/dinov3.safetensors                          DINOv3 weights, only when packed with a copy
//! ```
//!
//! `parts` of `model.json`: `diffusion` and `vae` name checkpoint folders inside the directory;
//! `video` says which backbone the video branch runs ([`VideoPart`]):
//!
//! ```text
//! "video": { "kind": "conv", "path": "video" }      the conv backbone's checkpoint folder
//! "video": "video"                                  the same, as written before DINOv3 parts
//! "video": { "kind": "dinov3",
//!            "weights": "../../weights/dinov3-vits16.safetensors",
//!            "bytes": …, "fnv1a": "…16 hex digits…",
//!            "config": { "patch_size": 16, "hidden_size": 384, … } }
//! ```
//!
//! DINOv3 weights (86 MB for ViT-S/16, official safetensors with Hugging Face or original names)
//! are referenced, not copied, unless the packer asks for a copy: `weights` is a path relative to
//! the model directory unless absolute; `bytes` and `fnv1a` (checked when present) make sure the
//! file is the one the model was packed with; `config` is the ViT (ViT-S/16 when absent), so a
//! tiny test ViT loads the same way. The manifest format stays version 1: every manifest written
//! before the `kind` form existed loads as it did (a binary from before then refuses the `kind`
//! form, naming `parts.video`).
//!
//! Each checkpoint part is a checkpoint folder as the trainers write them (see
//! [`crate::checkpoint`]): the manifest carries the part's configuration (`config.model`,
//! `config.vae`, `config.backbone`), the tensor file its weights. [`ModelBundle::assemble`] copies
//! the inference weights (EMA when kept) of the latest checkpoint of each training folder into a
//! new model directory, without the optimiser state, and records (or copies) the DINOv3 weights;
//! [`ModelBundle::load`] refuses a directory whose `model.json` is damaged, whose parts are
//! missing or damaged, whose DINOv3 weights are missing, altered or of another shape, or whose
//! parts do not fit together (a backbone's token width against the video adapter's `in_dim`),
//! naming the file and field.
//!
//! [`ModelBundle::predict`] is the whole learned predictor on plain buffers (past trajectory, VM,
//! latest RGB frame in; futures out), so callers never handle tensors.
//!
//! This module's files: `manifest` (`model.json` and its compatibility rules), `load` (reading
//! parts, checksums), `fit` (encoders against adapters), `pack` (writing model directories),
//! `infer` (encode and sample). [`ModelBundle`] and [`BundleError`] live in this file, and every
//! public item is re-exported here (`bundle::X`).

use std::path::{Path, PathBuf};

use crate::checkpoint::CheckpointError;
use crate::model::TrajectoryModel;
use crate::vae::VmVae;
use crate::video::{Backbone, BackboneKind};

mod fit;
#[cfg(test)]
mod fixtures;
mod infer;
mod load;
mod manifest;
mod pack;

pub use self::fit::check_encoders;
pub use self::infer::{ConditionInputs, SampleOptions};
pub use self::load::{PartInfo, load_diffusion, load_dinov3, load_vae, load_video_backbone, part_config};
pub use self::manifest::{
    BUNDLE_FORMAT, BUNDLE_MANIFEST, BUNDLE_VERSION, BundleManifest, BundleParts, DINOV3_COPY, DinoPart,
    SamplerDefaults, VideoPart,
};
pub use self::pack::VideoSource;

/// Errors loading or writing a model directory; each names the file and, where it applies, the
/// field.
#[derive(Debug, thiserror::Error)]
pub enum BundleError {
    /// A checkpoint of a part could not be read or is damaged.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// Reading or writing a file failed.
    #[error("model file {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A field of a file is missing or has a bad value.
    #[error("model file {path}: field {field}: {reason}")]
    Field {
        /// The file.
        path: PathBuf,
        /// The field (JSON path or tensor name).
        field: String,
        /// What is wrong.
        reason: String,
    },
}

/// A loaded model directory: the diffusion model with its frozen encoders.
#[derive(Debug)]
pub struct ModelBundle {
    /// The directory.
    pub dir: PathBuf,
    /// `model.json`.
    pub manifest: BundleManifest,
    /// The diffusion model.
    pub model: TrajectoryModel,
    /// The VM encoder, if the model uses the VM.
    pub vae: Option<VmVae>,
    /// The video backbone (conv or DINOv3), if the model uses video.
    pub video: Option<Backbone>,
    /// Where each part came from, by part name (`diffusion`, `vae`, `video`).
    pub parts: Vec<(String, PartInfo)>,
}

fn manifest_field(path: &Path, field: &str, reason: impl Into<String>) -> BundleError {
    BundleError::Field { path: path.to_path_buf(), field: field.into(), reason: reason.into() }
}

impl ModelBundle {
    /// Whether the model has (and the bundle carries) a video branch.
    pub fn has_video(&self) -> bool {
        self.video.is_some()
    }

    /// Which backbone the video branch runs, if there is one.
    pub fn video_backbone(&self) -> Option<BackboneKind> {
        self.video.as_ref().map(Backbone::kind)
    }

    /// Whether the model is conditioned on the VM.
    pub fn has_vm(&self) -> bool {
        self.vae.is_some()
    }
}
