//! Channels-last 1D convolution: im2col (with its adjoint col2im as backward) and one GEMM.

use candle_core::{CpuStorage, CustomOp1, CustomOp3, Layout, Module, Result, Shape, Storage, Tensor};
use candle_nn::VarBuilder;
use rayon::prelude::*;

use super::bias::add_rows;
use super::fused::NormPlan;
use super::{FusedNormOp, add_bias, cpu_f32, uniform_bound};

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

    /// Whether the im2col rows of one zero-padded sample are a sliding window over it: stride 1,
    /// no upsampling, no ones column, and as many outputs as inputs (`K − 1` padding in all), so
    /// row `i` is the `K·C` values from padded position `i` (see [`FusedConvOp`]).
    fn sliding(&self) -> bool {
        self.stride == 1
            && self.upsample == 1
            && !self.ones
            && self.pad_left + self.pad_right + 1 == self.kernel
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

impl Im2Col1d {
    /// Appends the im2col rows of one sample `xb` `[L, C]` to `cols` (each value written once,
    /// nothing zeroed first).
    fn extend_sample(&self, xb: &[f32], c: usize, cols: &mut Vec<f32>) {
        let l = xb.len() / c;
        for i in 0..self.out_len(l) {
            for k in 0..self.kernel {
                match self.source(i, k, l) {
                    Some(s) => cols.extend_from_slice(&xb[s * c..(s + 1) * c]),
                    None => cols.resize(cols.len() + c, 0.0),
                }
            }
            if self.ones {
                cols.push(1.0);
            }
        }
    }
}

/// A convolution and its epilogue (bias alone, or [`FusedNormOp`]'s bias, group norm, Mish, FiLM
/// or residual), run a chunk of whole samples at a time: the chunk's im2col rows (sized to stay in
/// the L2 cache; at stride 1 with "same" padding a sliding window over the zero-padded samples
/// instead of a copy, [`Im2Col1d::sliding`]), one GEMM on the chunk's thread ([`gemm_rows`]), and
/// the epilogue while the GEMM's output is still in cache. The unfused path makes three passes over
/// memory per layer with a buffer K times the activations; this one reads the input and writes the
/// output once. Sampling only (no backward).
#[derive(Debug, Clone)]
struct FusedConvOp {
    geom: Im2Col1d,
    weight: Tensor,
    /// `None`: the bias alone (the second input, `[C_out]`).
    norm: Option<FusedNormOp>,
}

/// Im2col bytes per chunk of [`FusedConvOp`]: half a typical 512 KiB–2 MiB L2. Weights larger
/// than this take the unfused path.
const FUSED_CHUNK_BYTES: usize = 256 * 1024;

thread_local! {
    /// Per thread, [`FusedConvOp`]'s im2col rows and GEMM output of one chunk, kept between
    /// chunks and calls so that neither is allocated (nor zeroed) again.
    static CHUNK_SCRATCH: std::cell::RefCell<(Vec<f32>, Vec<f32>)> = const { std::cell::RefCell::new((Vec::new(), Vec::new())) };
}

/// `dst = lhs · rhs` for `rhs` `[k, n]` row-major and `lhs` `[m, k]` with rows `lhs_rs` values
/// apart (`k` for a plain row-major matrix; less for the overlapping rows of a sliding window),
/// `m` from `dst`'s length, on this thread: the `gemm` crate's kernels called as candle's matmul
/// calls them, without their own parallelism, since [`FusedConvOp`] already runs one chunk per
/// thread. The same kernels, the same blocking and the same sums as candle's matmul, so the same
/// bits (tested).
fn gemm_rows(dst: &mut [f32], lhs: &[f32], lhs_rs: usize, rhs: &[f32], k: usize, n: usize) {
    let m = dst.len() / n.max(1);
    assert!(
        k > 0
            && n > 0
            && m > 0
            && lhs_rs > 0
            && dst.len() == m * n
            && lhs.len() == (m - 1) * lhs_rs + k
            && rhs.len() == k * n,
        "gemm_rows: {m} rows of {k} values {lhs_rs} apart in {} values, x {} values into {} values",
        lhs.len(),
        rhs.len(),
        dst.len()
    );
    // SAFETY: `lhs` holds `m` rows of `k` values `lhs_rs` apart, `rhs` the `[k, n]` and `dst` the
    // `[m, n]` row-major matrix the strides below describe (checked above: the last row ends at
    // the slice's end); `dst` is borrowed mutably and so aliases neither input, and
    // `read_dst = false` means its old values are never read. Overlapping `lhs` rows are only read.
    #[expect(unsafe_code, reason = "gemm's entry point takes raw pointers and strides")]
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            false,
            lhs.as_ptr(),
            1,
            lhs_rs as isize,
            rhs.as_ptr(),
            1,
            n as isize,
            0.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

impl CustomOp3 for FusedConvOp {
    fn name(&self) -> &'static str {
        "fused-conv1d"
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
        let x = cpu_f32(s1, l1, "fused-conv1d")?;
        let params = cpu_f32(s2, l2, "fused-conv1d")?;
        let extra = cpu_f32(s3, l3, "fused-conv1d")?;
        let (b, l, cin) = l1.shape().dims3()?;
        let (width, cout) = self.weight.dims2()?;
        if width != self.geom.kernel * cin + usize::from(self.geom.ones) {
            candle_core::bail!("fused-conv1d: weight has {width} rows for {cin} input channels");
        }
        let lo = self.geom.out_len(l);
        let plan = match self.norm {
            Some(norm) => Some(NormPlan::new(&FusedNormOp { len: lo, ..norm }, b * lo, cout, params, extra)?),
            None if params.len() == cout => None,
            None => candle_core::bail!("fused-conv1d: {} bias values for {cout} channels", params.len()),
        };
        let per_chunk = (FUSED_CHUNK_BYTES / (4 * lo * width)).clamp(1, b);
        let (weight, weight_layout) = self.weight.storage_and_layout();
        let w = match &*weight {
            Storage::Cpu(s) => cpu_f32(s, weight_layout, "fused-conv1d")?,
            _ => candle_core::bail!("fused-conv1d: the weight is not on the CPU"),
        };
        let mut out = vec![0f32; b * lo * cout];
        let sliding = self.geom.sliding();
        let (pad_left, pad_right) = (self.geom.pad_left, self.geom.pad_right);
        out.par_chunks_mut(per_chunk * lo * cout).enumerate().for_each(|(ci, oc)| {
            let first = ci * per_chunk;
            let samples = oc.len() / (lo * cout);
            CHUNK_SCRATCH.with_borrow_mut(|(cols, h)| {
                cols.clear();
                // The GEMM's lhs rows, their stride, and the GEMM output rows per sample.
                let (rows, lhs_rs, rows_per_sample) = if sliding {
                    // The chunk's samples one after the other, each between its zero padding: row
                    // `i` of a sample's im2col matrix is then the `K·C_in` values from its position
                    // `i`, so the GEMM reads overlapping rows `C_in` apart instead of a K-fold copy.
                    // The rows that straddle two samples are computed and skipped.
                    for bi in first..first + samples {
                        cols.resize(cols.len() + pad_left * cin, 0.0);
                        cols.extend_from_slice(&x[bi * l * cin..(bi + 1) * l * cin]);
                        cols.resize(cols.len() + pad_right * cin, 0.0);
                    }
                    let padded = l + pad_left + pad_right;
                    (samples * padded - (self.geom.kernel - 1), cin, padded)
                } else {
                    for bi in first..first + samples {
                        self.geom.extend_sample(&x[bi * l * cin..(bi + 1) * l * cin], cin, cols);
                    }
                    (samples * lo, width, lo)
                };
                if plan.is_none() && rows_per_sample == lo {
                    // The bias alone on rows with no gaps: the GEMM writes the output itself.
                    gemm_rows(oc, cols, lhs_rs, w, width, cout);
                    add_rows(oc, params);
                    return;
                }
                h.resize(rows * cout, 0.0);
                gemm_rows(h, cols, lhs_rs, w, width, cout);
                for (j, os) in oc.chunks_exact_mut(lo * cout).enumerate() {
                    let hs = &h[j * rows_per_sample * cout..][..lo * cout];
                    match &plan {
                        Some(plan) => plan.sample(first + j, hs, os),
                        None => {
                            os.copy_from_slice(hs);
                            add_rows(os, params);
                        }
                    }
                }
            });
        });
        Ok((CpuStorage::F32(out), Shape::from((b, lo, cout))))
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

    /// The convolution followed by the fused epilogue `norm` (its `len` is set here), with
    /// `params` `[4, C_out]` and `extra` as [`FusedNormOp`] takes them: one pass over memory
    /// (see `FusedConvOp`). Output `[B, L_out, C_out]`. Sampling only: the inputs must not need
    /// a gradient.
    pub fn forward_fused(
        &self,
        xs: &Tensor,
        params: &Tensor,
        extra: &Tensor,
        norm: FusedNormOp,
    ) -> Result<Tensor> {
        if !self.fits_a_chunk() {
            let (h, lo) = self.forward_no_bias(xs, 1)?;
            let norm = FusedNormOp { len: lo, ..norm };
            return h.apply_op3_no_bwd(&params.contiguous()?, &extra.contiguous()?, &norm);
        }
        self.chunked(xs, 1, params, extra, Some(norm))
    }

    /// Whether the weight fits the cache beside a chunk of [`FusedConvOp`]. One that does not
    /// would be packed again for every chunk (the paper config's 20 MB ones for every sample):
    /// it takes one GEMM over the batch.
    fn fits_a_chunk(&self) -> bool {
        4 * self.weight.elem_count() <= FUSED_CHUNK_BYTES
    }

    fn chunked(
        &self,
        xs: &Tensor,
        upsample: usize,
        params: &Tensor,
        extra: &Tensor,
        norm: Option<FusedNormOp>,
    ) -> Result<Tensor> {
        let (_, _, c) = xs.dims3()?;
        if c != self.in_dim {
            candle_core::bail!("conv1d: expected {} input channels, got {c}", self.in_dim);
        }
        let geom = Im2Col1d { upsample: upsample.max(1), ..self.geom() };
        let op = FusedConvOp { geom, weight: self.weight.detach(), norm };
        xs.contiguous()?.apply_op3_no_bwd(&params.contiguous()?, &extra.contiguous()?, &op)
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
        if self.fits_a_chunk() {
            return self.chunked(xs, upsample, &self.bias, &self.bias, None);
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
#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::Epilogue;
    use crate::nn::test_support::{max_diff, rand};
    use candle_core::Var;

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

    /// The chunked conv + epilogue is the unfused pair (im2col over the whole batch, one GEMM,
    /// [`FusedNormOp`] or the bias add) to the bit, with chunks that split FiLM conditions and a
    /// short last chunk.
    #[test]
    fn fused_conv_is_the_unfused_conv_and_epilogue_to_the_bit() {
        let (b, l, cin, cout) = (12, 40, 64, 16);
        // 40 × 320 × 4 bytes of im2col a sample: chunks of 5, 5 and 2 samples; a 20 KB weight.
        assert_eq!(FUSED_CHUNK_BYTES / (4 * l * 5 * cin), 5);
        assert!(4 * 5 * cin * cout < FUSED_CHUNK_BYTES);
        let x = rand(&[b, l, cin], 11);
        let params = rand(&[4, cout], 12);
        let bits = |t: &Tensor| -> Vec<u32> {
            t.flatten_all().unwrap().to_vec1::<f32>().unwrap().iter().map(|v| v.to_bits()).collect()
        };
        // Stride 1 with "same" padding takes the sliding-window GEMM, stride 2 the im2col copy.
        for (kernel, padding, stride) in [(5, 2, 1), (5, 2, 2), (3, 1, 1), (1, 0, 1)] {
            let conv = Conv1d {
                weight: rand(&[kernel * cin, cout], 13),
                bias: rand(&[cout], 14),
                kernel,
                stride,
                padding,
                in_dim: cin,
                out_dim: cout,
            };
            assert_eq!(conv.geom().sliding(), stride == 1);
            let lo = conv.out_len(l);
            let film = rand(&[3, 2, cout], 15); // 3 conditions of 4 samples
            let residual = rand(&[b * lo, cout], 16);
            for (epilogue, extra) in
                [(Epilogue::Plain, &params), (Epilogue::Film, &film), (Epilogue::Residual, &residual)]
            {
                let op = FusedNormOp { groups: 4, len: lo, epilogue, eps: 1e-5 };
                let (h, _) = conv.forward_no_bias(&x, 1).unwrap();
                let unfused = h.apply_op3_no_bwd(&params, extra, &op).unwrap();
                let fused = conv.forward_fused(&x, &params, extra, op).unwrap();
                assert_eq!(fused.dims(), &[b, lo, cout]);
                assert_eq!(bits(&fused), bits(&unfused), "kernel {kernel}, stride {stride}, {epilogue:?}");
            }
            // The bias alone (the down and up convolutions), upsampled or not.
            for upsample in [1, 2] {
                let (h, lo) = conv.forward_no_bias(&x, upsample).unwrap();
                let unfused = add_bias(&h, &conv.bias).unwrap().reshape((b, lo, cout)).unwrap();
                let fused = conv.forward_upsampled(&x, upsample).unwrap();
                assert_eq!(
                    bits(&fused),
                    bits(&unfused),
                    "kernel {kernel}, stride {stride}, upsample {upsample}"
                );
            }
        }
    }

    /// `gemm_rows` by hand: `[[1, 2, 3], [4, 5, 6]] · [[1, 0], [0, 1], [1, -1]]`; at the fused
    /// convolution's shapes, candle's matmul to the bit; stale values in `dst` are not read.
    #[test]
    fn gemm_rows_is_the_product_by_hand_and_candles_matmul_to_the_bit() {
        let mut dst = [f32::NAN; 4];
        gemm_rows(&mut dst, &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0], 3, &[1.0, 0.0, 0.0, 1.0, 1.0, -1.0], 3, 2);
        assert_eq!(dst, [4.0, -1.0, 10.0, -1.0]);
        for (m, k, n) in [(800, 321, 64), (200, 241, 24), (7, 16, 48)] {
            let (a, b) = (rand(&[m, k], 1), rand(&[k, n], 2));
            let want: Vec<f32> = a.matmul(&b).unwrap().flatten_all().unwrap().to_vec1().unwrap();
            let mut got = vec![f32::NAN; m * n];
            let (av, bv): (Vec<f32>, Vec<f32>) =
                (a.flatten_all().unwrap().to_vec1().unwrap(), b.flatten_all().unwrap().to_vec1().unwrap());
            gemm_rows(&mut got, &av, k, &bv, k, n);
            assert!(
                got.iter().zip(&want).all(|(g, w)| g.to_bits() == w.to_bits()),
                "[{m}, {k}] x [{k}, {n}]"
            );
        }
    }

    #[test]
    #[should_panic(expected = "gemm_rows")]
    fn gemm_rows_refuses_mismatched_lengths() {
        gemm_rows(&mut [0.0; 4], &[1.0; 5], 3, &[1.0; 6], 3, 2);
    }

    #[test]
    fn fused_conv_refuses_mismatched_inputs() {
        let conv = Conv1d {
            weight: rand(&[15, 4], 1),
            bias: rand(&[4], 2),
            kernel: 5,
            stride: 1,
            padding: 2,
            in_dim: 3,
            out_dim: 4,
        };
        let params = rand(&[4, 4], 3);
        let op = |epilogue| FusedNormOp { groups: 2, len: 9, epilogue, eps: 1e-5 };
        let x = rand(&[6, 9, 3], 4);
        // Six samples do not split over four FiLM conditions.
        let film = rand(&[4, 2, 4], 5);
        let err = conv.forward_fused(&x, &params, &film, op(Epilogue::Film)).unwrap_err().to_string();
        assert!(err.contains("do not split over 4 conditions"), "{err}");
        // A residual of the wrong length.
        let short = rand(&[6 * 9 - 1, 4], 6);
        let err = conv.forward_fused(&x, &params, &short, op(Epilogue::Residual)).unwrap_err().to_string();
        assert!(err.contains("residual has"), "{err}");
        // Input channels other than the weight's.
        let wide = rand(&[6, 9, 5], 7);
        assert!(conv.forward_fused(&wide, &params, &params, op(Epilogue::Plain)).is_err());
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
}
