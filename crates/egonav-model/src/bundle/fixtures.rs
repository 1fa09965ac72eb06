//! Tiny parts, training folders and model directories that the bundle tests build.

use std::path::Path;

use candle_core::Device;

use super::{ModelBundle, SamplerDefaults, VideoSource};
use crate::init::ParamStore;
use crate::model::{ModelConfig, TrajectoryModel};
use crate::train::TrainState;
use crate::vae::{VaeConfig, VmVae};
use crate::video::{ConvBackbone, ConvBackboneConfig};
use crate::vit::{self, DinoConfig};

pub(super) fn tiny_configs() -> (ModelConfig, VaeConfig, ConvBackboneConfig) {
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
pub(super) fn save_training_folder(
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
pub(super) fn diffusion_and_vae_folders(root: &Path, cfg: &ModelConfig, vae_cfg: &VaeConfig) {
    save_training_folder(root, "diffusion", "model", serde_json::to_value(cfg).unwrap(), &|s| {
        TrajectoryModel::new(cfg, s.var_builder()).unwrap();
    });
    save_training_folder(root, "vae", "vae", serde_json::to_value(vae_cfg).unwrap(), &|s| {
        VmVae::new(vae_cfg, s.var_builder()).unwrap();
    });
}

/// Tiny parts saved as training folders (with optimiser state), then assembled.
pub(super) fn tiny_bundle(root: &Path) -> ModelBundle {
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

/// A tiny DINOv3 (one block of width 16): fast on a 240 × 432 frame.
pub(super) fn tiny_dino() -> DinoConfig {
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
pub(super) fn write_dino_weights(path: &Path, cfg: &DinoConfig, seed: u64) {
    let w = vit::random_weights(cfg, seed).unwrap();
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    candle_core::safetensors::save(&w, path).unwrap();
}

pub(super) fn rgb_frame() -> Vec<f32> {
    (0..3 * 240 * 432).map(|i| (i % 11) as f32 / 11.0).collect()
}

pub(super) fn read_json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}
