//! Group norm over channels-last sequences, optionally fused with Mish, with its analytic
//! backward.

use candle_core::{CpuStorage, CustomOp2, Layout, Module, Result, Shape, Tensor};
use candle_nn::{Init, VarBuilder};
use rayon::prelude::*;

use super::mish::mish;
use super::{cpu_f32, mish_act};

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
        let (gamma, beta) = affine.split_at(c);
        let mut out = vec![0f32; b * l * c];
        out.par_chunks_mut(l * c)
            .zip(x.par_chunks(l * c))
            .take(b)
            .for_each(|(ob, xb)| norm_sample(xb, gamma, beta, g, self.eps, self.mish, ob));
        Ok((CpuStorage::F32(out), l1.shape().clone()))
    }
}

/// One sample `[L, C]` of [`GroupNormOp`], compiled for AVX-512, AVX2 + FMA and baseline x86-64
/// and picked at run time (the same bits on every path: IEEE operations in a fixed order).
#[cfg_attr(
    feature = "avx512",
    multiversion::multiversion(targets("x86_64+avx512f+avx512bw+avx512vl+avx2+fma", "x86_64+avx2+fma"))
)]
#[cfg_attr(not(feature = "avx512"), multiversion::multiversion(targets("x86_64+avx2+fma")))]
fn norm_sample(xb: &[f32], gamma: &[f32], beta: &[f32], g: usize, eps: f32, act: bool, ob: &mut [f32]) {
    let c = gamma.len();
    let cg = c / g;
    let mut scale = vec![0f32; c];
    let mut shift = vec![0f32; c];
    for (gi, (mean, inv)) in group_moments(xb, c, g, None, f64::from(eps)).into_iter().enumerate() {
        for ci in gi * cg..(gi + 1) * cg {
            scale[ci] = (inv as f32) * gamma[ci];
            shift[ci] = beta[ci] - (mean * inv) as f32 * gamma[ci];
        }
    }
    for (orow, xrow) in ob.chunks_exact_mut(c).zip(xb.chunks_exact(c)) {
        for (((o, &x), &a), &s) in orow.iter_mut().zip(xrow).zip(&scale).zip(&shift) {
            let y = x * a + s;
            *o = if act { mish(y) } else { y };
        }
    }
}

/// Per group of one sample's `[L, C]` values (each plus `bias[ci]` when given): the mean and
/// 1/σ = 1/√(max(E[v²] − mean², 0) + `eps`), in f64, from [`group_sums`]. What the fused epilogue,
/// the inference group norm and the training op each normalise by.
#[inline(always)]
pub(super) fn group_moments(
    xb: &[f32],
    c: usize,
    groups: usize,
    bias: Option<&[f32]>,
    eps: f64,
) -> Vec<(f64, f64)> {
    let n = (xb.len() / c * (c / groups)) as f64;
    let (sum, sq) = group_sums(xb, c, groups, bias);
    sum.iter()
        .zip(&sq)
        .map(|(&s, &q)| {
            let mean = s / n;
            let var = (q / n - mean * mean).max(0.0);
            (mean, 1.0 / (var + eps).sqrt())
        })
        .collect()
}

/// Per group of one sample's `[L, C]` values (each plus `bias[ci]` when given): the sum and the
/// sum of squares. Every row's group is summed in f32 in channel order and added into an f64
/// total: the order that every caller, path and build takes, so the statistics have one set of
/// bits. The usual 8 groups are summed side by side, their totals in registers.
#[inline(always)]
fn group_sums(xb: &[f32], c: usize, groups: usize, bias: Option<&[f32]>) -> (Vec<f64>, Vec<f64>) {
    match (groups, bias) {
        (8, Some(b)) => {
            let (s, q) = group_sums_n::<8, true>(xb, c, b);
            (s.to_vec(), q.to_vec())
        }
        (8, None) => {
            let (s, q) = group_sums_n::<8, false>(xb, c, &[]);
            (s.to_vec(), q.to_vec())
        }
        _ => group_sums_any(xb, c, groups, bias),
    }
}

/// [`group_sums`] for `G` groups: the groups' f32 sums advance one channel at a time together
/// (each still in channel order), so `G` independent chains fill the FP units.
#[inline(always)]
fn group_sums_n<const G: usize, const BIAS: bool>(
    xb: &[f32],
    c: usize,
    bias: &[f32],
) -> ([f64; G], [f64; G]) {
    let cg = c / G;
    let mut sum = [0f64; G];
    let mut sq = [0f64; G];
    if cg == 0 {
        return (sum, sq);
    }
    let bias = if BIAS { &bias[..c] } else { bias };
    for row in xb.chunks_exact(c) {
        let mut s = [0f32; G];
        let mut q = [0f32; G];
        for k in 0..cg {
            for g in 0..G {
                let v = if BIAS { row[g * cg + k] + bias[g * cg + k] } else { row[g * cg + k] };
                s[g] += v;
                q[g] += v * v;
            }
        }
        for g in 0..G {
            sum[g] += f64::from(s[g]);
            sq[g] += f64::from(q[g]);
        }
    }
    (sum, sq)
}

/// [`group_sums`] for any number of groups.
fn group_sums_any(xb: &[f32], c: usize, groups: usize, bias: Option<&[f32]>) -> (Vec<f64>, Vec<f64>) {
    let cg = c / groups;
    let mut sum = vec![0f64; groups];
    let mut sq = vec![0f64; groups];
    for row in xb.chunks_exact(c) {
        for gi in 0..groups {
            let (mut s, mut q) = (0f32, 0f32);
            for ci in gi * cg..(gi + 1) * cg {
                let v = match bias {
                    Some(b) => row[ci] + b[ci],
                    None => row[ci],
                };
                s += v;
                q += v * v;
            }
            sum[gi] += f64::from(s);
            sq[gi] += f64::from(q);
        }
    }
    (sum, sq)
}

/// Group norm + affine on contiguous `[B, L, C]` with its analytic backward (training path).
#[derive(Debug, Clone, Copy)]
struct GroupNormTrainOp {
    groups: usize,
    eps: f32,
}

/// Per (sample, group): mean and 1/σ over the group's `L × C/G` values.
fn group_stats(xb: &[f32], c: usize, groups: usize, eps: f64) -> (Vec<f32>, Vec<f32>) {
    group_moments(xb, c, groups, None, eps).into_iter().map(|(m, inv)| (m as f32, inv as f32)).unzip()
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

impl GroupNorm {
    /// `[4, C]` parameter block for [`FusedNormOp`](super::FusedNormOp): (conv bias, γ, β,
    /// residual bias or 0).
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
#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::test_support::{max_diff, rand};
    use candle_core::{DType, Device, Var};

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
    /// [`group_sums`]'s order written plainly: per row and group an f32 sum in channel order,
    /// added into an f64 total.
    fn group_sums_by_hand(xb: &[f32], c: usize, groups: usize, bias: Option<&[f32]>) -> (Vec<f64>, Vec<f64>) {
        let cg = c / groups;
        let mut sum = vec![0f64; groups];
        let mut sq = vec![0f64; groups];
        for row in xb.chunks_exact(c) {
            for (gi, grp) in row.chunks_exact(cg).enumerate() {
                let (mut s, mut q) = (0f32, 0f32);
                for (k, &v) in grp.iter().enumerate() {
                    let v = bias.map_or(v, |b| v + b[gi * cg + k]);
                    s += v;
                    q += v * v;
                }
                sum[gi] += f64::from(s);
                sq[gi] += f64::from(q);
            }
        }
        (sum, sq)
    }

    #[test]
    fn group_sums_are_the_plain_loops_sums_to_the_bit() {
        // The bench widths (3, 6 and 8 channels a group), one of the wide configs' (32), a width
        // with other group counts, and one sample of a single position.
        for (seed, (l, c, groups)) in
            [(100, 24, 8), (50, 48, 8), (25, 64, 8), (13, 256, 8), (17, 12, 4), (9, 30, 3), (1, 8, 8)]
                .into_iter()
                .enumerate()
        {
            let x = rand(&[l * c], 40 + seed as u64).to_vec1::<f32>().unwrap();
            let bias = rand(&[c], 60 + seed as u64).to_vec1::<f32>().unwrap();
            for b in [None, Some(bias.as_slice())] {
                let (s, q) = group_sums(&x, c, groups, b);
                let (sr, qr) = group_sums_by_hand(&x, c, groups, b);
                assert_eq!(s.len(), groups);
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&s), bits(&sr), "sums, L {l} C {c} G {groups} bias {}", b.is_some());
                assert_eq!(bits(&q), bits(&qr), "squares, L {l} C {c} G {groups} bias {}", b.is_some());
            }
        }
        // Against the definition: 2 positions, 2 groups of 2 channels, bias on the second group.
        let x = [1.0, 2.0, 3.0, 4.0, -1.0, 0.5, 0.0, 2.0];
        let (s, q) = group_sums(&x, 4, 2, Some(&[0.0, 0.0, 1.0, -1.0]));
        assert_eq!(s, vec![2.5, 9.0]); // 1+2-1+0.5; (3+1)+(4-1)+(0+1)+(2-1)
        assert_eq!(q, vec![1.0 + 4.0 + 1.0 + 0.25, 16.0 + 9.0 + 1.0 + 1.0]);
    }
}
