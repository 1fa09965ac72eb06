//! DINOv3 against the `transformers` reference: the fixture (made by
//! `scripts/make_dinov3_fixture.py`, a tiny random-weight model) must reproduce the reference
//! `last_hidden_state` to 1e-4, from the Hugging Face names and from the original repository's
//! names. Skips, saying so, when the fixture is absent.

#![allow(clippy::unwrap_used, reason = "test code")]

use std::collections::HashMap;
use std::path::PathBuf;

use egonav_model::external::candle_core::{DType, Device, Tensor};
use egonav_model::video::VideoBackbone as _;
use egonav_model::vit::{DinoFileConfig, DinoV3, canonical_weights};

fn fixtures() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures")
}

fn max_diff(a: &Tensor, b: &Tensor) -> f32 {
    (a - b).unwrap().abs().unwrap().flatten_all().unwrap().max(0).unwrap().to_scalar().unwrap()
}

/// The fixture's weights renamed to the original facebookresearch/dinov3 layout.
fn to_original_names(hf: &HashMap<String, Tensor>, hidden: usize, layers: usize) -> HashMap<String, Tensor> {
    let mut out = HashMap::new();
    for (k, v) in hf {
        let k = k.strip_prefix("model.").unwrap_or(k);
        let name = match k {
            "embeddings.cls_token" => "cls_token".to_string(),
            "embeddings.mask_token" => "mask_token".to_string(),
            "embeddings.register_tokens" => "storage_tokens".to_string(),
            _ if k.starts_with("embeddings.patch_embeddings.") => {
                k.replace("embeddings.patch_embeddings.", "patch_embed.proj.")
            }
            _ if k.contains(".attention.q_proj")
                || k.contains(".attention.k_proj")
                || k.contains(".attention.v_proj") =>
            {
                continue;
            }
            _ => k
                .replace("layer.", "blocks.")
                .replace(".attention.o_proj.", ".attn.proj.")
                .replace(".layer_scale1.lambda1", ".ls1.gamma")
                .replace(".layer_scale2.lambda1", ".ls2.gamma")
                .replace(".mlp.up_proj.", ".mlp.fc1.")
                .replace(".mlp.down_proj.", ".mlp.fc2."),
        };
        out.insert(name, v.clone());
    }
    let dev = Device::Cpu;
    for i in 0..layers {
        let get = |n: &str| {
            hf.get(&format!("model.layer.{i}.attention.{n}"))
                .or_else(|| hf.get(&format!("layer.{i}.attention.{n}")))
                .unwrap()
                .clone()
        };
        let w = Tensor::cat(&[get("q_proj.weight"), get("k_proj.weight"), get("v_proj.weight")], 0).unwrap();
        // The released models mask the key bias to zero; store a non-zero one to prove it is dropped.
        let b = Tensor::cat(
            &[get("q_proj.bias"), Tensor::full(5f32, hidden, &dev).unwrap(), get("v_proj.bias")],
            0,
        )
        .unwrap();
        out.insert(format!("blocks.{i}.attn.qkv.weight"), w);
        out.insert(format!("blocks.{i}.attn.qkv.bias"), b);
        out.insert(
            format!("blocks.{i}.attn.qkv.bias_mask"),
            Tensor::ones(3 * hidden, DType::F32, &dev).unwrap(),
        );
    }
    out
}

#[test]
fn dinov3_matches_transformers_reference() {
    let dir = fixtures();
    let weights = dir.join("dinov3_tiny.safetensors");
    if !weights.exists() {
        eprintln!("SKIPPED: {} is absent; run scripts/make_dinov3_fixture.py", weights.display());
        return;
    }
    let dev = Device::Cpu;
    let cfg: DinoFileConfig =
        serde_json::from_str(&std::fs::read_to_string(dir.join("dinov3_tiny_config.json")).unwrap()).unwrap();
    let cfg = cfg.into_config().unwrap();
    let io =
        egonav_model::external::candle_core::safetensors::load(dir.join("dinov3_tiny_io.safetensors"), &dev)
            .unwrap();
    let (pixels, reference) = (&io["pixel_values"], &io["last_hidden_state"]);

    let model = DinoV3::from_safetensors(&weights, &cfg, &dev).unwrap();
    let out = model.forward(pixels).unwrap();
    assert_eq!(out.dims(), reference.dims());
    let d = max_diff(&out, reference);
    assert!(d < 1e-4, "HF names: max |Δ| = {d}");

    let hf = egonav_model::external::candle_core::safetensors::load(&weights, &dev).unwrap();
    let original = to_original_names(&hf, cfg.hidden_size, cfg.num_layers);
    assert!(original.contains_key("blocks.0.attn.qkv.weight") && original.contains_key("storage_tokens"));
    let vb = egonav_model::external::candle_nn::VarBuilder::from_tensors(
        canonical_weights(original, cfg.hidden_size).unwrap(),
        DType::F32,
        &dev,
    );
    let model2 = DinoV3::new(&cfg, vb).unwrap();
    let d2 = max_diff(&model2.forward(pixels).unwrap(), reference);
    assert!(d2 < 1e-4, "original names: max |Δ| = {d2}");

    // The backbone interface: RGB 240×432 → a 15×27 grid of tokens.
    let rgb = Tensor::full(0.5f32, (1, 3, 240, 432), &dev).unwrap();
    assert_eq!(model.tokens(&rgb).unwrap().dims(), &[1, 15, 27, cfg.hidden_size]);
}

#[test]
fn vit_small_has_the_published_size() {
    // DINOv3 ViT-S/16: 21.6M parameters (patch 16, width 384, 12 blocks, 4 registers).
    let n = egonav_model::vit::param_count(&egonav_model::vit::DinoConfig::vit_small_patch16());
    assert!((21_000_000..22_200_000).contains(&n), "{n}");
}
