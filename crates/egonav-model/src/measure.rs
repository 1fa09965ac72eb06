//! Measurements behind `egonav model info` and `egonav bench sampler`. They return figures; the
//! CLI prints them. Nothing here asserts on wall-clock time.

use std::time::Instant;

use candle_core::{Device, Result};
use serde::Serialize;

use crate::init::{ParamStore, frozen_var_builder, seeded_normal};
use crate::model::{Conditions, ModelConfig, TrajectoryModel};
use crate::sampler::{HybridConfig, SamplerState};

/// What the model's kernels can use on this CPU, and the paths they take: the `gemm` crate
/// chooses its GEMM kernels at run time, its AVX-512 ones where `avx512f` is present and this
/// crate's `avx512` feature (on by default) built them in, else FMA (AVX2 machines), else scalar;
/// our element-wise kernels (`nn`) pick their clone the same way.
/// Results of the learned stack are bit-identical only between runs on the same GEMM path (and
/// the same cache sizes: `docs/statistics.md`); the element-wise clones give the same bits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct KernelPath {
    /// The CPU has AVX2.
    pub avx2: bool,
    /// The CPU has FMA.
    pub fma: bool,
    /// The CPU has AVX-512 F.
    pub avx512f: bool,
    /// The GEMM path taken: `avx512f`, `fma`, `scalar`, or `other` off x86.
    pub gemm: &'static str,
    /// The element-wise kernels' clone (group norm, Mish, the fused epilogue, bias): `avx512`,
    /// `avx2+fma`, `baseline` (x86-64's SSE2), or `other` off x86.
    pub elementwise: &'static str,
}

/// The [`KernelPath`] of this CPU.
pub fn kernel_path() -> KernelPath {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::is_x86_feature_detected as has;
        let (avx2, fma, avx512f) = (has!("avx2"), has!("fma"), has!("avx512f"));
        let avx512_built = cfg!(feature = "avx512");
        let gemm = if avx512f && avx512_built {
            "avx512f"
        } else if fma {
            "fma"
        } else {
            "scalar"
        };
        // The clones' target sets (`nn`'s kernels).
        let elementwise = if avx512_built && avx512f && has!("avx512bw") && has!("avx512vl") && avx2 && fma {
            "avx512"
        } else if avx2 && fma {
            "avx2+fma"
        } else {
            "baseline"
        };
        KernelPath { avx2, fma, avx512f, gemm, elementwise }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        KernelPath { avx2: false, fma: false, avx512f: false, gemm: "other", elementwise: "other" }
    }
}

/// Parameter count of one part of the model.
#[derive(Debug, Clone, Serialize)]
pub struct PartParams {
    /// Part name (`unet`, `condition_adapter`, …).
    pub part: String,
    /// Scalars.
    pub params: usize,
}

/// Parameter counts per part for a configuration (built with seeded random weights).
pub fn param_counts(cfg: &ModelConfig) -> Result<Vec<PartParams>> {
    let store = ParamStore::new(0, &Device::Cpu);
    let _model = TrajectoryModel::new(cfg, store.var_builder())?;
    let mut parts = vec![
        PartParams { part: "unet".into(), params: store.count("unet.") },
        PartParams { part: "condition_adapter".into(), params: store.count("cond.") },
        PartParams { part: "vm_adapter".into(), params: store.count("vm_adapter.") },
        PartParams { part: "video_adapter".into(), params: store.count("video_adapter.") },
    ];
    if cfg.vm_adapter.is_some() {
        let vae_cfg =
            if cfg.name == "paper" { crate::vae::VaeConfig::paper() } else { crate::vae::VaeConfig::bench() };
        let vs = ParamStore::new(0, &Device::Cpu);
        let _ = crate::vae::VmVae::new(&vae_cfg, vs.var_builder())?;
        parts.push(PartParams { part: "vae (frozen)".into(), params: vs.count("") });
    }
    if let Some(video) = &cfg.video_adapter {
        if video.in_dim == 384 {
            let n = crate::vit::param_count(&crate::vit::DinoConfig::vit_small_patch16());
            parts.push(PartParams { part: "dinov3_vits16 (frozen)".into(), params: n });
        } else {
            let bs = ParamStore::new(0, &Device::Cpu);
            let _ = crate::video::ConvBackbone::new(
                &crate::video::ConvBackboneConfig::bench(),
                bs.var_builder(),
            )?;
            parts.push(PartParams { part: "conv_backbone (frozen)".into(), params: bs.count("") });
        }
    }
    Ok(parts)
}

/// Result of a sampler benchmark.
#[derive(Debug, Clone, Serialize)]
pub struct SamplerBench {
    /// Configuration name.
    pub config: String,
    /// UNet parameters.
    pub unet_params: usize,
    /// Trajectories per sampler call.
    pub samples: usize,
    /// DDIM + DDPM steps.
    pub ddim_steps: usize,
    /// DDPM steps.
    pub ddpm_steps: usize,
    /// Rows per UNet forward (2 × samples with guidance).
    pub batch_per_step: usize,
    /// Timed calls.
    pub repeats: usize,
    /// Median wall time of one call (ms).
    pub ms_per_call: f64,
    /// Fastest call (ms).
    pub ms_best: f64,
    /// samples / median call time.
    pub trajectories_per_s: f64,
    /// UNet multiply-adds per sample forward.
    pub macs_per_sample_forward: usize,
    /// 2 × MACs × rows × steps / median call time.
    pub gflop_per_s: f64,
}

/// Random conditions of one observation for `cfg` (the past, and the VM latent and video tokens
/// where the model has those branches), drawn from seeds `seed`, `seed + 1` and `seed + 2`.
pub fn seeded_conditions(cfg: &ModelConfig, seed: u64, dev: &Device) -> Result<Conditions> {
    Ok(Conditions {
        past: seeded_normal(&[1, cfg.condition.past_steps, cfg.unet.traj_dim], seed, dev)?,
        vm_latent: cfg
            .vm_adapter
            .as_ref()
            .map(|a| seeded_normal(&[1, a.rows, a.cols, a.in_dim], seed + 1, dev))
            .transpose()?,
        video_tokens: cfg
            .video_adapter
            .as_ref()
            .map(|a| seeded_normal(&[1, a.rows, a.cols, a.in_dim], seed + 2, dev))
            .transpose()?,
    })
}

/// Times `repeats` sampler calls (after one warm-up) of `samples` trajectories with guidance
/// `guidance` (batched CFG) for `cfg`, random weights, random conditions.
pub fn bench_sampler(
    cfg: &ModelConfig,
    samples: usize,
    hybrid: HybridConfig,
    guidance: Option<f64>,
    repeats: usize,
) -> Result<SamplerBench> {
    let dev = Device::Cpu;
    let store = ParamStore::new(7, &dev);
    let _ = TrajectoryModel::new(cfg, store.var_builder())?;
    let unet_params = store.count("unet.");
    let model = TrajectoryModel::new(cfg, frozen_var_builder(store.snapshot()?, &dev))?;
    drop(store);
    let sampler = model.sampler(hybrid)?;
    let conditions = seeded_conditions(cfg, 1, &dev)?;
    let _ = model.sample(&conditions, samples, guidance, &sampler, &mut SamplerState::new(0))?;
    let mut times = Vec::with_capacity(repeats.max(1));
    for r in 0..repeats.max(1) {
        let start = Instant::now();
        let _ =
            model.sample(&conditions, samples, guidance, &sampler, &mut SamplerState::new(r as u64 + 1))?;
        times.push(start.elapsed().as_secs_f64() * 1e3);
    }
    times.sort_by(f64::total_cmp);
    let median = times[times.len() / 2];
    let steps = hybrid.ddim_steps + hybrid.ddpm_steps;
    let rows = if guidance.is_some() { 2 * samples } else { samples };
    let macs = model.unet().macs_per_sample_forward();
    Ok(SamplerBench {
        config: cfg.name.clone(),
        unet_params,
        samples,
        ddim_steps: hybrid.ddim_steps,
        ddpm_steps: hybrid.ddpm_steps,
        batch_per_step: rows,
        repeats: times.len(),
        ms_per_call: median,
        ms_best: times[0],
        trajectories_per_s: samples as f64 / (median / 1e3),
        macs_per_sample_forward: macs,
        gflop_per_s: 2.0 * macs as f64 * rows as f64 * steps as f64 / (median / 1e3) / 1e9,
    })
}
