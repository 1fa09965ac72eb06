//! The trajectory diffusion model: condition adapters + conditional UNet + schedule, and the
//! classifier-free-guided denoiser the samplers call.
//!
//! Parameter names: `unet.*`, `cond.*`, `vm_adapter.*`, `video_adapter.*`.

use candle_core::{DType, Device, Result, Tensor};
use candle_nn::VarBuilder;
use serde::{Deserialize, Serialize};

use crate::adapter::{AdapterConfig, AxialAdapter, ConditionAdapter, ConditionConfig, KeepMasks};
use crate::sampler::{HybridSampler, NoisePredictor, SamplerState};
use crate::schedule::{Schedule, ScheduleConfig};
use crate::unet1d::{self, ConditionalUnet1d};

/// Resolved model configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelConfig {
    /// Preset name this came from (`paper`, `bench`, or a file's own name).
    pub name: String,
    /// The UNet.
    pub unet: unet1d::Config,
    /// The condition adapter.
    pub condition: ConditionConfig,
    /// VM-latent adapter; `None` = no VM input (trajectory-only or video-only variants).
    pub vm_adapter: Option<AdapterConfig>,
    /// Video-token adapter; `None` = no video input (the paper's "w/o DINOv3").
    pub video_adapter: Option<AdapterConfig>,
    /// Noise schedule.
    pub schedule: ScheduleConfig,
    /// Metres per normalised unit for positions (x, y, z); ortho6d channels are left as they are.
    pub position_scale: f32,
    /// Probability of dropping each condition during training (classifier-free guidance).
    pub cond_drop_prob: f64,
    /// What the UNet predicts. The presets predict the clean sample x_0: with v (or ε) the
    /// network has to reproduce the noise's high-frequency part exactly, and an under-trained
    /// one leaves it in the futures (the first bench model, v after 1,500 steps, removed only
    /// two thirds of the noise at every level and its futures jittered by ±0.5 m per step; x_0
    /// after 500 steps gave smooth ones). Files written without the field were trained with v.
    #[serde(default)]
    pub prediction: crate::sampler::Prediction,
}

impl ModelConfig {
    fn with_unet(
        name: &str,
        unet: unet1d::Config,
        past_hidden: usize,
        adapter_dim: usize,
        video_in: usize,
    ) -> Self {
        let condition = ConditionConfig {
            past_steps: egonav_core::TRAJECTORY_STEPS,
            traj_dim: unet.traj_dim,
            past_hidden,
            past_dim: past_hidden / 2,
            vm_dim: 64,
            video_dim: 64,
            out_dim: unet.cond_dim,
        };
        Self {
            name: name.into(),
            unet,
            condition,
            vm_adapter: Some(AdapterConfig::vm_latent(adapter_dim)),
            video_adapter: Some(AdapterConfig::video(video_in, adapter_dim)),
            schedule: ScheduleConfig::default(),
            position_scale: 2.5,
            cond_drop_prob: 0.1,
            prediction: crate::sampler::Prediction::Sample,
        }
    }

    /// The paper's model: 46M-parameter UNet, DINOv3 ViT-S/16 tokens (384-d) for video.
    pub fn paper() -> Self {
        Self::with_unet("paper", unet1d::Config::paper(), 512, 128, 384)
    }

    /// The bench default (2 CPU cores); video tokens from the small conv backbone (64-d).
    pub fn bench() -> Self {
        Self::with_unet(
            "bench",
            unet1d::Config::bench(),
            128,
            32,
            crate::video::ConvBackboneConfig::bench().out_dim,
        )
    }

    /// A preset by name.
    pub fn preset(name: &str) -> Option<Self> {
        match name {
            "paper" => Some(Self::paper()),
            "bench" => Some(Self::bench()),
            _ => None,
        }
    }

    /// The same model without VM or video inputs (the paper's "w/o VM or DINO").
    #[must_use]
    pub fn trajectory_only(mut self) -> Self {
        self.vm_adapter = None;
        self.video_adapter = None;
        self
    }
}

/// A model configuration as stored in a JSON file: a preset plus optional overrides.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelFileConfig {
    /// Preset to start from (`bench` when absent).
    #[serde(default)]
    pub preset: Option<String>,
    /// UNet widths.
    #[serde(default)]
    pub down_dims: Option<Vec<usize>>,
    /// UNet kernel.
    #[serde(default)]
    pub kernel: Option<usize>,
    /// Drop the VM branch.
    #[serde(default)]
    pub no_vm: bool,
    /// Drop the video branch.
    #[serde(default)]
    pub no_video: bool,
    /// Width of the video tokens the video adapter takes (the preset's when absent: 64 for
    /// `bench`, the conv backbone's; 384 for `paper`, DINOv3 ViT-S/16's).
    #[serde(default)]
    pub video_in_dim: Option<usize>,
    /// Training time steps.
    #[serde(default)]
    pub train_steps: Option<usize>,
    /// Position scale (m).
    #[serde(default)]
    pub position_scale: Option<f32>,
    /// What the denoiser predicts (`epsilon`, `sample` or `v`).
    #[serde(default)]
    pub prediction: Option<crate::sampler::Prediction>,
}

impl ModelFileConfig {
    /// Resolves presets and overrides.
    pub fn into_config(self) -> std::result::Result<ModelConfig, String> {
        let preset = self.preset.unwrap_or_else(|| "bench".into());
        let mut cfg =
            ModelConfig::preset(&preset).ok_or_else(|| format!("unknown model preset {preset:?}"))?;
        if let Some(d) = self.down_dims {
            cfg.unet.down_dims = d;
        }
        if let Some(k) = self.kernel {
            cfg.unet.kernel = k;
        }
        if self.no_vm {
            cfg.vm_adapter = None;
        }
        if let Some(d) = self.video_in_dim {
            match cfg.video_adapter.as_mut() {
                Some(a) if d > 0 => a.in_dim = d,
                Some(_) => return Err("video_in_dim must be at least 1".into()),
                None => return Err(format!("video_in_dim given, but preset {preset:?} has no video branch")),
            }
        }
        if self.no_video {
            cfg.video_adapter = None;
        }
        if let Some(t) = self.train_steps {
            cfg.schedule.train_steps = t;
        }
        if let Some(s) = self.position_scale {
            cfg.position_scale = s;
        }
        if let Some(p) = self.prediction {
            cfg.prediction = p;
        }
        Ok(cfg)
    }
}

/// One set of conditions, batch `[B, …]` (B = 1 for a sampler call).
#[derive(Debug, Clone)]
pub struct Conditions {
    /// Past trajectory `[B, 100, 9]` in metres (egocentric).
    pub past: Tensor,
    /// VM latent grid `[B, 8, 20, 8]` (rows, columns, channels), if any.
    pub vm_latent: Option<Tensor>,
    /// Video tokens `[B, 15, 27, C]`, if any.
    pub video_tokens: Option<Tensor>,
}

/// The diffusion model (weights only).
#[derive(Debug, Clone)]
pub struct TrajectoryModel {
    cfg: ModelConfig,
    unet: ConditionalUnet1d,
    cond: ConditionAdapter,
    vm_adapter: Option<AxialAdapter>,
    video_adapter: Option<AxialAdapter>,
    scale: Tensor,
}

impl TrajectoryModel {
    /// Builds (or loads) the model.
    pub fn new(cfg: &ModelConfig, vb: VarBuilder<'_>) -> Result<Self> {
        let mut scale = vec![1f32; cfg.unet.traj_dim];
        for s in scale.iter_mut().take(3) {
            *s = cfg.position_scale;
        }
        Ok(Self {
            cfg: cfg.clone(),
            unet: ConditionalUnet1d::new(&cfg.unet, vb.pp("unet"))?,
            cond: ConditionAdapter::new(&cfg.condition, vb.pp("cond"))?,
            vm_adapter: cfg
                .vm_adapter
                .as_ref()
                .map(|c| AxialAdapter::new(c, vb.pp("vm_adapter")))
                .transpose()?,
            video_adapter: cfg
                .video_adapter
                .as_ref()
                .map(|c| AxialAdapter::new(c, vb.pp("video_adapter")))
                .transpose()?,
            scale: Tensor::from_vec(scale, (1, 1, cfg.unet.traj_dim), vb.device())?,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &ModelConfig {
        &self.cfg
    }

    /// The UNet.
    pub fn unet(&self) -> &ConditionalUnet1d {
        &self.unet
    }

    /// Metres → normalised units.
    pub fn normalize(&self, traj: &Tensor) -> Result<Tensor> {
        traj.broadcast_div(&self.scale)
    }

    /// Normalised units → metres.
    pub fn denormalize(&self, traj: &Tensor) -> Result<Tensor> {
        traj.broadcast_mul(&self.scale)
    }

    /// Condition vectors `[B, cond_dim]`; `keep` drops conditions per row.
    pub fn encode_conditions(&self, c: &Conditions, keep: Option<&KeepMasks>) -> Result<Tensor> {
        let past = self.normalize(&c.past)?;
        let vm = match (&self.vm_adapter, &c.vm_latent) {
            (Some(a), Some(l)) => Some(a.forward(l)?),
            _ => None,
        };
        let video = match (&self.video_adapter, &c.video_tokens) {
            (Some(a), Some(t)) => Some(a.forward(t)?),
            _ => None,
        };
        self.cond.forward(&past, vm.as_ref(), video.as_ref(), keep)
    }

    /// The unconditional vector `[1, cond_dim]`.
    pub fn unconditional(&self) -> Result<Tensor> {
        self.cond.unconditional()
    }

    /// Noise prediction for `x` `[G·n, 100, 9]` (normalised) at per-condition time steps `t` `[G]`.
    pub fn predict_noise(&self, x: &Tensor, t: &Tensor, cond: &Tensor) -> Result<Tensor> {
        self.unet.forward(x, t, cond)
    }

    /// A denoiser for one set of conditions. `guidance = Some(w)` runs classifier-free guidance
    /// with the conditioned and unconditioned passes in one batch (`ε_u + w·(ε_c − ε_u)`);
    /// `None` runs the conditioned model alone.
    pub fn denoiser(&self, conditions: &Conditions, guidance: Option<f64>) -> Result<GuidedDenoiser<'_>> {
        let cond = self.encode_conditions(conditions, None)?;
        if cond.dim(0)? != 1 {
            candle_core::bail!("denoiser: one set of conditions expected, got {}", cond.dim(0)?);
        }
        let pair = match guidance {
            Some(_) => Tensor::cat(&[&cond, &self.unconditional()?], 0)?,
            None => cond,
        };
        Ok(GuidedDenoiser { model: self, cond: pair, guidance })
    }

    /// Draws `n` future trajectories `[n, 100, 9]` in metres for one set of conditions.
    pub fn sample(
        &self,
        conditions: &Conditions,
        n: usize,
        guidance: Option<f64>,
        sampler: &HybridSampler,
        state: &mut SamplerState,
    ) -> Result<Tensor> {
        let den = self.denoiser(conditions, guidance)?;
        let x = sampler.sample(
            &den,
            n,
            self.cfg.unet.horizon,
            self.cfg.unet.traj_dim,
            self.unet_device(),
            state,
        )?;
        self.denormalize(&x)
    }

    /// A sampler over this model's schedule.
    pub fn sampler(&self, cfg: crate::sampler::HybridConfig) -> Result<HybridSampler> {
        HybridSampler::new(Schedule::new(&self.cfg.schedule), cfg)
    }

    fn unet_device(&self) -> &Device {
        self.scale.device()
    }
}

/// Classifier-free-guided noise prediction for one set of conditions (see
/// [`TrajectoryModel::denoiser`]).
#[derive(Debug)]
pub struct GuidedDenoiser<'a> {
    model: &'a TrajectoryModel,
    /// `[1, cond]` or, with guidance, `[2, cond]` (conditioned, unconditioned).
    cond: Tensor,
    guidance: Option<f64>,
}

impl NoisePredictor for GuidedDenoiser<'_> {
    fn prediction(&self) -> crate::sampler::Prediction {
        self.model.cfg.prediction
    }

    fn predict_noise(&self, x: &Tensor, t: usize) -> Result<Tensor> {
        let n = x.dim(0)?;
        let g = self.cond.dim(0)?;
        let ts = Tensor::full(t as f32, g, x.device())?.to_dtype(DType::F32)?;
        match self.guidance {
            None => self.model.predict_noise(x, &ts, &self.cond),
            Some(w) => {
                let x2 = Tensor::cat(&[x, x], 0)?;
                let eps = self.model.predict_noise(&x2, &ts, &self.cond)?;
                let eps_c = eps.narrow(0, 0, n)?;
                let eps_u = eps.narrow(0, n, n)?;
                &eps_u + ((eps_c - &eps_u)? * w)?
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::init::{ParamStore, frozen_var_builder, seeded_normal};
    use crate::sampler::HybridConfig;
    use crate::testing::MaxAbs as _;

    fn tiny() -> ModelConfig {
        let mut cfg = ModelConfig::bench();
        cfg.unet.down_dims = vec![16, 32];
        cfg.unet.time_dim = 16;
        cfg
    }

    fn conditions(dev: &Device) -> Conditions {
        Conditions {
            past: seeded_normal(&[1, 100, 9], 11, dev).unwrap(),
            vm_latent: Some(seeded_normal(&[1, 8, 20, 8], 12, dev).unwrap()),
            video_tokens: Some(seeded_normal(&[1, 15, 27, 64], 13, dev).unwrap()),
        }
    }

    #[test]
    fn guidance_scale_one_equals_conditioned_model() {
        let dev = Device::Cpu;
        let cfg = tiny();
        let store = ParamStore::new(21, &dev);
        let _ = TrajectoryModel::new(&cfg, store.var_builder()).unwrap();
        let model = TrajectoryModel::new(&cfg, frozen_var_builder(store.snapshot().unwrap(), &dev)).unwrap();
        let sampler = model.sampler(HybridConfig::default()).unwrap();
        let c = conditions(&dev);
        let a = model.sample(&c, 6, Some(1.0), &sampler, &mut SamplerState::new(3)).unwrap();
        let b = model.sample(&c, 6, None, &sampler, &mut SamplerState::new(3)).unwrap();
        let d = model.sample(&c, 6, Some(3.0), &sampler, &mut SamplerState::new(3)).unwrap();
        let diff = |x: &Tensor, y: &Tensor| -> f32 { (x - y).unwrap().max_abs() };
        assert!(diff(&a, &b) < 1e-3, "{}", diff(&a, &b));
        // A different scale does change the samples (so the test above can fail).
        assert!(diff(&a, &d) > 1e-2);
        assert_eq!(a.dims(), &[6, 100, 9]);
    }

    #[test]
    fn the_batch_split_over_threads_changes_no_bit() {
        // The sampler denoises one part of the batch per thread (`HybridSampler::run`); 7 futures
        // split 7, 4 + 3 and 3 + 2 + 2 ways must give the one-thread samples to the bit.
        let dev = Device::Cpu;
        let cfg = tiny();
        let store = ParamStore::new(22, &dev);
        let _ = TrajectoryModel::new(&cfg, store.var_builder()).unwrap();
        let model = TrajectoryModel::new(&cfg, frozen_var_builder(store.snapshot().unwrap(), &dev)).unwrap();
        let sampler = model.sampler(HybridConfig::default()).unwrap();
        let c = conditions(&dev);
        let draw = |threads: usize| -> Vec<u32> {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            let x =
                pool.install(|| model.sample(&c, 7, Some(2.0), &sampler, &mut SamplerState::new(5)).unwrap());
            x.flatten_all().unwrap().to_vec1::<f32>().unwrap().iter().map(|v| v.to_bits()).collect()
        };
        let one = draw(1);
        assert_eq!(one.len(), 7 * 100 * 9);
        assert!(one.iter().any(|&b| b != 0));
        // The futures differ from one another (the split could not hide a swapped part).
        assert_ne!(one[..900], one[900..1800]);
        for threads in [2, 3] {
            assert_eq!(draw(threads), one, "{threads} threads");
        }
    }

    #[test]
    fn presets_and_file_config() {
        let f: ModelFileConfig = serde_json::from_str(r#"{"preset":"paper","no_video":true}"#).unwrap();
        let cfg = f.into_config().unwrap();
        assert_eq!(cfg.unet.down_dims, vec![256, 512, 1024]);
        assert!(cfg.video_adapter.is_none());
        assert!(serde_json::from_str::<ModelFileConfig>(r#"{"bogus":1}"#).is_err());
        assert!(ModelFileConfig { preset: Some("nope".into()), ..Default::default() }.into_config().is_err());
        // The bench model with DINOv3 ViT-S/16 tokens.
        let f: ModelFileConfig = serde_json::from_str(r#"{"preset":"bench","video_in_dim":384}"#).unwrap();
        let cfg = f.into_config().unwrap();
        assert_eq!(cfg.video_adapter.map(|a| a.in_dim), Some(384));
        assert_eq!(ModelConfig::paper().video_adapter.map(|a| a.in_dim), Some(384));
        assert!(ModelFileConfig { video_in_dim: Some(0), ..Default::default() }.into_config().is_err());
    }
}
