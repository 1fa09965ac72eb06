//! Video branch backbones: the interface (RGB 240×432 → 15×27 token grid), the small
//! convolutional backbone that trains on our own data, so the bench has a working video branch
//! without DINOv3 weights (DINOv3 ViT-S/16 itself is in [`crate::vit`]), and [`Backbone`], either
//! of the two, as a model directory holds it.
//!
//! The conv backbone is pretrained to predict, per token, the depth and the semantic class
//! distribution of the VM's forward sector (the camera's view: what DINOv3 features are good at),
//! then frozen like DINOv3, so its tokens can be cached.

use candle_core::{Module as _, Result, Tensor};
use candle_nn::VarBuilder;
use serde::{Deserialize, Serialize};

use egonav_core::{VIDEO_FRAME_HEIGHT, VIDEO_FRAME_WIDTH};

use crate::nn::{self, Linear};
use crate::vit::{DinoConfig, DinoV3};

/// Token grid rows (240 / 16).
pub const GRID_ROWS: usize = 15;
/// Token grid columns (432 / 16).
pub const GRID_COLS: usize = 27;

/// A frozen image backbone for the video branch.
pub trait VideoBackbone {
    /// RGB `[B, 3, 240, 432]` in `[0, 1]` → tokens `[B, 15, 27, token_dim]` (channels last).
    fn tokens(&self, rgb: &Tensor) -> Result<Tensor>;
    /// Width of one token.
    fn token_dim(&self) -> usize;
}

/// Widths of the conv backbone.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConvBackboneConfig {
    /// Channels after the 4×4 patch stem, the first and the second 2×2 merge.
    pub widths: [usize; 3],
    /// Token width.
    pub out_dim: usize,
}

impl ConvBackboneConfig {
    /// Bench preset.
    pub fn bench() -> Self {
        Self { widths: [16, 32, 64], out_dim: 64 }
    }
}

/// Stride-16 conv backbone: 4×4/4 stem, two 2×2/2 merges, a 3×3 conv, and a token projection.
#[derive(Debug, Clone)]
pub struct ConvBackbone {
    cfg: ConvBackboneConfig,
    stem: candle_nn::Conv2d,
    merge1: candle_nn::Conv2d,
    merge2: candle_nn::Conv2d,
    mix: candle_nn::Conv2d,
    proj: Linear,
    /// Pretraining head: depth (1) + semantic logits (8) per token.
    head: Linear,
}

fn conv2d(cin: usize, cout: usize, k: usize, stride: usize, vb: VarBuilder<'_>) -> Result<candle_nn::Conv2d> {
    let b = 1.0 / ((cin * k * k) as f64).sqrt();
    let init = candle_nn::Init::Uniform { lo: -b, up: b };
    let w = vb.get_with_hints((cout, cin, k, k), "weight", init)?;
    let bias = vb.get_with_hints(cout, "bias", init)?;
    // Padding stays 0 (candle's conv backward is fast only unpadded); callers pad explicitly.
    let cfg = candle_nn::Conv2dConfig { stride, ..Default::default() };
    Ok(candle_nn::Conv2d::new(w, Some(bias), cfg))
}

/// Explicit zero padding of 1 on both spatial axes of `[B, C, H, W]`.
pub(crate) fn pad1(x: &Tensor) -> Result<Tensor> {
    x.pad_with_zeros(2, 1, 1)?.pad_with_zeros(3, 1, 1)
}

impl ConvBackbone {
    /// Builds the backbone.
    pub fn new(cfg: &ConvBackboneConfig, vb: VarBuilder<'_>) -> Result<Self> {
        let [w0, w1, w2] = cfg.widths;
        Ok(Self {
            cfg: cfg.clone(),
            stem: conv2d(3, w0, 4, 4, vb.pp("stem"))?,
            merge1: conv2d(w0, w1, 2, 2, vb.pp("merge1"))?,
            merge2: conv2d(w1, w2, 2, 2, vb.pp("merge2"))?,
            mix: conv2d(w2, w2, 3, 1, vb.pp("mix"))?,
            proj: nn::linear(w2, cfg.out_dim, vb.pp("proj"))?,
            head: nn::linear(cfg.out_dim, 1 + egonav_core::SemanticClass::COUNT, vb.pp("head"))?,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &ConvBackboneConfig {
        &self.cfg
    }

    /// Pretraining prediction per token: `[B, 15, 27, 9]` (depth / 10 m, then 8 class logits).
    pub fn pretrain_head(&self, tokens: &Tensor) -> Result<Tensor> {
        self.head.forward(&nn::mish_act(tokens)?)
    }
}

impl VideoBackbone for ConvBackbone {
    fn tokens(&self, rgb: &Tensor) -> Result<Tensor> {
        let (_, c, h, w) = rgb.dims4()?;
        if (c, h, w) != (3, VIDEO_FRAME_HEIGHT, VIDEO_FRAME_WIDTH) {
            candle_core::bail!(
                "conv backbone: expected [B, 3, {VIDEO_FRAME_HEIGHT}, {VIDEO_FRAME_WIDTH}], got {:?}",
                rgb.dims()
            );
        }
        let x = nn::mish_act(&self.stem.forward(&(rgb - 0.5)?)?)?;
        let x = nn::mish_act(&self.merge1.forward(&x)?)?;
        let x = nn::mish_act(&self.merge2.forward(&x)?)?;
        let x = (&x + nn::mish_act(&self.mix.forward(&pad1(&x)?)?)?)?;
        self.proj.forward(&x.permute((0, 2, 3, 1))?.contiguous()?)
    }

    fn token_dim(&self) -> usize {
        self.cfg.out_dim
    }
}

/// Which network a video backbone is (`model.json` names it `conv` or `dinov3`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum BackboneKind {
    /// The small conv backbone ([`ConvBackbone`]), trained on our own data.
    #[serde(rename = "conv")]
    Conv,
    /// DINOv3 ([`DinoV3`]) with the official (or any compatible) weights.
    #[serde(rename = "dinov3")]
    DinoV3,
}

impl BackboneKind {
    /// The name `model.json` and the CLI use.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Conv => "conv",
            Self::DinoV3 => "dinov3",
        }
    }
}

impl std::fmt::Display for BackboneKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The configuration of either backbone.
#[derive(Debug, Clone, PartialEq)]
pub enum BackboneConfig {
    /// The conv backbone.
    Conv(ConvBackboneConfig),
    /// DINOv3.
    DinoV3(DinoConfig),
}

impl BackboneConfig {
    /// Which backbone.
    pub fn kind(&self) -> BackboneKind {
        match self {
            Self::Conv(_) => BackboneKind::Conv,
            Self::DinoV3(_) => BackboneKind::DinoV3,
        }
    }

    /// Width of one token.
    pub fn token_dim(&self) -> usize {
        match self {
            Self::Conv(c) => c.out_dim,
            Self::DinoV3(c) => c.hidden_size,
        }
    }
}

/// A frozen video backbone of either kind.
#[derive(Debug, Clone)]
pub enum Backbone {
    /// The conv backbone.
    Conv(ConvBackbone),
    /// DINOv3.
    DinoV3(DinoV3),
}

impl Backbone {
    /// Which backbone.
    pub fn kind(&self) -> BackboneKind {
        match self {
            Self::Conv(_) => BackboneKind::Conv,
            Self::DinoV3(_) => BackboneKind::DinoV3,
        }
    }

    /// Its configuration.
    pub fn config(&self) -> BackboneConfig {
        match self {
            Self::Conv(b) => BackboneConfig::Conv(b.config().clone()),
            Self::DinoV3(b) => BackboneConfig::DinoV3(b.config().clone()),
        }
    }
}

impl VideoBackbone for Backbone {
    fn tokens(&self, rgb: &Tensor) -> Result<Tensor> {
        match self {
            Self::Conv(b) => b.tokens(rgb),
            Self::DinoV3(b) => b.tokens(rgb),
        }
    }

    fn token_dim(&self) -> usize {
        match self {
            Self::Conv(b) => b.token_dim(),
            Self::DinoV3(b) => b.token_dim(),
        }
    }
}

/// Pretraining targets from a VM `[B, 5, 180, 360]` (channels first): the forward sector
/// (87° × 58° around column 180, row 90) pooled to 15 × 27 cells → `([B, 15, 27] depth / 10 m,
/// [B, 15, 27] majority class index)`.
pub fn forward_view_targets(vm: &Tensor) -> Result<(Tensor, Tensor)> {
    let (b, c, h, w) = vm.dims4()?;
    if c != 5 || h != 180 || w != 360 {
        candle_core::bail!("forward_view_targets: VM must be [B, 5, 180, 360], got {:?}", vm.dims());
    }
    let data: Vec<f32> = vm.flatten_all()?.to_vec1()?;
    let (r0, rows) = (90 - 29, 58);
    let (c0, cols) = (180 - 43, 87);
    let mut depth = vec![0f32; b * GRID_ROWS * GRID_COLS];
    let mut class = vec![0u32; b * GRID_ROWS * GRID_COLS];
    let plane = h * w;
    for bi in 0..b {
        for gr in 0..GRID_ROWS {
            for gc in 0..GRID_COLS {
                let (ra, rb) = (r0 + gr * rows / GRID_ROWS, r0 + (gr + 1) * rows / GRID_ROWS);
                let (ca, cb) = (c0 + gc * cols / GRID_COLS, c0 + (gc + 1) * cols / GRID_COLS);
                let mut sum = 0f32;
                let mut n = 0usize;
                let mut hist = [0usize; egonav_core::SemanticClass::COUNT];
                for r in ra..rb.max(ra + 1) {
                    for col in ca..cb.max(ca + 1) {
                        let base = bi * 5 * plane + r * w + col;
                        let d = data[base + 3 * plane];
                        if d > 0.0 {
                            sum += d;
                            n += 1;
                        }
                        let s = data[base + 4 * plane].round().clamp(0.0, 7.0) as usize;
                        hist[s] += 1;
                    }
                }
                let i = (bi * GRID_ROWS + gr) * GRID_COLS + gc;
                depth[i] = if n > 0 { sum / n as f32 / 10.0 } else { 0.0 };
                class[i] = hist.iter().enumerate().max_by_key(|(_, v)| **v).map_or(7, |(k, _)| k as u32);
            }
        }
    }
    let dev = vm.device();
    Ok((
        Tensor::from_vec(depth, (b, GRID_ROWS, GRID_COLS), dev)?,
        Tensor::from_vec(class, (b, GRID_ROWS, GRID_COLS), dev)?,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::init::ParamStore;
    use candle_core::{DType, Device};

    #[test]
    fn conv_backbone_grid_and_targets() {
        let dev = Device::Cpu;
        let store = ParamStore::new(5, &dev);
        let bb = ConvBackbone::new(&ConvBackboneConfig::bench(), store.var_builder()).unwrap();
        let rgb = Tensor::full(0.3f32, (2, 3, 240, 432), &dev).unwrap();
        let tokens = bb.tokens(&rgb).unwrap();
        assert_eq!(tokens.dims(), &[2, 15, 27, 64]);
        assert_eq!(bb.pretrain_head(&tokens).unwrap().dims(), &[2, 15, 27, 9]);
        assert!(bb.tokens(&Tensor::zeros((1, 3, 240, 430), DType::F32, &dev).unwrap()).is_err());

        // A VM with depth 4 m and class 3 (wall) everywhere in front.
        let mut vm = vec![0f32; 5 * 180 * 360];
        for i in 0..180 * 360 {
            vm[3 * 180 * 360 + i] = 4.0;
            vm[4 * 180 * 360 + i] = 3.0;
        }
        let vm = Tensor::from_vec(vm, (1, 5, 180, 360), &dev).unwrap();
        let (d, c) = forward_view_targets(&vm).unwrap();
        assert_eq!(d.dims(), &[1, 15, 27]);
        let d: Vec<f32> = d.flatten_all().unwrap().to_vec1().unwrap();
        assert!(d.iter().all(|v| (v - 0.4).abs() < 1e-6));
        let c: Vec<u32> = c.flatten_all().unwrap().to_vec1().unwrap();
        assert!(c.iter().all(|&v| v == 3));
    }
}
