//! Fused conv epilogue for inference: bias + group norm + affine + Mish, then FiLM or residual.

use candle_core::{CpuStorage, Layout, Result, Shape};
use rayon::prelude::*;

use super::cpu_f32;
use super::group_norm::group_moments;
use super::mish::mish;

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
        let plan = NormPlan::new(self, rows, c, params, extra)?;
        let (b, l) = (rows / self.len, self.len);
        let mut out = vec![0f32; rows * c];
        out.par_chunks_mut(l * c).enumerate().for_each(|(bi, ob)| {
            plan.sample(bi, &x[bi * l * c..(bi + 1) * l * c], ob);
        });
        Ok((CpuStorage::F32(out), Shape::from((b, l, c))))
    }
}

/// The per-channel parameters of one [`FusedNormOp`] call.
struct Params<'a> {
    bias: &'a [f32],
    gamma: &'a [f32],
    beta: &'a [f32],
    res_bias: &'a [f32],
    groups: usize,
    eps: f32,
}

/// One sample's [`Epilogue`] with its data.
#[derive(Clone, Copy)]
enum Tail<'a> {
    Plain,
    /// `[2, C]`: scale, shift of the sample's condition.
    Film(&'a [f32]),
    /// The sample's `[L, C]` residual.
    Residual(&'a [f32]),
}

/// One [`FusedNormOp`] over `rows` GEMM output rows of `c` channels, its inputs checked: what
/// [`FusedNormOp`] runs per sample, and the fused convolutions of [`super::conv1d`] per chunk.
pub(super) struct NormPlan<'a> {
    params: Params<'a>,
    epilogue: Epilogue,
    extra: &'a [f32],
    /// Positions per sample.
    len: usize,
    /// Samples per FiLM condition.
    per_group: usize,
}

impl<'a> NormPlan<'a> {
    /// Checks `params` `[4, c]` and `extra` (FiLM `[G, 2, c]`, residual `[rows, c]`) against `op`.
    pub(super) fn new(
        op: &FusedNormOp,
        rows: usize,
        c: usize,
        params: &'a [f32],
        extra: &'a [f32],
    ) -> Result<Self> {
        let l = op.len;
        if l == 0
            || !rows.is_multiple_of(l)
            || params.len() != 4 * c
            || op.groups == 0
            || !c.is_multiple_of(op.groups)
        {
            candle_core::bail!("fused-norm: bad shapes rows {rows} len {l} channels {c}");
        }
        let b = rows / l;
        let per_group = match op.epilogue {
            Epilogue::Film => {
                let g = extra.len() / (2 * c);
                if g == 0 || !b.is_multiple_of(g) || extra.len() != g * 2 * c {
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
        let (bias, rest) = params.split_at(c);
        let (gamma, rest) = rest.split_at(c);
        let (beta, res_bias) = rest.split_at(c);
        let params = Params { bias, gamma, beta, res_bias, groups: op.groups, eps: op.eps };
        Ok(Self { params, epilogue: op.epilogue, extra, len: l, per_group })
    }

    /// Sample `bi`: `xb` (its `[L, C]` GEMM output) normalised, activated and combined into `ob`.
    pub(super) fn sample(&self, bi: usize, xb: &[f32], ob: &mut [f32]) {
        let c = self.params.bias.len();
        let lc = self.len * c;
        let tail = match self.epilogue {
            Epilogue::Plain => Tail::Plain,
            Epilogue::Film => {
                let g = bi / self.per_group;
                Tail::Film(&self.extra[g * 2 * c..(g + 1) * 2 * c])
            }
            Epilogue::Residual => Tail::Residual(&self.extra[bi * lc..(bi + 1) * lc]),
        };
        fused_sample(xb, &self.params, tail, ob);
    }
}

/// One sample `[L, C]` of [`FusedNormOp`]: group statistics, then the normalised, activated and
/// combined output. Compiled for AVX-512, AVX2 + FMA and baseline x86-64 and picked at run time
/// (`multiversion`): every operation is an IEEE one (Rust never contracts `a·b + c` into an
/// FMA, and the reductions keep their order), so all paths give the same bits.
#[cfg_attr(
    feature = "avx512",
    multiversion::multiversion(targets("x86_64+avx512f+avx512bw+avx512vl+avx2+fma", "x86_64+avx2+fma"))
)]
#[cfg_attr(not(feature = "avx512"), multiversion::multiversion(targets("x86_64+avx2+fma")))]
fn fused_sample(xb: &[f32], p: &Params<'_>, tail: Tail<'_>, ob: &mut [f32]) {
    let c = p.bias.len();
    let groups = p.groups;
    let cg = c / groups;
    let mut scale = vec![0f32; c];
    let mut shift = vec![0f32; c];
    let moments = group_moments(xb, c, groups, Some(p.bias), f64::from(p.eps));
    for (gi, (mean, inv)) in moments.into_iter().enumerate() {
        for ci in gi * cg..(gi + 1) * cg {
            scale[ci] = inv as f32 * p.gamma[ci];
            shift[ci] = p.beta[ci] + (p.bias[ci] - mean as f32) * scale[ci];
        }
    }
    // Iterator zips (no indexing, so no bounds checks) so the loops vectorise.
    match tail {
        Tail::Plain => {
            for (orow, xrow) in ob.chunks_exact_mut(c).zip(xb.chunks_exact(c)) {
                for (((o, &x), &a), &s) in orow.iter_mut().zip(xrow).zip(&scale).zip(&shift) {
                    *o = mish(x * a + s);
                }
            }
        }
        Tail::Film(film) => {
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
        Tail::Residual(rb) => {
            for ((orow, xrow), rrow) in ob.chunks_exact_mut(c).zip(xb.chunks_exact(c)).zip(rb.chunks_exact(c))
            {
                for (((((o, &x), &a), &s), &r), &rbias) in
                    orow.iter_mut().zip(xrow).zip(&scale).zip(&shift).zip(rrow).zip(p.res_bias)
                {
                    *o = mish(x * a + s) + r + rbias;
                }
            }
        }
    }
}
