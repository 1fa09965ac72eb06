//! Channels-last 2D convolution: im2col + GEMM, with the adjoint col2im as backward.

use candle_core::{CpuStorage, CustomOp1, Layout, Result, Shape, Tensor};
use candle_nn::VarBuilder;
use rayon::prelude::*;

use super::{add_bias, cpu_f32, uniform_bound};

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
#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::test_support::{max_diff, rand};
    use candle_core::Var;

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
}
