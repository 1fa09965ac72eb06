//! Small channels-last layers shared by the networks, and the CPU kernels behind them.
//!
//! Every sequence tensor here is `[batch, length, channels]` (channels last), so a 1D convolution
//! is one im2col pass and one GEMM, and group norm, Mish and FiLM walk memory in order. Each layer
//! has two paths with the same arithmetic:
//! - a differentiable path built from candle ops (plus custom ops that carry their own backward),
//!   taken whenever the graph is tracked (training);
//! - a fused path (single-pass CPU kernels, rayon over rows), taken when no input needs a gradient
//!   (sampling with plain weight tensors, see [`crate::init::frozen_var_builder`]).
//!
//! Tests check that both paths agree.
//!
//! Layout: one file per family of layers (`linear`, `bias`, `conv1d`, `conv2d`, `mish`,
//! `group_norm`, `fused`, `attention`, `misc`), every public item re-exported here (`nn::X`);
//! this file keeps what they share: PyTorch's initialisation bound and the kernels' input check.
//!
//! The element-wise kernels (`fused`, `group_norm`, `bias`, `mish`) are compiled for AVX-512
//! (where the crate's `avx512` feature builds that clone in), AVX2 + FMA and baseline x86-64, one
//! clone picked at run time by CPU detection (`multiversion`). Without the feature an AVX-512 CPU
//! takes the AVX2 clone, as an AVX2 runner does: how such a machine measures that path (issue 19,
//! [`crate::measure::kernel_path`]). They use IEEE operations in a fixed order (Rust never
//! contracts `a·b + c` into an FMA), so every clone gives the same bits.

use candle_core::{CpuStorage, Layout, Result};
use candle_nn::Init;

mod attention;
mod bias;
mod conv1d;
mod conv2d;
mod fused;
mod group_norm;
mod linear;
mod misc;
mod mish;

pub use self::attention::{LayerNorm, SelfAttention, attention, layer_norm, self_attention, softmax_last};
pub use self::bias::add_bias;
pub use self::conv1d::{Conv1d, conv1d, conv1d_same};
pub use self::conv2d::{Conv2d, conv2d};
pub use self::fused::{Epilogue, FusedNormOp};
pub use self::group_norm::{GroupNorm, group_norm};
pub use self::linear::{Linear, linear, linear_no_bias};
pub use self::misc::{count_params, sinusoidal_embedding, upsample2};
pub use self::mish::{fast_exp, mish_act};

/// PyTorch's default initialisation bound for a layer with `fan_in` inputs.
fn uniform_bound(fan_in: usize) -> Init {
    let b = 1.0 / (fan_in.max(1) as f64).sqrt();
    Init::Uniform { lo: -b, up: b }
}

/// Contiguous `f32` data of a CPU tensor, or an error naming the op.
fn cpu_f32<'a>(storage: &'a CpuStorage, layout: &Layout, op: &str) -> Result<&'a [f32]> {
    let data = match storage {
        CpuStorage::F32(d) => d.as_slice(),
        _ => candle_core::bail!("{op}: only f32 is supported"),
    };
    match layout.contiguous_offsets() {
        Some((start, end)) => Ok(&data[start..end]),
        None => candle_core::bail!("{op}: input must be contiguous"),
    }
}

/// Helpers shared by the layers' tests.
#[cfg(test)]
mod test_support {
    use crate::testing::MaxAbs as _;
    use candle_core::{Device, Tensor};

    pub(super) fn rand(shape: &[usize], seed: u64) -> Tensor {
        use rand::{Rng as _, SeedableRng as _};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let n: usize = shape.iter().product();
        let v: Vec<f32> = (0..n).map(|_| rng.random_range(-2.0..2.0)).collect();
        Tensor::from_vec(v, shape, &Device::Cpu).unwrap()
    }

    pub(super) fn max_diff(a: &Tensor, b: &Tensor) -> f32 {
        (a - b).unwrap().max_abs()
    }
}
