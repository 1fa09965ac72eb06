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

use std::collections::HashMap;
use std::path::{Component, Path, PathBuf};

use candle_core::{Device, Tensor};
use serde::{Deserialize, Serialize};

use crate::checkpoint::{self, CheckpointError, Manifest};
use crate::init::{ParamStore, frozen_var_builder};
use crate::model::{Conditions, ModelConfig, TrajectoryModel};
use crate::sampler::{HybridConfig, SamplerState};
use crate::train::{RGB_SHAPE, VM_SHAPE};
use crate::vae::{VaeConfig, VmVae};
use crate::video::{
    Backbone, BackboneConfig, BackboneKind, ConvBackbone, ConvBackboneConfig, VideoBackbone as _,
};
use crate::vit::{self, DinoConfig, DinoV3};
use egonav_core::{STEP_WIDTH, TRAJECTORY_STEPS};

/// `model.json`'s `format` value.
pub const BUNDLE_FORMAT: &str = "egonav-model";
/// `model.json`'s `version` value.
pub const BUNDLE_VERSION: u32 = 1;
/// The manifest's file name in a model directory.
pub const BUNDLE_MANIFEST: &str = "model.json";
/// Where [`ModelBundle::assemble`] puts copied DINOv3 weights, relative to the model directory.
pub const DINOV3_COPY: &str = "video/dinov3.safetensors";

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

/// One loaded part: where it came from.
#[derive(Debug, Clone)]
pub struct PartInfo {
    /// The file that describes the part: its checkpoint manifest (`NAME.json`), or for DINOv3
    /// the weights file itself.
    pub file: PathBuf,
    /// The checkpoint manifest; `None` for DINOv3 weights (not a checkpoint of ours).
    pub manifest: Option<Manifest>,
    /// Size of the tensor file in bytes.
    pub tensor_bytes: u64,
    /// FNV-1a 64 of the tensor file, 16 hex digits.
    pub tensor_fnv1a: String,
    /// Parameters (scalars) the network uses.
    pub params: usize,
}

impl PartInfo {
    /// The training step of a checkpoint part (`None` for DINOv3 weights).
    pub fn step(&self) -> Option<u64> {
        self.manifest.as_ref().map(|m| m.step)
    }
}

/// The configuration `config.<field>` of a checkpoint manifest (read from `manifest_path`) that
/// must be of `kind` (`diffusion` with `model`, `vae` with `vae`, `video` with `backbone`), as the
/// part loaders read it; errors name the file and the field.
pub fn part_config<C: serde::de::DeserializeOwned>(
    manifest: &Manifest,
    manifest_path: &Path,
    kind: &str,
    field: &str,
) -> Result<C, BundleError> {
    if manifest.kind != kind {
        return Err(BundleError::Field {
            path: manifest_path.to_path_buf(),
            field: "kind".into(),
            reason: format!("expected {kind:?}, found {:?}", manifest.kind),
        });
    }
    let value = manifest.config.get(field).cloned().ok_or_else(|| BundleError::Field {
        path: manifest_path.to_path_buf(),
        field: format!("config.{field}"),
        reason: "missing".into(),
    })?;
    serde_json::from_value(value).map_err(|e| BundleError::Field {
        path: manifest_path.to_path_buf(),
        field: format!("config.{field}"),
        reason: e.to_string(),
    })
}

/// Loads the inference weights of the latest `{kind}-*` checkpoint of `dir` and parses its
/// configuration field `config.<field>`.
fn load_part<C: serde::de::DeserializeOwned>(
    dir: &Path,
    kind: &str,
    field: &str,
) -> Result<(C, HashMap<String, Tensor>, PartInfo), BundleError> {
    let Some((_, name)) = checkpoint::list(dir, kind).pop() else {
        return Err(BundleError::Io {
            path: dir.join(format!("{kind}-*.json")),
            source: std::io::Error::new(std::io::ErrorKind::NotFound, "no checkpoint"),
        });
    };
    let (_, manifest_path) = checkpoint::paths(dir, &name);
    let (manifest, tensors) = checkpoint::load(dir, &name, &Device::Cpu)?;
    let cfg: C = part_config(&manifest, &manifest_path, kind, field)?;
    let has_ema = tensors.keys().any(|k| k.starts_with("ema."));
    let prefix = if has_ema { "ema." } else { "model." };
    let weights: HashMap<String, Tensor> = tensors
        .iter()
        .filter_map(|(k, v)| k.strip_prefix(prefix).map(|s| (s.to_string(), v.clone())))
        .collect();
    let params = weights.values().map(Tensor::elem_count).sum();
    let info = PartInfo {
        file: manifest_path,
        tensor_bytes: manifest.tensor_bytes,
        tensor_fnv1a: manifest.tensor_fnv1a.clone(),
        manifest: Some(manifest),
        params,
    };
    Ok((cfg, weights, info))
}

/// A candle error's message without the backtrace candle attaches when `RUST_BACKTRACE` is set.
fn candle_reason(e: &candle_core::Error) -> String {
    match e {
        candle_core::Error::WithBacktrace { inner, .. } => candle_reason(inner),
        e => e.to_string(),
    }
}

/// Maps a network-construction error (a missing or misshapen tensor) to the part's tensor file.
fn build_err(info: &PartInfo) -> impl Fn(candle_core::Error) -> BundleError + '_ {
    move |e| BundleError::Field {
        path: info.file.with_extension("safetensors"),
        field: "tensors".into(),
        reason: candle_reason(&e),
    }
}

/// The frozen VM VAE of the latest `vae-*` checkpoint in `dir`.
pub fn load_vae(dir: &Path) -> Result<(VmVae, PartInfo), BundleError> {
    let (cfg, w, info) = load_part::<VaeConfig>(dir, "vae", "vae")?;
    let vae = VmVae::new(&cfg, frozen_var_builder(w, &Device::Cpu)).map_err(build_err(&info))?;
    Ok((vae, info))
}

/// The frozen conv video backbone of the latest `video-*` checkpoint in `dir`.
pub fn load_video_backbone(dir: &Path) -> Result<(ConvBackbone, PartInfo), BundleError> {
    let (cfg, w, info) = load_part::<ConvBackboneConfig>(dir, "video", "backbone")?;
    let bb = ConvBackbone::new(&cfg, frozen_var_builder(w, &Device::Cpu)).map_err(build_err(&info))?;
    Ok((bb, info))
}

/// A DINOv3 weights file as read: its bytes and checksum.
struct WeightsFile {
    path: PathBuf,
    bytes: Vec<u8>,
    fnv1a: String,
}

fn read_weights(path: &Path) -> Result<WeightsFile, std::io::Error> {
    let bytes = std::fs::read(path)?;
    let fnv1a = format!("{:016x}", egonav_core::hash::fnv1a(&bytes));
    Ok(WeightsFile { path: path.to_path_buf(), bytes, fnv1a })
}

/// Why DINOv3 weights do not build.
enum DinoFault {
    /// Not a safetensors file, or a tensor is missing or misshapen.
    Tensors(String),
    /// The file holds this many blocks, not `config.num_layers`.
    Blocks(usize),
}

fn build_dinov3(file: &WeightsFile, cfg: &DinoConfig) -> Result<(DinoV3, PartInfo), DinoFault> {
    let raw = candle_core::safetensors::load_buffer(&file.bytes, &Device::Cpu)
        .map_err(|e| DinoFault::Tensors(format!("not a readable safetensors file: {}", candle_reason(&e))))?;
    let w =
        vit::canonical_weights(raw, cfg.hidden_size).map_err(|e| DinoFault::Tensors(candle_reason(&e)))?;
    let blocks = vit::block_count(&w);
    if blocks != cfg.num_layers {
        return Err(DinoFault::Blocks(blocks));
    }
    let model =
        DinoV3::from_tensors(w, cfg, &Device::Cpu).map_err(|e| DinoFault::Tensors(candle_reason(&e)))?;
    let info = PartInfo {
        file: file.path.clone(),
        manifest: None,
        tensor_bytes: file.bytes.len() as u64,
        tensor_fnv1a: file.fnv1a.clone(),
        params: vit::param_count(cfg),
    };
    Ok((model, info))
}

/// "The configuration has N blocks, the file M", for a depth that does not match.
fn blocks_reason(configured: usize, found: usize) -> String {
    let s = if found == 1 { "" } else { "s" };
    format!("{configured} in the configuration, but the file holds {found} block{s}")
}

/// Reads, checks and builds DINOv3 weights, errors naming the file (see [`load_dinov3`]).
fn open_dinov3(weights: &Path, cfg: &DinoConfig) -> Result<(WeightsFile, DinoV3, PartInfo), BundleError> {
    let field =
        |field: String, reason: String| BundleError::Field { path: weights.to_path_buf(), field, reason };
    cfg.validate().map_err(|(f, r)| field(format!("config.{f}"), r))?;
    let file =
        read_weights(weights).map_err(|source| BundleError::Io { path: weights.to_path_buf(), source })?;
    let (model, info) = build_dinov3(&file, cfg).map_err(|e| match e {
        DinoFault::Tensors(r) => field("tensors".into(), r),
        DinoFault::Blocks(n) => field("config.num_layers".into(), blocks_reason(cfg.num_layers, n)),
    })?;
    Ok((file, model, info))
}

/// DINOv3 from a weights file (safetensors, Hugging Face or original names) and its
/// configuration, as `egonav train diffusion --dinov3` loads it. Errors name the file and the
/// field: `config.*` for a configuration the video branch cannot use or that does not fit the
/// file's depth, `tensors` for a missing or misshapen tensor.
pub fn load_dinov3(weights: &Path, cfg: &DinoConfig) -> Result<(DinoV3, PartInfo), BundleError> {
    open_dinov3(weights, cfg).map(|(_, model, info)| (model, info))
}

/// The diffusion model (inference weights) of the latest `diffusion-*` checkpoint in `dir`.
pub fn load_diffusion(dir: &Path) -> Result<(TrajectoryModel, PartInfo), BundleError> {
    let (cfg, w, info) = load_part::<ModelConfig>(dir, "diffusion", "model")?;
    let m = TrajectoryModel::new(&cfg, frozen_var_builder(w, &Device::Cpu)).map_err(build_err(&info))?;
    Ok((m, info))
}

/// Checks the VAE's latent grid against the VM adapter. `Err` says what differs.
fn check_vae(cfg: &ModelConfig, vae: Option<&VaeConfig>) -> Result<(), String> {
    match (&cfg.vm_adapter, vae) {
        (Some(a), Some(v)) => {
            let (c, h, w) = v.latent_shape();
            if (a.rows, a.cols, a.in_dim) != (h, w, c) {
                return Err(format!(
                    "the VAE's latent grid is {h}×{w}×{c}, the VM adapter expects {}×{}×{}",
                    a.rows, a.cols, a.in_dim
                ));
            }
            Ok(())
        }
        (Some(_), None) => Err("the model has a VM adapter but no VAE is given".into()),
        (None, _) => Ok(()),
    }
}

/// Checks a backbone's token width against the video adapter. `Err` says what differs.
fn check_video(cfg: &ModelConfig, token_dim: Option<usize>) -> Result<(), String> {
    match (&cfg.video_adapter, token_dim) {
        (Some(a), Some(d)) if a.in_dim != d => {
            Err(format!("the video backbone's tokens are {d}-d, the video adapter expects {}", a.in_dim))
        }
        (Some(_), None) => Err("the model has a video adapter but no video backbone is given".into()),
        _ => Ok(()),
    }
}

/// Checks that frozen encoders fit a diffusion configuration: the VAE's latent grid against the
/// VM adapter, the backbone's token width (`video_tokens`: 384 for DINOv3 ViT-S/16, `out_dim`
/// for the conv backbone) against the video adapter's `in_dim`. `Err` says what differs.
pub fn check_encoders(
    cfg: &ModelConfig,
    vae: Option<&VaeConfig>,
    video_tokens: Option<usize>,
) -> Result<(), String> {
    check_vae(cfg, vae)?;
    check_video(cfg, video_tokens)
}

/// Options of one sampling call.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SampleOptions {
    /// Futures to draw.
    pub samples: usize,
    /// Hybrid sampler settings.
    pub hybrid: HybridConfig,
    /// Guidance scale (`None` = conditioned model alone).
    pub guidance: Option<f64>,
    /// Use the video branch (off = its null embedding: the paper's "w/o DINOv3" at inference).
    pub video: bool,
}

impl SampleOptions {
    /// The options a bundle's sampler defaults give.
    pub fn from_defaults(d: &SamplerDefaults) -> Self {
        Self {
            samples: d.samples,
            hybrid: HybridConfig {
                ddim_steps: d.ddim_steps,
                ddpm_steps: d.ddpm_steps,
                eta: d.eta,
                clip_sample: d.clip_sample,
            },
            guidance: d.guidance,
            video: true,
        }
    }
}

/// What the model is conditioned on, as plain buffers.
#[derive(Debug, Clone, Copy)]
pub struct ConditionInputs<'a> {
    /// Past trajectory, 100 × 9 row-major, egocentric, metres.
    pub past: &'a [f32],
    /// VM, 5 × 180 × 360 channels first, if any.
    pub vm: Option<&'a [f32]>,
    /// Latest RGB frame, 3 × 240 × 432 channels first in [0, 1], if any.
    pub rgb: Option<&'a [f32]>,
}

/// Where [`ModelBundle::assemble`] takes the video backbone from.
#[derive(Debug, Clone, Copy)]
pub enum VideoSource<'a> {
    /// The training folder of the conv backbone (`egonav train video --out`).
    Conv(&'a Path),
    /// DINOv3 weights (safetensors, Hugging Face or original names) with their configuration.
    DinoV3 {
        /// The weights file. Referenced from `model.json` unless `copy`: an absolute path as
        /// given, a relative one (to the working directory) rewritten relative to the model
        /// directory.
        weights: &'a Path,
        /// The ViT configuration ([`DinoConfig::vit_small_patch16`] for the official ViT-S/16).
        config: &'a DinoConfig,
        /// Copy the weights into the model directory ([`DINOV3_COPY`]) instead.
        copy: bool,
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

/// Whether `p` names a folder inside the model directory.
fn inside(p: &str) -> bool {
    !(p.is_empty() || Path::new(p).is_absolute() || p.contains(".."))
}

/// `target` relative to `base` (both absolute and free of `.` and `..`).
fn relative_path(base: &Path, target: &Path) -> PathBuf {
    let b: Vec<Component<'_>> = base.components().collect();
    let t: Vec<Component<'_>> = target.components().collect();
    let common = b.iter().zip(&t).take_while(|(x, y)| x == y).count();
    let mut out = PathBuf::new();
    for _ in common..b.len() {
        out.push("..");
    }
    for c in &t[common..] {
        out.push(c.as_os_str());
    }
    out
}

/// How `out/model.json` refers to DINOv3 weights it does not copy: an absolute path as given; a
/// relative one (to the working directory) rewritten relative to `out`, so that the model
/// directory and the weights can move together; the absolute path where no relative path from
/// `out` reaches the same file.
fn weights_reference(out: &Path, weights: &Path) -> Result<String, BundleError> {
    let utf8 = |p: &Path| {
        p.to_str().map(str::to_string).ok_or_else(|| {
            manifest_field(
                &out.join(BUNDLE_MANIFEST),
                "parts.video.weights",
                format!("{} is not valid UTF-8", p.display()),
            )
        })
    };
    if weights.is_absolute() {
        return utf8(weights);
    }
    let canonical = |p: &Path| {
        std::fs::canonicalize(p).map_err(|source| BundleError::Io { path: p.to_path_buf(), source })
    };
    let target = canonical(weights)?;
    let base = canonical(out)?;
    // The folder resolved, the file name kept (a symbolic link stays a link, as in the Hugging
    // Face cache).
    let named = match (weights.parent(), weights.file_name()) {
        (Some(parent), Some(name)) => {
            let parent = if parent.as_os_str().is_empty() { Path::new(".") } else { parent };
            canonical(parent)?.join(name)
        }
        _ => target.clone(),
    };
    let rel = relative_path(&base, &named);
    if std::fs::canonicalize(out.join(&rel)).is_ok_and(|p| p == target) { utf8(&rel) } else { utf8(&target) }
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

    /// Loads the DINOv3 part `d` of the model directory `dir`: the weights file must exist, be
    /// the one `bytes` and `fnv1a` describe, and hold the tensors `config` needs.
    fn load_dinov3_part(dir: &Path, d: &DinoPart) -> Result<(DinoV3, PartInfo), BundleError> {
        let mpath = dir.join(BUNDLE_MANIFEST);
        let weights = if Path::new(&d.weights).is_absolute() {
            PathBuf::from(&d.weights)
        } else {
            dir.join(&d.weights)
        };
        let file = read_weights(&weights).map_err(|e| {
            manifest_field(
                &mpath,
                "parts.video.weights",
                format!(
                    "the DINOv3 weights {:?} ({}) cannot be read: {e}; they are referenced, not \
                     copied into the model directory: put the file there, or pack the model again \
                     with --dinov3 PATH",
                    d.weights,
                    weights.display()
                ),
            )
        })?;
        let len = file.bytes.len() as u64;
        if let Some(n) = d.bytes
            && n != len
        {
            return Err(manifest_field(
                &mpath,
                "parts.video.bytes",
                format!(
                    "{n}, but {} has {len} bytes: not the DINOv3 weights this model was packed with",
                    weights.display()
                ),
            ));
        }
        if let Some(h) = &d.fnv1a
            && !h.eq_ignore_ascii_case(&file.fnv1a)
        {
            return Err(manifest_field(
                &mpath,
                "parts.video.fnv1a",
                format!(
                    "{h}, but {} has checksum {}: not the DINOv3 weights this model was packed with",
                    weights.display(),
                    file.fnv1a
                ),
            ));
        }
        build_dinov3(&file, &d.config).map_err(|e| match e {
            DinoFault::Tensors(r) => BundleError::Field {
                path: weights.clone(),
                field: "tensors".into(),
                reason: format!("{r} (DINOv3 weights of {}, parts.video)", mpath.display()),
            },
            DinoFault::Blocks(n) => manifest_field(
                &mpath,
                "parts.video.config.num_layers",
                format!("{} ({})", blocks_reason(d.config.num_layers, n), weights.display()),
            ),
        })
    }

    /// Loads a model directory (layout in the module doc), refusing damaged, missing or
    /// mismatched parts.
    pub fn load(dir: &Path) -> Result<Self, BundleError> {
        let manifest = Self::read_manifest(dir)?;
        let mpath = dir.join(BUNDLE_MANIFEST);
        let (model, dinfo) = load_diffusion(&dir.join(&manifest.parts.diffusion))?;
        let mut parts = vec![("diffusion".to_string(), dinfo)];
        let cfg = model.config().clone();
        let vae = match (&cfg.vm_adapter, &manifest.parts.vae) {
            (Some(_), Some(p)) => {
                let (v, info) = load_vae(&dir.join(p))?;
                parts.push(("vae".into(), info));
                Some(v)
            }
            (Some(_), None) => {
                return Err(manifest_field(
                    &mpath,
                    "parts.vae",
                    "missing: the diffusion model has a VM adapter",
                ));
            }
            (None, Some(_)) => {
                return Err(manifest_field(
                    &mpath,
                    "parts.vae",
                    "given, but the diffusion model has no VM adapter",
                ));
            }
            (None, None) => None,
        };
        check_vae(&cfg, vae.as_ref().map(VmVae::config))
            .map_err(|r| manifest_field(&mpath, "parts.vae", r))?;
        let video = match (&cfg.video_adapter, &manifest.parts.video) {
            (Some(_), Some(VideoPart::Conv { path })) => {
                let (v, info) = load_video_backbone(&dir.join(path))?;
                check_video(&cfg, Some(v.config().out_dim)).map_err(|r| {
                    manifest_field(
                        &mpath,
                        "parts.video",
                        format!("{r} (conv backbone of {})", info.file.display()),
                    )
                })?;
                parts.push(("video".into(), info));
                Some(Backbone::Conv(v))
            }
            (Some(_), Some(VideoPart::DinoV3(d))) => {
                // The width is in the manifest: checked before 86 MB of weights are read.
                check_video(&cfg, Some(d.config.hidden_size)).map_err(|r| {
                    manifest_field(&mpath, "parts.video.config.hidden_size", format!("{r} (DINOv3)"))
                })?;
                let (v, info) = Self::load_dinov3_part(dir, d)?;
                parts.push(("video".into(), info));
                Some(Backbone::DinoV3(v))
            }
            (Some(_), None) => {
                return Err(manifest_field(
                    &mpath,
                    "parts.video",
                    "missing: the diffusion model has a video adapter",
                ));
            }
            (None, Some(_)) => {
                return Err(manifest_field(
                    &mpath,
                    "parts.video",
                    "given, but the diffusion model has no video adapter",
                ));
            }
            (None, None) => None,
        };
        Ok(Self { dir: dir.to_path_buf(), manifest, model, vae, video, parts })
    }

    /// Writes a model directory `out` from training folders: the inference weights of the latest
    /// checkpoint of each (`diffusion`, and `vae` / the conv `video` backbone when the model uses
    /// them) or a reference to (or copy of) the DINOv3 weights, then `model.json`, then loads the
    /// result back to check it.
    pub fn assemble(
        out: &Path,
        name: &str,
        diffusion: &Path,
        vae: Option<&Path>,
        video: Option<VideoSource<'_>>,
        sampler: SamplerDefaults,
    ) -> Result<Self, BundleError> {
        let copy = |src: &Path, kind: &str| -> Result<(Manifest, PathBuf), BundleError> {
            let Some((_, ckpt)) = checkpoint::list(src, kind).pop() else {
                return Err(BundleError::Io {
                    path: src.join(format!("{kind}-*.json")),
                    source: std::io::Error::new(std::io::ErrorKind::NotFound, "no checkpoint"),
                });
            };
            let (m, t) = checkpoint::load(src, &ckpt, &Device::Cpu)?;
            let has_ema = t.keys().any(|k| k.starts_with("ema."));
            let prefix = if has_ema { "ema." } else { "model." };
            let weights: HashMap<String, Tensor> = t
                .iter()
                .filter_map(|(k, v)| k.strip_prefix(prefix).map(|s| (format!("model.{s}"), v.clone())))
                .collect();
            let saved = checkpoint::save(&out.join(kind), &ckpt, kind, m.step, m.config, &weights)?;
            Ok((saved, checkpoint::paths(src, &ckpt).1))
        };
        let (dmanifest, dpath) = copy(diffusion, "diffusion")?;
        if let Some(v) = vae {
            copy(v, "vae")?;
        }
        let video = match video {
            None => None,
            Some(VideoSource::Conv(dir)) => {
                copy(dir, "video")?;
                Some(VideoPart::Conv { path: "video".into() })
            }
            Some(VideoSource::DinoV3 { weights, config, copy }) => {
                // Refuse a backbone that cannot fit before 86 MB are read or copied.
                if let Some(model) = dmanifest.config.get("model")
                    && let Ok(model) = serde_json::from_value::<ModelConfig>(model.clone())
                {
                    check_video(&model, Some(config.hidden_size)).map_err(|r| {
                        manifest_field(
                            &dpath,
                            "config.model.video_adapter.in_dim",
                            format!("{r} (DINOv3 hidden_size of {})", weights.display()),
                        )
                    })?;
                }
                let (file, _, _) = open_dinov3(weights, config)?;
                let reference = if copy {
                    let dst = out.join(DINOV3_COPY);
                    if let Some(parent) = dst.parent() {
                        std::fs::create_dir_all(parent)
                            .map_err(|source| BundleError::Io { path: parent.to_path_buf(), source })?;
                    }
                    egonav_fsio::write_atomic(&dst, &file.bytes).map_err(CheckpointError::from)?;
                    DINOV3_COPY.to_string()
                } else {
                    weights_reference(out, weights)?
                };
                Some(VideoPart::DinoV3(DinoPart {
                    weights: reference,
                    bytes: Some(file.bytes.len() as u64),
                    fnv1a: Some(file.fnv1a),
                    config: config.clone(),
                }))
            }
        };
        let manifest = BundleManifest {
            format: BUNDLE_FORMAT.into(),
            version: BUNDLE_VERSION,
            name: name.into(),
            parts: BundleParts { diffusion: "diffusion".into(), vae: vae.map(|_| "vae".into()), video },
            sampler,
        };
        Self::write_manifest(out, &manifest)?;
        Self::load(out)
    }

    /// Writes a model directory `out` with seeded random weights for the given parts (tests,
    /// shape checks and latency benchmarks: such a model predicts nothing useful). The VAE and
    /// backbone must be given exactly when the model has a VM / video adapter. Random DINOv3
    /// weights go into the directory ([`DINOV3_COPY`]).
    pub fn random(
        out: &Path,
        name: &str,
        model: &ModelConfig,
        vae: Option<&VaeConfig>,
        backbone: Option<&BackboneConfig>,
        seed: u64,
        sampler: SamplerDefaults,
    ) -> Result<Self, BundleError> {
        check_encoders(model, vae, backbone.map(BackboneConfig::token_dim))
            .map_err(|r| manifest_field(&out.join(BUNDLE_MANIFEST), "parts", r))?;
        let save = |kind: &str,
                    field: &str,
                    config: serde_json::Value,
                    build: &dyn Fn(&ParamStore) -> candle_core::Result<()>| {
            let dir = out.join(kind);
            let path = dir.join(format!("{kind}-00000000.safetensors"));
            let tensor_err =
                |source| BundleError::Checkpoint(CheckpointError::Tensor { path: path.clone(), source });
            let store = ParamStore::new(seed, &Device::Cpu);
            build(&store).map_err(tensor_err)?;
            let weights: HashMap<String, Tensor> = store
                .snapshot()
                .map_err(tensor_err)?
                .into_iter()
                .map(|(k, v)| (format!("model.{k}"), v))
                .collect();
            checkpoint::save(
                &dir,
                &format!("{kind}-00000000"),
                kind,
                0,
                serde_json::json!({ field: config }),
                &weights,
            )?;
            Ok::<_, BundleError>(())
        };
        save("diffusion", "model", to_json(model), &|s| {
            TrajectoryModel::new(model, s.var_builder()).map(|_| ())
        })?;
        if let Some(v) = vae {
            save("vae", "vae", to_json(v), &|s| VmVae::new(v, s.var_builder()).map(|_| ()))?;
        }
        let video = match backbone {
            None => None,
            Some(BackboneConfig::Conv(b)) => {
                save("video", "backbone", to_json(b), &|s| {
                    ConvBackbone::new(b, s.var_builder()).map(|_| ())
                })?;
                Some(VideoPart::Conv { path: "video".into() })
            }
            Some(BackboneConfig::DinoV3(c)) => {
                let path = out.join(DINOV3_COPY);
                c.validate().map_err(|(f, r)| manifest_field(&path, &format!("config.{f}"), r))?;
                let tensor_err =
                    |source| BundleError::Checkpoint(CheckpointError::Tensor { path: path.clone(), source });
                let weights = vit::random_weights(c, seed).map_err(tensor_err)?;
                let mut sorted: Vec<(&String, &Tensor)> = weights.iter().collect();
                sorted.sort_by(|a, b| a.0.cmp(b.0));
                let bytes = safetensors::serialize(sorted, None).map_err(|e| {
                    BundleError::Checkpoint(CheckpointError::Corrupted {
                        path: path.clone(),
                        reason: format!("serialising: {e}"),
                    })
                })?;
                if let Some(parent) = path.parent() {
                    std::fs::create_dir_all(parent)
                        .map_err(|source| BundleError::Io { path: parent.to_path_buf(), source })?;
                }
                egonav_fsio::write_atomic(&path, &bytes).map_err(CheckpointError::from)?;
                Some(VideoPart::DinoV3(DinoPart {
                    weights: DINOV3_COPY.into(),
                    bytes: Some(bytes.len() as u64),
                    fnv1a: Some(format!("{:016x}", egonav_core::hash::fnv1a(&bytes))),
                    config: c.clone(),
                }))
            }
        };
        let manifest = BundleManifest {
            format: BUNDLE_FORMAT.into(),
            version: BUNDLE_VERSION,
            name: name.into(),
            parts: BundleParts { diffusion: "diffusion".into(), vae: vae.map(|_| "vae".into()), video },
            sampler,
        };
        Self::write_manifest(out, &manifest)?;
        Self::load(out)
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

    /// Draws `opts.samples` futures (`[samples, 100, 9]` row-major, egocentric metres) for one
    /// set of conditions, noise seeded by `seed`. A missing VM or frame (or `opts.video` off) uses
    /// that condition's null embedding. The same as [`Self::encode`] then [`Self::sample`].
    pub fn predict(
        &self,
        inputs: &ConditionInputs<'_>,
        opts: &SampleOptions,
        seed: u64,
    ) -> candle_core::Result<Vec<f32>> {
        self.sample(&self.encode(inputs, opts.video)?, opts, seed)
    }

    /// The conditions of one prediction with the frozen encoders applied (VM latent grid, video
    /// tokens unless `video` is off): computed once, they can be sampled from many times, as
    /// the hybrid-step sweep does.
    pub fn encode(&self, inputs: &ConditionInputs<'_>, video: bool) -> candle_core::Result<Conditions> {
        let dev = Device::Cpu;
        if inputs.past.len() != TRAJECTORY_STEPS * STEP_WIDTH {
            candle_core::bail!(
                "past trajectory: {} values, expected {}",
                inputs.past.len(),
                TRAJECTORY_STEPS * STEP_WIDTH
            );
        }
        let past = Tensor::from_slice(inputs.past, (1, TRAJECTORY_STEPS, STEP_WIDTH), &dev)?;
        let vm_latent = match (&self.vae, inputs.vm) {
            (Some(vae), Some(vm)) => {
                let vm = Tensor::from_slice(vm, (1, VM_SHAPE[0], VM_SHAPE[1], VM_SHAPE[2]), &dev)?;
                Some(vae.latent_grid(&vm)?)
            }
            _ => None,
        };
        let video_tokens = match (&self.video, inputs.rgb, video) {
            (Some(bb), Some(rgb), true) => {
                let rgb = Tensor::from_slice(rgb, (1, RGB_SHAPE[0], RGB_SHAPE[1], RGB_SHAPE[2]), &dev)?;
                Some(bb.tokens(&rgb)?)
            }
            _ => None,
        };
        Ok(Conditions { past, vm_latent, video_tokens })
    }

    /// Draws `opts.samples` futures for encoded conditions (see [`Self::predict`]); `opts.video`
    /// is not looked at here (it acts in [`Self::encode`]).
    pub fn sample(
        &self,
        conditions: &Conditions,
        opts: &SampleOptions,
        seed: u64,
    ) -> candle_core::Result<Vec<f32>> {
        let sampler = self.model.sampler(opts.hybrid)?;
        let mut state = SamplerState::new(seed);
        let x = self.model.sample(conditions, opts.samples, opts.guidance, &sampler, &mut state)?;
        x.flatten_all()?.to_vec1::<f32>()
    }
}

/// A part configuration as JSON (plain data: serialising cannot fail).
fn to_json<T: Serialize>(v: &T) -> serde_json::Value {
    serde_json::to_value(v).unwrap_or(serde_json::Value::Null)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::init::ParamStore;
    use crate::train::TrainState;

    fn tiny_configs() -> (ModelConfig, VaeConfig, ConvBackboneConfig) {
        let mut cfg = ModelConfig::bench();
        cfg.unet.down_dims = vec![8, 16];
        cfg.unet.time_dim = 8;
        (
            cfg,
            VaeConfig { widths: [2, 4, 4], ..VaeConfig::bench() },
            ConvBackboneConfig { widths: [2, 4, 8], out_dim: 64 },
        )
    }

    /// A part saved as a training folder `root/kind` (with optimiser state).
    fn save_training_folder(
        root: &Path,
        kind: &str,
        field: &str,
        config: serde_json::Value,
        build: &dyn Fn(&ParamStore),
    ) {
        let store = ParamStore::new(3, &Device::Cpu);
        build(&store);
        let state = TrainState::new(store, 0.99, kind).unwrap();
        state.save(&root.join(kind), serde_json::json!({ field: config })).unwrap();
    }

    /// Diffusion model and VAE training folders in `root`.
    fn diffusion_and_vae_folders(root: &Path, cfg: &ModelConfig, vae_cfg: &VaeConfig) {
        save_training_folder(root, "diffusion", "model", serde_json::to_value(cfg).unwrap(), &|s| {
            TrajectoryModel::new(cfg, s.var_builder()).unwrap();
        });
        save_training_folder(root, "vae", "vae", serde_json::to_value(vae_cfg).unwrap(), &|s| {
            VmVae::new(vae_cfg, s.var_builder()).unwrap();
        });
    }

    /// Tiny parts saved as training folders (with optimiser state), then assembled.
    fn tiny_bundle(root: &Path) -> ModelBundle {
        let (cfg, vae_cfg, bb_cfg) = tiny_configs();
        diffusion_and_vae_folders(root, &cfg, &vae_cfg);
        save_training_folder(root, "video", "backbone", serde_json::to_value(&bb_cfg).unwrap(), &|s| {
            ConvBackbone::new(&bb_cfg, s.var_builder()).unwrap();
        });
        ModelBundle::assemble(
            &root.join("model"),
            "tiny",
            &root.join("diffusion"),
            Some(&root.join("vae")),
            Some(VideoSource::Conv(&root.join("video"))),
            SamplerDefaults { samples: 4, ..SamplerDefaults::default() },
        )
        .unwrap()
    }

    #[test]
    fn random_bundle_matches_assembled_one_and_drops_optimiser_state() {
        let dir = tempfile::tempdir().unwrap();
        let a = tiny_bundle(dir.path());
        let (cfg, vae_cfg, bb_cfg) = tiny_configs();
        let b = ModelBundle::random(
            &dir.path().join("random"),
            "tiny",
            &cfg,
            Some(&vae_cfg),
            Some(&BackboneConfig::Conv(bb_cfg.clone())),
            3,
            a.manifest.sampler,
        )
        .unwrap();
        let past = vec![0.1f32; 900];
        let vm = vec![0.5f32; 5 * 180 * 360];
        let inputs = ConditionInputs { past: &past, vm: Some(&vm), rgb: None };
        let opts = SampleOptions::from_defaults(&a.manifest.sampler);
        assert_eq!(a.predict(&inputs, &opts, 1).unwrap(), b.predict(&inputs, &opts, 1).unwrap());
        let (_, name) = checkpoint::list(&dir.path().join("model/diffusion"), "diffusion").pop().unwrap();
        let (_, t) = checkpoint::load(&dir.path().join("model/diffusion"), &name, &Device::Cpu).unwrap();
        assert!(t.keys().all(|k| k.starts_with("model.")), "optimiser or EMA state copied");
        // Encoders that do not fit are refused.
        let wide = BackboneConfig::Conv(ConvBackboneConfig { out_dim: 32, ..bb_cfg });
        assert!(
            ModelBundle::random(
                &dir.path().join("bad"),
                "bad",
                &cfg,
                Some(&vae_cfg),
                Some(&wide),
                3,
                a.manifest.sampler
            )
            .is_err()
        );
    }

    #[test]
    fn assembled_bundle_loads_and_damage_is_refused_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let b = tiny_bundle(dir.path());
        assert!(b.has_vm() && b.has_video());
        let model = dir.path().join("model");
        let again = ModelBundle::load(&model).unwrap();
        assert_eq!(again.manifest, b.manifest);

        // A wrong field value in model.json.
        let mpath = model.join(BUNDLE_MANIFEST);
        let good = std::fs::read_to_string(&mpath).unwrap();
        std::fs::write(&mpath, good.replace("\"version\": 1", "\"version\": 7")).unwrap();
        let err = ModelBundle::load(&model).unwrap_err().to_string();
        assert!(err.contains("model.json") && err.contains("version") && err.contains('7'), "{err}");
        // A missing part.
        let mut m: BundleManifest = serde_json::from_str(&good).unwrap();
        m.parts.vae = None;
        ModelBundle::write_manifest(&model, &m).unwrap();
        let err = ModelBundle::load(&model).unwrap_err().to_string();
        assert!(err.contains("parts.vae") && err.contains("missing"), "{err}");
        std::fs::write(&mpath, &good).unwrap();
        // A truncated tensor file.
        let (_, name) = checkpoint::list(&model.join("video"), "video").pop().unwrap();
        let (tpath, _) = checkpoint::paths(&model.join("video"), &name);
        let bytes = std::fs::read(&tpath).unwrap();
        std::fs::write(&tpath, &bytes[..bytes.len() - 8]).unwrap();
        let err = ModelBundle::load(&model).unwrap_err().to_string();
        assert!(err.contains(&format!("{name}.safetensors")) && err.contains("corrupted"), "{err}");
    }

    #[test]
    fn encoders_must_fit_the_adapters() {
        let cfg = ModelConfig::bench();
        let conv = ConvBackboneConfig::bench().out_dim;
        // The bench preset's video adapter takes the bench conv backbone's tokens.
        check_encoders(&cfg, Some(&VaeConfig::bench()), Some(conv)).unwrap();
        assert!(check_encoders(&cfg, Some(&VaeConfig::bench()), Some(32)).unwrap_err().contains("32"));
        let tall = VaeConfig { crop_rows: 180, ..VaeConfig::bench() };
        assert!(check_encoders(&cfg, Some(&tall), Some(conv)).is_err());
        assert!(check_encoders(&cfg.clone().trajectory_only(), None, None).is_ok());
        // The paper preset's takes DINOv3 ViT-S/16's, and not the conv backbone's.
        let dino = DinoConfig::vit_small_patch16().hidden_size;
        check_encoders(&ModelConfig::paper(), Some(&VaeConfig::bench()), Some(dino)).unwrap();
        let e = check_encoders(&ModelConfig::paper(), Some(&VaeConfig::bench()), Some(conv)).unwrap_err();
        assert!(e.contains("64-d") && e.contains("384"), "{e}");
    }

    #[test]
    fn predict_is_seeded_and_video_switch_matters() {
        let dir = tempfile::tempdir().unwrap();
        let b = tiny_bundle(dir.path());
        let past: Vec<f32> = (0..900).map(|i| (i % 9) as f32 * 0.01).collect();
        let vm = vec![0.5f32; 5 * 180 * 360];
        let rgb: Vec<f32> = (0..3 * 240 * 432).map(|i| (i % 7) as f32 / 7.0).collect();
        let inputs = ConditionInputs { past: &past, vm: Some(&vm), rgb: Some(&rgb) };
        let opts = SampleOptions { samples: 3, ..SampleOptions::from_defaults(&b.manifest.sampler) };
        let a = b.predict(&inputs, &opts, 9).unwrap();
        assert_eq!(a.len(), 3 * 900);
        assert!(a.iter().all(|v| v.is_finite()));
        assert_eq!(a, b.predict(&inputs, &opts, 9).unwrap());
        assert_ne!(a, b.predict(&inputs, &opts, 10).unwrap());
        let no_video = b.predict(&inputs, &SampleOptions { video: false, ..opts }, 9).unwrap();
        assert_ne!(a, no_video);
        // Video off equals a missing frame.
        let no_frame = b.predict(&ConditionInputs { rgb: None, ..inputs }, &opts, 9).unwrap();
        assert_eq!(no_video, no_frame);
        assert!(b.predict(&ConditionInputs { past: &past[..10], ..inputs }, &opts, 9).is_err());
    }

    /// A tiny DINOv3 (one block of width 16): fast on a 240 × 432 frame.
    fn tiny_dino() -> DinoConfig {
        DinoConfig {
            hidden_size: 16,
            num_layers: 1,
            num_heads: 2,
            intermediate_size: 32,
            num_register_tokens: 2,
            ..DinoConfig::vit_small_patch16()
        }
    }

    /// Random DINOv3 weights for `cfg` written to `path` (Hugging Face names).
    fn write_dino_weights(path: &Path, cfg: &DinoConfig, seed: u64) {
        let w = vit::random_weights(cfg, seed).unwrap();
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        candle_core::safetensors::save(&w, path).unwrap();
    }

    fn rgb_frame() -> Vec<f32> {
        (0..3 * 240 * 432).map(|i| (i % 11) as f32 / 11.0).collect()
    }

    fn read_json(path: &Path) -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
    }

    #[test]
    fn dinov3_part_is_referenced_or_copied_loads_and_samples() {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path();
        let (mut cfg, vae_cfg, _) = tiny_configs();
        let dino = tiny_dino();
        cfg.video_adapter.as_mut().unwrap().in_dim = dino.hidden_size;
        diffusion_and_vae_folders(root, &cfg, &vae_cfg);
        let weights = root.join("weights/dino.safetensors");
        write_dino_weights(&weights, &dino, 5);
        let sampler = SamplerDefaults { samples: 3, ..SamplerDefaults::default() };
        let pack = |out: &str, copy: bool| {
            ModelBundle::assemble(
                &root.join(out),
                "dino",
                &root.join("diffusion"),
                Some(&root.join("vae")),
                Some(VideoSource::DinoV3 { weights: &weights, config: &dino, copy }),
                sampler,
            )
        };

        // Referenced: model.json names the file, its size and checksum, and the ViT; no copy.
        let b = pack("models/dino", false).unwrap();
        let model = root.join("models/dino");
        assert_eq!(b.video_backbone(), Some(BackboneKind::DinoV3));
        assert!(b.has_video() && b.has_vm());
        assert!(!model.join(DINOV3_COPY).exists());
        let json = read_json(&model.join(BUNDLE_MANIFEST));
        let part = &json["parts"]["video"];
        assert_eq!(part["kind"], "dinov3");
        assert_eq!(part["weights"], weights.to_str().unwrap(), "an absolute path is kept as given");
        assert_eq!(part["bytes"], std::fs::metadata(&weights).unwrap().len());
        assert_eq!(part["config"]["hidden_size"], 16);
        let (_, info) = b.parts.iter().find(|(n, _)| n == "video").unwrap();
        assert_eq!((info.step(), info.file.as_path()), (None, weights.as_path()));
        assert_eq!(info.params, vit::param_count(&dino));

        // It samples, seeded, and the frame matters.
        let past: Vec<f32> = (0..900).map(|i| (i % 9) as f32 * 0.01).collect();
        let vm = vec![0.5f32; 5 * 180 * 360];
        let rgb = rgb_frame();
        let inputs = ConditionInputs { past: &past, vm: Some(&vm), rgb: Some(&rgb) };
        let opts = SampleOptions::from_defaults(&sampler);
        let a = b.predict(&inputs, &opts, 4).unwrap();
        assert_eq!(a.len(), 3 * 900);
        assert!(a.iter().all(|v| v.is_finite()));
        assert_eq!(a, ModelBundle::load(&model).unwrap().predict(&inputs, &opts, 4).unwrap());
        assert_ne!(a, b.predict(&ConditionInputs { rgb: None, ..inputs }, &opts, 4).unwrap());

        // Copied: the same weights inside the directory, the same futures.
        let c = pack("models/dino-copy", true).unwrap();
        let copied = root.join("models/dino-copy");
        assert_eq!(read_json(&copied.join(BUNDLE_MANIFEST))["parts"]["video"]["weights"], DINOV3_COPY);
        assert_eq!(std::fs::read(copied.join(DINOV3_COPY)).unwrap(), std::fs::read(&weights).unwrap());
        assert_eq!(c.predict(&inputs, &opts, 4).unwrap(), a);

        // A relative path is resolved against the model directory, not the working directory.
        let mut m = ModelBundle::read_manifest(&model).unwrap();
        let Some(VideoPart::DinoV3(d)) = &mut m.parts.video else { panic!("not a DINOv3 part") };
        d.weights = "../../weights/dino.safetensors".into();
        ModelBundle::write_manifest(&model, &m).unwrap();
        assert_eq!(ModelBundle::load(&model).unwrap().predict(&inputs, &opts, 4).unwrap(), a);

        // The weights gone: refused naming model.json, the field and the file; the copy still loads.
        std::fs::rename(&weights, root.join("weights/elsewhere.safetensors")).unwrap();
        let err = ModelBundle::load(&model).unwrap_err().to_string();
        assert!(
            err.contains("model.json")
                && err.contains("parts.video.weights")
                && err.contains("dino.safetensors"),
            "{err}"
        );
        ModelBundle::load(&copied).unwrap();
        // Other weights of the same shape in their place: not the file the model was packed with.
        write_dino_weights(&weights, &dino, 6);
        let err = ModelBundle::load(&model).unwrap_err().to_string();
        assert!(err.contains("parts.video.fnv1a") && err.contains("dino.safetensors"), "{err}");
    }

    #[test]
    fn dinov3_weights_of_another_shape_or_width_are_refused_naming_file_and_field() {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path();
        let (mut cfg, vae_cfg, _) = tiny_configs();
        let dino = tiny_dino();
        cfg.video_adapter.as_mut().unwrap().in_dim = dino.hidden_size;
        let sampler = SamplerDefaults { samples: 2, ..SamplerDefaults::default() };
        let model = root.join("model");
        ModelBundle::random(
            &model,
            "dino",
            &cfg,
            Some(&vae_cfg),
            Some(&BackboneConfig::DinoV3(dino.clone())),
            1,
            sampler,
        )
        .unwrap();
        let good = ModelBundle::read_manifest(&model).unwrap();
        let with = |edit: &dyn Fn(&mut DinoPart)| {
            let mut m = good.clone();
            let Some(VideoPart::DinoV3(d)) = &mut m.parts.video else { panic!("not a DINOv3 part") };
            edit(d);
            ModelBundle::write_manifest(&model, &m).unwrap();
            ModelBundle::load(&model).map(|_| ()).unwrap_err().to_string()
        };

        // Token width: the manifest's ViT is 32 wide, the adapter takes 16.
        let err = with(&|d| d.config.hidden_size = 32);
        assert!(
            err.contains("model.json")
                && err.contains("parts.video.config.hidden_size")
                && err.contains("32-d"),
            "{err}"
        );
        // A configuration the video branch cannot run.
        let err = with(&|d| d.config.patch_size = 8);
        assert!(err.contains("parts.video.config.patch_size"), "{err}");
        // Deeper than the file: named as the config's field.
        let err = with(&|d| d.config.num_layers = 2);
        assert!(err.contains("parts.video.config.num_layers") && err.contains("holds 1 block "), "{err}");
        // Misshapen (an MLP of another width) and missing tensors: named in the weights file.
        let other = root.join("other.safetensors");
        write_dino_weights(&other, &DinoConfig { intermediate_size: 24, ..dino.clone() }, 2);
        let other_s = other.to_str().unwrap().to_string();
        let err = with(&|d| {
            d.weights = other_s.clone();
            (d.bytes, d.fnv1a) = (None, None);
        });
        assert!(
            err.contains("other.safetensors") && err.contains("tensors") && err.contains("up_proj"),
            "{err}"
        );
        let mut w = vit::random_weights(&dino, 2).unwrap();
        w.remove("layer.0.norm1.weight").unwrap();
        candle_core::safetensors::save(&w, &other).unwrap();
        let err = with(&|d| {
            d.weights = other_s.clone();
            (d.bytes, d.fnv1a) = (None, None);
        });
        assert!(err.contains("other.safetensors") && err.contains("layer.0.norm1.weight"), "{err}");
        // Not a safetensors file at all.
        std::fs::write(&other, b"not weights").unwrap();
        let err = with(&|d| {
            d.weights = other_s.clone();
            (d.bytes, d.fnv1a) = (None, None);
        });
        assert!(err.contains("other.safetensors") && err.contains("tensors"), "{err}");
        // The size recorded: a file of another size is refused before it is parsed.
        let err = with(&|d| d.bytes = Some(12));
        assert!(err.contains("parts.video.bytes") && err.contains("12"), "{err}");

        // An unknown kind, and fields of another kind, are refused naming parts.video.
        let mut json = read_json(&model.join(BUNDLE_MANIFEST));
        json["parts"]["video"]["kind"] = "vit-b".into();
        std::fs::write(model.join(BUNDLE_MANIFEST), serde_json::to_vec(&json).unwrap()).unwrap();
        let err = ModelBundle::load(&model).unwrap_err().to_string();
        assert!(err.contains("parts.video") && err.contains("vit-b"), "{err}");
        json["parts"]["video"] = serde_json::json!({ "kind": "conv", "path": "video", "weights": "x" });
        std::fs::write(model.join(BUNDLE_MANIFEST), serde_json::to_vec(&json).unwrap()).unwrap();
        let err = ModelBundle::load(&model).unwrap_err().to_string();
        assert!(err.contains("parts.video") && err.contains("weights"), "{err}");

        // Packing refuses a ViT whose width does not fit, naming the diffusion checkpoint's field,
        // before anything is copied.
        diffusion_and_vae_folders(root, &cfg, &vae_cfg);
        let wide = DinoConfig { hidden_size: 32, ..dino.clone() };
        let weights = root.join("wide.safetensors");
        write_dino_weights(&weights, &wide, 3);
        let err = ModelBundle::assemble(
            &root.join("packed"),
            "wide",
            &root.join("diffusion"),
            Some(&root.join("vae")),
            Some(VideoSource::DinoV3 { weights: &weights, config: &wide, copy: true }),
            sampler,
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("video_adapter.in_dim") && err.contains("32-d"), "{err}");
        assert!(!root.join("packed").join(DINOV3_COPY).exists());
        // And weights that do not fit their configuration, naming the file.
        let err = ModelBundle::assemble(
            &root.join("packed"),
            "deep",
            &root.join("diffusion"),
            Some(&root.join("vae")),
            Some(VideoSource::DinoV3 { weights: &weights, config: &dino, copy: false }),
            sampler,
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("wide.safetensors") && err.contains("tensors"), "{err}");
    }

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

    #[test]
    fn relative_paths_between_folders() {
        let r = |a: &str, b: &str| relative_path(Path::new(a), Path::new(b));
        assert_eq!(r("/w/models/dino", "/w/weights/d.safetensors"), Path::new("../../weights/d.safetensors"));
        assert_eq!(r("/w/models/dino", "/w/models/dino/d.safetensors"), Path::new("d.safetensors"));
        assert_eq!(r("/a", "/b/c"), Path::new("../b/c"));
    }
}
