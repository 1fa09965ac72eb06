//! Small channels-last layers shared by the networks, and the CPU kernels behind them.
//!
//! Every sequence tensor here is `[batch, length, channels]` (channels last), so a 1D convolution
//! is one im2col pass and one GEMM, and group norm, Mish and FiLM walk memory in order. Each layer
//! has two paths with the same arithmetic:
//! - a differentiable path built from candle ops (plus custom ops that carry their own backward),
//!   taken whenever the graph is tracked (training);
//! - a fused path (single-pass CPU kernels, rayon over rows), taken when no input needs a gradient
//!   (sampling with plain weight tensors, see [`crate::init::detach_all`]).
//!
//! Tests check that both paths agree.

use candle_core::{CpuStorage, CustomOp1, CustomOp2, D, DType, Layout, Module, Result, Shape, Tensor};
use candle_nn::{Init, VarBuilder};
use rayon::prelude::*;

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

// --------------------------------------------------------------------------------------------
// Linear

/// Dense layer over the last axis: weight `[out, in]` (PyTorch layout), bias `[out]`.
#[derive(Debug, Clone)]
pub struct Linear {
    weight: Tensor,
    bias: Option<Tensor>,
}

impl Linear {
    /// A layer from its tensors.
    pub fn new(weight: Tensor, bias: Option<Tensor>) -> Self {
        Self { weight, bias }
    }

    /// Number of output features.
    pub fn out_dim(&self) -> usize {
        self.weight.dims().first().copied().unwrap_or(0)
    }
}

/// A [`Linear`] with bias, named `weight` / `bias` under `vb`.
pub fn linear(in_dim: usize, out_dim: usize, vb: VarBuilder<'_>) -> Result<Linear> {
    let init = uniform_bound(in_dim);
    let weight = vb.get_with_hints((out_dim, in_dim), "weight", init)?;
    let bias = vb.get_with_hints(out_dim, "bias", init)?;
    Ok(Linear::new(weight, Some(bias)))
}

/// A [`Linear`] without bias.
pub fn linear_no_bias(in_dim: usize, out_dim: usize, vb: VarBuilder<'_>) -> Result<Linear> {
    let weight = vb.get_with_hints((out_dim, in_dim), "weight", uniform_bound(in_dim))?;
    Ok(Linear::new(weight, None))
}

impl Module for Linear {
    fn forward(&self, xs: &Tensor) -> Result<Tensor> {
        let dims = xs.dims().to_vec();
        let in_dim = dims.last().copied().unwrap_or(0);
        let rows = xs.elem_count() / in_dim.max(1);
        let x2 = xs.reshape((rows, in_dim))?;
        let mut y = x2.matmul(&self.weight.t()?)?;
        if let Some(b) = &self.bias {
            y = add_bias(&y, b)?;
        }
        let mut out_dims = dims;
        if let Some(last) = out_dims.last_mut() {
            *last = self.out_dim();
        }
        y.reshape(out_dims)
    }
}

// --------------------------------------------------------------------------------------------
// im2col for 1D convolution

/// `[B, L, C]` → `[B·L_out, K·C]`: row `b·L_out + i` holds the `K` taps of output position `i`,
/// tap-major (`k·C + c`), zero outside the padded input.
#[derive(Debug, Clone, Copy)]
struct Im2Col1d {
    kernel: usize,
    stride: usize,
    pad_left: usize,
    pad_right: usize,
    /// Nearest-neighbour upsampling of the input by this factor first (1 = none).
    upsample: usize,
    /// Append a column of ones (so a bias row in the weight is learnt by the GEMM).
    ones: bool,
}

impl Im2Col1d {
    fn out_len(&self, len: usize) -> usize {
        (len * self.upsample + self.pad_left + self.pad_right).saturating_sub(self.kernel) / self.stride + 1
    }

    /// Input position feeding tap `k` of output `i`, if inside the input.
    #[inline]
    fn source(&self, i: usize, k: usize, len: usize) -> Option<usize> {
        let p = (i * self.stride + k) as isize - self.pad_left as isize;
        (p >= 0 && (p as usize) < len * self.upsample).then(|| p as usize / self.upsample)
    }
}

impl CustomOp1 for Im2Col1d {
    fn name(&self) -> &'static str {
        "im2col1d"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = cpu_f32(storage, layout, "im2col1d")?;
        let (b, l, c) = layout.shape().dims3()?;
        let lo = self.out_len(l);
        let kc = self.kernel * c;
        let width = kc + usize::from(self.ones);
        let mut out = vec![0f32; b * lo * width];
        out.par_chunks_mut(lo * width).enumerate().for_each(|(bi, ob)| {
            let xb = &x[bi * l * c..(bi + 1) * l * c];
            for i in 0..lo {
                let row = &mut ob[i * width..(i + 1) * width];
                for k in 0..self.kernel {
                    if let Some(s) = self.source(i, k, l) {
                        row[k * c..(k + 1) * c].copy_from_slice(&xb[s * c..(s + 1) * c]);
                    }
                }
                if self.ones {
                    row[kc] = 1.0;
                }
            }
        });
        Ok((CpuStorage::F32(out), Shape::from((b * lo, width))))
    }

    fn bwd(&self, arg: &Tensor, _res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        let (b, l, c) = arg.dims3()?;
        let g = grad_res.contiguous()?;
        let op = Col2Im1d { geom: *self, len: l, batch: b, channels: c };
        Ok(Some(g.apply_op1_no_bwd(&op)?))
    }
}

/// The adjoint of [`Im2Col1d`]: sums each column back onto the input position it came from.
#[derive(Debug, Clone, Copy)]
struct Col2Im1d {
    geom: Im2Col1d,
    len: usize,
    batch: usize,
    channels: usize,
}

impl CustomOp1 for Col2Im1d {
    fn name(&self) -> &'static str {
        "col2im1d"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let cols = cpu_f32(storage, layout, "col2im1d")?;
        let (l, c) = (self.len, self.channels);
        let lo = self.geom.out_len(l);
        let kc = self.geom.kernel * c;
        let width = kc + usize::from(self.geom.ones);
        let mut out = vec![0f32; self.batch * l * c];
        out.par_chunks_mut(l * c).enumerate().for_each(|(bi, xb)| {
            let cb = &cols[bi * lo * width..(bi + 1) * lo * width];
            for i in 0..lo {
                let row = &cb[i * width..i * width + kc];
                for k in 0..self.geom.kernel {
                    if let Some(s) = self.geom.source(i, k, l) {
                        for (o, v) in xb[s * c..(s + 1) * c].iter_mut().zip(&row[k * c..(k + 1) * c]) {
                            *o += v;
                        }
                    }
                }
            }
        });
        Ok((CpuStorage::F32(out), Shape::from((self.batch, l, c))))
    }
}

// --------------------------------------------------------------------------------------------
// Bias add (inference)

/// `[N, C] + bias [C]` in one parallel pass (candle's broadcast add walks an N-d iterator per
/// chunk and is several times slower on these shapes). No backward.
#[derive(Debug, Clone, Copy)]
struct AddBias;

impl CustomOp2 for AddBias {
    fn name(&self) -> &'static str {
        "add-bias"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let x = cpu_f32(s1, l1, "add-bias")?;
        let b = cpu_f32(s2, l2, "add-bias")?;
        let c = b.len();
        if c == 0 || x.len() % c != 0 {
            candle_core::bail!("add-bias: {} values do not split into rows of {c}", x.len());
        }
        let mut out = x.to_vec();
        let rows_per_chunk = (16384 / c).max(1);
        out.par_chunks_mut(rows_per_chunk * c).for_each(|chunk| {
            for row in chunk.chunks_exact_mut(c) {
                for (o, &bb) in row.iter_mut().zip(b) {
                    *o += bb;
                }
            }
        });
        Ok((CpuStorage::F32(out), l1.shape().clone()))
    }
}

/// `x [N, C] + bias [C]`: the fused kernel when nothing is tracked, candle's broadcast add
/// otherwise.
pub fn add_bias(x: &Tensor, bias: &Tensor) -> Result<Tensor> {
    if x.track_op() || bias.track_op() {
        x.broadcast_add(bias)
    } else {
        x.contiguous()?.apply_op2_no_bwd(bias, &AddBias)
    }
}

// --------------------------------------------------------------------------------------------
// Conv1d

/// Channels-last 1D convolution. Weight `[K·C_in, C_out]` (row `k·C_in + c`: the GEMM layout, so
/// sampling never re-lays weights), bias `[C_out]`.
#[derive(Debug, Clone)]
pub struct Conv1d {
    weight: Tensor,
    bias: Tensor,
    kernel: usize,
    stride: usize,
    padding: usize,
    in_dim: usize,
    out_dim: usize,
}

/// A [`Conv1d`] named `weight` / `bias` under `vb`.
pub fn conv1d(
    in_dim: usize,
    out_dim: usize,
    kernel: usize,
    stride: usize,
    padding: usize,
    vb: VarBuilder<'_>,
) -> Result<Conv1d> {
    let init = uniform_bound(in_dim * kernel);
    let weight = vb.get_with_hints((kernel * in_dim, out_dim), "weight", init)?;
    let bias = vb.get_with_hints(out_dim, "bias", init)?;
    Ok(Conv1d { weight, bias, kernel, stride, padding, in_dim, out_dim })
}

/// A "same" convolution (stride 1, padding `(K−1)/2`).
pub fn conv1d_same(in_dim: usize, out_dim: usize, kernel: usize, vb: VarBuilder<'_>) -> Result<Conv1d> {
    conv1d(in_dim, out_dim, kernel, 1, (kernel - 1) / 2, vb)
}

impl Conv1d {
    /// Multiply-adds per output position.
    pub fn macs_per_position(&self) -> usize {
        self.kernel * self.in_dim * self.out_dim
    }

    /// Output length for an input of `len` positions.
    pub fn out_len(&self, len: usize) -> usize {
        self.geom().out_len(len)
    }

    fn geom(&self) -> Im2Col1d {
        Im2Col1d {
            kernel: self.kernel,
            stride: self.stride,
            pad_left: self.padding,
            pad_right: self.padding,
            upsample: 1,
            ones: false,
        }
    }

    /// The convolution without its bias: `[B·L_out, C_out]` rows (input optionally upsampled
    /// ×`upsample` by nearest neighbour first).
    pub fn forward_no_bias(&self, xs: &Tensor, upsample: usize) -> Result<(Tensor, usize)> {
        let (b, l, c) = xs.dims3()?;
        if c != self.in_dim {
            candle_core::bail!("conv1d: expected {} input channels, got {c}", self.in_dim);
        }
        let geom = Im2Col1d { upsample: upsample.max(1), ..self.geom() };
        let lo = geom.out_len(l);
        let cols = if self.kernel == 1 && self.stride == 1 && self.padding == 0 && upsample <= 1 {
            xs.reshape((b * l, c))?
        } else {
            xs.contiguous()?.apply_op1(geom)?
        };
        Ok((cols.matmul(&self.weight)?, lo))
    }

    /// The convolution of the ×`upsample` nearest-upsampled input.
    pub fn forward_upsampled(&self, xs: &Tensor, upsample: usize) -> Result<Tensor> {
        let b = xs.dim(0)?;
        if xs.track_op() || self.is_trainable() {
            // Training: the bias is one more GEMM row against a ones column, so its gradient
            // comes out of the weight GEMM instead of a strided column sum.
            let (_, l, c) = xs.dims3()?;
            if c != self.in_dim {
                candle_core::bail!("conv1d: expected {} input channels, got {c}", self.in_dim);
            }
            let geom = Im2Col1d { upsample: upsample.max(1), ones: true, ..self.geom() };
            let lo = geom.out_len(l);
            let cols = xs.contiguous()?.apply_op1(geom)?;
            let w = Tensor::cat(&[&self.weight, &self.bias.unsqueeze(0)?], 0)?;
            return cols.matmul(&w)?.reshape((b, lo, self.out_dim));
        }
        let (y, lo) = self.forward_no_bias(xs, upsample)?;
        add_bias(&y, &self.bias)?.reshape((b, lo, self.out_dim))
    }

    /// Whether the weights are tracked for gradients (then the fused kernels are not used).
    pub fn is_trainable(&self) -> bool {
        self.weight.track_op()
    }

    /// The bias.
    pub fn bias(&self) -> &Tensor {
        &self.bias
    }

    /// Output channels.
    pub fn out_dim(&self) -> usize {
        self.out_dim
    }
}

impl Module for Conv1d {
    fn forward(&self, xs: &Tensor) -> Result<Tensor> {
        self.forward_upsampled(xs, 1)
    }
}

// --------------------------------------------------------------------------------------------
// Conv2d (channels last): im2col + GEMM, with the adjoint col2im as backward

/// `[B, H, W, C]` → `[B·H_out·W_out, K·K·C]`: row `(b·H_out + y)·W_out + x` holds the taps of
/// output pixel (y, x), tap-major (`(ky·K + kx)·C + c`), zero outside the padded input. The input
/// is first upsampled ×`upsample` by nearest neighbour (1 = none), so "upsample, pad, conv" is one
/// pass with no intermediate image.
#[derive(Debug, Clone, Copy)]
struct Im2Col2d {
    kernel: usize,
    stride: usize,
    pad: usize,
    upsample: usize,
    /// Append a column of ones (so a bias row in the weight is learnt by the GEMM).
    ones: bool,
}

impl Im2Col2d {
    fn out_len(&self, len: usize) -> usize {
        (len * self.upsample + 2 * self.pad).saturating_sub(self.kernel) / self.stride + 1
    }

    /// Input index along one axis feeding tap `k` of output `i`, if inside the input.
    #[inline]
    fn source(&self, i: usize, k: usize, len: usize) -> Option<usize> {
        let p = (i * self.stride + k) as isize - self.pad as isize;
        (p >= 0 && (p as usize) < len * self.upsample).then(|| p as usize / self.upsample)
    }

    fn width(&self, c: usize) -> usize {
        self.kernel * self.kernel * c + usize::from(self.ones)
    }
}

impl CustomOp1 for Im2Col2d {
    fn name(&self) -> &'static str {
        "im2col2d"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = cpu_f32(storage, layout, "im2col2d")?;
        let (b, h, w, c) = layout.shape().dims4()?;
        let (ho, wo) = (self.out_len(h), self.out_len(w));
        let k = self.kernel;
        let width = self.width(c);
        let mut out = vec![0f32; b * ho * wo * width];
        // One output row of one image per task.
        out.par_chunks_mut(wo * width).enumerate().for_each(|(row, o)| {
            let (bi, oy) = (row / ho, row % ho);
            let xb = &x[bi * h * w * c..(bi + 1) * h * w * c];
            for ky in 0..k {
                let Some(sy) = self.source(oy, ky, h) else { continue };
                let xr = &xb[sy * w * c..(sy + 1) * w * c];
                for ox in 0..wo {
                    let dst = &mut o[ox * width..(ox + 1) * width];
                    for kx in 0..k {
                        if let Some(sx) = self.source(ox, kx, w) {
                            let t = (ky * k + kx) * c;
                            dst[t..t + c].copy_from_slice(&xr[sx * c..(sx + 1) * c]);
                        }
                    }
                }
            }
            if self.ones {
                for ox in 0..wo {
                    o[ox * width + width - 1] = 1.0;
                }
            }
        });
        Ok((CpuStorage::F32(out), Shape::from((b * ho * wo, width))))
    }

    fn bwd(&self, arg: &Tensor, _res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        let (b, h, w, c) = arg.dims4()?;
        let g = grad_res.contiguous()?;
        let op = Col2Im2d { geom: *self, batch: b, height: h, width: w, channels: c };
        Ok(Some(g.apply_op1_no_bwd(&op)?))
    }
}

/// The adjoint of [`Im2Col2d`]: sums each column entry back onto the input pixel it came from.
#[derive(Debug, Clone, Copy)]
struct Col2Im2d {
    geom: Im2Col2d,
    batch: usize,
    height: usize,
    width: usize,
    channels: usize,
}

impl CustomOp1 for Col2Im2d {
    fn name(&self) -> &'static str {
        "col2im2d"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let cols = cpu_f32(storage, layout, "col2im2d")?;
        let (h, w, c) = (self.height, self.width, self.channels);
        let g = self.geom;
        let (ho, wo) = (g.out_len(h), g.out_len(w));
        let k = g.kernel;
        let width = g.width(c);
        // Input rows touched by output row oy are disjoint across rows only when stride ≥ kernel
        // and no upsampling; in general parallelise over images and bands of input rows, each
        // band gathering from the output rows that reach it.
        let mut out = vec![0f32; self.batch * h * w * c];
        out.par_chunks_mut(w * c).enumerate().for_each(|(row, xr)| {
            let (bi, sy) = (row / h, row % h);
            let cb = &cols[bi * ho * wo * width..(bi + 1) * ho * wo * width];
            for oy in 0..ho {
                for ky in 0..k {
                    if g.source(oy, ky, h) != Some(sy) {
                        continue;
                    }
                    for ox in 0..wo {
                        let src = &cb[(oy * wo + ox) * width..(oy * wo + ox + 1) * width];
                        for kx in 0..k {
                            if let Some(sx) = g.source(ox, kx, w) {
                                let t = (ky * k + kx) * c;
                                for (o, v) in xr[sx * c..(sx + 1) * c].iter_mut().zip(&src[t..t + c]) {
                                    *o += v;
                                }
                            }
                        }
                    }
                }
            }
        });
        Ok((CpuStorage::F32(out), Shape::from((self.batch, h, w, c))))
    }
}

/// Channels-last 2D convolution with a square kernel: weight `[C_out, C_in, K, K]` (PyTorch's
/// layout, so checkpoints of candle's `Conv2d` load unchanged), bias `[C_out]`; symmetric zero
/// padding; optional nearest upsampling of the input first. im2col + one GEMM forward, col2im
/// backward (candle's own conv2d has no im2col on CPU and its backward is slow).
#[derive(Debug, Clone)]
pub struct Conv2d {
    weight: Tensor,
    bias: Tensor,
    kernel: usize,
    stride: usize,
    padding: usize,
    in_dim: usize,
    out_dim: usize,
}

/// A [`Conv2d`] named `weight` / `bias` under `vb` (PyTorch's default initialisation).
pub fn conv2d(
    in_dim: usize,
    out_dim: usize,
    kernel: usize,
    stride: usize,
    padding: usize,
    vb: VarBuilder<'_>,
) -> Result<Conv2d> {
    let init = uniform_bound(in_dim * kernel * kernel);
    let weight = vb.get_with_hints((out_dim, in_dim, kernel, kernel), "weight", init)?;
    let bias = vb.get_with_hints(out_dim, "bias", init)?;
    Ok(Conv2d { weight, bias, kernel, stride, padding, in_dim, out_dim })
}

impl Conv2d {
    /// `x` `[B, H, W, C_in]` → `[B, H_out, W_out, C_out]`, the input upsampled ×`upsample`
    /// (nearest) before padding.
    pub fn forward_nhwc(&self, xs: &Tensor, upsample: usize) -> Result<Tensor> {
        let (b, h, w, c) = xs.dims4()?;
        if c != self.in_dim {
            candle_core::bail!("conv2d: expected {} input channels, got {c}", self.in_dim);
        }
        let k = self.kernel;
        let trainable = xs.track_op() || self.weight.track_op();
        let geom = Im2Col2d {
            kernel: k,
            stride: self.stride,
            pad: self.padding,
            upsample: upsample.max(1),
            ones: trainable,
        };
        let (ho, wo) = (geom.out_len(h), geom.out_len(w));
        // [C_out, C_in, K, K] → [K·K·C_in, C_out], the im2col column order.
        let wmat = self.weight.permute((2, 3, 1, 0))?.reshape((k * k * c, self.out_dim))?;
        let plain = k == 1 && self.stride == 1 && self.padding == 0 && upsample <= 1;
        let y = if trainable {
            let cols = xs.contiguous()?.apply_op1(geom)?;
            let wb = Tensor::cat(&[&wmat, &self.bias.unsqueeze(0)?], 0)?;
            cols.matmul(&wb)?
        } else {
            let cols = if plain {
                xs.contiguous()?.reshape((b * h * w, c))?
            } else {
                xs.contiguous()?.apply_op1(geom)?
            };
            add_bias(&cols.matmul(&wmat)?, &self.bias)?
        };
        y.reshape((b, ho, wo, self.out_dim))
    }

    /// Output channels.
    pub fn out_dim(&self) -> usize {
        self.out_dim
    }
}

// --------------------------------------------------------------------------------------------
// Mish

/// Mish(x) = x·tanh(softplus(x)), with its own backward.
#[derive(Debug, Clone, Copy)]
struct MishOp;

/// e^x for f32, branch-free so that loops over it vectorise: range reduction by ln 2 and a
/// degree-6 polynomial (Cephes `expf` coefficients), ≈2 ulp over [−87, 88].
#[inline(always)]
pub fn fast_exp(x: f32) -> f32 {
    let x = x.clamp(-87.0, 88.0);
    // Round to nearest by the 1.5·2^23 trick (`round()` is a libm call on baseline x86-64).
    let n = (x * std::f32::consts::LOG2_E + 12_582_912.0) - 12_582_912.0;
    let r = x - n * 0.693_359_4 - n * -2.121_944_4e-4;
    // Plain multiply-adds, not `mul_add`: without a compile-time FMA target feature `mul_add`
    // becomes a libm call.
    let p = 1.987_569_1e-4f32;
    let p = p * r + 1.398_199_9e-3;
    let p = p * r + 8.333_452e-3;
    let p = p * r + 4.166_579_6e-2;
    let p = p * r + 1.666_666_5e-1;
    let p = p * r + 5e-1;
    let p = p * r * r + r + 1.0;
    p * f32::from_bits(((n as i32 + 127) as u32) << 23)
}

#[inline(always)]
fn mish(x: f32) -> f32 {
    // tanh(ln(1+e^x)) = (e^2x + 2e^x) / (e^2x + 2e^x + 2), exactly 1 in f32 beyond x = 20.
    let e = fast_exp(x.min(20.0));
    let n = e * (e + 2.0);
    x * n / (n + 2.0)
}

#[inline(always)]
fn mish_grad(x: f32) -> f32 {
    // d/dx x·tanh(sp(x)) = t + x·(1 − t²)·σ(x), t = tanh(softplus(x)) = n/(n+2), n = e(e+2).
    let e = fast_exp(x.min(20.0));
    let n = e * (e + 2.0);
    let t = n / (n + 2.0);
    let sig = e / (1.0 + e);
    t + x * (1.0 - t * t) * sig
}

fn map_f32(
    storage: &CpuStorage,
    layout: &Layout,
    op: &str,
    f: fn(f32) -> f32,
) -> Result<(CpuStorage, Shape)> {
    let x = cpu_f32(storage, layout, op)?;
    let mut out = vec![0f32; x.len()];
    out.par_chunks_mut(4096).zip(x.par_chunks(4096)).for_each(|(o, i)| {
        for (o, &v) in o.iter_mut().zip(i) {
            *o = f(v);
        }
    });
    Ok((CpuStorage::F32(out), layout.shape().clone()))
}

impl CustomOp1 for MishOp {
    fn name(&self) -> &'static str {
        "mish"
    }
    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        map_f32(storage, layout, "mish", mish)
    }
    fn bwd(&self, arg: &Tensor, _res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        let d = arg.contiguous()?.apply_op1_no_bwd(&MishGradOp)?;
        Ok(Some(grad_res.mul(&d)?))
    }
}

#[derive(Debug, Clone, Copy)]
struct MishGradOp;

impl CustomOp1 for MishGradOp {
    fn name(&self) -> &'static str {
        "mish-grad"
    }
    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        map_f32(storage, layout, "mish-grad", mish_grad)
    }
}

/// Mish activation (differentiable).
pub fn mish_act(xs: &Tensor) -> Result<Tensor> {
    xs.contiguous()?.apply_op1(MishOp)
}

// --------------------------------------------------------------------------------------------
// Group norm (channels last), optionally fused with Mish

/// Group normalisation over `[B, L, C]` (statistics per sample and group over length and the
/// group's channels), affine `weight`/`bias` of shape `[C]`.
#[derive(Debug, Clone)]
pub struct GroupNorm {
    weight: Tensor,
    bias: Tensor,
    /// `[2, C]`: weight and bias stacked, for the fused kernel.
    affine: Tensor,
    groups: usize,
    channels: usize,
    eps: f64,
}

/// A [`GroupNorm`] named `weight` / `bias` under `vb`.
pub fn group_norm(groups: usize, channels: usize, vb: VarBuilder<'_>) -> Result<GroupNorm> {
    if groups == 0 || !channels.is_multiple_of(groups) {
        candle_core::bail!("group_norm: {channels} channels do not split into {groups} groups");
    }
    let weight = vb.get_with_hints(channels, "weight", Init::Const(1.0))?;
    let bias = vb.get_with_hints(channels, "bias", Init::Const(0.0))?;
    let affine = Tensor::stack(&[&weight, &bias], 0)?;
    Ok(GroupNorm { weight, bias, affine, groups, channels, eps: 1e-5 })
}

/// Fused group norm + affine (+ Mish) on contiguous `[B, L, C]` with affine `[2, C]`.
#[derive(Debug, Clone, Copy)]
struct GroupNormOp {
    groups: usize,
    eps: f32,
    mish: bool,
}

impl CustomOp2 for GroupNormOp {
    fn name(&self) -> &'static str {
        "group-norm-fused"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let x = cpu_f32(s1, l1, "group-norm")?;
        let affine = cpu_f32(s2, l2, "group-norm")?;
        let (b, l, c) = l1.shape().dims3()?;
        let g = self.groups;
        let cg = c / g;
        let (gamma, beta) = affine.split_at(c);
        let mut out = vec![0f32; b * l * c];
        let n = (l * cg) as f64;
        out.par_chunks_mut(l * c).zip(x.par_chunks(l * c)).take(b).for_each(|(ob, xb)| {
            let mut sum = vec![0f64; g];
            let mut sq = vec![0f64; g];
            for row in xb.chunks_exact(c) {
                for (gi, grp) in row.chunks_exact(cg).enumerate() {
                    let mut s = 0f32;
                    let mut q = 0f32;
                    for &v in grp {
                        s += v;
                        q += v * v;
                    }
                    sum[gi] += s as f64;
                    sq[gi] += q as f64;
                }
            }
            let mut scale = vec![0f32; c];
            let mut shift = vec![0f32; c];
            for gi in 0..g {
                let mean = sum[gi] / n;
                let var = (sq[gi] / n - mean * mean).max(0.0);
                let inv = 1.0 / (var + self.eps as f64).sqrt();
                for ci in gi * cg..(gi + 1) * cg {
                    scale[ci] = (inv as f32) * gamma[ci];
                    shift[ci] = beta[ci] - (mean * inv) as f32 * gamma[ci];
                }
            }
            for (orow, xrow) in ob.chunks_exact_mut(c).zip(xb.chunks_exact(c)) {
                for ci in 0..c {
                    let y = xrow[ci] * scale[ci] + shift[ci];
                    orow[ci] = if self.mish { mish(y) } else { y };
                }
            }
        });
        Ok((CpuStorage::F32(out), l1.shape().clone()))
    }
}

/// Group norm + affine on contiguous `[B, L, C]` with its analytic backward (training path).
#[derive(Debug, Clone, Copy)]
struct GroupNormTrainOp {
    groups: usize,
    eps: f32,
}

/// Per (sample, group): mean and 1/σ over the group's `L × C/G` values.
fn group_stats(xb: &[f32], c: usize, groups: usize, eps: f64) -> (Vec<f32>, Vec<f32>) {
    let cg = c / groups;
    let mut sum = vec![0f64; groups];
    let mut sq = vec![0f64; groups];
    for row in xb.chunks_exact(c) {
        for (gi, grp) in row.chunks_exact(cg).enumerate() {
            let (mut s, mut q) = (0f32, 0f32);
            for &v in grp {
                s += v;
                q += v * v;
            }
            sum[gi] += f64::from(s);
            sq[gi] += f64::from(q);
        }
    }
    let n = (xb.len() / c * cg) as f64;
    let mut mean = vec![0f32; groups];
    let mut inv = vec![0f32; groups];
    for gi in 0..groups {
        let m = sum[gi] / n;
        mean[gi] = m as f32;
        inv[gi] = (1.0 / ((sq[gi] / n - m * m).max(0.0) + eps).sqrt()) as f32;
    }
    (mean, inv)
}

impl candle_core::CustomOp3 for GroupNormTrainOp {
    fn name(&self) -> &'static str {
        "group-norm"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let x = cpu_f32(s1, l1, "group-norm")?;
        let gamma = cpu_f32(s2, l2, "group-norm")?;
        let beta = cpu_f32(s3, l3, "group-norm")?;
        let (b, l, c) = l1.shape().dims3()?;
        let cg = c / self.groups;
        let mut out = vec![0f32; b * l * c];
        out.par_chunks_mut(l * c).zip(x.par_chunks(l * c)).for_each(|(ob, xb)| {
            let (mean, inv) = group_stats(xb, c, self.groups, f64::from(self.eps));
            for (orow, xrow) in ob.chunks_exact_mut(c).zip(xb.chunks_exact(c)) {
                for ci in 0..c {
                    let g = ci / cg;
                    orow[ci] = (xrow[ci] - mean[g]) * inv[g] * gamma[ci] + beta[ci];
                }
            }
        });
        Ok((CpuStorage::F32(out), l1.shape().clone()))
    }

    fn bwd(
        &self,
        arg1: &Tensor,
        arg2: &Tensor,
        _arg3: &Tensor,
        _res: &Tensor,
        grad_res: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (b, l, c) = arg1.dims3()?;
        let packed = arg1.apply_op3_no_bwd(
            arg2,
            &grad_res.contiguous()?,
            &GroupNormBwdOp { groups: self.groups, eps: self.eps },
        )?;
        let n = b * l * c;
        let dx = packed.narrow(0, 0, n)?.reshape((b, l, c))?;
        let dgamma = packed.narrow(0, n, c)?;
        let dbeta = packed.narrow(0, n + c, c)?;
        Ok((Some(dx), Some(dgamma), Some(dbeta)))
    }
}

/// Backward of [`GroupNormTrainOp`]: (x, γ, dy) → flat `[dx (B·L·C), dγ (C), dβ (C)]`.
#[derive(Debug, Clone, Copy)]
struct GroupNormBwdOp {
    groups: usize,
    eps: f32,
}

impl candle_core::CustomOp3 for GroupNormBwdOp {
    fn name(&self) -> &'static str {
        "group-norm-bwd"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let x = cpu_f32(s1, l1, "group-norm-bwd")?;
        let gamma = cpu_f32(s2, l2, "group-norm-bwd")?;
        let dy = cpu_f32(s3, l3, "group-norm-bwd")?;
        let (b, l, c) = l1.shape().dims3()?;
        let groups = self.groups;
        let cg = c / groups;
        let n = (l * cg) as f32;
        let per: Vec<(Vec<f32>, Vec<f32>, Vec<f32>)> = (0..b)
            .into_par_iter()
            .map(|bi| {
                let xb = &x[bi * l * c..(bi + 1) * l * c];
                let gb = &dy[bi * l * c..(bi + 1) * l * c];
                let (mean, inv) = group_stats(xb, c, groups, f64::from(self.eps));
                let mut dgamma = vec![0f32; c];
                let mut dbeta = vec![0f32; c];
                // Per group: mean of dxhat and of dxhat·xhat.
                let mut m1 = vec![0f32; groups];
                let mut m2 = vec![0f32; groups];
                for (xrow, grow) in xb.chunks_exact(c).zip(gb.chunks_exact(c)) {
                    for ci in 0..c {
                        let g = ci / cg;
                        let xhat = (xrow[ci] - mean[g]) * inv[g];
                        dgamma[ci] += grow[ci] * xhat;
                        dbeta[ci] += grow[ci];
                        let dxhat = grow[ci] * gamma[ci];
                        m1[g] += dxhat;
                        m2[g] += dxhat * xhat;
                    }
                }
                for g in 0..groups {
                    m1[g] /= n;
                    m2[g] /= n;
                }
                let mut dx = vec![0f32; l * c];
                for ((drow, xrow), grow) in
                    dx.chunks_exact_mut(c).zip(xb.chunks_exact(c)).zip(gb.chunks_exact(c))
                {
                    for ci in 0..c {
                        let g = ci / cg;
                        let xhat = (xrow[ci] - mean[g]) * inv[g];
                        drow[ci] = inv[g] * (grow[ci] * gamma[ci] - m1[g] - xhat * m2[g]);
                    }
                }
                (dx, dgamma, dbeta)
            })
            .collect();
        let mut out = Vec::with_capacity(b * l * c + 2 * c);
        let mut dgamma = vec![0f32; c];
        let mut dbeta = vec![0f32; c];
        for (dx, dg, db) in per {
            out.extend_from_slice(&dx);
            for ci in 0..c {
                dgamma[ci] += dg[ci];
                dbeta[ci] += db[ci];
            }
        }
        out.extend_from_slice(&dgamma);
        out.extend_from_slice(&dbeta);
        let len = out.len();
        Ok((CpuStorage::F32(out), Shape::from(len)))
    }
}

impl GroupNorm {
    fn forward_impl(&self, xs: &Tensor, with_mish: bool) -> Result<Tensor> {
        let (b, l, c) = xs.dims3()?;
        if c != self.channels {
            candle_core::bail!("group_norm: expected {} channels, got {c}", self.channels);
        }
        if !xs.track_op() && !self.weight.track_op() {
            let op = GroupNormOp { groups: self.groups, eps: self.eps as f32, mish: with_mish };
            return xs.contiguous()?.apply_op2_no_bwd(&self.affine, &op);
        }
        let _ = (b, l);
        let op = GroupNormTrainOp { groups: self.groups, eps: self.eps as f32 };
        let y = xs.contiguous()?.apply_op3(&self.weight, &self.bias, op)?;
        if with_mish { mish_act(&y) } else { Ok(y) }
    }

    /// Group norm followed by Mish.
    pub fn forward_mish(&self, xs: &Tensor) -> Result<Tensor> {
        self.forward_impl(xs, true)
    }
}

impl Module for GroupNorm {
    fn forward(&self, xs: &Tensor) -> Result<Tensor> {
        self.forward_impl(xs, false)
    }
}

// --------------------------------------------------------------------------------------------
// Fused conv epilogue for inference: bias + group norm + affine + Mish, then FiLM or residual

/// What follows the normalised, activated block output in [`FusedNormOp`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Epilogue {
    /// Nothing.
    Plain,
    /// `y·(1 + scale_g) + shift_g` with the third input `[G, 2, C]` (scale, shift per condition).
    Film,
    /// `y + r + r_bias` with the third input `r` `[B·L, C]` and `r_bias` = params row 3.
    Residual,
}

/// `Mish(GN(x + bias)·γ + β)` followed by an [`Epilogue`], on the GEMM output `x` `[B·L, C]`
/// (rows of `len` positions per sample), params `[4, C]` = (bias, γ, β, residual bias). Output
/// `[B, L, C]`. No backward: the training path composes the same arithmetic from candle ops.
#[derive(Debug, Clone, Copy)]
pub struct FusedNormOp {
    /// Group-norm groups.
    pub groups: usize,
    /// Positions per sample.
    pub len: usize,
    /// Epilogue.
    pub epilogue: Epilogue,
    /// Group-norm epsilon.
    pub eps: f32,
}

impl candle_core::CustomOp3 for FusedNormOp {
    fn name(&self) -> &'static str {
        "fused-norm"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let x = cpu_f32(s1, l1, "fused-norm")?;
        let params = cpu_f32(s2, l2, "fused-norm")?;
        let extra = cpu_f32(s3, l3, "fused-norm")?;
        let (rows, c) = l1.shape().dims2()?;
        let l = self.len;
        if l == 0 || rows % l != 0 || params.len() != 4 * c || c % self.groups != 0 {
            candle_core::bail!("fused-norm: bad shapes rows {rows} len {l} channels {c}");
        }
        let b = rows / l;
        let (bias, rest) = params.split_at(c);
        let (gamma, rest) = rest.split_at(c);
        let (beta, res_bias) = rest.split_at(c);
        let per_group = match self.epilogue {
            Epilogue::Film => {
                let g = extra.len() / (2 * c);
                if g == 0 || !b.is_multiple_of(g) {
                    candle_core::bail!("fused-norm: {b} samples do not split over {g} conditions");
                }
                b / g
            }
            Epilogue::Residual => {
                if extra.len() != rows * c {
                    candle_core::bail!(
                        "fused-norm: residual has {} values, expected {}",
                        extra.len(),
                        rows * c
                    );
                }
                1
            }
            Epilogue::Plain => 1,
        };
        let groups = self.groups;
        let cg = c / groups;
        let n = (l * cg) as f64;
        let eps = f64::from(self.eps);
        let mut out = vec![0f32; rows * c];
        out.par_chunks_mut(l * c).enumerate().for_each(|(bi, ob)| {
            let xb = &x[bi * l * c..(bi + 1) * l * c];
            let mut sum = vec![0f64; groups];
            let mut sq = vec![0f64; groups];
            for row in xb.chunks_exact(c) {
                for (gi, (grp, bg)) in row.chunks_exact(cg).zip(bias.chunks_exact(cg)).enumerate() {
                    let mut s = 0f32;
                    let mut q = 0f32;
                    for (&v, &bb) in grp.iter().zip(bg) {
                        let v = v + bb;
                        s += v;
                        q += v * v;
                    }
                    sum[gi] += f64::from(s);
                    sq[gi] += f64::from(q);
                }
            }
            let mut scale = vec![0f32; c];
            let mut shift = vec![0f32; c];
            for gi in 0..groups {
                let mean = sum[gi] / n;
                let var = (sq[gi] / n - mean * mean).max(0.0);
                let inv = 1.0 / (var + eps).sqrt();
                for ci in gi * cg..(gi + 1) * cg {
                    scale[ci] = inv as f32 * gamma[ci];
                    shift[ci] = beta[ci] + (bias[ci] - mean as f32) * scale[ci];
                }
            }
            match self.epilogue {
                // Iterator zips (no indexing, so no bounds checks) so the loops vectorise.
                Epilogue::Plain => {
                    for (orow, xrow) in ob.chunks_exact_mut(c).zip(xb.chunks_exact(c)) {
                        for (((o, &x), &a), &s) in orow.iter_mut().zip(xrow).zip(&scale).zip(&shift) {
                            *o = mish(x * a + s);
                        }
                    }
                }
                Epilogue::Film => {
                    let g = bi / per_group;
                    let film = &extra[g * 2 * c..(g + 1) * 2 * c];
                    let (fs, ft) = film.split_at(c);
                    let fs1: Vec<f32> = fs.iter().map(|v| 1.0 + v).collect();
                    for (orow, xrow) in ob.chunks_exact_mut(c).zip(xb.chunks_exact(c)) {
                        for (((((o, &x), &a), &s), &m), &t) in
                            orow.iter_mut().zip(xrow).zip(&scale).zip(&shift).zip(&fs1).zip(ft)
                        {
                            *o = mish(x * a + s) * m + t;
                        }
                    }
                }
                Epilogue::Residual => {
                    let rb = &extra[bi * l * c..(bi + 1) * l * c];
                    for ((orow, xrow), rrow) in
                        ob.chunks_exact_mut(c).zip(xb.chunks_exact(c)).zip(rb.chunks_exact(c))
                    {
                        for (((((o, &x), &a), &s), &r), &rbias) in
                            orow.iter_mut().zip(xrow).zip(&scale).zip(&shift).zip(rrow).zip(res_bias)
                        {
                            *o = mish(x * a + s) + r + rbias;
                        }
                    }
                }
            }
        });
        Ok((CpuStorage::F32(out), Shape::from((b, l, c))))
    }
}

impl GroupNorm {
    /// `[4, C]` parameter block for [`FusedNormOp`]: (conv bias, γ, β, residual bias or 0).
    pub fn fused_params(&self, conv_bias: &Tensor, residual_bias: Option<&Tensor>) -> Result<Tensor> {
        let zeros = self.bias.zeros_like()?;
        let rb = residual_bias.unwrap_or(&zeros);
        Tensor::stack(&[&conv_bias.detach(), &self.weight.detach(), &self.bias.detach(), &rb.detach()], 0)
    }

    /// Group count.
    pub fn groups(&self) -> usize {
        self.groups
    }

    /// Epsilon.
    pub fn eps(&self) -> f32 {
        self.eps as f32
    }
}

// --------------------------------------------------------------------------------------------
// Layer norm (unfused, differentiable) and softmax choice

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

// --------------------------------------------------------------------------------------------
// Embeddings and misc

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::MaxAbs as _;
    use candle_core::{Device, Var};

    fn rand(shape: &[usize], seed: u64) -> Tensor {
        use rand::{Rng as _, SeedableRng as _};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let n: usize = shape.iter().product();
        let v: Vec<f32> = (0..n).map(|_| rng.random_range(-2.0..2.0)).collect();
        Tensor::from_vec(v, shape, &Device::Cpu).unwrap()
    }

    fn max_diff(a: &Tensor, b: &Tensor) -> f32 {
        (a - b).unwrap().max_abs()
    }

    #[test]
    fn im2col_conv_matches_candle_conv1d() {
        let x = rand(&[2, 11, 3], 1);
        let w = rand(&[5, 3, 4], 2); // [K, Cin, Cout]
        let b = rand(&[4], 3);
        for (stride, pad) in [(1, 2), (2, 1), (1, 0)] {
            let conv = Conv1d {
                weight: w.reshape((15, 4)).unwrap(),
                bias: b.clone(),
                kernel: 5,
                stride,
                padding: pad,
                in_dim: 3,
                out_dim: 4,
            };
            let ours = conv.forward(&x).unwrap();
            // candle conv1d: x [B, C, L], w [Cout, Cin, K]
            let wt = w.permute((2, 1, 0)).unwrap().contiguous().unwrap();
            let reference = x
                .transpose(1, 2)
                .unwrap()
                .contiguous()
                .unwrap()
                .conv1d(&wt, pad, stride, 1, 1)
                .unwrap()
                .broadcast_add(&b.reshape((1, 4, 1)).unwrap())
                .unwrap()
                .transpose(1, 2)
                .unwrap();
            assert_eq!(ours.dims(), reference.dims());
            assert!(max_diff(&ours, &reference) < 1e-4);
        }
    }

    #[test]
    fn im2col_backward_matches_composed_ops() {
        let x = Var::from_tensor(&rand(&[2, 7, 3], 4)).unwrap();
        let op = Im2Col1d { kernel: 3, stride: 2, pad_left: 1, pad_right: 1, upsample: 1, ones: false };
        let cols = x.as_tensor().apply_op1(op).unwrap();
        let weights = rand(cols.dims(), 5);
        let g1 = (cols * &weights).unwrap().sum_all().unwrap().backward().unwrap();
        let g1 = g1.get(x.as_tensor()).unwrap();
        // Composed: pad, gather taps by narrow.
        let p = x.as_tensor().pad_with_zeros(1, 1, 1).unwrap();
        let lo = op.out_len(7);
        let mut rows = Vec::new();
        for i in 0..lo {
            let taps: Vec<Tensor> = (0..3).map(|k| p.narrow(1, i * 2 + k, 1).unwrap()).collect();
            rows.push(Tensor::cat(&taps, 2).unwrap());
        }
        let composed = Tensor::cat(&rows, 1).unwrap().reshape((2 * lo, 9)).unwrap();
        let g2 = (composed * &weights).unwrap().sum_all().unwrap().backward().unwrap();
        let g2 = g2.get(x.as_tensor()).unwrap();
        assert!(max_diff(g1, g2) < 1e-5);
    }

    /// Our conv2d (channels last, fused upsample + pad) against candle's conv2d on channels-first
    /// input with explicit nearest upsampling and zero padding: outputs and the gradients of
    /// input, weight and bias, for the VAE's and backbone's geometries.
    #[test]
    fn im2col_conv2d_matches_candle_conv2d_forward_and_backward() {
        for (k, stride, pad, up, (h, w)) in [
            (3, 1, 1, 1, (7, 9)),
            (2, 2, 0, 1, (8, 6)),
            (3, 3, 0, 1, (9, 12)),
            (3, 1, 1, 3, (3, 4)),
            (1, 1, 0, 1, (4, 5)),
            (4, 4, 0, 1, (8, 8)),
            (3, 1, 1, 2, (4, 3)),
        ] {
            let (cin, cout) = (3, 4);
            let x = Var::from_tensor(&rand(&[2, h, w, cin], 11)).unwrap();
            let wt = Var::from_tensor(&rand(&[cout, cin, k, k], 12)).unwrap();
            let bias = Var::from_tensor(&rand(&[cout], 13)).unwrap();
            let conv = Conv2d {
                weight: wt.as_tensor().clone(),
                bias: bias.as_tensor().clone(),
                kernel: k,
                stride,
                padding: pad,
                in_dim: cin,
                out_dim: cout,
            };
            let ours = conv.forward_nhwc(x.as_tensor(), up).unwrap();
            let nchw = x.as_tensor().permute((0, 3, 1, 2)).unwrap();
            let nchw = if up > 1 { nchw.upsample_nearest2d(h * up, w * up).unwrap() } else { nchw };
            let padded = nchw.pad_with_zeros(2, pad, pad).unwrap().pad_with_zeros(3, pad, pad).unwrap();
            let reference = padded
                .conv2d(wt.as_tensor(), 0, stride, 1, 1)
                .unwrap()
                .broadcast_add(&bias.as_tensor().reshape((1, cout, 1, 1)).unwrap())
                .unwrap()
                .permute((0, 2, 3, 1))
                .unwrap();
            assert_eq!(ours.dims(), reference.dims(), "k {k} stride {stride} up {up}");
            assert!(max_diff(&ours, &reference) < 1e-4, "forward, k {k} stride {stride} up {up}");
            let probe = rand(ours.dims(), 14);
            let g1 = (ours * &probe).unwrap().sum_all().unwrap().backward().unwrap();
            let g2 = (reference * &probe).unwrap().sum_all().unwrap().backward().unwrap();
            for (name, v) in [("input", &x), ("weight", &wt), ("bias", &bias)] {
                let d = max_diff(g1.get(v.as_tensor()).unwrap(), g2.get(v.as_tensor()).unwrap());
                assert!(d < 1e-4, "{name} gradient differs by {d}, k {k} stride {stride} up {up}");
            }
            // The inference path (no tracking) gives the same output.
            let frozen =
                Conv2d { weight: wt.as_tensor().detach(), bias: bias.as_tensor().detach(), ..conv.clone() };
            let inf = frozen.forward_nhwc(&x.as_tensor().detach(), up).unwrap();
            assert!(max_diff(&inf, &conv.forward_nhwc(x.as_tensor(), up).unwrap()) < 1e-5);
        }
    }

    #[test]
    fn fast_exp_is_accurate() {
        for i in -870..=880 {
            let x = i as f32 / 10.0;
            let (a, b) = (fast_exp(x), x.exp());
            assert!(((a - b) / b).abs() < 1e-6, "exp({x}): {a} vs {b}");
        }
    }

    #[test]
    fn bias_kernel_matches_broadcast_add() {
        let x = rand(&[37, 5], 9);
        let b = rand(&[5], 10);
        assert!(max_diff(&add_bias(&x, &b).unwrap(), &x.broadcast_add(&b).unwrap()) < 1e-7);
    }

    #[test]
    fn mish_forward_and_gradient() {
        let x = Var::from_tensor(&rand(&[64], 6)).unwrap();
        let y = mish_act(x.as_tensor()).unwrap();
        let reference = (x.as_tensor()
            * x.as_tensor().exp().unwrap().affine(1.0, 1.0).unwrap().log().unwrap().tanh().unwrap())
        .unwrap();
        assert!(max_diff(&y, &reference) < 1e-5);
        let g = y.sum_all().unwrap().backward().unwrap();
        let g = g.get(x.as_tensor()).unwrap();
        let gr = reference.sum_all().unwrap().backward().unwrap();
        assert!(max_diff(g, gr.get(x.as_tensor()).unwrap()) < 1e-4);
    }

    #[test]
    fn group_norm_backward_matches_composed_ops() {
        let x = Var::from_tensor(&rand(&[3, 7, 8], 20)).unwrap();
        let gamma = Var::from_tensor(&rand(&[8], 21)).unwrap();
        let beta = Var::from_tensor(&rand(&[8], 22)).unwrap();
        let w = rand(&[3, 7, 8], 23);
        let op = GroupNormTrainOp { groups: 4, eps: 1e-5 };
        let y = x.as_tensor().apply_op3(gamma.as_tensor(), beta.as_tensor(), op).unwrap();
        let g1 = (&y * &w).unwrap().sum_all().unwrap().backward().unwrap();
        // Composed reference.
        let xg = x.as_tensor().reshape((3, 7, 4, 2)).unwrap();
        let mean = xg.mean_keepdim((1, 3)).unwrap();
        let cen = xg.broadcast_sub(&mean).unwrap();
        let var = cen.sqr().unwrap().mean_keepdim((1, 3)).unwrap();
        let yr = cen
            .broadcast_div(&(var + 1e-5).unwrap().sqrt().unwrap())
            .unwrap()
            .reshape((3, 7, 8))
            .unwrap()
            .broadcast_mul(gamma.as_tensor())
            .unwrap()
            .broadcast_add(beta.as_tensor())
            .unwrap();
        assert!(max_diff(&y, &yr) < 1e-5);
        let g2 = (&yr * &w).unwrap().sum_all().unwrap().backward().unwrap();
        for v in [x.as_tensor(), gamma.as_tensor(), beta.as_tensor()] {
            assert!(max_diff(g1.get(v).unwrap(), g2.get(v).unwrap()) < 1e-4);
        }
    }

    #[test]
    fn fused_group_norm_matches_composed() {
        let dev = Device::Cpu;
        let varmap = candle_nn::VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &dev);
        let gn = group_norm(4, 8, vb).unwrap();
        let w = Var::from_tensor(&rand(&[8], 7)).unwrap();
        let gn = GroupNorm {
            weight: w.as_tensor().clone(),
            affine: Tensor::stack(&[w.as_tensor(), &gn.bias], 0).unwrap(),
            ..gn
        };
        let x = rand(&[3, 10, 8], 8);
        let composed = gn.forward_mish(&x).unwrap(); // weight is a Var: composed path
        let plain = GroupNorm {
            weight: gn.weight.detach(),
            bias: gn.bias.detach(),
            affine: gn.affine.detach(),
            ..gn.clone()
        };
        let fused = plain.forward_mish(&x).unwrap();
        assert!(max_diff(&composed, &fused) < 1e-4);
        assert!(max_diff(&gn.forward(&x).unwrap(), &plain.forward(&x).unwrap()) < 1e-4);
    }
}
