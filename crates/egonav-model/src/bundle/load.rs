//! Loading a model directory and its parts: checkpoint folders, DINOv3 weights checked against
//! their recorded size and checksum, and the fit of each part to the diffusion model.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use candle_core::{Device, Tensor};

use super::fit::{check_vae, check_video};
use super::{BUNDLE_MANIFEST, BundleError, DinoPart, ModelBundle, VideoPart, manifest_field};
use crate::checkpoint::{self, Manifest};
use crate::init::frozen_var_builder;
use crate::model::{ModelConfig, TrajectoryModel};
use crate::vae::{VaeConfig, VmVae};
use crate::video::{Backbone, ConvBackbone, ConvBackboneConfig};
use crate::vit::{self, DinoConfig, DinoV3};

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
pub(super) struct WeightsFile {
    path: PathBuf,
    pub(super) bytes: Vec<u8>,
    pub(super) fnv1a: String,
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
pub(super) fn open_dinov3(
    weights: &Path,
    cfg: &DinoConfig,
) -> Result<(WeightsFile, DinoV3, PartInfo), BundleError> {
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

impl ModelBundle {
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
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bundle::fixtures::{
        diffusion_and_vae_folders, read_json, tiny_bundle, tiny_configs, tiny_dino, write_dino_weights,
    };
    use crate::bundle::{BundleManifest, DINOV3_COPY, SamplerDefaults, VideoSource};
    use crate::video::BackboneConfig;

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
}
