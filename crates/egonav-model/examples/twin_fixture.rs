//! Writes the reference fixture that `bench/torch_twin.py` (the PyTorch twin of the trajectory
//! diffusion network) compares itself against. Not part of CI.
//!
//! ```text
//! cargo run --locked -p egonav-model --example twin_fixture -- \
//!     (--checkpoint DIR | --preset NAME_OR_JSON [--seed N]) --out FILE.safetensors [--samples N]
//! ```
//!
//! - `--checkpoint DIR`: the latest `diffusion-*` checkpoint of `DIR` (e.g.
//!   `models/default/diffusion`), loaded as `egonav` loads it (`bundle::load_diffusion`). The
//!   twin reads the same checkpoint folder itself; the fixture only names it.
//! - `--preset NAME_OR_JSON`: a preset (`bench`, `paper`) or a model JSON file
//!   (`ModelFileConfig`, as `egonav bench sampler --configs` takes), built with seeded random
//!   weights (`ParamStore`, seed `--seed`, default 7 as in `bench sampler`). The weights are
//!   written into the fixture as `param.<name>`.
//!
//! The fixture (one safetensors file) holds, all f32:
//! - `input.past` `[1, 100, 9]` (metres), `input.vm_latent`, `input.video_tokens` (when the
//!   model has those branches), `input.x` `[2·n, 100, 9]`, `input.t` `[2]`;
//! - `out.cond` = `encode_conditions` `[1, cond]`, `out.uncond` = `unconditional` `[1, cond]`;
//! - `out.unet` = `predict_noise(x, t, [cond; uncond])`: the UNet with G = 2 conditions (rows
//!   `0..n` under `cond` at `t[0]`, rows `n..2n` under `uncond` at `t[1]`);
//! - `out.guided` = the CFG denoiser (guidance 2.0, one batch of 2n rows) on `input.x[..n]` at
//!   time step `meta.guided_t`;
//! - `ddim.x_start` `[s, 100, 9]` and `out.ddim` (normalised units): a deterministic DDIM-only
//!   run (`meta.ddim_steps` steps, η = 0, clip 4, guidance 2.0) from `ddim.x_start`;
//! - `hybrid.x_start`, `hybrid.noise` `[m − 1, s, 100, 9]` (the fresh noise of the DDPM steps
//!   t = m−1 … 1, in order) and `out.hybrid`: the paper's 5 + 5 hybrid run with guidance 2.0.
//!   The noise comes from a clone of the run's `SamplerState`, so it is exactly what the run drew.
//!
//! The safetensors metadata holds `meta` (JSON: the resolved `ModelConfig`, the source, the
//! step settings).

#![expect(clippy::print_stdout, reason = "a command-line tool")]

use std::collections::HashMap;
use std::path::PathBuf;

use egonav_model::external::candle_core::{self, DType, Device, Tensor};
use egonav_model::init::{ParamStore, frozen_var_builder, seeded_normal};
use egonav_model::model::ModelFileConfig;
use egonav_model::sampler::NoisePredictor as _;
use egonav_model::{HybridConfig, ModelConfig, SamplerState, TrajectoryModel};

/// What the model is built from.
enum Source {
    Checkpoint(PathBuf),
    Preset { name: String, seed: u64 },
}

struct Args {
    source: Source,
    out: PathBuf,
    samples: usize,
}

const USAGE: &str = "usage: twin_fixture (--checkpoint DIR | --preset NAME_OR_JSON [--seed N]) \
                     --out FILE.safetensors [--samples N]";

fn parse_args() -> Result<Args, String> {
    let mut checkpoint = None;
    let mut preset = None;
    let mut seed = 7u64;
    let mut out = None;
    let mut samples = 8usize;
    let mut it = std::env::args().skip(1);
    while let Some(a) = it.next() {
        let mut value = || it.next().ok_or_else(|| format!("{a} needs a value\n{USAGE}"));
        match a.as_str() {
            "--checkpoint" => checkpoint = Some(PathBuf::from(value()?)),
            "--preset" => preset = Some(value()?),
            "--seed" => seed = value()?.parse().map_err(|e| format!("--seed: {e}"))?,
            "--out" => out = Some(PathBuf::from(value()?)),
            "--samples" => samples = value()?.parse().map_err(|e| format!("--samples: {e}"))?,
            "-h" | "--help" => return Err(USAGE.into()),
            other => return Err(format!("unknown argument {other:?}\n{USAGE}")),
        }
    }
    let source = match (checkpoint, preset) {
        (Some(dir), None) => Source::Checkpoint(dir),
        (None, Some(name)) => Source::Preset { name, seed },
        _ => return Err(format!("give exactly one of --checkpoint and --preset\n{USAGE}")),
    };
    let out = out.ok_or_else(|| format!("--out is required\n{USAGE}"))?;
    if samples == 0 {
        return Err("--samples must be at least 1".into());
    }
    Ok(Args { source, out, samples })
}

/// A preset name or a model JSON file, resolved as `egonav bench sampler --configs` does.
fn resolve_config(name: &str) -> Result<ModelConfig, String> {
    if let Some(cfg) = ModelConfig::preset(name) {
        return Ok(cfg);
    }
    let text = std::fs::read_to_string(name)
        .map_err(|e| format!("{name} is neither a preset (paper, bench) nor a readable file: {e}"))?;
    let file: ModelFileConfig = serde_json::from_str(&text).map_err(|e| format!("parsing {name}: {e}"))?;
    file.into_config()
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    let args = parse_args()?;
    let dev = Device::Cpu;
    let mut tensors: HashMap<String, Tensor> = HashMap::new();
    let (model, source_meta) = match &args.source {
        Source::Checkpoint(dir) => {
            let (model, info) = egonav_model::bundle::load_diffusion(dir)?;
            let meta = serde_json::json!({
                "kind": "checkpoint",
                "dir": dir.display().to_string(),
                "manifest": info.file.display().to_string(),
                "tensor_bytes": info.tensor_bytes,
                "tensor_fnv1a": info.tensor_fnv1a,
            });
            (model, meta)
        }
        Source::Preset { name, seed } => {
            let cfg = resolve_config(name)?;
            let store = ParamStore::new(*seed, &dev);
            let _ = TrajectoryModel::new(&cfg, store.var_builder())?;
            let weights = store.snapshot()?;
            for (k, v) in &weights {
                tensors.insert(format!("param.{k}"), v.clone());
            }
            let model = TrajectoryModel::new(&cfg, frozen_var_builder(weights, &dev))?;
            (model, serde_json::json!({ "kind": "preset", "name": name, "seed": seed }))
        }
    };
    let cfg = model.config().clone();
    let (horizon, width) = (cfg.unet.horizon, cfg.unet.traj_dim);

    // Seeded inputs: one set of conditions, a noisy batch of 2 conditions × n samples.
    let n = 4;
    let conditions = egonav_model::measure::seeded_conditions(&cfg, 101, &dev)?;
    let x = seeded_normal(&[2 * n, horizon, width], 104, &dev)?;
    let t = Tensor::new(&[37f32, 812.0], &dev)?;

    // One denoiser forward: the condition encoder, the null condition, the UNet on both.
    let cond = model.encode_conditions(&conditions, None)?;
    let uncond = model.unconditional()?;
    let pair = Tensor::cat(&[&cond, &uncond], 0)?;
    let unet = model.predict_noise(&x, &t, &pair)?;

    // The batched-CFG denoiser the sampler calls.
    let guidance = 2.0;
    let guided_t = 500usize;
    let den = model.denoiser(&conditions, Some(guidance))?;
    let guided = den.predict_noise(&x.narrow(0, 0, n)?, guided_t)?;

    // Deterministic DDIM-only sampling (η = 0, so no noise is drawn after the start).
    let s = args.samples;
    let ddim_cfg = HybridConfig { ddim_steps: 5, ddpm_steps: 0, eta: 0.0, clip_sample: Some(4.0) };
    let ddim = model.sampler(ddim_cfg)?;
    let mut state = SamplerState::new(11);
    let ddim_start = state.normal(&[s, horizon, width], &dev)?;
    let ddim_out = ddim.run(&den, ddim_start.clone(), &mut state)?;

    // The paper's hybrid 5 + 5: the DDPM steps t = m−1 … 1 draw fresh noise, in that order, from
    // the state; a clone of the state after the start sample yields the same draws.
    let hybrid_cfg = HybridConfig::steps(5, 5);
    let hybrid = model.sampler(hybrid_cfg)?;
    let mut state = SamplerState::new(12);
    let hybrid_start = state.normal(&[s, horizon, width], &dev)?;
    let mut probe = state.clone();
    let draws = hybrid.plan().iter().filter(|p| p.coefficients.sigma > 0.0).count();
    let noise: Vec<Tensor> =
        (0..draws).map(|_| probe.normal(&[s, horizon, width], &dev)).collect::<candle_core::Result<_>>()?;
    let hybrid_out = hybrid.run(&den, hybrid_start.clone(), &mut state)?;

    let mut put = |name: &str, t: &Tensor| -> candle_core::Result<()> {
        tensors.insert(name.into(), t.to_dtype(DType::F32)?.contiguous()?);
        Ok(())
    };
    put("input.past", &conditions.past)?;
    if let Some(v) = &conditions.vm_latent {
        put("input.vm_latent", v)?;
    }
    if let Some(v) = &conditions.video_tokens {
        put("input.video_tokens", v)?;
    }
    put("input.x", &x)?;
    put("input.t", &t)?;
    put("out.cond", &cond)?;
    put("out.uncond", &uncond)?;
    put("out.unet", &unet)?;
    put("out.guided", &guided)?;
    put("ddim.x_start", &ddim_start)?;
    put("out.ddim", &ddim_out)?;
    put("hybrid.x_start", &hybrid_start)?;
    if !noise.is_empty() {
        put("hybrid.noise", &Tensor::stack(&noise, 0)?)?;
    }
    put("out.hybrid", &hybrid_out)?;

    let meta = serde_json::json!({
        "fixture_version": 1,
        "source": source_meta,
        "model": cfg,
        "samples_per_condition": n,
        "guidance": guidance,
        "guided_t": guided_t,
        "ddim": ddim_cfg,
        "hybrid": hybrid_cfg,
        "hybrid_noise_draws": draws,
    });
    let metadata = HashMap::from([("meta".to_string(), meta.to_string())]);
    let mut sorted: Vec<(&String, &Tensor)> = tensors.iter().collect();
    sorted.sort_by(|a, b| a.0.cmp(b.0));
    if let Some(parent) = args.out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)?;
    }
    let bytes = safetensors::serialize(sorted, Some(metadata))
        .map_err(|e| format!("serialising {}: {e}", args.out.display()))?;
    // Whole or not at all: a run that dies leaves no truncated fixture for the twin to read.
    egonav_fsio::write_atomic(&args.out, &bytes)
        .map_err(|e| format!("writing {}: {e}", args.out.display()))?;
    println!(
        "wrote {} ({} tensors; model {:?}, down_dims {:?}, {} futures per sampling run)",
        args.out.display(),
        tensors.len(),
        cfg.name,
        cfg.unet.down_dims,
        s
    );
    Ok(())
}

fn main() -> std::process::ExitCode {
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("twin_fixture: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}
