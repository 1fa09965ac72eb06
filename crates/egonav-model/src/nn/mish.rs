//! Mish activation with its own backward, and the branch-free `exp` behind it.

use candle_core::{CpuStorage, CustomOp1, Layout, Result, Shape, Tensor};
use rayon::prelude::*;

use super::cpu_f32;

/// Mish(x) = x·tanh(softplus(x)), with its own backward.
#[derive(Debug, Clone, Copy)]
struct MishOp;

/// e^x for f32, branch-free so that loops over it vectorise: range reduction by ln 2 and a
/// degree-6 polynomial (Cephes `expf` coefficients), ≈2 ulp over [−87, 88].
#[inline(always)]
pub fn fast_exp(x: f32) -> f32 {
    let x = x.clamp(-87.0, 88.0);
    // Round to nearest by the 1.5·2^23 trick (`round()` is a libm call on baseline x86-64):
    // `t`'s low mantissa bits then hold n itself, offset by 1.5·2^23's bits.
    let t = x * std::f32::consts::LOG2_E + 12_582_912.0;
    let n = t - 12_582_912.0;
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
    // 2^n from those bits in integer arithmetic: `n as i32` is a saturating cast, which keeps
    // the loops around this function scalar (a compare and a branchless select per element).
    p * f32::from_bits(t.to_bits().wrapping_sub(0x4B40_0000 - 127) << 23)
}

#[inline(always)]
pub(super) fn mish(x: f32) -> f32 {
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

/// `out[i] = f(x[i])` for `f` = [`mish`] or [`mish_grad`], compiled for AVX-512, AVX2 + FMA and
/// baseline x86-64 and picked at run time (the same bits on every path).
#[cfg_attr(
    feature = "avx512",
    multiversion::multiversion(targets("x86_64+avx512f+avx512bw+avx512vl+avx2+fma", "x86_64+avx2+fma"))
)]
#[cfg_attr(not(feature = "avx512"), multiversion::multiversion(targets("x86_64+avx2+fma")))]
fn map_slice(out: &mut [f32], x: &[f32], grad: bool) {
    if grad {
        for (o, &v) in out.iter_mut().zip(x) {
            *o = mish_grad(v);
        }
    } else {
        for (o, &v) in out.iter_mut().zip(x) {
            *o = mish(v);
        }
    }
}

fn map_f32(storage: &CpuStorage, layout: &Layout, op: &str, grad: bool) -> Result<(CpuStorage, Shape)> {
    let x = cpu_f32(storage, layout, op)?;
    let mut out = vec![0f32; x.len()];
    out.par_chunks_mut(4096).zip(x.par_chunks(4096)).for_each(|(o, i)| map_slice(o, i, grad));
    Ok((CpuStorage::F32(out), layout.shape().clone()))
}

impl CustomOp1 for MishOp {
    fn name(&self) -> &'static str {
        "mish"
    }
    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        map_f32(storage, layout, "mish", false)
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
        map_f32(storage, layout, "mish-grad", true)
    }
}

/// Mish activation (differentiable).
pub fn mish_act(xs: &Tensor) -> Result<Tensor> {
    xs.contiguous()?.apply_op1(MishOp)
}
#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::test_support::{max_diff, rand};
    use candle_core::Var;

    #[test]
    fn fast_exp_is_accurate() {
        for i in -870..=880 {
            let x = i as f32 / 10.0;
            let (a, b) = (fast_exp(x), x.exp());
            assert!(((a - b) / b).abs() < 1e-6, "exp({x}): {a} vs {b}");
        }
    }

    /// The exponent taken from the rounding's bits is the cast's, so `fast_exp` (and every
    /// result of the shipped model) kept its bits when the cast went.
    #[test]
    fn fast_exp_exponent_is_the_rounded_value_cast() {
        let by_cast = |x: f32| {
            let x = x.clamp(-87.0, 88.0);
            let n = (x * std::f32::consts::LOG2_E + 12_582_912.0) - 12_582_912.0;
            f32::from_bits(((n as i32 + 127) as u32) << 23)
        };
        let by_bits = |x: f32| {
            let t = x.clamp(-87.0, 88.0) * std::f32::consts::LOG2_E + 12_582_912.0;
            f32::from_bits(t.to_bits().wrapping_sub(0x4B40_0000 - 127) << 23)
        };
        // Every 61st f32 from −100 to 100 (about 34 million values), and the ends.
        let mut checked = 0;
        for bits in (0..0x42C8_0000u32).step_by(61).chain([0x42C8_0000]) {
            for x in [f32::from_bits(bits), -f32::from_bits(bits)] {
                assert_eq!(by_bits(x).to_bits(), by_cast(x).to_bits(), "x = {x}");
                checked += 1;
            }
        }
        assert!(checked > 30_000_000);
        assert!(fast_exp(f32::NAN).is_nan());
        assert_eq!(fast_exp(-200.0), fast_exp(-87.0));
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
}
