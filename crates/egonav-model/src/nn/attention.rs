//! Transformer layers: layer norm (unfused, differentiable), softmax over the last axis, and
//! multi-head self-attention.

use candle_core::{D, Module, Result, Tensor};
use candle_nn::{Init, VarBuilder};

use super::{Linear, linear};

/// Layer norm over the last axis, `weight`/`bias` of shape `[C]`.
#[derive(Debug, Clone)]
pub struct LayerNorm {
    weight: Tensor,
    bias: Option<Tensor>,
    eps: f64,
}

/// A [`LayerNorm`] named `weight` / `bias` under `vb`.
pub fn layer_norm(channels: usize, eps: f64, vb: VarBuilder<'_>) -> Result<LayerNorm> {
    let weight = vb.get_with_hints(channels, "weight", Init::Const(1.0))?;
    let bias = vb.get_with_hints(channels, "bias", Init::Const(0.0))?;
    Ok(LayerNorm { weight, bias: Some(bias), eps })
}

impl Module for LayerNorm {
    fn forward(&self, xs: &Tensor) -> Result<Tensor> {
        let mean = xs.mean_keepdim(D::Minus1)?;
        let centred = xs.broadcast_sub(&mean)?;
        let var = centred.sqr()?.mean_keepdim(D::Minus1)?;
        let y = centred.broadcast_div(&(var + self.eps)?.sqrt()?)?.broadcast_mul(&self.weight)?;
        match &self.bias {
            Some(b) => y.broadcast_add(b),
            None => Ok(y),
        }
    }
}

/// Softmax over the last axis: candle's fused kernel when no gradient is needed, the composed
/// (differentiable) form otherwise.
pub fn softmax_last(xs: &Tensor) -> Result<Tensor> {
    if xs.track_op() { candle_nn::ops::softmax(xs, D::Minus1) } else { candle_nn::ops::softmax_last_dim(xs) }
}

// --------------------------------------------------------------------------------------------
// Multi-head self-attention

/// Multi-head self-attention over `[B, N, C]` with a fused `qkv` projection and an output
/// projection.
#[derive(Debug, Clone)]
pub struct SelfAttention {
    qkv: Linear,
    proj: Linear,
    heads: usize,
    dim: usize,
}

/// A [`SelfAttention`] with `qkv` and `proj` under `vb`.
pub fn self_attention(dim: usize, heads: usize, vb: VarBuilder<'_>) -> Result<SelfAttention> {
    if heads == 0 || !dim.is_multiple_of(heads) {
        candle_core::bail!("attention: width {dim} does not split into {heads} heads");
    }
    Ok(SelfAttention {
        qkv: linear(dim, 3 * dim, vb.pp("qkv"))?,
        proj: linear(dim, dim, vb.pp("proj"))?,
        heads,
        dim,
    })
}

/// Scaled dot-product attention on `[B, H, N, Dh]` tensors.
pub fn attention(q: &Tensor, k: &Tensor, v: &Tensor) -> Result<Tensor> {
    let dh = q.dim(D::Minus1)?;
    let scores = (q.matmul(&k.t()?)? * (1.0 / (dh as f64).sqrt()))?;
    softmax_last(&scores)?.matmul(v)
}

impl Module for SelfAttention {
    fn forward(&self, xs: &Tensor) -> Result<Tensor> {
        let (b, n, c) = xs.dims3()?;
        let dh = self.dim / self.heads;
        let qkv = self.qkv.forward(xs)?.reshape((b, n, 3, self.heads, dh))?.permute((2, 0, 3, 1, 4))?;
        let q = qkv.get(0)?.contiguous()?;
        let k = qkv.get(1)?.contiguous()?;
        let v = qkv.get(2)?.contiguous()?;
        let o = attention(&q, &k, &v)?.transpose(1, 2)?.reshape((b, n, c))?;
        self.proj.forward(&o)
    }
}
