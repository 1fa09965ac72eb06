//! Shipped model directories and the frozen parts they are made of.
//!
//! Layout of a model directory (`models/<name>/`):
//!
//! ```text
//! model.json                      format "egonav-model", version 1, name, parts, sampler defaults
//! diffusion/diffusion-NNNNNNNN.{json,safetensors}   UNet + condition adapters (inference weights)
//! vae/vae-NNNNNNNN.{json,safetensors}               VM encoder, when the model uses the VM
//! video/video-NNNNNNNN.{json,safetensors}           conv video backbone, when it uses video
//! ```
//!
//! Each part is a checkpoint folder as the trainers write them (see [`crate::checkpoint`]): the
//! manifest carries the part's configuration (`config.model`, `config.vae`, `config.backbone`),
//! the tensor file its weights. [`ModelBundle::assemble`] copies the inference weights (EMA when
//! kept) of the latest checkpoint of each training folder into a new model directory, without the
//! optimiser state; [`ModelBundle::load`] refuses a directory whose `model.json` is damaged, whose
//! parts are missing or damaged, or whose parts do not fit together, naming the file and field.
//!
//! [`ModelBundle::predict`] is the whole learned predictor on plain buffers (past trajectory, VM,
//! latest RGB frame in; futures out), so callers never handle tensors.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use candle_core::{Device, Tensor};
use serde::{Deserialize, Serialize};

use crate::checkpoint::{self, CheckpointError, Manifest};
use crate::init::{ParamStore, frozen_var_builder};
use crate::model::{Conditions, ModelConfig, TrajectoryModel};
use crate::sampler::{HybridConfig, SamplerState};
use crate::train::{RGB_SHAPE, TRAJ_DIM, TRAJ_STEPS, VM_SHAPE};
use crate::vae::{VaeConfig, VmVae};
use crate::video::{ConvBackbone, ConvBackboneConfig, VideoBackbone as _};

/// `model.json`'s `format` value.
pub const BUNDLE_FORMAT: &str = "egonav-model";
/// `model.json`'s `version` value.
pub const BUNDLE_VERSION: u32 = 1;
/// The manifest's file name in a model directory.
pub const BUNDLE_MANIFEST: &str = "model.json";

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
    pub video: Option<String>,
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

/// One loaded part: where it came from and its checkpoint manifest.
#[derive(Debug, Clone)]
pub struct PartInfo {
    /// The checkpoint manifest file.
    pub manifest_path: PathBuf,
    /// Its manifest.
    pub manifest: Manifest,
    /// Parameters (scalars).
    pub params: usize,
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
    if manifest.kind != kind {
        return Err(BundleError::Field {
            path: manifest_path,
            field: "kind".into(),
            reason: format!("expected {kind:?}, found {:?}", manifest.kind),
        });
    }
    let value = manifest.config.get(field).cloned().ok_or_else(|| BundleError::Field {
        path: manifest_path.clone(),
        field: format!("config.{field}"),
        reason: "missing".into(),
    })?;
    let cfg: C = serde_json::from_value(value).map_err(|e| BundleError::Field {
        path: manifest_path.clone(),
        field: format!("config.{field}"),
        reason: e.to_string(),
    })?;
    let has_ema = tensors.keys().any(|k| k.starts_with("ema."));
    let prefix = if has_ema { "ema." } else { "model." };
    let weights: HashMap<String, Tensor> = tensors
        .iter()
        .filter_map(|(k, v)| k.strip_prefix(prefix).map(|s| (s.to_string(), v.clone())))
        .collect();
    let params = weights.values().map(Tensor::elem_count).sum();
    Ok((cfg, weights, PartInfo { manifest_path, manifest, params }))
}

/// Maps a network-construction error (a missing or misshapen tensor) to the part's tensor file.
fn build_err(info: &PartInfo) -> impl Fn(candle_core::Error) -> BundleError + '_ {
    move |e| BundleError::Field {
        path: info.manifest_path.with_extension("safetensors"),
        field: "tensors".into(),
        reason: e.to_string(),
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

/// The diffusion model (inference weights) of the latest `diffusion-*` checkpoint in `dir`.
pub fn load_diffusion(dir: &Path) -> Result<(TrajectoryModel, PartInfo), BundleError> {
    let (cfg, w, info) = load_part::<ModelConfig>(dir, "diffusion", "model")?;
    let m = TrajectoryModel::new(&cfg, frozen_var_builder(w, &Device::Cpu)).map_err(build_err(&info))?;
    Ok((m, info))
}

/// Checks that frozen encoders fit a diffusion configuration: the VAE's latent grid against the
/// VM adapter, the backbone's token width against the video adapter. `Err` says what differs.
pub fn check_encoders(
    cfg: &ModelConfig,
    vae: Option<&VaeConfig>,
    backbone: Option<&ConvBackboneConfig>,
) -> Result<(), String> {
    match (&cfg.vm_adapter, vae) {
        (Some(a), Some(v)) => {
            let (c, h, w) = v.latent_shape();
            if (a.rows, a.cols, a.in_dim) != (h, w, c) {
                return Err(format!(
                    "the VAE's latent grid is {h}×{w}×{c}, the VM adapter expects {}×{}×{}",
                    a.rows, a.cols, a.in_dim
                ));
            }
        }
        (Some(_), None) => return Err("the model has a VM adapter but no VAE is given".into()),
        (None, _) => {}
    }
    match (&cfg.video_adapter, backbone) {
        (Some(a), Some(b)) if a.in_dim != b.out_dim => Err(format!(
            "the video backbone's tokens are {}-d, the video adapter expects {}",
            b.out_dim, a.in_dim
        )),
        (Some(_), None) => Err("the model has a video adapter but no video backbone is given".into()),
        _ => Ok(()),
    }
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
    /// The video backbone, if the model uses video.
    pub video: Option<ConvBackbone>,
    /// Where each part came from, by part name (`diffusion`, `vae`, `video`).
    pub parts: Vec<(String, PartInfo)>,
}

fn manifest_field(path: &Path, field: &str, reason: impl Into<String>) -> BundleError {
    BundleError::Field { path: path.to_path_buf(), field: field.into(), reason: reason.into() }
}

impl ModelBundle {
    /// Reads and validates `dir/model.json` alone.
    pub fn read_manifest(dir: &Path) -> Result<BundleManifest, BundleError> {
        let path = dir.join(BUNDLE_MANIFEST);
        let text = std::fs::read(&path).map_err(|source| BundleError::Io { path: path.clone(), source })?;
        let m: BundleManifest = serde_json::from_slice(&text).map_err(|e| {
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
        if s.samples == 0 {
            return Err(manifest_field(&path, "sampler.samples", "must be at least 1"));
        }
        if s.ddim_steps + s.ddpm_steps == 0 {
            return Err(manifest_field(
                &path,
                "sampler.ddim_steps",
                "ddim_steps + ddpm_steps must be at least 1",
            ));
        }
        if let Some(g) = s.guidance
            && !g.is_finite()
        {
            return Err(manifest_field(&path, "sampler.guidance", format!("{g} is not finite")));
        }
        for (field, part) in [
            ("parts.diffusion", Some(&m.parts.diffusion)),
            ("parts.vae", m.parts.vae.as_ref()),
            ("parts.video", m.parts.video.as_ref()),
        ] {
            if let Some(p) = part
                && (p.is_empty() || Path::new(p).is_absolute() || p.contains(".."))
            {
                return Err(manifest_field(
                    &path,
                    field,
                    format!("{p:?} is not a folder inside the model directory"),
                ));
            }
        }
        Ok(m)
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
        let video = match (&cfg.video_adapter, &manifest.parts.video) {
            (Some(_), Some(p)) => {
                let (v, info) = load_video_backbone(&dir.join(p))?;
                parts.push(("video".into(), info));
                Some(v)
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
        let field = if vae.is_some() && cfg.video_adapter.is_none() { "parts.vae" } else { "parts" };
        check_encoders(&cfg, vae.as_ref().map(VmVae::config), video.as_ref().map(ConvBackbone::config))
            .map_err(|r| manifest_field(&mpath, field, r))?;
        Ok(Self { dir: dir.to_path_buf(), manifest, model, vae, video, parts })
    }

    /// Writes a model directory `out` from training folders: the inference weights of the latest
    /// checkpoint of each (`diffusion`, and `vae` / `video` when the model uses them), then
    /// `model.json`, then loads the result back to check it.
    pub fn assemble(
        out: &Path,
        name: &str,
        diffusion: &Path,
        vae: Option<&Path>,
        video: Option<&Path>,
        sampler: SamplerDefaults,
    ) -> Result<Self, BundleError> {
        let copy = |src: &Path, kind: &str| -> Result<(), BundleError> {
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
            checkpoint::save(&out.join(kind), &ckpt, kind, m.step, m.config, &weights)?;
            Ok(())
        };
        copy(diffusion, "diffusion")?;
        if let Some(v) = vae {
            copy(v, "vae")?;
        }
        if let Some(v) = video {
            copy(v, "video")?;
        }
        let manifest = BundleManifest {
            format: BUNDLE_FORMAT.into(),
            version: BUNDLE_VERSION,
            name: name.into(),
            parts: BundleParts {
                diffusion: "diffusion".into(),
                vae: vae.map(|_| "vae".into()),
                video: video.map(|_| "video".into()),
            },
            sampler,
        };
        Self::write_manifest(out, &manifest)?;
        Self::load(out)
    }

    /// Writes a model directory `out` with seeded random weights for the given parts (tests,
    /// shape checks and latency benchmarks: such a model predicts nothing useful). The VAE and
    /// backbone must be given exactly when the model has a VM / video adapter.
    pub fn random(
        out: &Path,
        name: &str,
        model: &ModelConfig,
        vae: Option<&VaeConfig>,
        backbone: Option<&ConvBackboneConfig>,
        seed: u64,
        sampler: SamplerDefaults,
    ) -> Result<Self, BundleError> {
        check_encoders(model, vae, backbone)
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
        if let Some(b) = backbone {
            save("video", "backbone", to_json(b), &|s| ConvBackbone::new(b, s.var_builder()).map(|_| ()))?;
        }
        let manifest = BundleManifest {
            format: BUNDLE_FORMAT.into(),
            version: BUNDLE_VERSION,
            name: name.into(),
            parts: BundleParts {
                diffusion: "diffusion".into(),
                vae: vae.map(|_| "vae".into()),
                video: backbone.map(|_| "video".into()),
            },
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
        checkpoint::write_atomic(&path, &json)?;
        Ok(())
    }

    /// Whether the model has (and the bundle carries) a video branch.
    pub fn has_video(&self) -> bool {
        self.video.is_some()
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
        if inputs.past.len() != TRAJ_STEPS * TRAJ_DIM {
            candle_core::bail!(
                "past trajectory: {} values, expected {}",
                inputs.past.len(),
                TRAJ_STEPS * TRAJ_DIM
            );
        }
        let past = Tensor::from_slice(inputs.past, (1, TRAJ_STEPS, TRAJ_DIM), &dev)?;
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

    /// Tiny parts saved as training folders (with optimiser state), then assembled.
    fn tiny_bundle(root: &Path) -> ModelBundle {
        let dev = Device::Cpu;
        let (cfg, vae_cfg, bb_cfg) = tiny_configs();
        let save = |kind: &str, field: &str, config: serde_json::Value, build: &dyn Fn(&ParamStore)| {
            let store = ParamStore::new(3, &dev);
            build(&store);
            let state = TrainState::new(store, 0.99, kind).unwrap();
            state.save(&root.join(kind), serde_json::json!({ field: config })).unwrap();
        };
        save("diffusion", "model", serde_json::to_value(&cfg).unwrap(), &|s| {
            TrajectoryModel::new(&cfg, s.var_builder()).unwrap();
        });
        save("vae", "vae", serde_json::to_value(&vae_cfg).unwrap(), &|s| {
            VmVae::new(&vae_cfg, s.var_builder()).unwrap();
        });
        save("video", "backbone", serde_json::to_value(&bb_cfg).unwrap(), &|s| {
            ConvBackbone::new(&bb_cfg, s.var_builder()).unwrap();
        });
        ModelBundle::assemble(
            &root.join("model"),
            "tiny",
            &root.join("diffusion"),
            Some(&root.join("vae")),
            Some(&root.join("video")),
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
            Some(&bb_cfg),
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
        let wide = ConvBackboneConfig { out_dim: 32, ..bb_cfg };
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
        // The bench preset's video adapter takes the bench conv backbone's tokens.
        check_encoders(&cfg, Some(&VaeConfig::bench()), Some(&ConvBackboneConfig::bench())).unwrap();
        let wide = ConvBackboneConfig { out_dim: 32, ..ConvBackboneConfig::bench() };
        assert!(check_encoders(&cfg, Some(&VaeConfig::bench()), Some(&wide)).unwrap_err().contains("32"));
        let tall = VaeConfig { crop_rows: 180, ..VaeConfig::bench() };
        assert!(check_encoders(&cfg, Some(&tall), Some(&ConvBackboneConfig::bench())).is_err());
        assert!(check_encoders(&cfg.clone().trajectory_only(), None, None).is_ok());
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
}
