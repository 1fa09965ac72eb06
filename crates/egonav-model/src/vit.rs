//! DINOv3 ViT (Siméoni et al., "DINOv3", 2025), the frozen video backbone of the paper
//! (ViT-S/16: patch 16, width 384, 12 blocks, 6 heads, 4 register tokens, RoPE on patch tokens,
//! LayerScale). Follows `transformers`' `DINOv3ViTModel` (`models/dinov3_vit/modeling_dinov3_vit.py`)
//! and loads its safetensors names, or the original `facebookresearch/dinov3` names (`blocks.*`,
//! fused `qkv`, `storage_tokens`, `ls1.gamma`), which [`canonical_weights`] renames.
//!
//! Inference only (no training path). Input to [`VideoBackbone::tokens`]: RGB in [0, 1]; the
//! ImageNet normalisation DINOv3 was trained with is applied here.

use std::collections::HashMap;

use candle_core::{D, DType, Device, Module as _, Result, Tensor};
use candle_nn::VarBuilder;
use serde::{Deserialize, Serialize};

use crate::nn::{self, Linear};
use crate::video::VideoBackbone;

/// Resolved DINOv3 ViT configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DinoConfig {
    /// Patch size.
    pub patch_size: usize,
    /// Token width.
    pub hidden_size: usize,
    /// Blocks.
    pub num_layers: usize,
    /// Attention heads.
    pub num_heads: usize,
    /// MLP width.
    pub intermediate_size: usize,
    /// Register ("storage") tokens.
    pub num_register_tokens: usize,
    /// RoPE base.
    pub rope_theta: f64,
    /// Layer-norm epsilon.
    pub layer_norm_eps: f64,
    /// Bias on the query projection.
    pub query_bias: bool,
    /// Bias on the key projection (masked to zero in the released models).
    pub key_bias: bool,
    /// Bias on the value projection.
    pub value_bias: bool,
    /// Bias on the output projection.
    pub proj_bias: bool,
    /// Biases in the MLP.
    pub mlp_bias: bool,
}

impl DinoConfig {
    /// ViT-S/16 (`facebook/dinov3-vits16-pretrain-lvd1689m`, its `config.json`).
    pub fn vit_small_patch16() -> Self {
        Self {
            patch_size: 16,
            hidden_size: 384,
            num_layers: 12,
            num_heads: 6,
            intermediate_size: 1536,
            num_register_tokens: 4,
            rope_theta: 100.0,
            layer_norm_eps: 1e-5,
            query_bias: true,
            key_bias: false,
            value_bias: true,
            proj_bias: true,
            mlp_bias: true,
        }
    }

    /// Checks that the configuration can serve as the video backbone (patch 16, so 240 × 432
    /// gives the 15 × 27 grid; a head width RoPE can split in four). `Err` is (field, reason).
    pub fn validate(&self) -> std::result::Result<(), (&'static str, String)> {
        let grid = egonav_core::VIDEO_FRAME_HEIGHT / crate::video::GRID_ROWS;
        if self.patch_size != grid {
            return Err((
                "patch_size",
                format!(
                    "{}, but the video branch needs patch {grid} ({} × {} pixels → {} × {} tokens)",
                    self.patch_size,
                    egonav_core::VIDEO_FRAME_HEIGHT,
                    egonav_core::VIDEO_FRAME_WIDTH,
                    crate::video::GRID_ROWS,
                    crate::video::GRID_COLS
                ),
            ));
        }
        if self.hidden_size == 0 {
            return Err(("hidden_size", "must be at least 1".into()));
        }
        if self.num_layers == 0 {
            return Err(("num_layers", "must be at least 1".into()));
        }
        if self.intermediate_size == 0 {
            return Err(("intermediate_size", "must be at least 1".into()));
        }
        if self.num_heads == 0
            || !self.hidden_size.is_multiple_of(self.num_heads)
            || !(self.hidden_size / self.num_heads).is_multiple_of(4)
        {
            return Err((
                "num_heads",
                format!(
                    "{} heads do not split width {} into heads whose width is a multiple of 4 (RoPE)",
                    self.num_heads, self.hidden_size
                ),
            ));
        }
        if !(self.rope_theta.is_finite() && self.rope_theta > 0.0) {
            return Err(("rope_theta", format!("{} is not a positive number", self.rope_theta)));
        }
        if !(self.layer_norm_eps.is_finite() && self.layer_norm_eps > 0.0) {
            return Err(("layer_norm_eps", format!("{} is not a positive number", self.layer_norm_eps)));
        }
        Ok(())
    }
}

/// `config.json` of a `transformers` DINOv3 ViT (only the fields this model needs).
#[derive(Debug, Clone, Deserialize)]
pub struct DinoFileConfig {
    #[serde(default = "d_patch")]
    patch_size: usize,
    #[serde(default = "d_hidden")]
    hidden_size: usize,
    #[serde(default = "d_layers")]
    num_hidden_layers: usize,
    #[serde(default = "d_heads")]
    num_attention_heads: usize,
    #[serde(default = "d_inter")]
    intermediate_size: usize,
    #[serde(default)]
    num_register_tokens: usize,
    #[serde(default = "d_theta")]
    rope_theta: f64,
    #[serde(default = "d_eps")]
    layer_norm_eps: f64,
    #[serde(default = "d_true")]
    query_bias: bool,
    #[serde(default)]
    key_bias: bool,
    #[serde(default = "d_true")]
    value_bias: bool,
    #[serde(default = "d_true")]
    proj_bias: bool,
    #[serde(default = "d_true")]
    mlp_bias: bool,
    #[serde(default)]
    use_gated_mlp: bool,
    #[serde(default = "d_act")]
    hidden_act: String,
}

fn d_patch() -> usize {
    16
}
fn d_hidden() -> usize {
    384
}
fn d_layers() -> usize {
    12
}
fn d_heads() -> usize {
    6
}
fn d_inter() -> usize {
    1536
}
fn d_theta() -> f64 {
    100.0
}
fn d_eps() -> f64 {
    1e-5
}
fn d_true() -> bool {
    true
}
fn d_act() -> String {
    "gelu".into()
}

impl DinoFileConfig {
    /// Resolves the file config; gated MLPs and activations other than GELU are refused.
    pub fn into_config(self) -> Result<DinoConfig> {
        if self.use_gated_mlp || self.hidden_act != "gelu" {
            candle_core::bail!("dinov3: only the plain GELU MLP (ViT-S/B/L) is supported");
        }
        Ok(DinoConfig {
            patch_size: self.patch_size,
            hidden_size: self.hidden_size,
            num_layers: self.num_hidden_layers,
            num_heads: self.num_attention_heads,
            intermediate_size: self.intermediate_size,
            num_register_tokens: self.num_register_tokens,
            rope_theta: self.rope_theta,
            layer_norm_eps: self.layer_norm_eps,
            query_bias: self.query_bias,
            key_bias: self.key_bias,
            value_bias: self.value_bias,
            proj_bias: self.proj_bias,
            mlp_bias: self.mlp_bias,
        })
    }
}

/// Renames a checkpoint to the `transformers` names: strips a `dinov3_vit.` / `model.` prefix and
/// converts original-repository names (`blocks.N.attn.qkv`, `ls1.gamma`, `mlp.fc1`, …), splitting
/// the fused `qkv` (its key bias is masked to zero in the released models and is dropped).
pub fn canonical_weights(tensors: HashMap<String, Tensor>, hidden: usize) -> Result<HashMap<String, Tensor>> {
    let mut out = HashMap::new();
    for (name, t) in tensors {
        let name = name
            .strip_prefix("dinov3_vit.")
            .or_else(|| name.strip_prefix("model."))
            .unwrap_or(&name)
            .to_string();
        if name.contains("bias_mask") || name.starts_with("rope_embed") || name.starts_with("rope_embeddings")
        {
            continue;
        }
        let renamed = match name.as_str() {
            "cls_token" => "embeddings.cls_token".to_string(),
            "mask_token" => "embeddings.mask_token".to_string(),
            "storage_tokens" => "embeddings.register_tokens".to_string(),
            _ => name
                .replace("patch_embed.proj.", "embeddings.patch_embeddings.")
                .replace("embeddings.patch_embeddings.proj.", "embeddings.patch_embeddings."),
        };
        let renamed = if let Some(rest) = renamed.strip_prefix("blocks.") {
            let rest = rest
                .replace(".attn.proj.", ".attention.o_proj.")
                .replace(".ls1.gamma", ".layer_scale1.lambda1")
                .replace(".ls2.gamma", ".layer_scale2.lambda1")
                .replace(".mlp.fc1.", ".mlp.up_proj.")
                .replace(".mlp.fc2.", ".mlp.down_proj.");
            format!("layer.{rest}")
        } else {
            renamed
        };
        if let Some(prefix) = renamed.strip_suffix(".attn.qkv.weight") {
            out.insert(format!("{prefix}.attention.q_proj.weight"), t.narrow(0, 0, hidden)?);
            out.insert(format!("{prefix}.attention.k_proj.weight"), t.narrow(0, hidden, hidden)?);
            out.insert(format!("{prefix}.attention.v_proj.weight"), t.narrow(0, 2 * hidden, hidden)?);
        } else if let Some(prefix) = renamed.strip_suffix(".attn.qkv.bias") {
            out.insert(format!("{prefix}.attention.q_proj.bias"), t.narrow(0, 0, hidden)?);
            out.insert(format!("{prefix}.attention.v_proj.bias"), t.narrow(0, 2 * hidden, hidden)?);
        } else {
            out.insert(renamed, t);
        }
    }
    Ok(out)
}

fn linear_opt(in_dim: usize, out_dim: usize, bias: bool, vb: VarBuilder<'_>) -> Result<Linear> {
    if bias { nn::linear(in_dim, out_dim, vb) } else { nn::linear_no_bias(in_dim, out_dim, vb) }
}

#[derive(Debug, Clone)]
struct Block {
    norm1: candle_nn::LayerNorm,
    q: Linear,
    k: Linear,
    v: Linear,
    o: Linear,
    ls1: Tensor,
    norm2: candle_nn::LayerNorm,
    up: Linear,
    down: Linear,
    ls2: Tensor,
}

/// DINOv3 ViT (weights only).
#[derive(Debug, Clone)]
pub struct DinoV3 {
    cfg: DinoConfig,
    patch: candle_nn::Conv2d,
    cls: Tensor,
    registers: Option<Tensor>,
    blocks: Vec<Block>,
    norm: candle_nn::LayerNorm,
}

impl DinoV3 {
    /// Builds the model from `transformers`-named weights (see [`canonical_weights`]).
    pub fn new(cfg: &DinoConfig, vb: VarBuilder<'_>) -> Result<Self> {
        let d = cfg.hidden_size;
        let e = vb.pp("embeddings");
        // The hints only matter for random weights ([`random_weights`]); loaded weights ignore them.
        let b = 1.0 / ((3 * cfg.patch_size * cfg.patch_size) as f64).sqrt();
        let patch_init = candle_nn::Init::Uniform { lo: -b, up: b };
        let token_init = candle_nn::Init::Randn { mean: 0.0, stdev: 0.02 };
        let scale_init = candle_nn::Init::Const(1.0);
        let pw = e.pp("patch_embeddings").get_with_hints(
            (d, 3, cfg.patch_size, cfg.patch_size),
            "weight",
            patch_init,
        )?;
        let pb = e.pp("patch_embeddings").get_with_hints(d, "bias", patch_init)?;
        let conv_cfg = candle_nn::Conv2dConfig { stride: cfg.patch_size, ..Default::default() };
        let ln = |vb: VarBuilder<'_>| candle_nn::layer_norm(d, cfg.layer_norm_eps, vb);
        let mut blocks = Vec::with_capacity(cfg.num_layers);
        for i in 0..cfg.num_layers {
            let b = vb.pp(format!("layer.{i}"));
            let a = b.pp("attention");
            blocks.push(Block {
                norm1: ln(b.pp("norm1"))?,
                q: linear_opt(d, d, cfg.query_bias, a.pp("q_proj"))?,
                k: linear_opt(d, d, cfg.key_bias, a.pp("k_proj"))?,
                v: linear_opt(d, d, cfg.value_bias, a.pp("v_proj"))?,
                o: linear_opt(d, d, cfg.proj_bias, a.pp("o_proj"))?,
                ls1: b.pp("layer_scale1").get_with_hints(d, "lambda1", scale_init)?,
                norm2: ln(b.pp("norm2"))?,
                up: linear_opt(d, cfg.intermediate_size, cfg.mlp_bias, b.pp("mlp").pp("up_proj"))?,
                down: linear_opt(cfg.intermediate_size, d, cfg.mlp_bias, b.pp("mlp").pp("down_proj"))?,
                ls2: b.pp("layer_scale2").get_with_hints(d, "lambda1", scale_init)?,
            });
        }
        Ok(Self {
            cfg: cfg.clone(),
            patch: candle_nn::Conv2d::new(pw, Some(pb), conv_cfg),
            cls: e.get_with_hints((1, 1, d), "cls_token", token_init)?,
            registers: if cfg.num_register_tokens > 0 {
                Some(e.get_with_hints((1, cfg.num_register_tokens, d), "register_tokens", token_init)?)
            } else {
                None
            },
            blocks,
            norm: ln(vb.pp("norm"))?,
        })
    }

    /// Loads a safetensors file (either naming) with `cfg`.
    pub fn from_safetensors(path: &std::path::Path, cfg: &DinoConfig, device: &Device) -> Result<Self> {
        let raw = candle_core::safetensors::load(path, device)
            .map_err(|e| candle_core::Error::Msg(format!("DINOv3 weights {}: {e}", path.display())))?;
        Self::from_tensors(raw, cfg, device)
    }

    /// Builds the model from a checkpoint's tensors (either naming, any float type), refusing
    /// weights with more or fewer blocks than `cfg.num_layers`.
    pub fn from_tensors(raw: HashMap<String, Tensor>, cfg: &DinoConfig, device: &Device) -> Result<Self> {
        let w = canonical_weights(raw, cfg.hidden_size)?;
        let blocks = block_count(&w);
        if blocks != cfg.num_layers {
            candle_core::bail!(
                "dinov3: the weights hold {blocks} blocks, the configuration has num_layers = {}",
                cfg.num_layers
            );
        }
        let w = w
            .into_iter()
            .map(|(k, v)| Ok((k, v.to_dtype(DType::F32)?)))
            .collect::<Result<HashMap<_, _>>>()?;
        Self::new(cfg, VarBuilder::from_tensors(w, DType::F32, device))
    }

    /// RoPE cos/sin `[h·w, head_dim]` for a patch grid (patch centres in [−1, 1] per axis).
    fn rope(&self, h: usize, w: usize, device: &Device) -> Result<(Tensor, Tensor)> {
        let hd = self.cfg.hidden_size / self.cfg.num_heads;
        let nf = hd / 4;
        let inv: Vec<f64> =
            (0..nf).map(|i| 1.0 / self.cfg.rope_theta.powf(4.0 * i as f64 / hd as f64)).collect();
        let mut cos = Vec::with_capacity(h * w * hd);
        let mut sin = Vec::with_capacity(h * w * hd);
        for r in 0..h {
            for c in 0..w {
                let y = 2.0 * (r as f64 + 0.5) / h as f64 - 1.0;
                let x = 2.0 * (c as f64 + 0.5) / w as f64 - 1.0;
                let mut angles = Vec::with_capacity(2 * nf);
                angles.extend(inv.iter().map(|f| 2.0 * std::f64::consts::PI * y * f));
                angles.extend(inv.iter().map(|f| 2.0 * std::f64::consts::PI * x * f));
                for _ in 0..2 {
                    cos.extend(angles.iter().map(|a| a.cos() as f32));
                    sin.extend(angles.iter().map(|a| a.sin() as f32));
                }
            }
        }
        Ok((Tensor::from_vec(cos, (h * w, hd), device)?, Tensor::from_vec(sin, (h * w, hd), device)?))
    }

    /// Normalised pixels `[B, 3, H, W]` → last hidden state `[B, 1 + registers + patches, D]`
    /// (after the final layer norm).
    pub fn forward(&self, pixels: &Tensor) -> Result<Tensor> {
        let (b, _, ih, iw) = pixels.dims4()?;
        let p = self.cfg.patch_size;
        let (h, w) = (ih / p, iw / p);
        let d = self.cfg.hidden_size;
        let heads = self.cfg.num_heads;
        let hd = d / heads;
        let patches = self.patch.forward(pixels)?.flatten_from(2)?.transpose(1, 2)?; // [B, N, D]
        let mut parts = vec![self.cls.broadcast_as((b, 1, d))?.contiguous()?];
        if let Some(r) = &self.registers {
            parts.push(r.broadcast_as((b, r.dim(1)?, d))?.contiguous()?);
        }
        parts.push(patches.contiguous()?);
        let mut x = Tensor::cat(&parts, 1)?;
        let t = x.dim(1)?;
        let prefix = t - h * w;
        let (cos, sin) = self.rope(h, w, pixels.device())?;
        let rope = |q: &Tensor| -> Result<Tensor> {
            let pre = q.narrow(2, 0, prefix)?;
            let pat = q.narrow(2, prefix, h * w)?;
            let x1 = pat.narrow(D::Minus1, 0, hd / 2)?;
            let x2 = pat.narrow(D::Minus1, hd / 2, hd / 2)?;
            let rot = Tensor::cat(&[&x2.neg()?, &x1], D::Minus1)?;
            let pat = (pat.broadcast_mul(&cos)? + rot.broadcast_mul(&sin)?)?;
            Tensor::cat(&[&pre, &pat], 2)
        };
        for blk in &self.blocks {
            let hn = blk.norm1.forward(&x)?;
            let split = |l: &Linear| -> Result<Tensor> {
                l.forward(&hn)?.reshape((b, t, heads, hd))?.transpose(1, 2)?.contiguous()
            };
            let q = rope(&split(&blk.q)?)?.contiguous()?;
            let k = rope(&split(&blk.k)?)?.contiguous()?;
            let v = split(&blk.v)?;
            let a = nn::attention(&q, &k, &v)?.transpose(1, 2)?.reshape((b, t, d))?;
            x = (x + blk.o.forward(&a)?.broadcast_mul(&blk.ls1)?)?;
            let hn = blk.norm2.forward(&x)?;
            let m = blk.down.forward(&blk.up.forward(&hn)?.gelu_erf()?)?;
            x = (x + m.broadcast_mul(&blk.ls2)?)?;
        }
        self.norm.forward(&x)
    }

    /// The configuration.
    pub fn config(&self) -> &DinoConfig {
        &self.cfg
    }
}

impl VideoBackbone for DinoV3 {
    fn tokens(&self, rgb: &Tensor) -> Result<Tensor> {
        let (b, _, ih, iw) = rgb.dims4()?;
        let dev = rgb.device();
        let mean = Tensor::new(&[0.485f32, 0.456, 0.406], dev)?.reshape((1, 3, 1, 1))?;
        let std = Tensor::new(&[0.229f32, 0.224, 0.225], dev)?.reshape((1, 3, 1, 1))?;
        let x = rgb.broadcast_sub(&mean)?.broadcast_div(&std)?;
        let out = self.forward(&x)?;
        let p = self.cfg.patch_size;
        let (h, w) = (ih / p, iw / p);
        let prefix = out.dim(1)? - h * w;
        out.narrow(1, prefix, h * w)?.reshape((b, h, w, self.cfg.hidden_size))
    }

    fn token_dim(&self) -> usize {
        self.cfg.hidden_size
    }
}

/// Blocks a set of `transformers`-named weights holds (one more than the highest `layer.N.`).
pub fn block_count(weights: &HashMap<String, Tensor>) -> usize {
    weights
        .keys()
        .filter_map(|k| k.strip_prefix("layer.")?.split('.').next()?.parse::<usize>().ok())
        .max()
        .map_or(0, |n| n + 1)
}

/// Seeded random weights of a configuration, `transformers`-named (tests and shape checks: such
/// a backbone sees nothing useful).
pub fn random_weights(cfg: &DinoConfig, seed: u64) -> Result<HashMap<String, Tensor>> {
    let store = crate::init::ParamStore::new(seed, &Device::Cpu);
    DinoV3::new(cfg, store.var_builder())?;
    store.snapshot()
}

/// Parameter count of a DINOv3 configuration (without building it).
pub fn param_count(cfg: &DinoConfig) -> usize {
    let d = cfg.hidden_size;
    let lin = |i: usize, o: usize, b: bool| i * o + if b { o } else { 0 };
    let block = 2 * 2 * d
        + lin(d, d, cfg.query_bias)
        + lin(d, d, cfg.key_bias)
        + lin(d, d, cfg.value_bias)
        + lin(d, d, cfg.proj_bias)
        + lin(d, cfg.intermediate_size, cfg.mlp_bias)
        + lin(cfg.intermediate_size, d, cfg.mlp_bias)
        + 2 * d;
    3 * d * cfg.patch_size * cfg.patch_size
        + d
        + 2 * d
        + cfg.num_register_tokens * d
        + cfg.num_layers * block
        + 2 * d
}
