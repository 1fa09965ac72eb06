//! Sinusoidal time-step embedding, nearest ×2 upsampling and parameter counts.

use candle_core::{DType, Result, Tensor};

/// Sinusoidal embedding of (diffusion) time steps `t` `[B]` → `[B, dim]` (sin half, cos half), as
/// in Diffusion Policy's `SinusoidalPosEmb`.
pub fn sinusoidal_embedding(t: &Tensor, dim: usize) -> Result<Tensor> {
    let half = dim / 2;
    let scale = (10000f64).ln() / (half.saturating_sub(1).max(1) as f64);
    let freqs: Vec<f32> = (0..half).map(|i| (-(i as f64) * scale).exp() as f32).collect();
    let freqs = Tensor::from_vec(freqs, (1, half), t.device())?;
    let args = t.to_dtype(DType::F32)?.unsqueeze(1)?.broadcast_mul(&freqs)?;
    Tensor::cat(&[args.sin()?, args.cos()?], 1)
}

/// Nearest-neighbour ×2 upsampling along the length of `[B, L, C]`.
pub fn upsample2(xs: &Tensor) -> Result<Tensor> {
    let (b, l, c) = xs.dims3()?;
    xs.unsqueeze(2)?.broadcast_as((b, l, 2, c))?.contiguous()?.reshape((b, 2 * l, c))
}

/// Number of scalar parameters in a list of tensors.
pub fn count_params<'a>(tensors: impl IntoIterator<Item = &'a Tensor>) -> usize {
    tensors.into_iter().map(Tensor::elem_count).sum()
}
