//! Training: samples and the dataset cache, AdamW with serialisable state, EMA weights, the
//! diffusion / VAE / video-backbone trainers, checkpoints and resume.
//!
//! Data enters as [`Sample`]s from any [`SampleSource`] (recordings, toy data, the pedestrian
//! benchmark). The diffusion trainer never sees raw VMs or images: [`DiffusionCache::build`] runs
//! the frozen VAE encoder and video backbone once and keeps latents and tokens.
//!
//! Repeatability: every random draw of step `s` comes from a ChaCha stream seeded by
//! (run seed, s), so a run resumed from a checkpoint continues exactly as if uninterrupted.

use std::collections::HashMap;
use std::path::Path;

use candle_core::{Device, Result, Tensor, Var};
use rand::{Rng as _, SeedableRng as _};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::adapter::KeepMasks;
use egonav_core::{STEP_WIDTH, TRAJECTORY_STEPS, VIDEO_FRAME_HEIGHT, VIDEO_FRAME_WIDTH};

use crate::checkpoint::{self, CheckpointError, Manifest};
use crate::init::ParamStore;
use crate::init::rand_distr_free::normal;
use crate::model::{Conditions, ModelConfig, TrajectoryModel};
use crate::schedule::Schedule;
use crate::vae::{VaeConfig, VmVae};
use crate::video::{ConvBackbone, ConvBackboneConfig, VideoBackbone};

/// VM shape: channels, rows, columns.
pub const VM_SHAPE: [usize; 3] = [5, 180, 360];
/// RGB shape: channels, rows, columns.
pub const RGB_SHAPE: [usize; 3] = [3, VIDEO_FRAME_HEIGHT, VIDEO_FRAME_WIDTH];

/// A tensor shape as the messages write it (`3×240×432`).
fn shape(dims: &[usize]) -> String {
    dims.iter().map(usize::to_string).collect::<Vec<_>>().join("×")
}

/// One training sample, in the egocentric frame at its time t (DESIGN §4).
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// Past trajectory, 100 × 9, row-major, ending at t.
    pub past: Vec<f32>,
    /// Future trajectory t+1 … t+100, 100 × 9.
    pub future: Vec<f32>,
    /// VM, 5 × 180 × 360 channels first (R, G, B, depth m, class index), if any.
    pub vm: Option<Vec<f32>>,
    /// Latest RGB frame, 3 × 240 × 432 channels first in [0, 1], if any.
    pub rgb: Option<Vec<f32>>,
}

impl Sample {
    /// Checks the lengths of every field.
    pub fn validate(&self) -> std::result::Result<(), String> {
        let n = TRAJECTORY_STEPS * STEP_WIDTH;
        if self.past.len() != n || self.future.len() != n {
            return Err(format!(
                "past/future must have {n} values, got {}/{}",
                self.past.len(),
                self.future.len()
            ));
        }
        if let Some(vm) = &self.vm
            && vm.len() != VM_SHAPE.iter().product::<usize>()
        {
            return Err(format!("VM must be {}, got {} values", shape(&VM_SHAPE), vm.len()));
        }
        if let Some(rgb) = &self.rgb
            && rgb.len() != RGB_SHAPE.iter().product::<usize>()
        {
            return Err(format!("RGB must be {}, got {} values", shape(&RGB_SHAPE), rgb.len()));
        }
        Ok(())
    }
}

/// A source of training samples (the seam where recordings plug in).
pub trait SampleSource {
    /// Number of samples.
    fn len(&self) -> usize;
    /// Whether there are none.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Sample `i` (`i < len()`).
    fn get(&self, i: usize) -> Result<Sample>;
}

impl SampleSource for Vec<Sample> {
    fn len(&self) -> usize {
        self.as_slice().len()
    }
    fn get(&self, i: usize) -> Result<Sample> {
        self.as_slice()
            .get(i)
            .cloned()
            .ok_or_else(|| candle_core::Error::Msg(format!("sample {i} out of range")))
    }
}

/// The diffusion trainer's view of a data set: trajectories plus frozen-encoder outputs.
#[derive(Debug, Clone)]
pub struct DiffusionCache {
    /// `[N, 100, 9]` metres.
    pub past: Tensor,
    /// `[N, 100, 9]` metres.
    pub future: Tensor,
    /// `[N, rows, 20, 8]` VAE latent grids, if the VM branch is used.
    pub vm_latent: Option<Tensor>,
    /// `[N, 15, 27, C]` video tokens, if the video branch is used.
    pub video_tokens: Option<Tensor>,
}

/// Builds a [`DiffusionCache`] from samples pushed one at a time, running the frozen encoders on
/// every `batch` samples, so raw VMs and frames never accumulate (an hour of walking is ≈14k
/// windows, ≈35 GB of VMs and frames, but only ≈60 MB of latents and tokens).
pub struct DiffusionCacheBuilder<'a> {
    vae: Option<&'a VmVae>,
    backbone: Option<&'a dyn VideoBackbone>,
    batch: usize,
    device: Device,
    past: Vec<f32>,
    future: Vec<f32>,
    vms: Vec<f32>,
    rgbs: Vec<f32>,
    pending: usize,
    count: usize,
    latents: Vec<Tensor>,
    tokens: Vec<Tensor>,
}

impl std::fmt::Debug for DiffusionCacheBuilder<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DiffusionCacheBuilder")
            .field("count", &self.count)
            .field("batch", &self.batch)
            .finish()
    }
}

impl<'a> DiffusionCacheBuilder<'a> {
    /// A builder; samples need a VM when `vae` is given and an RGB frame when `backbone` is.
    pub fn new(
        vae: Option<&'a VmVae>,
        backbone: Option<&'a dyn VideoBackbone>,
        batch: usize,
        device: &Device,
    ) -> Self {
        Self {
            vae,
            backbone,
            batch: batch.max(1),
            device: device.clone(),
            past: Vec::new(),
            future: Vec::new(),
            vms: Vec::new(),
            rgbs: Vec::new(),
            pending: 0,
            count: 0,
            latents: Vec::new(),
            tokens: Vec::new(),
        }
    }

    /// Samples pushed so far.
    pub fn len(&self) -> usize {
        self.count
    }

    /// Whether none were pushed.
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// Adds one sample (encoded once a batch is full).
    pub fn push(&mut self, s: &Sample) -> Result<()> {
        let i = self.count;
        s.validate().map_err(|e| candle_core::Error::Msg(format!("sample {i}: {e}")))?;
        if self.vae.is_some() {
            let vm = s.vm.as_ref().ok_or_else(|| candle_core::Error::Msg(format!("sample {i} has no VM")))?;
            self.vms.extend_from_slice(vm);
        }
        if self.backbone.is_some() {
            let rgb =
                s.rgb.as_ref().ok_or_else(|| candle_core::Error::Msg(format!("sample {i} has no RGB")))?;
            self.rgbs.extend_from_slice(rgb);
        }
        self.past.extend_from_slice(&s.past);
        self.future.extend_from_slice(&s.future);
        self.count += 1;
        self.pending += 1;
        if self.pending == self.batch {
            self.flush()?;
        }
        Ok(())
    }

    fn flush(&mut self) -> Result<()> {
        let b = self.pending;
        if b == 0 {
            return Ok(());
        }
        if let Some(vae) = self.vae {
            let vms = std::mem::take(&mut self.vms);
            let vm = Tensor::from_vec(vms, (b, VM_SHAPE[0], VM_SHAPE[1], VM_SHAPE[2]), &self.device)?;
            self.latents.push(vae.latent_grid(&vm)?.detach());
        }
        if let Some(bb) = self.backbone {
            let rgbs = std::mem::take(&mut self.rgbs);
            let rgb = Tensor::from_vec(rgbs, (b, RGB_SHAPE[0], RGB_SHAPE[1], RGB_SHAPE[2]), &self.device)?;
            self.tokens.push(bb.tokens(&rgb)?.detach());
        }
        self.pending = 0;
        Ok(())
    }

    /// Encodes the last partial batch and returns the cache.
    pub fn finish(mut self) -> Result<DiffusionCache> {
        self.flush()?;
        let n = self.count;
        if n == 0 {
            candle_core::bail!("dataset is empty");
        }
        Ok(DiffusionCache {
            past: Tensor::from_vec(self.past, (n, TRAJECTORY_STEPS, STEP_WIDTH), &self.device)?,
            future: Tensor::from_vec(self.future, (n, TRAJECTORY_STEPS, STEP_WIDTH), &self.device)?,
            vm_latent: if self.latents.is_empty() { None } else { Some(Tensor::cat(&self.latents, 0)?) },
            video_tokens: if self.tokens.is_empty() { None } else { Some(Tensor::cat(&self.tokens, 0)?) },
        })
    }
}

impl DiffusionCache {
    /// Runs the frozen encoders over `source` in batches of `batch` and keeps the results.
    /// Samples without a VM (or RGB) are refused when `vae` (or `backbone`) is given.
    pub fn build(
        source: &dyn SampleSource,
        vae: Option<&VmVae>,
        backbone: Option<&dyn VideoBackbone>,
        batch: usize,
        device: &Device,
    ) -> Result<Self> {
        let mut builder = DiffusionCacheBuilder::new(vae, backbone, batch, device);
        for i in 0..source.len() {
            builder.push(&source.get(i)?)?;
        }
        builder.finish()
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.past.dims().first().copied().unwrap_or(0)
    }

    /// Whether it is empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Rows `idx` as model conditions and the matching futures.
    pub fn batch(&self, idx: &Tensor) -> Result<(Conditions, Tensor)> {
        Ok((
            Conditions {
                past: self.past.index_select(idx, 0)?,
                vm_latent: self.vm_latent.as_ref().map(|t| t.index_select(idx, 0)).transpose()?,
                video_tokens: self.video_tokens.as_ref().map(|t| t.index_select(idx, 0)).transpose()?,
            },
            self.future.index_select(idx, 0)?,
        ))
    }

    /// Saves the cache (atomic safetensors + manifest) so later runs skip the encoders.
    pub fn save(
        &self,
        dir: &Path,
        name: &str,
        key: serde_json::Value,
    ) -> std::result::Result<(), CheckpointError> {
        let mut t = HashMap::new();
        t.insert("past".to_string(), self.past.clone());
        t.insert("future".to_string(), self.future.clone());
        if let Some(v) = &self.vm_latent {
            t.insert("vm_latent".to_string(), v.clone());
        }
        if let Some(v) = &self.video_tokens {
            t.insert("video_tokens".to_string(), v.clone());
        }
        checkpoint::save(dir, name, "dataset-cache", 0, key, &t).map(|_| ())
    }

    /// Loads a cache saved with `key`; `Ok(None)` if absent or made with another key.
    pub fn load(
        dir: &Path,
        name: &str,
        key: &serde_json::Value,
        device: &Device,
    ) -> std::result::Result<Option<Self>, CheckpointError> {
        let (_, mpath) = checkpoint::paths(dir, name);
        if !mpath.exists() {
            return Ok(None);
        }
        let (m, mut t) = checkpoint::load(dir, name, device)?;
        if &m.config != key {
            return Ok(None);
        }
        let (past, future) = match (t.remove("past"), t.remove("future")) {
            (Some(p), Some(f)) => (p, f),
            _ => {
                return Err(CheckpointError::Corrupted {
                    path: mpath,
                    reason: "cache lacks past/future".into(),
                });
            }
        };
        Ok(Some(Self {
            past,
            future,
            vm_latent: t.remove("vm_latent"),
            video_tokens: t.remove("video_tokens"),
        }))
    }
}

/// Optimiser and schedule settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// Total optimiser steps.
    pub steps: u64,
    /// Samples per step.
    pub batch_size: usize,
    /// AdamW learning rate (after warm-up).
    pub lr: f64,
    /// Linear warm-up steps.
    pub warmup_steps: u64,
    /// AdamW decoupled weight decay.
    pub weight_decay: f64,
    /// EMA decay (0 = no EMA).
    pub ema_decay: f64,
    /// Run seed.
    pub seed: u64,
    /// Checkpoint every N steps (0 = only at the end).
    pub checkpoint_every: u64,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            steps: 2000,
            batch_size: 64,
            lr: 1e-3,
            warmup_steps: 50,
            weight_decay: 1e-6,
            ema_decay: 0.995,
            seed: 0,
            checkpoint_every: 500,
        }
    }
}

impl TrainConfig {
    fn lr_at(&self, step: u64) -> f64 {
        if self.warmup_steps == 0 {
            self.lr
        } else {
            self.lr * ((step + 1) as f64 / self.warmup_steps as f64).min(1.0)
        }
    }

    fn step_rng(&self, step: u64) -> ChaCha8Rng {
        ChaCha8Rng::seed_from_u64(self.seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ step.wrapping_add(1))
    }
}

/// AdamW (Loshchilov & Hutter) with state that checkpoints can carry.
#[derive(Debug)]
pub struct AdamW {
    vars: Vec<(String, Var)>,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
    t: u64,
    beta1: f64,
    beta2: f64,
    eps: f64,
}

impl AdamW {
    /// Optimiser over `vars`.
    pub fn new(vars: Vec<(String, Var)>) -> Result<Self> {
        let m = vars.iter().map(|(_, v)| v.as_tensor().zeros_like()).collect::<Result<Vec<_>>>()?;
        let v = m.clone();
        Ok(Self { vars, m, v, t: 0, beta1: 0.9, beta2: 0.999, eps: 1e-8 })
    }

    /// One update from the gradients of `loss`.
    pub fn backward_step(&mut self, loss: &Tensor, lr: f64, weight_decay: f64) -> Result<()> {
        let grads = loss.backward()?;
        self.t += 1;
        let bc1 = 1.0 - self.beta1.powi(self.t as i32);
        let bc2 = 1.0 - self.beta2.powi(self.t as i32);
        for (i, (_, var)) in self.vars.iter().enumerate() {
            let Some(g) = grads.get(var.as_tensor()) else { continue };
            // Gradients of products with weights are themselves tracked: detach, or every
            // step's graph would stay alive through the moments.
            let g = g.detach();
            let m = ((&self.m[i] * self.beta1)? + (&g * (1.0 - self.beta1))?)?;
            let v = ((&self.v[i] * self.beta2)? + (g.sqr()? * (1.0 - self.beta2))?)?;
            let update = ((&m / bc1)? / ((&v / bc2)?.sqrt()? + self.eps)?)?;
            let theta = var.as_tensor().detach();
            let next = ((&theta * (1.0 - lr * weight_decay))? - (update * lr)?)?;
            var.set(&next)?;
            self.m[i] = m;
            self.v[i] = v;
        }
        Ok(())
    }

    fn state_tensors(&self, out: &mut HashMap<String, Tensor>) {
        for (i, (name, _)) in self.vars.iter().enumerate() {
            out.insert(format!("adam.m.{name}"), self.m[i].clone());
            out.insert(format!("adam.v.{name}"), self.v[i].clone());
        }
    }

    fn load_state(&mut self, t: &HashMap<String, Tensor>, steps: u64) -> Result<()> {
        for (i, (name, _)) in self.vars.iter().enumerate() {
            match (t.get(&format!("adam.m.{name}")), t.get(&format!("adam.v.{name}"))) {
                (Some(m), Some(v)) => {
                    self.m[i] = m.clone();
                    self.v[i] = v.clone();
                }
                _ => candle_core::bail!("optimizer state for {name} missing"),
            }
        }
        self.t = steps;
        Ok(())
    }
}

/// Exponential moving average of the weights (what sampling uses).
#[derive(Debug, Clone)]
pub struct Ema {
    decay: f64,
    shadow: HashMap<String, Tensor>,
}

impl Ema {
    /// Starts from the current weights.
    pub fn new(store: &ParamStore, decay: f64) -> Result<Self> {
        Ok(Self { decay, shadow: store.snapshot()? })
    }

    /// `shadow ← d·shadow + (1 − d)·θ`, with the usual warm-up `d = min(decay, (1+s)/(10+s))`.
    pub fn update(&mut self, store: &ParamStore, step: u64) -> Result<()> {
        let d = self.decay.min((1.0 + step as f64) / (10.0 + step as f64));
        for (name, var) in store.vars() {
            let cur = var.as_tensor().detach();
            let next = match self.shadow.get(&name) {
                Some(s) => ((s * d)? + (cur * (1.0 - d))?)?,
                None => cur.copy()?,
            };
            self.shadow.insert(name, next);
        }
        Ok(())
    }

    /// The averaged weights.
    pub fn weights(&self) -> &HashMap<String, Tensor> {
        &self.shadow
    }
}

/// Figures of one optimiser step.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct StepStats {
    /// Step number (1-based, after the update).
    pub step: u64,
    /// Loss of the batch.
    pub loss: f32,
    /// Learning rate used.
    pub lr: f64,
}

/// Trainable parameters + optimiser + EMA + step counter, with checkpointing.
#[derive(Debug)]
pub struct TrainState {
    /// Parameters.
    pub store: ParamStore,
    opt: AdamW,
    ema: Option<Ema>,
    /// Steps done.
    pub step: u64,
    kind: String,
}

impl TrainState {
    /// State over every parameter of `store`.
    pub fn new(store: ParamStore, ema_decay: f64, kind: &str) -> Result<Self> {
        let opt = AdamW::new(store.vars())?;
        let ema = if ema_decay > 0.0 { Some(Ema::new(&store, ema_decay)?) } else { None };
        Ok(Self { store, opt, ema, step: 0, kind: kind.into() })
    }

    /// Backward + AdamW + EMA.
    pub fn apply(&mut self, loss: &Tensor, cfg: &TrainConfig) -> Result<StepStats> {
        let lr = cfg.lr_at(self.step);
        self.opt.backward_step(loss, lr, cfg.weight_decay)?;
        self.step += 1;
        if let Some(e) = &mut self.ema {
            e.update(&self.store, self.step)?;
        }
        Ok(StepStats { step: self.step, loss: loss.to_scalar::<f32>()?, lr })
    }

    /// Weights to sample with: EMA if kept, else the live weights.
    pub fn inference_weights(&self) -> Result<HashMap<String, Tensor>> {
        match &self.ema {
            Some(e) => Ok(e.weights().clone()),
            None => self.store.snapshot(),
        }
    }

    /// Writes checkpoint `{kind}-{step:08}` into `dir`: weights (`model.*`), EMA (`ema.*`) and
    /// optimiser moments (`adam.*`), with `config` in the manifest.
    pub fn save(
        &self,
        dir: &Path,
        config: serde_json::Value,
    ) -> std::result::Result<Manifest, CheckpointError> {
        let name = format!("{}-{:08}", self.kind, self.step);
        let tensor_err = |source| CheckpointError::Tensor { path: dir.join(&name), source };
        let mut t = HashMap::new();
        for (k, v) in self.store.snapshot().map_err(tensor_err)? {
            t.insert(format!("model.{k}"), v);
        }
        if let Some(e) = &self.ema {
            for (k, v) in e.weights() {
                t.insert(format!("ema.{k}"), v.clone());
            }
        }
        self.opt.state_tensors(&mut t);
        checkpoint::save(dir, &name, &self.kind, self.step, config, &t)
    }

    /// Restores the latest `{kind}-*` checkpoint of `dir`, if any; returns its manifest.
    pub fn resume(&mut self, dir: &Path) -> std::result::Result<Option<Manifest>, CheckpointError> {
        let Some((_, name)) = checkpoint::list(dir, &self.kind).pop() else { return Ok(None) };
        let (manifest, tensors) = checkpoint::load(dir, &name, &Device::Cpu)?;
        let path = checkpoint::paths(dir, &name).0;
        let tensor_err = |source| CheckpointError::Tensor { path: path.clone(), source };
        let strip = |prefix: &str| -> HashMap<String, Tensor> {
            tensors
                .iter()
                .filter_map(|(k, v)| k.strip_prefix(prefix).map(|s| (s.to_string(), v.clone())))
                .collect()
        };
        self.store.load(&strip("model.")).map_err(tensor_err)?;
        if let Some(e) = &mut self.ema {
            let shadow = strip("ema.");
            if shadow.is_empty() {
                return Err(CheckpointError::Corrupted { path, reason: "no EMA weights".into() });
            }
            e.shadow = shadow;
        }
        self.opt.load_state(&tensors, manifest.step).map_err(tensor_err)?;
        self.step = manifest.step;
        Ok(Some(manifest))
    }
}

/// Loads inference weights (EMA when present) of the latest `{kind}-*` checkpoint in `dir`.
pub fn load_inference_weights(
    dir: &Path,
    kind: &str,
) -> std::result::Result<(Manifest, HashMap<String, Tensor>), CheckpointError> {
    let Some((_, name)) = checkpoint::list(dir, kind).pop() else {
        return Err(CheckpointError::Io {
            path: dir.join(format!("{kind}-*.json")),
            source: std::io::Error::new(std::io::ErrorKind::NotFound, "no checkpoint"),
        });
    };
    let (m, t) = checkpoint::load(dir, &name, &Device::Cpu)?;
    let has_ema = t.keys().any(|k| k.starts_with("ema."));
    let prefix = if has_ema { "ema." } else { "model." };
    let w =
        t.iter().filter_map(|(k, v)| k.strip_prefix(prefix).map(|s| (s.to_string(), v.clone()))).collect();
    Ok((m, w))
}

/// Uniform integers in `0..n` as a u32 index tensor.
fn random_indices(rng: &mut ChaCha8Rng, b: usize, n: usize, device: &Device) -> Result<Tensor> {
    let idx: Vec<u32> = (0..b).map(|_| rng.random_range(0..n as u32)).collect();
    Tensor::from_vec(idx, b, device)
}

fn normal_tensor(rng: &mut ChaCha8Rng, shape: &[usize], device: &Device) -> Result<Tensor> {
    let n: usize = shape.iter().product();
    let v: Vec<f32> = (0..n).map(|_| normal(rng) as f32).collect();
    Tensor::from_vec(v, shape, device)
}

/// Trains the diffusion model (with its condition adapters) on a [`DiffusionCache`].
#[derive(Debug)]
pub struct DiffusionTrainer {
    /// Model configuration.
    pub model_cfg: ModelConfig,
    /// Training configuration.
    pub cfg: TrainConfig,
    /// Parameters, optimiser, EMA.
    pub state: TrainState,
    model: TrajectoryModel,
    schedule: Schedule,
}

impl DiffusionTrainer {
    /// A fresh run (weights from `cfg.seed`).
    pub fn new(model_cfg: &ModelConfig, cfg: &TrainConfig) -> Result<Self> {
        let store = ParamStore::new(cfg.seed, &Device::Cpu);
        let model = TrajectoryModel::new(model_cfg, store.var_builder())?;
        Ok(Self {
            model_cfg: model_cfg.clone(),
            cfg: cfg.clone(),
            state: TrainState::new(store, cfg.ema_decay, "diffusion")?,
            model,
            schedule: Schedule::new(&model_cfg.schedule),
        })
    }

    /// The configuration JSON stored in checkpoints.
    pub fn config_json(&self) -> serde_json::Value {
        serde_json::json!({ "model": self.model_cfg, "train": self.cfg })
    }

    /// One optimiser step on a random batch of `cache`.
    pub fn step(&mut self, cache: &DiffusionCache) -> Result<StepStats> {
        let dev = Device::Cpu;
        let b = self.cfg.batch_size;
        let mut rng = self.cfg.step_rng(self.state.step);
        let idx = random_indices(&mut rng, b, cache.len(), &dev)?;
        let (cond, future) = cache.batch(&idx)?;
        let x0 = self.model.normalize(&future)?;
        let t_steps = self.schedule.train_steps();
        let ts: Vec<usize> = (0..b).map(|_| rng.random_range(0..t_steps)).collect();
        let mut coef: Vec<Vec<f32>> = (0..4).map(|_| Vec::with_capacity(b)).collect();
        for &t in &ts {
            let (a, n) = self.schedule.q_sample_coefficients(t);
            let (wx, we) = self.model_cfg.prediction.target_weights(self.schedule.alpha_bar(t as isize));
            for (v, c) in coef.iter_mut().zip([a, n, wx, we]) {
                v.push(c as f32);
            }
        }
        let col = |v: &Vec<f32>| Tensor::from_vec(v.clone(), (b, 1, 1), &dev);
        let (sa, sn, wx, we) = (col(&coef[0])?, col(&coef[1])?, col(&coef[2])?, col(&coef[3])?);
        let eps = normal_tensor(&mut rng, x0.dims(), &dev)?;
        let xt = (x0.broadcast_mul(&sa)? + eps.broadcast_mul(&sn)?)?;
        let target = (x0.broadcast_mul(&wx)? + eps.broadcast_mul(&we)?)?;
        let p = self.model_cfg.cond_drop_prob;
        let mut mask = |_: ()| -> Result<Tensor> {
            let m: Vec<f32> = (0..b).map(|_| if rng.random::<f64>() < p { 0.0 } else { 1.0 }).collect();
            Tensor::from_vec(m, b, &dev)
        };
        let keep = KeepMasks { past: mask(())?, vm: mask(())?, video: mask(())? };
        let c = self.model.encode_conditions(&cond, Some(&keep))?;
        let t = Tensor::from_vec(ts.iter().map(|&t| t as f32).collect::<Vec<_>>(), b, &dev)?;
        let pred = self.model.predict_noise(&xt, &t, &c)?;
        let loss = (pred - target)?.sqr()?.mean_all()?;
        self.state.apply(&loss, &self.cfg)
    }

    /// Writes a checkpoint.
    pub fn save(&self, dir: &Path) -> std::result::Result<Manifest, CheckpointError> {
        self.state.save(dir, self.config_json())
    }

    /// Resumes from the latest checkpoint of `dir`, if any (returns the step reached).
    pub fn resume(&mut self, dir: &Path) -> std::result::Result<Option<u64>, CheckpointError> {
        Ok(self.state.resume(dir)?.map(|m| m.step))
    }

    /// A frozen model with the inference (EMA) weights, for sampling.
    pub fn inference_model(&self) -> Result<TrajectoryModel> {
        TrajectoryModel::new(
            &self.model_cfg,
            crate::init::frozen_var_builder(self.state.inference_weights()?, &Device::Cpu),
        )
    }
}

/// Trains the VM VAE.
#[derive(Debug)]
pub struct VaeTrainer {
    /// VAE configuration.
    pub vae_cfg: VaeConfig,
    /// Training configuration.
    pub cfg: TrainConfig,
    /// Parameters, optimiser, EMA.
    pub state: TrainState,
    vae: VmVae,
}

impl VaeTrainer {
    /// A fresh run.
    pub fn new(vae_cfg: &VaeConfig, cfg: &TrainConfig) -> Result<Self> {
        let store = ParamStore::new(cfg.seed, &Device::Cpu);
        let vae = VmVae::new(vae_cfg, store.var_builder())?;
        Ok(Self {
            vae_cfg: vae_cfg.clone(),
            cfg: cfg.clone(),
            state: TrainState::new(store, cfg.ema_decay, "vae")?,
            vae,
        })
    }

    /// One step on a random batch of VMs `[N, 5, 180, 360]`.
    pub fn step(&mut self, vms: &Tensor) -> Result<(StepStats, crate::vae::VaeLosses)> {
        let dev = Device::Cpu;
        let mut rng = self.cfg.step_rng(self.state.step);
        let n = vms.dim(0)?;
        let b = self.cfg.batch_size.min(n).max(1);
        let idx = random_indices(&mut rng, b, n, &dev)?;
        let vm = vms.index_select(&idx, 0)?;
        let (c, h, w) = self.vae_cfg.latent_shape();
        let eps = normal_tensor(&mut rng, &[b, c, h, w], &dev)?;
        let losses = self.vae.losses(&vm, &eps)?;
        let stats = self.state.apply(&losses.total, &self.cfg)?;
        Ok((stats, losses))
    }

    /// Writes a checkpoint.
    pub fn save(&self, dir: &Path) -> std::result::Result<Manifest, CheckpointError> {
        self.state.save(dir, serde_json::json!({ "vae": self.vae_cfg, "train": self.cfg }))
    }

    /// Resumes from the latest checkpoint of `dir`.
    pub fn resume(&mut self, dir: &Path) -> std::result::Result<Option<u64>, CheckpointError> {
        Ok(self.state.resume(dir)?.map(|m| m.step))
    }
}

/// Pretrains the conv video backbone on forward-view depth and semantics from the VMs.
#[derive(Debug)]
pub struct VideoTrainer {
    /// Backbone configuration.
    pub backbone_cfg: ConvBackboneConfig,
    /// Training configuration.
    pub cfg: TrainConfig,
    /// Parameters, optimiser, EMA.
    pub state: TrainState,
    backbone: ConvBackbone,
}

impl VideoTrainer {
    /// A fresh run.
    pub fn new(backbone_cfg: &ConvBackboneConfig, cfg: &TrainConfig) -> Result<Self> {
        let store = ParamStore::new(cfg.seed, &Device::Cpu);
        let backbone = ConvBackbone::new(backbone_cfg, store.var_builder())?;
        Ok(Self {
            backbone_cfg: backbone_cfg.clone(),
            cfg: cfg.clone(),
            state: TrainState::new(store, cfg.ema_decay, "video")?,
            backbone,
        })
    }

    /// One step on random (RGB `[N, 3, 240, 432]`, VM `[N, 5, 180, 360]`) pairs.
    pub fn step(&mut self, rgb: &Tensor, vms: &Tensor) -> Result<StepStats> {
        let dev = Device::Cpu;
        let mut rng = self.cfg.step_rng(self.state.step);
        let n = rgb.dim(0)?;
        let b = self.cfg.batch_size.min(n).max(1);
        let idx = random_indices(&mut rng, b, n, &dev)?;
        let (depth, class) = crate::video::forward_view_targets(&vms.index_select(&idx, 0)?)?;
        let pred = self.backbone.pretrain_head(&self.backbone.tokens(&rgb.index_select(&idx, 0)?)?)?;
        let d_loss = (pred.narrow(3, 0, 1)?.squeeze(3)? - depth)?.abs()?.mean_all()?;
        let logits = pred.narrow(3, 1, egonav_core::SemanticClass::COUNT)?;
        let max = logits.max_keepdim(3)?.detach();
        let shifted = logits.broadcast_sub(&max)?;
        let log_p = shifted.broadcast_sub(&shifted.exp()?.sum_keepdim(3)?.log()?)?;
        let ce = (log_p.gather(&class.unsqueeze(3)?.contiguous()?, 3)?.mean_all()? * -1.0)?;
        let loss = (d_loss + ce)?;
        self.state.apply(&loss, &self.cfg)
    }

    /// Writes a checkpoint.
    pub fn save(&self, dir: &Path) -> std::result::Result<Manifest, CheckpointError> {
        self.state.save(dir, serde_json::json!({ "backbone": self.backbone_cfg, "train": self.cfg }))
    }

    /// Resumes from the latest checkpoint of `dir`.
    pub fn resume(&mut self, dir: &Path) -> std::result::Result<Option<u64>, CheckpointError> {
        Ok(self.state.resume(dir)?.map(|m| m.step))
    }
}

/// Stacks the VMs (and RGB frames) of a source into tensors, for the VAE / video trainers.
pub fn stack_images(source: &dyn SampleSource, device: &Device) -> Result<(Option<Tensor>, Option<Tensor>)> {
    let n = source.len();
    let mut vms = Vec::new();
    let mut rgbs = Vec::new();
    let (mut with_vm, mut with_rgb) = (0, 0);
    for i in 0..n {
        let s = source.get(i)?;
        if let Some(v) = s.vm {
            vms.extend(v);
            with_vm += 1;
        }
        if let Some(r) = s.rgb {
            rgbs.extend(r);
            with_rgb += 1;
        }
    }
    let vm = (with_vm > 0).then(|| Tensor::from_vec(vms, (with_vm, 5, 180, 360), device)).transpose()?;
    let rgb = (with_rgb > 0)
        .then(|| Tensor::from_vec(rgbs, (with_rgb, RGB_SHAPE[0], RGB_SHAPE[1], RGB_SHAPE[2]), device))
        .transpose()?;
    Ok((vm, rgb))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pedestrians;
    use crate::testing::MaxAbs as _;

    fn setup() -> (ModelConfig, TrainConfig, DiffusionCache) {
        let windows =
            pedestrians::windows(&pedestrians::parse(&pedestrians::synthetic_file(10, 3)).unwrap(), 1);
        let cache = pedestrians::cache_of(&windows, &Device::Cpu).unwrap();
        let train =
            TrainConfig { steps: 4, batch_size: 8, seed: 11, checkpoint_every: 2, ..TrainConfig::default() };
        (pedestrians::model_config(), train, cache)
    }

    #[test]
    fn same_seed_same_run_and_resume_continues_exactly() {
        let (model_cfg, train, cache) = setup();
        let mut a = DiffusionTrainer::new(&model_cfg, &train).unwrap();
        let la: Vec<f32> = (0..4).map(|_| a.step(&cache).unwrap().loss).collect();
        let mut b = DiffusionTrainer::new(&model_cfg, &train).unwrap();
        let lb: Vec<f32> = (0..4).map(|_| b.step(&cache).unwrap().loss).collect();
        assert_eq!(la, lb, "same seed, different losses");

        let dir = tempfile::tempdir().unwrap();
        let mut c = DiffusionTrainer::new(&model_cfg, &train).unwrap();
        let _ = (0..2).map(|_| c.step(&cache).unwrap().loss).collect::<Vec<_>>();
        c.save(dir.path()).unwrap();
        let mut d = DiffusionTrainer::new(&model_cfg, &TrainConfig { seed: 11, ..train.clone() }).unwrap();
        assert_eq!(d.resume(dir.path()).unwrap(), Some(2));
        let ld: Vec<f32> = (0..2).map(|_| d.step(&cache).unwrap().loss).collect();
        assert_eq!(&la[2..], &ld[..], "resumed run diverged");
        let wa = a.state.inference_weights().unwrap();
        let wd = d.state.inference_weights().unwrap();
        for (k, v) in &wa {
            let diff: f32 = (v - &wd[k]).unwrap().max_abs();
            assert!(diff == 0.0, "{k} differs by {diff}");
        }

        // A truncated checkpoint is refused, naming the file.
        let (tpath, _) = checkpoint::paths(dir.path(), "diffusion-00000002");
        let bytes = std::fs::read(&tpath).unwrap();
        std::fs::write(&tpath, &bytes[..bytes.len() / 2]).unwrap();
        let mut e = DiffusionTrainer::new(&model_cfg, &train).unwrap();
        let err = e.resume(dir.path()).unwrap_err().to_string();
        assert!(err.contains("diffusion-00000002.safetensors"), "{err}");
    }

    #[test]
    fn dataset_cache_round_trip_and_key() {
        let (_, _, cache) = setup();
        let dir = tempfile::tempdir().unwrap();
        let key = serde_json::json!({"source": "test"});
        cache.save(dir.path(), "cache", key.clone()).unwrap();
        let back = DiffusionCache::load(dir.path(), "cache", &key, &Device::Cpu).unwrap().unwrap();
        assert_eq!(back.len(), cache.len());
        let other = serde_json::json!({"source": "other"});
        assert!(DiffusionCache::load(dir.path(), "cache", &other, &Device::Cpu).unwrap().is_none());
    }
}
