//! Spatial VAE that encodes the visual memory (VM) into an 8×20×8 latent grid (the paper's VM
//! encoder), trained with L1 on RGB-D, cross-entropy on the semantic channel and an
//! InfoVAE-style MMD regulariser (Zhao et al., "InfoVAE", 2019), plus a small KL term.
//!
//! Input: VM `[B, 5, 180, 360]` channels first (R, G, B in [0, 1], depth in metres with 0 =
//! unobserved, semantic class index as f32). The encoder keeps the middle `crop_rows` rows (140 in
//! the authors' pipeline), pads them with "unobserved" to a multiple of 18, and downsamples ×2, ×3,
//! ×3 (strided convs with kernel = stride, no padding) to `[B, 8, rows/18, 20]`: 8 × 8 × 20 for
//! 140 rows. The decoder mirrors it with nearest upsampling + 3×3 convs; losses count only the
//! cropped rows.
//!
//! Inside, activations are channels last (`[B, H, W, C]`) and every convolution is
//! [`nn::Conv2d`] (im2col + GEMM, padding and nearest upsampling folded into the im2col pass);
//! parameter names and shapes are those of candle's `Conv2d`, so checkpoints of either load.

use candle_core::{D, DType, Result, Tensor};
use candle_nn::VarBuilder;
use serde::{Deserialize, Serialize};

use crate::nn;

/// Number of semantic classes.
const CLASSES: usize = egonav_core::SemanticClass::COUNT;
/// Depth normalisation (DESIGN §4: max range 10 m).
const DEPTH_SCALE: f64 = 10.0;

/// VAE hyper-parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VaeConfig {
    /// Middle VM rows kept (140 in the paper's pipeline; ≤ 180).
    pub crop_rows: usize,
    /// Encoder widths at 1/1, 1/2, 1/6 (and 1/18) resolution.
    pub widths: [usize; 3],
    /// Latent channels (8).
    pub latent_channels: usize,
    /// Weight of the semantic cross-entropy.
    pub ce_weight: f64,
    /// Weight of the MMD regulariser.
    pub mmd_weight: f64,
    /// Weight of the KL term (InfoVAE keeps a small one).
    pub kl_weight: f64,
}

impl VaeConfig {
    /// The bench preset.
    pub fn bench() -> Self {
        Self {
            crop_rows: 140,
            widths: [16, 32, 48],
            latent_channels: 8,
            ce_weight: 1.0,
            mmd_weight: 1.0,
            kl_weight: 1e-3,
        }
    }

    /// A wider preset for the paper-sized stack.
    pub fn paper() -> Self {
        Self { widths: [32, 64, 128], ..Self::bench() }
    }

    /// Rows after padding to a multiple of 18.
    pub fn padded_rows(&self) -> usize {
        self.crop_rows.div_ceil(18) * 18
    }

    /// Latent shape `(channels, rows, cols)`.
    pub fn latent_shape(&self) -> (usize, usize, usize) {
        (self.latent_channels, self.padded_rows() / 18, 20)
    }
}

/// The encoder's output: a diagonal Gaussian over the latent grid.
#[derive(Debug, Clone)]
pub struct DiagonalGaussian {
    /// Mean `[B, C, H, W]`.
    pub mean: Tensor,
    /// Log-variance, same shape.
    pub log_var: Tensor,
}

impl DiagonalGaussian {
    /// A reparameterised sample with standard-normal `eps` of the same shape.
    pub fn sample_with(&self, eps: &Tensor) -> Result<Tensor> {
        &self.mean + (&self.log_var * 0.5)?.exp()?.mul(eps)?
    }

    /// Mean KL divergence to N(0, I) per latent scalar.
    pub fn kl(&self) -> Result<Tensor> {
        let t = ((self.mean.sqr()? + self.log_var.exp()?)? - &self.log_var)? - 1.0;
        t?.mean_all()? * 0.5
    }
}

/// Loss terms of one VAE batch.
#[derive(Debug, Clone)]
pub struct VaeLosses {
    /// Weighted total (differentiable).
    pub total: Tensor,
    /// L1 on RGB-D (depth / 10 m).
    pub l1: f32,
    /// Semantic cross-entropy.
    pub ce: f32,
    /// MMD to N(0, I).
    pub mmd: f32,
    /// KL to N(0, I).
    pub kl: f32,
}

/// The VM VAE.
#[derive(Debug, Clone)]
pub struct VmVae {
    cfg: VaeConfig,
    enc_in: nn::Conv2d,
    enc_down1: nn::Conv2d,
    enc_mix1: nn::Conv2d,
    enc_down2: nn::Conv2d,
    enc_mix2: nn::Conv2d,
    enc_down3: nn::Conv2d,
    enc_out: nn::Conv2d,
    dec_in: nn::Conv2d,
    dec_mix: nn::Conv2d,
    dec_up1: nn::Conv2d,
    dec_up2: nn::Conv2d,
    dec_up3: nn::Conv2d,
    dec_out: nn::Conv2d,
}

/// A convolution; 3×3 kernels at stride 1 are padded by 1 ("same"), the strided ones are not.
fn conv(cin: usize, cout: usize, k: usize, stride: usize, vb: VarBuilder<'_>) -> Result<nn::Conv2d> {
    let pad = if k == 3 && stride == 1 { 1 } else { 0 };
    nn::conv2d(cin, cout, k, stride, pad, vb)
}

/// Channels first → channels last.
fn nhwc(x: &Tensor) -> Result<Tensor> {
    x.permute((0, 2, 3, 1))?.contiguous()
}

/// Channels last → channels first.
fn nchw(x: &Tensor) -> Result<Tensor> {
    x.permute((0, 3, 1, 2))?.contiguous()
}

impl VmVae {
    /// Builds the VAE.
    pub fn new(cfg: &VaeConfig, vb: VarBuilder<'_>) -> Result<Self> {
        if cfg.crop_rows == 0 || cfg.crop_rows > 180 {
            candle_core::bail!("vae: crop_rows must be in 1..=180, got {}", cfg.crop_rows);
        }
        let [w0, w1, w2] = cfg.widths;
        let lc = cfg.latent_channels;
        let e = vb.pp("encoder");
        let d = vb.pp("decoder");
        Ok(Self {
            cfg: cfg.clone(),
            enc_in: conv(4 + CLASSES, w0, 3, 1, e.pp("conv_in"))?,
            enc_down1: conv(w0, w1, 2, 2, e.pp("down1"))?,
            enc_mix1: conv(w1, w1, 3, 1, e.pp("mix1"))?,
            enc_down2: conv(w1, w2, 3, 3, e.pp("down2"))?,
            enc_mix2: conv(w2, w2, 3, 1, e.pp("mix2"))?,
            enc_down3: conv(w2, w2, 3, 3, e.pp("down3"))?,
            enc_out: conv(w2, 2 * lc, 1, 1, e.pp("conv_out"))?,
            dec_in: conv(lc, w2, 1, 1, d.pp("conv_in"))?,
            dec_mix: conv(w2, w2, 3, 1, d.pp("mix"))?,
            dec_up1: conv(w2, w2, 3, 1, d.pp("up1"))?,
            dec_up2: conv(w2, w1, 3, 1, d.pp("up2"))?,
            dec_up3: conv(w1, w0, 3, 1, d.pp("up3"))?,
            dec_out: conv(w0, 4 + CLASSES, 3, 1, d.pp("conv_out"))?,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &VaeConfig {
        &self.cfg
    }

    /// VM `[B, 5, 180, 360]` → network input `[B, 12, padded_rows, 360]` (RGB, depth/10, one-hot
    /// classes; padding rows are zero = unobserved) and the crop's first row in the padded frame.
    pub fn prepare(&self, vm: &Tensor) -> Result<(Tensor, usize)> {
        let (b, c, h, w) = vm.dims4()?;
        if c != 5 || h != 180 || w != 360 {
            candle_core::bail!("vae: VM must be [B, 5, 180, 360], got {:?}", vm.dims());
        }
        let top = (180 - self.cfg.crop_rows) / 2;
        let crop = vm.narrow(2, top, self.cfg.crop_rows)?;
        let rgb = crop.narrow(1, 0, 3)?;
        let depth = (crop.narrow(1, 3, 1)? / DEPTH_SCALE)?;
        let sem = crop.narrow(1, 4, 1)?;
        let classes = Tensor::arange(0u32, CLASSES as u32, vm.device())?
            .to_dtype(DType::F32)?
            .reshape((1, CLASSES, 1, 1))?;
        let one_hot = sem.broadcast_eq(&classes)?.to_dtype(DType::F32)?;
        let x = Tensor::cat(&[&rgb, &depth, &one_hot], 1)?;
        let pad = self.cfg.padded_rows() - self.cfg.crop_rows;
        let (pt, pb) = (pad / 2, pad - pad / 2);
        let _ = b;
        Ok((x.pad_with_zeros(2, pt, pb)?, pt))
    }

    /// Encodes a VM into the latent distribution `[B, 8, rows/18, 20]`.
    pub fn encode(&self, vm: &Tensor) -> Result<DiagonalGaussian> {
        let (x, _) = self.prepare(vm)?;
        self.encode_prepared(&x)
    }

    fn encode_prepared(&self, x: &Tensor) -> Result<DiagonalGaussian> {
        let out = self.encode_nhwc(x)?;
        let lc = self.cfg.latent_channels;
        Ok(DiagonalGaussian {
            mean: nchw(&out.narrow(3, 0, lc)?)?,
            log_var: nchw(&out.narrow(3, lc, lc)?.clamp(-10.0, 10.0)?)?,
        })
    }

    /// Encoder output `[B, rows/18, 20, 2·latent]` channels last (means, then log-variances).
    fn encode_nhwc(&self, x: &Tensor) -> Result<Tensor> {
        let f = |c: &nn::Conv2d, h: &Tensor, up: usize| c.forward_nhwc(h, up);
        let h = nn::mish_act(&f(&self.enc_in, &nhwc(x)?, 1)?)?;
        let h = nn::mish_act(&f(&self.enc_down1, &h, 1)?)?;
        let h = (&h + nn::mish_act(&f(&self.enc_mix1, &h, 1)?)?)?;
        let h = nn::mish_act(&f(&self.enc_down2, &h, 1)?)?;
        let h = (&h + nn::mish_act(&f(&self.enc_mix2, &h, 1)?)?)?;
        let h = nn::mish_act(&f(&self.enc_down3, &h, 1)?)?;
        f(&self.enc_out, &h, 1)
    }

    /// Decodes a latent into `[B, 12, padded_rows, 360]`: RGB, depth/10 (channels 0..4) and 8
    /// semantic logits.
    pub fn decode(&self, z: &Tensor) -> Result<Tensor> {
        let f = |c: &nn::Conv2d, h: &Tensor, up: usize| c.forward_nhwc(h, up);
        let h = nn::mish_act(&f(&self.dec_in, &nhwc(z)?, 1)?)?;
        let h = (&h + nn::mish_act(&f(&self.dec_mix, &h, 1)?)?)?;
        let h = nn::mish_act(&f(&self.dec_up1, &h, 3)?)?;
        let h = nn::mish_act(&f(&self.dec_up2, &h, 3)?)?;
        let h = nn::mish_act(&f(&self.dec_up3, &h, 2)?)?;
        nchw(&f(&self.dec_out, &h, 1)?)
    }

    /// The latent grid the diffusion model sees: the encoder mean, channels last
    /// `[B, rows/18, 20, 8]`.
    pub fn latent_grid(&self, vm: &Tensor) -> Result<Tensor> {
        let (x, _) = self.prepare(vm)?;
        self.encode_nhwc(&x)?.narrow(3, 0, self.cfg.latent_channels)?.contiguous()
    }

    /// Training losses for a VM batch; `eps` is standard-normal noise of the latent's shape.
    pub fn losses(&self, vm: &Tensor, eps: &Tensor) -> Result<VaeLosses> {
        let (x, top) = self.prepare(vm)?;
        let q = self.encode_prepared(&x)?;
        let z = q.sample_with(eps)?;
        let recon = self.decode(&z)?.narrow(2, top, self.cfg.crop_rows)?;
        let target = x.narrow(2, top, self.cfg.crop_rows)?;
        let l1 = (recon.narrow(1, 0, 4)? - target.narrow(1, 0, 4)?)?.abs()?.mean_all()?;
        // Cross-entropy over the class axis, composed from differentiable ops.
        let logits = recon.narrow(1, 4, CLASSES)?;
        let max = logits.max_keepdim(1)?.detach();
        let shifted = logits.broadcast_sub(&max)?;
        let lse = shifted.exp()?.sum_keepdim(1)?.log()?;
        let log_p = shifted.broadcast_sub(&lse)?;
        let ce = (log_p.mul(&target.narrow(1, 4, CLASSES)?)?.sum_keepdim(1)?.mean_all()? * -1.0)?;
        let b = z.dim(0)?;
        let flat = z.reshape((b, ()))?;
        let prior = eps.reshape((b, ()))?.detach();
        let mmd = mmd_rbf(&flat, &prior_shuffle(&prior)?)?;
        let kl = q.kl()?;
        let total = (((&l1 + (&ce * self.cfg.ce_weight)?)? + (&mmd * self.cfg.mmd_weight)?)?
            + (&kl * self.cfg.kl_weight)?)?;
        Ok(VaeLosses {
            l1: l1.to_scalar()?,
            ce: ce.to_scalar()?,
            mmd: mmd.to_scalar()?,
            kl: kl.to_scalar()?,
            total,
        })
    }
}

/// Prior samples for the MMD term: the reparameterisation noise rolled by one row, so prior and
/// posterior samples of a row are independent.
fn prior_shuffle(prior: &Tensor) -> Result<Tensor> {
    let b = prior.dim(0)?;
    if b < 2 {
        return Ok(prior.clone());
    }
    Tensor::cat(&[prior.narrow(0, 1, b - 1)?, prior.narrow(0, 0, 1)?], 0)
}

/// Biased MMD² estimate between sample sets `x` `[N, d]` and `y` `[M, d]` with an RBF kernel of
/// bandwidth² = d (InfoVAE's choice).
pub fn mmd_rbf(x: &Tensor, y: &Tensor) -> Result<Tensor> {
    let d = x.dim(D::Minus1)? as f64;
    let k = |a: &Tensor, b: &Tensor| -> Result<Tensor> {
        let aa = a.sqr()?.sum_keepdim(1)?;
        let bb = b.sqr()?.sum_keepdim(1)?.t()?;
        let ab = a.matmul(&b.t()?)?;
        let dist = (aa.broadcast_add(&bb)? - (ab * 2.0)?)?.relu()?;
        (dist * (-1.0 / d))?.exp()?.mean_all()
    };
    (k(x, x)? + k(y, y)?)? - (k(x, y)? * 2.0)?
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::init::{ParamStore, seeded_normal};
    use candle_core::Device;

    fn random_vm(b: usize, seed: u64, dev: &Device) -> Tensor {
        let n = seeded_normal(&[b, 5, 180, 360], seed, dev).unwrap();
        let rgb = candle_nn::ops::sigmoid(&n.narrow(1, 0, 3).unwrap()).unwrap();
        let depth = (n.narrow(1, 3, 1).unwrap().abs().unwrap() * 3.0).unwrap();
        let sem = ((n.narrow(1, 4, 1).unwrap() * 2.0).unwrap() + 4.0)
            .unwrap()
            .clamp(0.0, 7.0)
            .unwrap()
            .round()
            .unwrap();
        Tensor::cat(&[rgb, depth, sem], 1).unwrap()
    }

    #[test]
    fn latent_is_8_by_20_by_8_and_losses_are_finite() {
        let dev = Device::Cpu;
        let cfg = VaeConfig { widths: [4, 8, 8], ..VaeConfig::bench() };
        assert_eq!(cfg.latent_shape(), (8, 8, 20));
        let store = ParamStore::new(6, &dev);
        let vae = VmVae::new(&cfg, store.var_builder()).unwrap();
        let vm = random_vm(2, 1, &dev);
        let q = vae.encode(&vm).unwrap();
        assert_eq!(q.mean.dims(), &[2, 8, 8, 20]);
        assert_eq!(vae.latent_grid(&vm).unwrap().dims(), &[2, 8, 20, 8]);
        assert_eq!(vae.decode(&q.mean).unwrap().dims(), &[2, 12, 144, 360]);
        let eps = seeded_normal(q.mean.dims(), 2, &dev).unwrap();
        let l = vae.losses(&vm, &eps).unwrap();
        assert!(l.l1.is_finite() && l.ce > 0.0 && l.mmd.is_finite() && l.kl >= 0.0);
        // Another crop gives another latent height; a bad one is refused.
        let full =
            VmVae::new(&VaeConfig { crop_rows: 180, ..cfg.clone() }, ParamStore::new(6, &dev).var_builder())
                .unwrap();
        assert_eq!(full.encode(&vm).unwrap().mean.dims(), &[2, 8, 10, 20]);
        assert!(
            VmVae::new(&VaeConfig { crop_rows: 0, ..cfg }, ParamStore::new(6, &dev).var_builder()).is_err()
        );
    }

    #[test]
    fn mmd_separates_distributions() {
        let dev = Device::Cpu;
        let a = seeded_normal(&[64, 16], 1, &dev).unwrap();
        let b = seeded_normal(&[64, 16], 2, &dev).unwrap();
        let shifted = (seeded_normal(&[64, 16], 3, &dev).unwrap() + 2.0).unwrap();
        let same: f32 = mmd_rbf(&a, &b).unwrap().to_scalar().unwrap();
        let diff: f32 = mmd_rbf(&a, &shifted).unwrap().to_scalar().unwrap();
        assert!(same < 0.05, "{same}");
        assert!(diff > 5.0 * same.max(1e-3), "{diff} vs {same}");
    }
}
