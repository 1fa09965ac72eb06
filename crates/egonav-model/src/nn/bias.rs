//! Bias add: a fused inference kernel, candle's broadcast add when a gradient is tracked.

use candle_core::{CpuStorage, CustomOp2, Layout, Result, Shape, Tensor};
use rayon::prelude::*;

use super::cpu_f32;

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
        out.par_chunks_mut(rows_per_chunk * c).for_each(|chunk| add_rows(chunk, b));
        Ok((CpuStorage::F32(out), l1.shape().clone()))
    }
}

/// Adds `b` to every row of `rows`, compiled for AVX-512, AVX2 and baseline x86-64 and picked at
/// run time (the same bits on every path: one IEEE add per element).
#[cfg_attr(
    feature = "avx512",
    multiversion::multiversion(targets("x86_64+avx512f+avx512bw+avx512vl+avx2+fma", "x86_64+avx2+fma"))
)]
#[cfg_attr(not(feature = "avx512"), multiversion::multiversion(targets("x86_64+avx2+fma")))]
pub(super) fn add_rows(rows: &mut [f32], b: &[f32]) {
    for row in rows.chunks_exact_mut(b.len()) {
        for (o, &bb) in row.iter_mut().zip(b) {
            *o += bb;
        }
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
#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::test_support::{max_diff, rand};

    #[test]
    fn bias_kernel_matches_broadcast_add() {
        let x = rand(&[37, 5], 9);
        let b = rand(&[5], 10);
        assert!(max_diff(&add_bias(&x, &b).unwrap(), &x.broadcast_add(&b).unwrap()) < 1e-7);
    }
}
