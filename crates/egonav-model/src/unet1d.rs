//! Conditional 1D UNet that denoises a whole future trajectory (`[B, 100, 9]`) at once.
//!
//! Follows the `ConditionalUnet1D` of Diffusion Policy (Chi et al., 2023,
//! `diffusion_policy/model/diffusion/conditional_unet1d.py`): two residual blocks per level (conv,
//! group norm, Mish), a stride-2 conv down and nearest-×2 + conv up, a sinusoidal diffusion-time
//! embedding, and FiLM conditioning on (time, condition) in every residual block. As in the
//! EgoNav paper, multi-head self-attention sits between the down and up paths; the condition also
//! enters it as one extra token, so attention can relate it to parts of the trajectory.
//!
//! Tensors are channels last (`[batch, steps, channels]`). The batch may hold several samples per
//! condition: `x` has `G·n` rows and the time steps / conditions `G` rows (row `i` of `x` belongs to
//! condition `i / n`), so a sampler evaluates FiLM once per condition, not once per sample.

use candle_core::{Module as _, Result, Tensor};
use candle_nn::VarBuilder;
use serde::{Deserialize, Serialize};

use crate::nn::{self, Conv1d, GroupNorm, Linear, SelfAttention};

/// UNet hyper-parameters, resolved.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Config {
    /// Trajectory steps (100 = 5 s at 20 Hz). Must be divisible by 2^(levels − 1).
    pub horizon: usize,
    /// Channels per step (9: position + ortho6d).
    pub traj_dim: usize,
    /// Channel widths of the levels, finest first.
    pub down_dims: Vec<usize>,
    /// Convolution kernel size (odd).
    pub kernel: usize,
    /// Group-norm groups.
    pub groups: usize,
    /// Width of the diffusion-time embedding.
    pub time_dim: usize,
    /// Width of the fused condition vector (from the condition adapter).
    pub cond_dim: usize,
    /// Heads of the middle self-attention.
    pub attn_heads: usize,
}

impl Config {
    /// The paper-sized model: Diffusion-Policy dims 256/512/1024, ≈46M parameters.
    pub fn paper() -> Self {
        Self {
            horizon: egonav_core::TRAJECTORY_STEPS,
            traj_dim: egonav_core::STEP_WIDTH,
            down_dims: vec![256, 512, 1024],
            kernel: 3,
            groups: 8,
            time_dim: 128,
            cond_dim: 128,
            attn_heads: 8,
        }
    }

    /// The bench default: small enough to train and sample on 2 CPU cores (DESIGN.md §7).
    pub fn bench() -> Self {
        Self {
            horizon: egonav_core::TRAJECTORY_STEPS,
            traj_dim: egonav_core::STEP_WIDTH,
            down_dims: vec![24, 48, 64],
            kernel: 3,
            groups: 8,
            time_dim: 32,
            cond_dim: 64,
            attn_heads: 4,
        }
    }

    /// Width of the FiLM input: time embedding and condition, concatenated.
    pub fn global_dim(&self) -> usize {
        self.time_dim + self.cond_dim
    }

    fn check(&self) -> Result<()> {
        let levels = self.down_dims.len();
        if levels == 0 || self.kernel.is_multiple_of(2) {
            candle_core::bail!("unet: need at least one level and an odd kernel");
        }
        if !self.horizon.is_multiple_of(1 << (levels - 1)) {
            candle_core::bail!("unet: horizon {} not divisible by 2^{}", self.horizon, levels - 1);
        }
        Ok(())
    }
}

/// Residual block: conv → GN → Mish → FiLM → conv → GN → Mish, plus a (1×1) residual.
#[derive(Debug, Clone)]
struct ResBlock {
    conv1: Conv1d,
    norm1: GroupNorm,
    conv2: Conv1d,
    norm2: GroupNorm,
    film: Linear,
    residual: Option<Conv1d>,
    out_dim: usize,
    /// Parameter blocks of the fused inference kernels.
    fused1: Tensor,
    fused2: Tensor,
}

impl ResBlock {
    fn new(cin: usize, cout: usize, cfg: &Config, vb: VarBuilder<'_>) -> Result<Self> {
        let conv1 = nn::conv1d_same(cin, cout, cfg.kernel, vb.pp("conv1"))?;
        let norm1 = nn::group_norm(cfg.groups, cout, vb.pp("norm1"))?;
        let conv2 = nn::conv1d_same(cout, cout, cfg.kernel, vb.pp("conv2"))?;
        let norm2 = nn::group_norm(cfg.groups, cout, vb.pp("norm2"))?;
        let film = nn::linear(cfg.global_dim(), 2 * cout, vb.pp("film"))?;
        let residual =
            if cin == cout { None } else { Some(nn::conv1d(cin, cout, 1, 1, 0, vb.pp("residual"))?) };
        let fused1 = norm1.fused_params(conv1.bias(), None)?;
        let fused2 = norm2.fused_params(conv2.bias(), residual.as_ref().map(Conv1d::bias))?;
        Ok(Self { conv1, norm1, conv2, norm2, film, residual, out_dim: cout, fused1, fused2 })
    }

    /// The inference path: two GEMMs and two fused epilogues.
    fn forward_fused(&self, x: &Tensor, global: &Tensor) -> Result<Tensor> {
        let (b, l, cin) = x.dims3()?;
        let g = global.dim(0)?;
        let film = self.film.forward(global)?.reshape((g, 2, self.out_dim))?;
        let op = |epilogue| nn::FusedNormOp {
            groups: self.norm1.groups(),
            len: l,
            epilogue,
            eps: self.norm1.eps(),
        };
        let h = self.conv1.forward_fused(x, &self.fused1, &film, op(nn::Epilogue::Film))?;
        let r = match &self.residual {
            Some(c) => c.forward_no_bias(x, 1)?.0,
            None => x.reshape((b * l, cin))?,
        };
        self.conv2.forward_fused(&h, &self.fused2, &r, op(nn::Epilogue::Residual))
    }

    /// `x` `[G·n, L, Cin]`, `global` = Mish(time ⊕ cond) `[G, global_dim]`.
    fn forward(&self, x: &Tensor, global: &Tensor) -> Result<Tensor> {
        if !x.track_op() && !global.track_op() && !self.conv1.is_trainable() {
            return self.forward_fused(x, global);
        }
        let (b, l, _) = x.dims3()?;
        let g = global.dim(0)?;
        let h = self.norm1.forward_mish(&self.conv1.forward(x)?)?;
        let film = self.film.forward(global)?.reshape((g, 1, 2, self.out_dim))?;
        let scale = (film.narrow(2, 0, 1)?.squeeze(2)? + 1.0)?;
        let shift = film.narrow(2, 1, 1)?.squeeze(2)?;
        let h = h.reshape((g, (b / g) * l, self.out_dim))?.broadcast_mul(&scale)?.broadcast_add(&shift)?;
        let h = h.reshape((b, l, self.out_dim))?;
        let h = self.norm2.forward_mish(&self.conv2.forward(&h)?)?;
        let r = match &self.residual {
            Some(c) => c.forward(x)?,
            None => x.clone(),
        };
        h + r
    }

    fn macs(&self, l: usize) -> usize {
        l * (self.conv1.macs_per_position()
            + self.conv2.macs_per_position()
            + self.residual.as_ref().map_or(0, Conv1d::macs_per_position))
    }
}

/// Pre-norm multi-head self-attention over the trajectory tokens plus one condition token.
#[derive(Debug, Clone)]
struct MidAttention {
    norm: GroupNorm,
    cond_token: Linear,
    attn: SelfAttention,
    dim: usize,
}

impl MidAttention {
    fn new(dim: usize, cfg: &Config, vb: VarBuilder<'_>) -> Result<Self> {
        Ok(Self {
            norm: nn::group_norm(cfg.groups, dim, vb.pp("norm"))?,
            cond_token: nn::linear(cfg.global_dim(), dim, vb.pp("cond_token"))?,
            attn: nn::self_attention(dim, cfg.attn_heads, vb.pp("attn"))?,
            dim,
        })
    }

    fn forward(&self, x: &Tensor, global: &Tensor) -> Result<Tensor> {
        let (b, l, c) = x.dims3()?;
        let g = global.dim(0)?;
        let token = self.cond_token.forward(global)?.reshape((g, 1, 1, c))?;
        let token = token.broadcast_as((g, b / g, 1, c))?.reshape((b, 1, c))?;
        let tokens = Tensor::cat(&[&token, &self.norm.forward(x)?], 1)?;
        let out = self.attn.forward(&tokens)?.narrow(1, 1, l)?;
        x + out
    }

    fn macs(&self, l: usize) -> usize {
        let n = l + 1;
        // qkv + proj projections, scores and weighted sum.
        n * 4 * self.dim * self.dim + 2 * n * n * self.dim
    }
}

#[derive(Debug, Clone)]
struct DownLevel {
    res1: ResBlock,
    res2: ResBlock,
    down: Option<Conv1d>,
}

#[derive(Debug, Clone)]
struct UpLevel {
    res1: ResBlock,
    res2: ResBlock,
    up_conv: Conv1d,
}

/// The conditional UNet (weights only; sampling state lives in [`crate::sampler`]).
#[derive(Debug, Clone)]
pub struct ConditionalUnet1d {
    cfg: Config,
    time_fc1: Linear,
    time_fc2: Linear,
    down: Vec<DownLevel>,
    mid1: ResBlock,
    mid_attn: MidAttention,
    mid2: ResBlock,
    up: Vec<UpLevel>,
    final_conv: Conv1d,
    final_norm: GroupNorm,
    final_out: Conv1d,
}

impl ConditionalUnet1d {
    /// Builds (or loads, depending on `vb`) the UNet.
    pub fn new(cfg: &Config, vb: VarBuilder<'_>) -> Result<Self> {
        cfg.check()?;
        let td = cfg.time_dim;
        let time_fc1 = nn::linear(td, 4 * td, vb.pp("time_mlp.fc1"))?;
        let time_fc2 = nn::linear(4 * td, td, vb.pp("time_mlp.fc2"))?;
        let mut dims = vec![cfg.traj_dim];
        dims.extend(&cfg.down_dims);
        let levels = cfg.down_dims.len();
        let mut down = Vec::with_capacity(levels);
        for i in 0..levels {
            let (din, dout) = (dims[i], dims[i + 1]);
            let vbl = vb.pp(format!("down.{i}"));
            let last = i + 1 == levels;
            down.push(DownLevel {
                res1: ResBlock::new(din, dout, cfg, vbl.pp("res1"))?,
                res2: ResBlock::new(dout, dout, cfg, vbl.pp("res2"))?,
                down: if last { None } else { Some(nn::conv1d(dout, dout, 3, 2, 1, vbl.pp("down"))?) },
            });
        }
        let mid = cfg.down_dims[levels - 1];
        let mid1 = ResBlock::new(mid, mid, cfg, vb.pp("mid.res1"))?;
        let mid_attn = MidAttention::new(mid, cfg, vb.pp("mid.attn"))?;
        let mid2 = ResBlock::new(mid, mid, cfg, vb.pp("mid.res2"))?;
        let mut up = Vec::new();
        for (j, i) in (1..levels).rev().enumerate() {
            // Level i's output (dims[i+1]) concatenated with its skip → dims[i].
            let (din, dout) = (dims[i], dims[i + 1]);
            let vbl = vb.pp(format!("up.{j}"));
            up.push(UpLevel {
                res1: ResBlock::new(2 * dout, din, cfg, vbl.pp("res1"))?,
                res2: ResBlock::new(din, din, cfg, vbl.pp("res2"))?,
                up_conv: nn::conv1d_same(din, din, 3, vbl.pp("up"))?,
            });
        }
        let d0 = cfg.down_dims[0];
        Ok(Self {
            cfg: cfg.clone(),
            time_fc1,
            time_fc2,
            down,
            mid1,
            mid_attn,
            mid2,
            up,
            final_conv: nn::conv1d_same(d0, d0, cfg.kernel, vb.pp("final.conv"))?,
            final_norm: nn::group_norm(cfg.groups, d0, vb.pp("final.norm"))?,
            final_out: nn::conv1d(d0, cfg.traj_dim, 1, 1, 0, vb.pp("final.out"))?,
        })
    }

    /// The configuration it was built with.
    pub fn config(&self) -> &Config {
        &self.cfg
    }

    /// Mish(time embedding ⊕ condition), `[G, global_dim]`: the FiLM input of every block.
    pub fn global_features(&self, t: &Tensor, cond: &Tensor) -> Result<Tensor> {
        let temb = nn::sinusoidal_embedding(t, self.cfg.time_dim)?;
        let temb = self.time_fc2.forward(&nn::mish_act(&self.time_fc1.forward(&temb)?)?)?;
        nn::mish_act(&Tensor::cat(&[&temb, cond], 1)?)
    }

    /// Predicts the noise in `x` `[G·n, horizon, traj_dim]` at time steps `t` `[G]` (f32) under
    /// conditions `cond` `[G, cond_dim]`.
    pub fn forward(&self, x: &Tensor, t: &Tensor, cond: &Tensor) -> Result<Tensor> {
        let global = self.global_features(t, cond)?;
        self.forward_with_global(x, &global)
    }

    /// [`Self::forward`] with precomputed [`Self::global_features`].
    pub fn forward_with_global(&self, x: &Tensor, global: &Tensor) -> Result<Tensor> {
        let (b, l, c) = x.dims3()?;
        let g = global.dim(0)?;
        if l != self.cfg.horizon || c != self.cfg.traj_dim || g == 0 || b % g != 0 {
            candle_core::bail!(
                "unet: x {:?} / conditions {g} do not fit horizon {} × {} with a whole number of samples per condition",
                x.dims(),
                self.cfg.horizon,
                self.cfg.traj_dim
            );
        }
        let mut h = x.clone();
        let mut skips = Vec::with_capacity(self.down.len());
        for level in &self.down {
            h = level.res1.forward(&h, global)?;
            h = level.res2.forward(&h, global)?;
            skips.push(h.clone());
            if let Some(d) = &level.down {
                h = d.forward(&h)?;
            }
        }
        h = self.mid1.forward(&h, global)?;
        h = self.mid_attn.forward(&h, global)?;
        h = self.mid2.forward(&h, global)?;
        for level in &self.up {
            let skip = skips.pop().ok_or_else(|| candle_core::Error::Msg("unet: skip stack empty".into()))?;
            h = Tensor::cat(&[&h, &skip], 2)?;
            h = level.res1.forward(&h, global)?;
            h = level.res2.forward(&h, global)?;
            h = level.up_conv.forward_upsampled(&h, 2)?;
        }
        let h = if !h.track_op() && !self.final_conv.is_trainable() {
            let l = h.dim(1)?;
            let params = self.final_norm.fused_params(self.final_conv.bias(), None)?;
            let op = nn::FusedNormOp {
                groups: self.final_norm.groups(),
                len: l,
                epilogue: nn::Epilogue::Plain,
                eps: self.final_norm.eps(),
            };
            self.final_conv.forward_fused(&h, &params, &params, op)?
        } else {
            self.final_norm.forward_mish(&self.final_conv.forward(&h)?)?
        };
        self.final_out.forward(&h)
    }

    /// Multiply-adds of one sample's forward pass (convolutions, projections and attention; the
    /// per-condition FiLM and time MLP are excluded). FLOPs = 2 × this.
    pub fn macs_per_sample_forward(&self) -> usize {
        let mut l = self.cfg.horizon;
        let mut total = 0;
        for level in &self.down {
            total += level.res1.macs(l) + level.res2.macs(l);
            if let Some(d) = &level.down {
                let lo = d.out_len(l);
                total += lo * d.macs_per_position();
                l = lo;
            }
        }
        total += self.mid1.macs(l) + self.mid_attn.macs(l) + self.mid2.macs(l);
        for level in &self.up {
            total += level.res1.macs(l) + level.res2.macs(l);
            l *= 2;
            total += l * level.up_conv.macs_per_position();
        }
        total += l * (self.final_conv.macs_per_position() + self.final_out.macs_per_position());
        total
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::init::{ParamStore, seeded_normal};
    use crate::testing::MaxAbs as _;
    use candle_core::{DType, Device};

    fn tiny() -> Config {
        Config { down_dims: vec![16, 32], time_dim: 16, cond_dim: 8, attn_heads: 2, ..Config::bench() }
    }

    #[test]
    fn block_shapes() {
        let dev = Device::Cpu;
        let cfg = tiny();
        let store = ParamStore::new(1, &dev);
        let vb = store.var_builder();
        let rb = ResBlock::new(9, 16, &cfg, vb.pp("rb")).unwrap();
        let x = Tensor::zeros((6, 100, 9), DType::F32, &dev).unwrap();
        let global = Tensor::zeros((3, cfg.global_dim()), DType::F32, &dev).unwrap();
        assert_eq!(rb.forward(&x, &global).unwrap().dims(), &[6, 100, 16]);
        let attn = MidAttention::new(16, &cfg, vb.pp("attn")).unwrap();
        let h = Tensor::ones((6, 25, 16), DType::F32, &dev).unwrap();
        assert_eq!(attn.forward(&h, &global).unwrap().dims(), &[6, 25, 16]);
        let unet = ConditionalUnet1d::new(&cfg, vb.pp("unet")).unwrap();
        let t = Tensor::new(&[1f32, 50.0, 99.0], &dev).unwrap();
        let cond = Tensor::zeros((3, 8), DType::F32, &dev).unwrap();
        assert_eq!(unet.forward(&x, &t, &cond).unwrap().dims(), &[6, 100, 9]);
        // A batch that is not a whole number of samples per condition is refused.
        assert!(unet.forward(&x.narrow(0, 0, 5).unwrap(), &t, &cond).is_err());
    }

    #[test]
    fn frozen_and_trainable_paths_agree() {
        let dev = Device::Cpu;
        let cfg = tiny();
        let store = ParamStore::new(2, &dev);
        let unet = ConditionalUnet1d::new(&cfg, store.var_builder()).unwrap();
        let frozen =
            ConditionalUnet1d::new(&cfg, crate::init::frozen_var_builder(store.snapshot().unwrap(), &dev))
                .unwrap();
        let x = seeded_normal(&[4, 100, 9], 1, &dev).unwrap();
        let t = Tensor::new(&[3f32, 70.0], &dev).unwrap();
        let cond = seeded_normal(&[2, 8], 2, &dev).unwrap();
        let a = unet.forward(&x, &t, &cond).unwrap();
        let b = frozen.forward(&x, &t, &cond).unwrap();
        let diff: f32 = (a - b).unwrap().max_abs();
        assert!(diff < 1e-4, "paths differ by {diff}");
    }

    #[test]
    fn samples_of_one_condition_are_independent_rows() {
        // Row i of x with condition i / n gives the same output as a batch of one.
        let dev = Device::Cpu;
        let cfg = tiny();
        let store = ParamStore::new(3, &dev);
        let _ = ConditionalUnet1d::new(&cfg, store.var_builder()).unwrap();
        let unet =
            ConditionalUnet1d::new(&cfg, crate::init::frozen_var_builder(store.snapshot().unwrap(), &dev))
                .unwrap();
        let x = seeded_normal(&[4, 100, 9], 1, &dev).unwrap();
        let t = Tensor::new(&[3f32, 70.0], &dev).unwrap();
        let cond = seeded_normal(&[2, 8], 2, &dev).unwrap();
        let all = unet.forward(&x, &t, &cond).unwrap();
        let one = unet
            .forward(&x.narrow(0, 3, 1).unwrap(), &t.narrow(0, 1, 1).unwrap(), &cond.narrow(0, 1, 1).unwrap())
            .unwrap();
        let diff: f32 = (all.narrow(0, 3, 1).unwrap() - one).unwrap().max_abs();
        assert!(diff < 1e-4);
    }
}
