//! The axial attention adapter that turns a feature grid into one embedding (the paper's
//! "lightweight adapter shared with the DINOv3 branch"), and the condition adapter that fuses the
//! past trajectory, VM embedding and video embedding for the UNet.
//!
//! Axial adapter, for a grid `[B, H, W, C]` (channels last):
//! 1. project `C → d`, add learned row and column position embeddings (so direction survives);
//! 2. attention along the horizontal axis: per row, `heads` learned queries pool the `W` tokens;
//! 3. a 1D convolution (+ Mish) along the vertical axis over the pooled rows;
//! 4. attention along the vertical axis: learned queries pool the `H` rows;
//! 5. a linear map to the embedding (64-d).

use candle_core::{D, Module as _, Result, Tensor};
use candle_nn::{Init, VarBuilder};
use serde::{Deserialize, Serialize};

use crate::nn::{self, Conv1d, Linear};

/// Shape and width of an axial adapter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AdapterConfig {
    /// Grid rows H.
    pub rows: usize,
    /// Grid columns W.
    pub cols: usize,
    /// Input channels C.
    pub in_dim: usize,
    /// Internal width d.
    pub dim: usize,
    /// Pooling heads (each with its own learned query).
    pub heads: usize,
    /// Output embedding width (64 in the paper).
    pub out_dim: usize,
}

impl AdapterConfig {
    /// The adapter over the VM latent (8 channels on an 8 × 20 grid).
    pub fn vm_latent(dim: usize) -> Self {
        Self { rows: 8, cols: 20, in_dim: 8, dim, heads: 4, out_dim: 64 }
    }

    /// The adapter over a 15 × 27 video token grid of width `in_dim`.
    pub fn video(in_dim: usize, dim: usize) -> Self {
        Self { rows: 15, cols: 27, in_dim, dim, heads: 4, out_dim: 64 }
    }
}

/// Attention pooling: `heads` learned queries over `[N, T, d]` tokens → `[N, d]`.
#[derive(Debug, Clone)]
struct AttentionPool {
    query: Tensor,
    key: Linear,
    value: Linear,
    heads: usize,
    dim: usize,
}

impl AttentionPool {
    fn new(dim: usize, heads: usize, vb: VarBuilder<'_>) -> Result<Self> {
        if heads == 0 || !dim.is_multiple_of(heads) {
            candle_core::bail!("adapter: width {dim} does not split into {heads} heads");
        }
        let query =
            vb.get_with_hints((heads, dim / heads), "query", Init::Randn { mean: 0.0, stdev: 0.02 })?;
        Ok(Self {
            query,
            key: nn::linear(dim, dim, vb.pp("key"))?,
            value: nn::linear(dim, dim, vb.pp("value"))?,
            heads,
            dim,
        })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let (n, t, d) = x.dims3()?;
        let dh = self.dim / self.heads;
        let k = self.key.forward(x)?.reshape((n, t, self.heads, dh))?.transpose(1, 2)?.contiguous()?; // [n,h,t,dh]
        let v = self.value.forward(x)?.reshape((n, t, self.heads, dh))?.transpose(1, 2)?.contiguous()?;
        let q = self.query.unsqueeze(0)?.unsqueeze(2)?.broadcast_as((n, self.heads, 1, dh))?.contiguous()?;
        let o = nn::attention(&q, &k, &v)?; // [n, h, 1, dh]
        o.reshape((n, d))
    }
}

/// Grid → embedding adapter (see the module docs).
#[derive(Debug, Clone)]
pub struct AxialAdapter {
    cfg: AdapterConfig,
    proj: Linear,
    pos_rows: Tensor,
    pos_cols: Tensor,
    horizontal: AttentionPool,
    conv: Conv1d,
    vertical: AttentionPool,
    out: Linear,
}

impl AxialAdapter {
    /// Builds the adapter.
    pub fn new(cfg: &AdapterConfig, vb: VarBuilder<'_>) -> Result<Self> {
        let pos = Init::Randn { mean: 0.0, stdev: 0.02 };
        Ok(Self {
            cfg: cfg.clone(),
            proj: nn::linear(cfg.in_dim, cfg.dim, vb.pp("proj"))?,
            pos_rows: vb.get_with_hints((cfg.rows, 1, cfg.dim), "pos_rows", pos)?,
            pos_cols: vb.get_with_hints((1, cfg.cols, cfg.dim), "pos_cols", pos)?,
            horizontal: AttentionPool::new(cfg.dim, cfg.heads, vb.pp("horizontal"))?,
            conv: nn::conv1d_same(cfg.dim, cfg.dim, 3, vb.pp("conv"))?,
            vertical: AttentionPool::new(cfg.dim, cfg.heads, vb.pp("vertical"))?,
            out: nn::linear(cfg.dim, cfg.out_dim, vb.pp("out"))?,
        })
    }

    /// `[B, H, W, C]` → `[B, out_dim]`.
    pub fn forward(&self, grid: &Tensor) -> Result<Tensor> {
        let (b, h, w, c) = grid.dims4()?;
        if (h, w, c) != (self.cfg.rows, self.cfg.cols, self.cfg.in_dim) {
            candle_core::bail!(
                "adapter: grid {:?} does not match {}×{}×{}",
                grid.dims(),
                self.cfg.rows,
                self.cfg.cols,
                self.cfg.in_dim
            );
        }
        let x = self.proj.forward(grid)?.broadcast_add(&self.pos_rows)?.broadcast_add(&self.pos_cols)?;
        let rows =
            self.horizontal.forward(&x.reshape((b * h, w, self.cfg.dim))?)?.reshape((b, h, self.cfg.dim))?;
        let rows = nn::mish_act(&self.conv.forward(&rows)?)?;
        let pooled = self.vertical.forward(&rows)?;
        self.out.forward(&pooled)
    }
}

/// Widths of the condition adapter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConditionConfig {
    /// Past trajectory steps (100).
    pub past_steps: usize,
    /// Channels per step (9).
    pub traj_dim: usize,
    /// Hidden width of the past-trajectory MLP.
    pub past_hidden: usize,
    /// Width of the past-trajectory embedding.
    pub past_dim: usize,
    /// Width of the VM embedding (64).
    pub vm_dim: usize,
    /// Width of the video embedding (64).
    pub video_dim: usize,
    /// Output width (the UNet's `cond_dim`).
    pub out_dim: usize,
}

/// Fuses (past trajectory, VM embedding, video embedding) into one condition vector. Each input
/// can be replaced by its learned null embedding (per row, by a keep mask): dropped conditions in
/// training and the unconditional branch of classifier-free guidance.
#[derive(Debug, Clone)]
pub struct ConditionAdapter {
    cfg: ConditionConfig,
    past_fc1: Linear,
    past_fc2: Linear,
    null_past: Tensor,
    null_vm: Tensor,
    null_video: Tensor,
    fuse1: Linear,
    fuse2: Linear,
}

/// Per-row keep masks (1 = use the condition, 0 = its null embedding), each `[B]` f32.
#[derive(Debug, Clone)]
pub struct KeepMasks {
    /// Past trajectory.
    pub past: Tensor,
    /// VM embedding.
    pub vm: Tensor,
    /// Video embedding.
    pub video: Tensor,
}

impl ConditionAdapter {
    /// Builds the adapter.
    pub fn new(cfg: &ConditionConfig, vb: VarBuilder<'_>) -> Result<Self> {
        let null = Init::Randn { mean: 0.0, stdev: 0.02 };
        let fused_in = cfg.past_dim + cfg.vm_dim + cfg.video_dim;
        Ok(Self {
            cfg: cfg.clone(),
            past_fc1: nn::linear(cfg.past_steps * cfg.traj_dim, cfg.past_hidden, vb.pp("past.fc1"))?,
            past_fc2: nn::linear(cfg.past_hidden, cfg.past_dim, vb.pp("past.fc2"))?,
            null_past: vb.get_with_hints((1, cfg.past_dim), "null_past", null)?,
            null_vm: vb.get_with_hints((1, cfg.vm_dim), "null_vm", null)?,
            null_video: vb.get_with_hints((1, cfg.video_dim), "null_video", null)?,
            fuse1: nn::linear(fused_in, cfg.out_dim, vb.pp("fuse.fc1"))?,
            fuse2: nn::linear(cfg.out_dim, cfg.out_dim, vb.pp("fuse.fc2"))?,
        })
    }

    fn select(emb: Option<&Tensor>, null: &Tensor, keep: Option<&Tensor>, b: usize) -> Result<Tensor> {
        let null_b = null.broadcast_as((b, null.dim(1)?))?;
        match (emb, keep) {
            (None, _) => null_b.contiguous(),
            (Some(e), None) => Ok(e.clone()),
            (Some(e), Some(k)) => {
                let k = k.reshape((b, 1))?;
                e.broadcast_mul(&k)? + null_b.broadcast_mul(&(1.0 - &k)?)?
            }
        }
    }

    /// `past` `[B, steps, 9]` (normalised), optional `vm` / `video` embeddings `[B, 64]`; missing
    /// inputs use their null embedding; `keep` masks drop conditions per row. → `[B, out_dim]`.
    pub fn forward(
        &self,
        past: &Tensor,
        vm: Option<&Tensor>,
        video: Option<&Tensor>,
        keep: Option<&KeepMasks>,
    ) -> Result<Tensor> {
        let b = past.dim(0)?;
        let flat = past.reshape((b, self.cfg.past_steps * self.cfg.traj_dim))?;
        let p = self.past_fc2.forward(&nn::mish_act(&self.past_fc1.forward(&flat)?)?)?;
        let p = Self::select(Some(&p), &self.null_past, keep.map(|k| &k.past), b)?;
        let v = Self::select(vm, &self.null_vm, keep.map(|k| &k.vm), b)?;
        let d = Self::select(video, &self.null_video, keep.map(|k| &k.video), b)?;
        let fused = Tensor::cat(&[&p, &v, &d], D::Minus1)?;
        self.fuse2.forward(&nn::mish_act(&self.fuse1.forward(&fused)?)?)
    }

    /// The fully unconditional vector (every condition null), `[1, out_dim]`.
    pub fn unconditional(&self) -> Result<Tensor> {
        let fused = Tensor::cat(&[&self.null_past, &self.null_vm, &self.null_video], D::Minus1)?;
        self.fuse2.forward(&nn::mish_act(&self.fuse1.forward(&fused)?)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::init::ParamStore;
    use crate::testing::MaxAbs as _;
    use candle_core::{DType, Device};

    #[test]
    fn adapter_and_condition_shapes() {
        let dev = Device::Cpu;
        let store = ParamStore::new(4, &dev);
        let vb = store.var_builder();
        let vm = AxialAdapter::new(&AdapterConfig::vm_latent(32), vb.pp("vm")).unwrap();
        let grid = Tensor::ones((3, 8, 20, 8), DType::F32, &dev).unwrap();
        assert_eq!(vm.forward(&grid).unwrap().dims(), &[3, 64]);
        assert!(vm.forward(&Tensor::ones((3, 8, 21, 8), DType::F32, &dev).unwrap()).is_err());
        let video = AxialAdapter::new(&AdapterConfig::video(48, 32), vb.pp("video")).unwrap();
        let tokens = Tensor::ones((2, 15, 27, 48), DType::F32, &dev).unwrap();
        assert_eq!(video.forward(&tokens).unwrap().dims(), &[2, 64]);

        let cfg = ConditionConfig {
            past_steps: 100,
            traj_dim: 9,
            past_hidden: 64,
            past_dim: 32,
            vm_dim: 64,
            video_dim: 64,
            out_dim: 48,
        };
        let ca = ConditionAdapter::new(&cfg, vb.pp("cond")).unwrap();
        let past = Tensor::ones((3, 100, 9), DType::F32, &dev).unwrap();
        let e = Tensor::ones((3, 64), DType::F32, &dev).unwrap();
        let out = ca.forward(&past, Some(&e), None, None).unwrap();
        assert_eq!(out.dims(), &[3, 48]);
        // All masks zero = the unconditional vector, whatever the inputs.
        let zeros = Tensor::zeros(3, DType::F32, &dev).unwrap();
        let keep = KeepMasks { past: zeros.clone(), vm: zeros.clone(), video: zeros };
        let dropped = ca.forward(&past, Some(&e), Some(&e), Some(&keep)).unwrap();
        let uncond = ca.unconditional().unwrap().broadcast_as((3, 48)).unwrap();
        let diff: f32 = (dropped - uncond).unwrap().max_abs();
        assert!(diff < 1e-6);
    }
}
