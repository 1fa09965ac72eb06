//! Writing a model directory: packing the latest checkpoints of training folders (and DINOv3
//! weights, referenced or copied), or seeded random weights for tests and benchmarks.

use std::collections::HashMap;
use std::path::{Component, Path, PathBuf};

use candle_core::{Device, Tensor};
use serde::Serialize;

use super::fit::check_video;
use super::load::open_dinov3;
use super::{
    BUNDLE_FORMAT, BUNDLE_MANIFEST, BUNDLE_VERSION, BundleError, BundleManifest, BundleParts, DINOV3_COPY,
    DinoPart, ModelBundle, SamplerDefaults, VideoPart, check_encoders, manifest_field,
};
use crate::checkpoint::{self, CheckpointError, Manifest};
use crate::init::ParamStore;
use crate::model::{ModelConfig, TrajectoryModel};
use crate::vae::{VaeConfig, VmVae};
use crate::video::{BackboneConfig, ConvBackbone};
use crate::vit::{self, DinoConfig};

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
}

/// A part configuration as JSON (plain data: serialising cannot fail).
fn to_json<T: Serialize>(v: &T) -> serde_json::Value {
    serde_json::to_value(v).unwrap_or(serde_json::Value::Null)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bundle::fixtures::{
        diffusion_and_vae_folders, read_json, rgb_frame, tiny_bundle, tiny_configs, tiny_dino,
        write_dino_weights,
    };
    use crate::bundle::{ConditionInputs, SampleOptions};
    use crate::video::{BackboneKind, ConvBackboneConfig};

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
    fn relative_paths_between_folders() {
        let r = |a: &str, b: &str| relative_path(Path::new(a), Path::new(b));
        assert_eq!(r("/w/models/dino", "/w/weights/d.safetensors"), Path::new("../../weights/d.safetensors"));
        assert_eq!(r("/w/models/dino", "/w/models/dino/d.safetensors"), Path::new("d.safetensors"));
        assert_eq!(r("/a", "/b/c"), Path::new("../b/c"));
    }
}
