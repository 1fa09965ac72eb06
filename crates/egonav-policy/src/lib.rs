//! The learned policy behind the stack's [`egonav_stack::Predictor`] seam: a model directory
//! (`egonav_model::ModelBundle`: diffusion model, VM VAE, video backbone — the conv backbone or
//! DINOv3 ViT-S/16 —, sampler defaults)
//! turned into a [`LearnedPredictor`], and the offline metrics of the paper's Table I
//! ([`metrics`]).
//!
//! One cycle of [`LearnedPredictor`]: the past 100 × 9 trajectory, the VM (→ VAE latent → VM
//! adapter) and the latest frame (resized to 240 × 432 → backbone tokens → video adapter; its
//! null embedding when video is switched off or no frame came) condition the hybrid DDIM + DDPM
//! sampler with classifier-free guidance, which draws N futures. The noise of cycle `k` is seeded
//! by ([`cycle_seed`]) the caller's seed and `k`, so an episode replays exactly.
//!
//! Invariant: no candle here (tensors stay inside `egonav-model`; this crate passes plain
//! buffers), no I/O but loading the model directory, no clock, no globals; the same model, seed
//! and inputs give the same futures.

#![forbid(unsafe_code)]

pub mod metrics;

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use egonav_core::{STEP_WIDTH, TRAJECTORY_STEPS, Trajectory, VIDEO_FRAME_HEIGHT, VIDEO_FRAME_WIDTH};
use egonav_model::{BundleError, ConditionInputs, ModelBundle, SampleOptions};
use egonav_stack::{PredictionInput, Predictor, PredictorError};

/// Why a predictor could not be made.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    /// The model directory is missing, damaged or inconsistent.
    #[error(transparent)]
    Bundle(#[from] BundleError),
    /// An override does not fit the model.
    #[error("model {model}: {field} = {value}: {reason}")]
    Override {
        /// The model's name.
        model: String,
        /// The knob.
        field: &'static str,
        /// Its value.
        value: String,
        /// What is wrong.
        reason: String,
    },
}

/// Changes to a model's sampler defaults (`None` keeps the default of `model.json`).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PredictorOverrides {
    /// Futures per cycle.
    pub samples: Option<usize>,
    /// DDIM skip steps.
    pub ddim_steps: Option<usize>,
    /// Consecutive DDPM steps.
    pub ddpm_steps: Option<usize>,
    /// Guidance scale; `Some(None)` runs the conditioned model alone.
    pub guidance: Option<Option<f64>>,
    /// Video branch on or off (off = the paper's "w/o DINOv3" at inference).
    pub video: Option<bool>,
}

impl PredictorOverrides {
    /// The defaults of `bundle` with these overrides applied.
    pub fn apply(&self, bundle: &ModelBundle) -> SampleOptions {
        let mut o = SampleOptions::from_defaults(&bundle.manifest.sampler);
        if let Some(n) = self.samples {
            o.samples = n;
        }
        if let Some(k) = self.ddim_steps {
            o.hybrid.ddim_steps = k;
        }
        if let Some(m) = self.ddpm_steps {
            o.hybrid.ddpm_steps = m;
        }
        if let Some(g) = self.guidance {
            o.guidance = g;
        }
        if let Some(v) = self.video {
            o.video = v;
        }
        o
    }
}

/// The seed of one episode, from the scenario's name, the episode number and the run seed
/// (FNV-1a over the three, so it is stable across platforms).
pub fn episode_seed(scenario: &str, episode: u64, seed: u64) -> u64 {
    let mut h = egonav_core::hash::Fnv1a::default();
    for part in [scenario.as_bytes(), &episode.to_le_bytes(), &seed.to_le_bytes()] {
        h.update(part);
    }
    h.finish()
}

/// The sampler seed of cycle `cycle` of a predictor seeded with `seed` (SplitMix64 of the pair,
/// so neighbouring cycles get unrelated noise).
pub fn cycle_seed(seed: u64, cycle: u64) -> u64 {
    let mut z = seed ^ cycle.wrapping_add(1).wrapping_mul(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The learned predictor (see the crate doc).
#[derive(Debug, Clone)]
pub struct LearnedPredictor {
    bundle: Arc<ModelBundle>,
    options: SampleOptions,
    seed: u64,
    cycle: u64,
    name: String,
    /// Time in the encoders and in the sampler so far.
    stages: StageClock,
}

/// Nanoseconds spent in each of two stages, summed (atomic: `predict_at` takes `&self`).
#[derive(Debug, Default)]
struct StageClock([AtomicU64; 2]);

impl StageClock {
    fn add(&self, stage: usize, d: std::time::Duration) {
        self.0[stage].fetch_add(u64::try_from(d.as_nanos()).unwrap_or(u64::MAX), Ordering::Relaxed);
    }

    fn seconds(&self) -> [f64; 2] {
        std::array::from_fn(|k| self.0[k].load(Ordering::Relaxed) as f64 * 1e-9)
    }
}

impl Clone for StageClock {
    fn clone(&self) -> Self {
        Self(std::array::from_fn(|k| AtomicU64::new(self.0[k].load(Ordering::Relaxed))))
    }
}

impl LearnedPredictor {
    /// A predictor over a loaded model, its sampler defaults changed by `overrides`, seeded by
    /// `seed` (derive it with [`episode_seed`]). Settings the model cannot run are refused.
    pub fn new(
        bundle: Arc<ModelBundle>,
        overrides: &PredictorOverrides,
        seed: u64,
    ) -> Result<Self, PolicyError> {
        let options = overrides.apply(&bundle);
        let model = bundle.manifest.name.clone();
        let h = options.hybrid;
        if let Err(e) = egonav_core::sampling::check(
            Some(options.samples),
            Some(h.ddim_steps),
            Some(h.ddpm_steps),
            options.guidance,
        ) {
            return Err(PolicyError::Override {
                model,
                field: e.field,
                value: e.value,
                reason: format!("expected {}", e.expected),
            });
        }
        if let Err(e) = bundle.model.sampler(options.hybrid) {
            return Err(PolicyError::Override {
                model,
                field: "ddim_steps + ddpm_steps",
                value: format!("{} + {}", options.hybrid.ddim_steps, options.hybrid.ddpm_steps),
                reason: e.to_string(),
            });
        }
        let name = format!("learned:{}", bundle.manifest.name);
        Ok(Self { bundle, options, seed, cycle: 0, name, stages: StageClock::default() })
    }

    /// The sampling settings in use.
    pub fn options(&self) -> &SampleOptions {
        &self.options
    }

    /// The model.
    pub fn bundle(&self) -> &Arc<ModelBundle> {
        &self.bundle
    }

    /// Cycles predicted so far (the next cycle's number).
    pub fn cycle(&self) -> u64 {
        self.cycle
    }

    /// Draws the futures of one observation with the noise of cycle `cycle`, without advancing
    /// the predictor's own counter (offline evaluation calls this per window).
    pub fn predict_at(
        &self,
        input: &PredictionInput<'_>,
        cycle: u64,
    ) -> Result<Vec<Trajectory>, PredictorError> {
        let rgb = match (self.options.video && self.bundle.has_video(), input.latest_frame) {
            (true, Some(frame)) => {
                Some(egonav_data::resize_rgb(frame, VIDEO_FRAME_WIDTH as u32, VIDEO_FRAME_HEIGHT as u32))
            }
            _ => None,
        };
        self.predict_buffers(input.past, input.vm, rgb.as_deref(), cycle)
    }

    /// [`Self::predict_at`] with the video frame already resized to 3 × 240 × 432 channels first
    /// in [0, 1] (as `egonav_data::Sample::rgb` holds it); ignored when video is off.
    pub fn predict_buffers(
        &self,
        past: &Trajectory,
        vm: &egonav_vm::VisualMemory,
        rgb: Option<&[f32]>,
        cycle: u64,
    ) -> Result<Vec<Trajectory>, PredictorError> {
        if past.steps() != TRAJECTORY_STEPS {
            return Err(PredictorError::InvalidInput(format!(
                "the past trajectory has {} steps, the model takes {TRAJECTORY_STEPS}",
                past.steps()
            )));
        }
        let rgb = rgb.filter(|_| self.options.video);
        let inputs = ConditionInputs { past: past.as_tensor(), vm: Some(vm.as_tensor()), rgb };
        let failed = |e: egonav_model::external::candle_core::Error| {
            PredictorError::Failed(format!("{}: sampling failed: {e}", self.name))
        };
        // What `ModelBundle::predict` does, in its two stages, timed.
        let encoding = std::time::Instant::now();
        let conditions = self.bundle.encode(&inputs, self.options.video).map_err(failed)?;
        let sampling = std::time::Instant::now();
        let values =
            self.bundle.sample(&conditions, &self.options, cycle_seed(self.seed, cycle)).map_err(failed)?;
        self.stages.add(0, sampling - encoding);
        self.stages.add(1, sampling.elapsed());
        self.futures(values)
    }

    /// The conditions of one observation with the frozen encoders applied, to sample from many
    /// times with [`Self::sample_encoded`] (the hybrid-step sweep).
    pub fn encode(
        &self,
        past: &Trajectory,
        vm: &egonav_vm::VisualMemory,
        rgb: Option<&[f32]>,
    ) -> Result<egonav_model::Conditions, PredictorError> {
        if past.steps() != TRAJECTORY_STEPS {
            return Err(PredictorError::InvalidInput(format!(
                "the past trajectory has {} steps, the model takes {TRAJECTORY_STEPS}",
                past.steps()
            )));
        }
        let rgb = rgb.filter(|_| self.options.video);
        let inputs = ConditionInputs { past: past.as_tensor(), vm: Some(vm.as_tensor()), rgb };
        self.bundle
            .encode(&inputs, self.options.video)
            .map_err(|e| PredictorError::Failed(format!("{}: encoding failed: {e}", self.name)))
    }

    /// Draws the futures of encoded conditions with the noise of cycle `cycle` and the sampler
    /// steps `hybrid` (instead of the predictor's own).
    pub fn sample_encoded(
        &self,
        conditions: &egonav_model::Conditions,
        hybrid: egonav_model::HybridConfig,
        cycle: u64,
    ) -> Result<Vec<Trajectory>, PredictorError> {
        let options = SampleOptions { hybrid, ..self.options };
        let values = self
            .bundle
            .sample(conditions, &options, cycle_seed(self.seed, cycle))
            .map_err(|e| PredictorError::Failed(format!("{}: sampling failed: {e}", self.name)))?;
        self.futures(values)
    }

    /// Sampler output → trajectories; a non-finite value is an error naming the future and step.
    fn futures(&self, values: Vec<f32>) -> Result<Vec<Trajectory>, PredictorError> {
        if let Some(i) = values.iter().position(|v| !v.is_finite()) {
            return Err(PredictorError::BadOutput(format!(
                "{}: future {} step {} is not finite ({})",
                self.name,
                i / (TRAJECTORY_STEPS * STEP_WIDTH),
                i % (TRAJECTORY_STEPS * STEP_WIDTH) / STEP_WIDTH,
                values[i]
            )));
        }
        values
            .chunks_exact(TRAJECTORY_STEPS * STEP_WIDTH)
            .map(|c| {
                Trajectory::from_tensor(c.to_vec()).map_err(|e| PredictorError::BadOutput(e.to_string()))
            })
            .collect()
    }
}

impl Predictor for LearnedPredictor {
    fn predict(&mut self, input: &PredictionInput<'_>) -> Result<Vec<Trajectory>, PredictorError> {
        let cycle = self.cycle;
        self.cycle += 1;
        self.predict_at(input, cycle)
    }

    fn name(&self) -> &str {
        &self.name
    }

    fn stage_seconds(&self) -> Vec<(&'static str, f64)> {
        let [encoders, sampler] = self.stages.seconds();
        vec![("encoders", encoders), ("sampler", sampler)]
    }
}

/// Loads the model directory `dir` and makes its predictor: the entry point for the CLI and the
/// bench.
pub fn load_predictor(
    dir: &Path,
    overrides: &PredictorOverrides,
    seed: u64,
) -> Result<LearnedPredictor, PolicyError> {
    LearnedPredictor::new(Arc::new(ModelBundle::load(dir)?), overrides, seed)
}

#[cfg(test)]
mod tests {
    use super::*;
    use egonav_core::math::{Isometry3, Translation3, UnitQuaternion};
    use egonav_core::{PinholeIntrinsics, RgbdFrame};
    use egonav_model::ModelConfig;
    use egonav_model::vae::VaeConfig;
    use egonav_model::video::{BackboneConfig, BackboneKind, ConvBackboneConfig};
    use egonav_model::vit::DinoConfig;
    use egonav_vm::VisualMemory;

    fn tiny_model_with(dir: &Path, backbone: &BackboneConfig) {
        let mut cfg = ModelConfig::bench();
        cfg.unet.down_dims = vec![8, 16];
        cfg.unet.time_dim = 8;
        if let Some(a) = cfg.video_adapter.as_mut() {
            a.in_dim = backbone.token_dim();
        }
        let vae = VaeConfig { widths: [2, 4, 4], ..VaeConfig::bench() };
        let sampler = egonav_model::SamplerDefaults { samples: 5, ..Default::default() };
        ModelBundle::random(dir, "tiny", &cfg, Some(&vae), Some(backbone), 4, sampler).unwrap();
    }

    fn tiny_model(dir: &Path) {
        tiny_model_with(dir, &BackboneConfig::Conv(ConvBackboneConfig { widths: [2, 4, 8], out_dim: 64 }));
    }

    fn walk() -> Trajectory {
        let poses: Vec<Isometry3> = (0..100)
            .map(|i| {
                Isometry3::from_parts(
                    Translation3::new(-5.0 + 0.05 * i as f32, 0.0, 0.0),
                    UnitQuaternion::identity(),
                )
            })
            .collect();
        Trajectory::from_poses(&poses)
    }

    fn frame() -> RgbdFrame {
        let k = PinholeIntrinsics::d455(64, 36);
        let n = k.pixel_count();
        let rgb = (0..n).map(|i| [(i % 251) as u8, (i % 13) as u8 * 19, 90]).collect();
        RgbdFrame::new(0.0, k, rgb, vec![2.0; n], vec![3; n]).unwrap()
    }

    #[test]
    fn futures_have_the_stack_shape_and_replay_from_the_seed() {
        let dir = tempfile::tempdir().unwrap();
        tiny_model(dir.path());
        let (past, vm, f) = (walk(), VisualMemory::new(), frame());
        let input = PredictionInput {
            observed_at: 0.0,
            world_from_ego: Isometry3::identity(),
            past: &past,
            vm: &vm,
            latest_frame: Some(&f),
        };
        let mut a = load_predictor(dir.path(), &PredictorOverrides::default(), 7).unwrap();
        let mut b = load_predictor(dir.path(), &PredictorOverrides::default(), 7).unwrap();
        let a0 = a.predict(&input).unwrap();
        assert_eq!(a0.len(), 5);
        assert!(a0.iter().all(|t| t.steps() == 100));
        let a1 = a.predict(&input).unwrap();
        assert_ne!(a0, a1, "cycles must draw fresh noise");
        assert_eq!(b.predict(&input).unwrap(), a0);
        assert_eq!(b.predict(&input).unwrap(), a1);
        assert_eq!(a.predict_at(&input, 0).unwrap(), a0);
        assert_eq!(a.name(), "learned:tiny");

        // Knobs: sample count, video off (= no frame), a step count the schedule cannot take.
        let ov = PredictorOverrides { samples: Some(2), video: Some(false), ..Default::default() };
        let c = load_predictor(dir.path(), &ov, 7).unwrap();
        let no_video = c.predict_at(&input, 0).unwrap();
        assert_eq!(no_video.len(), 2);
        assert_ne!(no_video[..], a0[..2]);
        let c2 =
            load_predictor(dir.path(), &PredictorOverrides { samples: Some(2), ..Default::default() }, 7)
                .unwrap();
        let no_frame = PredictionInput { latest_frame: None, ..input };
        assert_eq!(c2.predict_at(&no_frame, 0).unwrap(), no_video);
        let bad = PredictorOverrides { ddpm_steps: Some(100_000), ..Default::default() };
        let err = load_predictor(dir.path(), &bad, 7).unwrap_err().to_string();
        assert!(err.contains("ddpm_steps") && err.contains("at most 1000"), "{err}");
        let bad = PredictorOverrides { ddpm_steps: Some(999), ..Default::default() };
        let err = load_predictor(dir.path(), &bad, 7).unwrap_err().to_string();
        assert!(err.contains("ddim_steps + ddpm_steps"), "{err}");
    }

    #[test]
    fn bad_inputs_and_damaged_models_fail_with_errors() {
        let dir = tempfile::tempdir().unwrap();
        tiny_model(dir.path());
        let p = load_predictor(dir.path(), &PredictorOverrides::default(), 1).unwrap();
        let vm = VisualMemory::new();
        let mut nan = walk().into_tensor();
        nan[5] = f32::NAN;
        let nan = Trajectory::from_tensor(nan).unwrap();
        let input = PredictionInput {
            observed_at: 0.0,
            world_from_ego: Isometry3::identity(),
            past: &nan,
            vm: &vm,
            latest_frame: None,
        };
        let err = p.predict_at(&input, 0).unwrap_err().message().to_string();
        assert!(err.contains("not finite"), "{err}");
        let short = Trajectory::from_tensor(vec![0.0; 90]).unwrap();
        assert!(p.predict_at(&PredictionInput { past: &short, ..input }, 0).is_err());

        // One flipped byte in the VAE's weights: refused, naming the file.
        let vae_dir = dir.path().join("vae");
        let file = std::fs::read_dir(&vae_dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .find(|p| p.extension().is_some_and(|e| e == "safetensors"))
            .unwrap();
        let mut bytes = std::fs::read(&file).unwrap();
        let last = bytes.len() - 1;
        bytes[last] ^= 0x11;
        std::fs::write(&file, bytes).unwrap();
        let err = load_predictor(dir.path(), &PredictorOverrides::default(), 1).unwrap_err().to_string();
        assert!(err.contains(&file.file_name().unwrap().to_string_lossy().to_string()), "{err}");
    }

    #[test]
    fn seeds_are_stable_and_distinct() {
        assert_ne!(episode_seed("a", 0, 0), episode_seed("a", 1, 0));
        assert_ne!(episode_seed("a", 0, 0), episode_seed("b", 0, 0));
        assert_eq!(episode_seed("office", 2, 9), episode_seed("office", 2, 9));
        assert_ne!(cycle_seed(1, 0), cycle_seed(1, 1));
        assert_ne!(cycle_seed(1, 0), cycle_seed(2, 0));
    }

    #[test]
    fn a_dinov3_model_predicts_and_its_video_switch_matters() {
        let dir = tempfile::tempdir().unwrap();
        let dino = DinoConfig {
            hidden_size: 16,
            num_layers: 1,
            num_heads: 2,
            intermediate_size: 32,
            num_register_tokens: 1,
            ..DinoConfig::vit_small_patch16()
        };
        tiny_model_with(dir.path(), &BackboneConfig::DinoV3(dino));
        let (past, vm, f) = (walk(), VisualMemory::new(), frame());
        let input = PredictionInput {
            observed_at: 0.0,
            world_from_ego: Isometry3::identity(),
            past: &past,
            vm: &vm,
            latest_frame: Some(&f),
        };
        let mut p = load_predictor(dir.path(), &PredictorOverrides::default(), 3).unwrap();
        assert!(p.bundle().has_video());
        assert_eq!(p.bundle().video_backbone(), Some(BackboneKind::DinoV3));
        let a = p.predict(&input).unwrap();
        assert_eq!(a.len(), 5);
        assert_eq!(p.predict_at(&input, 0).unwrap(), a);
        // Video off (the null embedding) equals no frame, and differs from the DINOv3 tokens.
        let off = PredictorOverrides { video: Some(false), ..Default::default() };
        let no_video = load_predictor(dir.path(), &off, 3).unwrap().predict_at(&input, 0).unwrap();
        assert_ne!(no_video, a);
        let no_frame = PredictionInput { latest_frame: None, ..input };
        assert_eq!(p.predict_at(&no_frame, 0).unwrap(), no_video);
    }
}
