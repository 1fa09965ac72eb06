//! Inference on plain buffers: the frozen encoders applied to one set of conditions, then the
//! hybrid sampler drawing futures from them.

use candle_core::{Device, Tensor};

use super::{ModelBundle, SamplerDefaults};
use crate::model::Conditions;
use crate::sampler::{HybridConfig, SamplerState};
use crate::train::{RGB_SHAPE, VM_SHAPE};
use crate::video::VideoBackbone as _;
use egonav_core::{STEP_WIDTH, TRAJECTORY_STEPS};

/// Options of one sampling call.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SampleOptions {
    /// Futures to draw.
    pub samples: usize,
    /// Hybrid sampler settings.
    pub hybrid: HybridConfig,
    /// Guidance scale (`None` = conditioned model alone).
    pub guidance: Option<f64>,
    /// Use the video branch (off = its null embedding: the paper's "w/o DINOv3" at inference).
    pub video: bool,
}

impl SampleOptions {
    /// The options a bundle's sampler defaults give.
    pub fn from_defaults(d: &SamplerDefaults) -> Self {
        Self {
            samples: d.samples,
            hybrid: HybridConfig {
                ddim_steps: d.ddim_steps,
                ddpm_steps: d.ddpm_steps,
                eta: d.eta,
                clip_sample: d.clip_sample,
            },
            guidance: d.guidance,
            video: true,
        }
    }
}

/// What the model is conditioned on, as plain buffers.
#[derive(Debug, Clone, Copy)]
pub struct ConditionInputs<'a> {
    /// Past trajectory, 100 × 9 row-major, egocentric, metres.
    pub past: &'a [f32],
    /// VM, 5 × 180 × 360 channels first, if any.
    pub vm: Option<&'a [f32]>,
    /// Latest RGB frame, 3 × 240 × 432 channels first in [0, 1], if any.
    pub rgb: Option<&'a [f32]>,
}

impl ModelBundle {
    /// Draws `opts.samples` futures (`[samples, 100, 9]` row-major, egocentric metres) for one
    /// set of conditions, noise seeded by `seed`. A missing VM or frame (or `opts.video` off) uses
    /// that condition's null embedding. The same as [`Self::encode`] then [`Self::sample`].
    pub fn predict(
        &self,
        inputs: &ConditionInputs<'_>,
        opts: &SampleOptions,
        seed: u64,
    ) -> candle_core::Result<Vec<f32>> {
        self.sample(&self.encode(inputs, opts.video)?, opts, seed)
    }

    /// The conditions of one prediction with the frozen encoders applied (VM latent grid, video
    /// tokens unless `video` is off): computed once, they can be sampled from many times, as
    /// the hybrid-step sweep does.
    pub fn encode(&self, inputs: &ConditionInputs<'_>, video: bool) -> candle_core::Result<Conditions> {
        let dev = Device::Cpu;
        if inputs.past.len() != TRAJECTORY_STEPS * STEP_WIDTH {
            candle_core::bail!(
                "past trajectory: {} values, expected {}",
                inputs.past.len(),
                TRAJECTORY_STEPS * STEP_WIDTH
            );
        }
        let past = Tensor::from_slice(inputs.past, (1, TRAJECTORY_STEPS, STEP_WIDTH), &dev)?;
        // The two encoders are independent: each runs on its own thread of rayon's pool.
        let (vm_latent, video_tokens) = rayon::join(
            || match (&self.vae, inputs.vm) {
                (Some(vae), Some(vm)) => {
                    let vm = Tensor::from_slice(vm, (1, VM_SHAPE[0], VM_SHAPE[1], VM_SHAPE[2]), &dev)?;
                    vae.latent_grid(&vm).map(Some)
                }
                _ => Ok(None),
            },
            || match (&self.video, inputs.rgb, video) {
                (Some(bb), Some(rgb), true) => {
                    let rgb = Tensor::from_slice(rgb, (1, RGB_SHAPE[0], RGB_SHAPE[1], RGB_SHAPE[2]), &dev)?;
                    bb.tokens(&rgb).map(Some)
                }
                _ => Ok(None),
            },
        );
        let (vm_latent, video_tokens) = (vm_latent?, video_tokens?);
        Ok(Conditions { past, vm_latent, video_tokens })
    }

    /// Draws `opts.samples` futures for encoded conditions (see [`Self::predict`]); `opts.video`
    /// is not looked at here (it acts in [`Self::encode`]).
    pub fn sample(
        &self,
        conditions: &Conditions,
        opts: &SampleOptions,
        seed: u64,
    ) -> candle_core::Result<Vec<f32>> {
        let sampler = self.model.sampler(opts.hybrid)?;
        let mut state = SamplerState::new(seed);
        let x = self.model.sample(conditions, opts.samples, opts.guidance, &sampler, &mut state)?;
        x.flatten_all()?.to_vec1::<f32>()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bundle::fixtures::tiny_bundle;

    #[test]
    fn predict_is_seeded_and_video_switch_matters() {
        let dir = tempfile::tempdir().unwrap();
        let b = tiny_bundle(dir.path());
        let past: Vec<f32> = (0..900).map(|i| (i % 9) as f32 * 0.01).collect();
        let vm = vec![0.5f32; 5 * 180 * 360];
        let rgb: Vec<f32> = (0..3 * 240 * 432).map(|i| (i % 7) as f32 / 7.0).collect();
        let inputs = ConditionInputs { past: &past, vm: Some(&vm), rgb: Some(&rgb) };
        let opts = SampleOptions { samples: 3, ..SampleOptions::from_defaults(&b.manifest.sampler) };
        let a = b.predict(&inputs, &opts, 9).unwrap();
        assert_eq!(a.len(), 3 * 900);
        assert!(a.iter().all(|v| v.is_finite()));
        assert_eq!(a, b.predict(&inputs, &opts, 9).unwrap());
        assert_ne!(a, b.predict(&inputs, &opts, 10).unwrap());
        let no_video = b.predict(&inputs, &SampleOptions { video: false, ..opts }, 9).unwrap();
        assert_ne!(a, no_video);
        // Video off equals a missing frame.
        let no_frame = b.predict(&ConditionInputs { rgb: None, ..inputs }, &opts, 9).unwrap();
        assert_eq!(no_video, no_frame);
        assert!(b.predict(&ConditionInputs { past: &past[..10], ..inputs }, &opts, 9).is_err());
    }
}
