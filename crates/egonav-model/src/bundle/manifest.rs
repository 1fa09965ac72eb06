//! `model.json`: its format, the parts it names, the sampler defaults, and the rules that keep
//! manifests written by earlier versions loading.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::{BundleError, ModelBundle, manifest_field};
use crate::checkpoint::CheckpointError;
use crate::sampler::HybridConfig;
use crate::video::BackboneKind;
use crate::vit::DinoConfig;

/// `model.json`'s `format` value.
pub const BUNDLE_FORMAT: &str = "egonav-model";
/// `model.json`'s `version` value.
pub const BUNDLE_VERSION: u32 = 1;
/// The manifest's file name in a model directory.
pub const BUNDLE_MANIFEST: &str = "model.json";
/// Where [`ModelBundle::assemble`] puts copied DINOv3 weights, relative to the model directory.
pub const DINOV3_COPY: &str = "video/dinov3.safetensors";

/// Which parts a model directory holds: folder names relative to it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BundleParts {
    /// The diffusion model (UNet + adapters), always present.
    pub diffusion: String,
    /// The VM VAE, when the diffusion model has a VM adapter.
    #[serde(default)]
    pub vae: Option<String>,
    /// The video backbone, when the diffusion model has a video adapter.
    #[serde(default)]
    pub video: Option<VideoPart>,
}

/// `parts.video` of `model.json`: which backbone, and where its weights are. Written as an object
/// with `kind`; a plain string (what manifests written before DINOv3 parts hold) is the conv
/// backbone's folder.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", try_from = "serde_json::Value")]
pub enum VideoPart {
    /// The conv backbone: a checkpoint folder inside the model directory.
    #[serde(rename = "conv")]
    Conv {
        /// The folder, relative to the model directory.
        path: String,
    },
    /// DINOv3: a safetensors file, referenced or copied in.
    #[serde(rename = "dinov3")]
    DinoV3(DinoPart),
}

/// A DINOv3 part of `model.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DinoPart {
    /// The weights file (safetensors, Hugging Face or original names): relative to the model
    /// directory unless absolute.
    pub weights: String,
    /// Its size in bytes; checked at load when given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bytes: Option<u64>,
    /// Its FNV-1a 64 as 16 hex digits; checked at load when given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fnv1a: Option<String>,
    /// The ViT configuration (ViT-S/16 when absent).
    #[serde(default = "DinoConfig::vit_small_patch16")]
    pub config: DinoConfig,
}

/// What `parts.video` reads as (the object form; see [`VideoPart`]).
#[derive(Deserialize)]
#[serde(tag = "kind", deny_unknown_fields)]
enum VideoPartRepr {
    #[serde(rename = "conv")]
    Conv { path: String },
    #[serde(rename = "dinov3")]
    DinoV3(DinoPart),
}

impl TryFrom<serde_json::Value> for VideoPart {
    type Error = String;

    fn try_from(value: serde_json::Value) -> Result<Self, String> {
        match value {
            serde_json::Value::String(path) => Ok(Self::Conv { path }),
            value => match serde_json::from_value::<VideoPartRepr>(value) {
                Ok(VideoPartRepr::Conv { path }) => Ok(Self::Conv { path }),
                Ok(VideoPartRepr::DinoV3(d)) => Ok(Self::DinoV3(d)),
                Err(e) => Err(format!("parts.video: {e}")),
            },
        }
    }
}

impl VideoPart {
    /// Which backbone.
    pub fn kind(&self) -> BackboneKind {
        match self {
            Self::Conv { .. } => BackboneKind::Conv,
            Self::DinoV3(_) => BackboneKind::DinoV3,
        }
    }
}

/// Sampling defaults of a model (what the predictor uses unless told otherwise).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SamplerDefaults {
    /// Futures drawn per cycle (`64`, the paper's batch).
    pub samples: usize,
    /// DDIM skip steps (`5`, the paper's optimum).
    pub ddim_steps: usize,
    /// Consecutive DDPM steps (`5`).
    pub ddpm_steps: usize,
    /// Classifier-free guidance scale; `null` = conditioned model alone (`2.0`; our choice, the
    /// paper gives none).
    pub guidance: Option<f64>,
    /// DDIM η (`0`).
    #[serde(default)]
    pub eta: f64,
    /// Clip of x̂₀ in normalised units (`4.0`).
    #[serde(default)]
    pub clip_sample: Option<f64>,
}

impl Default for SamplerDefaults {
    fn default() -> Self {
        let h = HybridConfig::default();
        Self {
            samples: 64,
            ddim_steps: h.ddim_steps,
            ddpm_steps: h.ddpm_steps,
            guidance: Some(2.0),
            eta: h.eta,
            clip_sample: h.clip_sample,
        }
    }
}

/// The contents of `model.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BundleManifest {
    /// `"egonav-model"`.
    pub format: String,
    /// `1`.
    pub version: u32,
    /// Model name (reports).
    pub name: String,
    /// The parts.
    pub parts: BundleParts,
    /// Sampling defaults.
    pub sampler: SamplerDefaults,
}

/// Whether `p` names a folder inside the model directory.
fn inside(p: &str) -> bool {
    !(p.is_empty() || Path::new(p).is_absolute() || p.contains(".."))
}

impl ModelBundle {
    /// Reads and validates `dir/model.json` alone.
    pub fn read_manifest(dir: &Path) -> Result<BundleManifest, BundleError> {
        let path = dir.join(BUNDLE_MANIFEST);
        let text = std::fs::read(&path).map_err(|source| BundleError::Io { path: path.clone(), source })?;
        Self::parse_manifest(&text, &path)
    }

    /// Parses and validates the bytes of a `model.json` (as [`Self::read_manifest`] reads it);
    /// `path` names the file in errors.
    pub fn parse_manifest(text: &[u8], path: &Path) -> Result<BundleManifest, BundleError> {
        let path = path.to_path_buf();
        let m: BundleManifest = serde_json::from_slice(text).map_err(|e| {
            manifest_field(&path, &format!("line {} column {}", e.line(), e.column()), e.to_string())
        })?;
        if m.format != BUNDLE_FORMAT {
            return Err(manifest_field(
                &path,
                "format",
                format!("expected {BUNDLE_FORMAT:?}, found {:?}", m.format),
            ));
        }
        if m.version != BUNDLE_VERSION {
            return Err(manifest_field(
                &path,
                "version",
                format!("expected {BUNDLE_VERSION}, found {}", m.version),
            ));
        }
        let s = &m.sampler;
        egonav_core::sampling::check(Some(s.samples), Some(s.ddim_steps), Some(s.ddpm_steps), s.guidance)
            .map_err(|e| manifest_field(&path, &format!("sampler.{}", e.field), e.to_string()))?;
        let conv = match &m.parts.video {
            Some(VideoPart::Conv { path }) => Some(path),
            _ => None,
        };
        for (field, part) in [
            ("parts.diffusion", Some(&m.parts.diffusion)),
            ("parts.vae", m.parts.vae.as_ref()),
            ("parts.video", conv),
        ] {
            if let Some(p) = part
                && !inside(p)
            {
                return Err(manifest_field(
                    &path,
                    field,
                    format!("{p:?} is not a folder inside the model directory"),
                ));
            }
        }
        if let Some(VideoPart::DinoV3(d)) = &m.parts.video {
            if d.weights.is_empty() {
                return Err(manifest_field(&path, "parts.video.weights", "empty"));
            }
            if let Some(h) = &d.fnv1a
                && !(h.len() == 16 && h.bytes().all(|b| b.is_ascii_hexdigit()))
            {
                return Err(manifest_field(
                    &path,
                    "parts.video.fnv1a",
                    format!("{h:?} is not 16 hex digits"),
                ));
            }
            d.config
                .validate()
                .map_err(|(f, r)| manifest_field(&path, &format!("parts.video.config.{f}"), r))?;
        }
        Ok(m)
    }

    /// Writes `dir/model.json` atomically.
    pub fn write_manifest(dir: &Path, manifest: &BundleManifest) -> Result<(), BundleError> {
        let path = dir.join(BUNDLE_MANIFEST);
        std::fs::create_dir_all(dir).map_err(|source| BundleError::Io { path: dir.to_path_buf(), source })?;
        let json =
            serde_json::to_vec_pretty(manifest).map_err(|e| manifest_field(&path, "", e.to_string()))?;
        egonav_fsio::write_atomic(&path, &json).map_err(CheckpointError::from)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bundle::fixtures::{read_json, rgb_frame, tiny_bundle};
    use crate::bundle::{ConditionInputs, SampleOptions};

    #[test]
    fn a_conv_part_is_written_with_its_kind_and_old_manifests_still_load() {
        let dir = tempfile::tempdir().unwrap();
        let b = tiny_bundle(dir.path());
        assert_eq!(b.video_backbone(), Some(BackboneKind::Conv));
        let mpath = dir.path().join("model").join(BUNDLE_MANIFEST);
        let json = read_json(&mpath);
        assert_eq!(json["parts"]["video"], serde_json::json!({ "kind": "conv", "path": "video" }));
        // The form written before DINOv3 parts: a plain folder name.
        let mut old = json.clone();
        old["parts"]["video"] = "video".into();
        std::fs::write(&mpath, serde_json::to_vec_pretty(&old).unwrap()).unwrap();
        let again = ModelBundle::load(&dir.path().join("model")).unwrap();
        assert_eq!(again.manifest, b.manifest);
        assert_eq!(again.video_backbone(), Some(BackboneKind::Conv));
    }

    #[test]
    fn the_shipped_default_model_loads_unchanged() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/default");
        let before = std::fs::read(dir.join(BUNDLE_MANIFEST)).unwrap();
        let raw: serde_json::Value = serde_json::from_slice(&before).unwrap();
        assert!(raw["parts"]["video"].is_string(), "models/default is a manifest of the old form");
        let b = ModelBundle::load(&dir).unwrap();
        assert_eq!(b.video_backbone(), Some(BackboneKind::Conv));
        assert!(b.has_vm());
        assert_eq!(b.parts.len(), 3);
        assert_eq!(std::fs::read(dir.join(BUNDLE_MANIFEST)).unwrap(), before);
        let past = vec![0.0f32; 900];
        let rgb = rgb_frame();
        let inputs = ConditionInputs { past: &past, vm: None, rgb: Some(&rgb) };
        let opts = SampleOptions { samples: 2, ..SampleOptions::from_defaults(&b.manifest.sampler) };
        assert!(b.predict(&inputs, &opts, 1).unwrap().iter().all(|v| v.is_finite()));
    }
}
