//! Samplers: DDPM, skip-step DDIM and the paper's hybrid (k DDIM skip steps down to a low-noise
//! point, then m consecutive DDPM steps; 5 + 5 by default).
//!
//! The sampler holds no weights and no RNG: the denoiser comes in as a [`NoisePredictor`] and all
//! noise is drawn from a [`SamplerState`] seeded by the caller, so a seed fixes the samples.

use candle_core::{Device, Result, Tensor};
use rand::SeedableRng as _;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::init::rand_distr_free::normal;
use crate::schedule::{Schedule, StepCoefficients};

/// What a denoiser's output is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Prediction {
    /// The noise ε (Ho et al.).
    Epsilon,
    /// The clean sample x_0.
    Sample,
    /// v = sqrt(ᾱ)·ε − sqrt(1−ᾱ)·x_0 (Salimans & Ho 2022): bounded x̂_0 at high noise, precise
    /// at low noise, which few-step DDIM from t = T−1 needs. The default of configurations that
    /// do not name one (the presets use [`Self::Sample`]).
    #[default]
    V,
}

impl Prediction {
    /// x̂_0 from the model output at a step with ᾱ = `alpha_bar`.
    pub fn clean_estimate(self, x: &Tensor, out: &Tensor, alpha_bar: f64) -> Result<Tensor> {
        match self {
            Self::Epsilon => (x - (out * (1.0 - alpha_bar).sqrt())?)? / alpha_bar.sqrt(),
            Self::Sample => Ok(out.clone()),
            Self::V => (x * alpha_bar.sqrt())? - (out * (1.0 - alpha_bar).sqrt())?,
        }
    }

    /// The training target for (x_0, ε) at ᾱ — as per-row weights `(w_x0, w_eps)` of
    /// `w_x0·x_0 + w_eps·ε`.
    pub fn target_weights(self, alpha_bar: f64) -> (f64, f64) {
        match self {
            Self::Epsilon => (0.0, 1.0),
            Self::Sample => (1.0, 0.0),
            Self::V => (-(1.0 - alpha_bar).sqrt(), alpha_bar.sqrt()),
        }
    }
}

/// Something that denoises `x` `[n, steps, channels]` at time step `t`.
pub trait NoisePredictor {
    /// The model output (see [`Self::prediction`]), same shape as `x`.
    fn predict_noise(&self, x: &Tensor, t: usize) -> Result<Tensor>;

    /// What the output is (ε unless said otherwise).
    fn prediction(&self) -> Prediction {
        Prediction::Epsilon
    }
}

impl<F: Fn(&Tensor, usize) -> Result<Tensor>> NoisePredictor for F {
    fn predict_noise(&self, x: &Tensor, t: usize) -> Result<Tensor> {
        self(x, t)
    }
}

/// The noise source of a sampler run (kept apart from the weights and the sampler settings).
#[derive(Debug, Clone)]
pub struct SamplerState {
    rng: ChaCha8Rng,
}

impl SamplerState {
    /// A state seeded by `seed`.
    pub fn new(seed: u64) -> Self {
        Self { rng: ChaCha8Rng::seed_from_u64(seed) }
    }

    /// Standard normal noise of `shape`.
    pub fn normal(&mut self, shape: &[usize], device: &Device) -> Result<Tensor> {
        let n: usize = shape.iter().product();
        let v: Vec<f32> = (0..n).map(|_| normal(&mut self.rng) as f32).collect();
        Tensor::from_vec(v, shape, device)
    }
}

/// Settings of the hybrid sampler. `ddim_steps = 0, ddpm_steps = T` is full DDPM;
/// `ddpm_steps = 0` is pure DDIM.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HybridConfig {
    /// k: DDIM skip steps from T−1 down to the start of the DDPM tail.
    pub ddim_steps: usize,
    /// m: consecutive DDPM steps at t = m−1 … 0.
    pub ddpm_steps: usize,
    /// DDIM stochasticity η (0 = deterministic DDIM).
    pub eta: f64,
    /// Clip x̂_0 to `[−c, c]` (normalised units) before each update, as Diffusion Policy's
    /// `clip_sample`; `None` = no clipping.
    #[serde(default)]
    pub clip_sample: Option<f64>,
}

impl Default for HybridConfig {
    fn default() -> Self {
        Self { ddim_steps: 5, ddpm_steps: 5, eta: 0.0, clip_sample: Some(4.0) }
    }
}

impl HybridConfig {
    /// k DDIM + m DDPM steps, η = 0, default clipping.
    pub fn steps(ddim_steps: usize, ddpm_steps: usize) -> Self {
        Self { ddim_steps, ddpm_steps, ..Self::default() }
    }
}

/// One planned update.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlannedStep {
    /// Time step the model is evaluated at.
    pub t: usize,
    /// Time step reached (−1 = clean data).
    pub to: isize,
    /// Update coefficients.
    pub coefficients: StepCoefficients,
}

/// The hybrid DDIM → DDPM sampler.
#[derive(Debug, Clone)]
pub struct HybridSampler {
    schedule: Schedule,
    cfg: HybridConfig,
}

impl HybridSampler {
    /// A sampler over `schedule`.
    pub fn new(schedule: Schedule, cfg: HybridConfig) -> Result<Self> {
        let t = schedule.train_steps();
        if cfg.ddpm_steps > t || cfg.ddim_steps + cfg.ddpm_steps == 0 {
            candle_core::bail!(
                "sampler: {} DDIM + {} DDPM steps do not fit T = {t}",
                cfg.ddim_steps,
                cfg.ddpm_steps
            );
        }
        if cfg.ddim_steps > 0 && t - cfg.ddpm_steps < cfg.ddim_steps {
            candle_core::bail!("sampler: {} DDIM steps do not fit above the DDPM tail", cfg.ddim_steps);
        }
        Ok(Self { schedule, cfg })
    }

    /// The settings.
    pub fn config(&self) -> HybridConfig {
        self.cfg
    }

    /// The time step the run starts from: T−1 with DDIM steps, else the top of the DDPM tail.
    pub fn start_step(&self) -> usize {
        if self.cfg.ddim_steps > 0 { self.schedule.train_steps() - 1 } else { self.cfg.ddpm_steps - 1 }
    }

    /// The updates of one run, in order: DDIM on evenly spaced time steps from T−1 down to
    /// `m − 1` (−1 when m = 0), then DDPM at `m − 1, …, 0`.
    pub fn plan(&self) -> Vec<PlannedStep> {
        let k = self.cfg.ddim_steps;
        let m = self.cfg.ddpm_steps;
        let top = self.schedule.train_steps() as f64 - 1.0;
        let bottom = m as f64 - 1.0;
        let mut steps = Vec::with_capacity(k + m);
        for i in 0..k {
            let t = (top - (top - bottom) * i as f64 / k as f64).round() as isize;
            let to = (top - (top - bottom) * (i + 1) as f64 / k as f64).round() as isize;
            let t = t.max(0) as usize;
            steps.push(PlannedStep { t, to, coefficients: self.schedule.ddim_step(t, to, self.cfg.eta) });
        }
        for t in (0..m).rev() {
            steps.push(PlannedStep { t, to: t as isize - 1, coefficients: self.schedule.ddpm_step(t) });
        }
        steps
    }

    /// Draws `n` samples of `[steps, channels]`: initial noise from `state`, then [`Self::plan`].
    pub fn sample(
        &self,
        model: &(dyn NoisePredictor + Sync),
        n: usize,
        steps: usize,
        channels: usize,
        device: &Device,
        state: &mut SamplerState,
    ) -> Result<Tensor> {
        let shape = [n, steps, channels];
        let x = state.normal(&shape, device)?;
        self.run(model, x, state)
    }

    /// Runs the plan from a given start sample `x` (at [`Self::start_step`]).
    ///
    /// The noise of every step is drawn first, in the order a single pass over the batch draws
    /// it; then the batch is split into one part of whole samples per thread of rayon's pool, and
    /// each part is denoised through the whole plan on its own thread. A sample's arithmetic is
    /// its own in every layer, so the split changes no bit (tested), and the pool's threads meet
    /// once per run instead of at every parallel layer of every step.
    pub fn run(
        &self,
        model: &(dyn NoisePredictor + Sync),
        x: Tensor,
        state: &mut SamplerState,
    ) -> Result<Tensor> {
        let plan = self.plan();
        let noise = plan
            .iter()
            .map(|step| {
                (step.coefficients.sigma > 0.0).then(|| state.normal(x.dims(), x.device())).transpose()
            })
            .collect::<Result<Vec<_>>>()?;
        let n = x.dim(0)?;
        let parts = rayon::current_num_threads().min(n);
        if parts <= 1 {
            return self.run_part(model, x, &plan, &noise);
        }
        let bounds: Vec<(usize, usize)> = (0..parts).map(|p| (p * n / parts, (p + 1) * n / parts)).collect();
        let outs = bounds
            .par_iter()
            .map(|&(a, b)| {
                let part = |t: &Tensor| t.narrow(0, a, b - a);
                let noise =
                    noise.iter().map(|z| z.as_ref().map(part).transpose()).collect::<Result<Vec<_>>>()?;
                self.run_part(model, part(&x)?, &plan, &noise)
            })
            .collect::<Result<Vec<_>>>()?;
        Tensor::cat(&outs, 0)
    }

    /// The plan over one part of the batch, with its noise (`noise[i]` for `plan[i]`).
    fn run_part(
        &self,
        model: &(dyn NoisePredictor + Sync),
        mut x: Tensor,
        plan: &[PlannedStep],
        noise: &[Option<Tensor>],
    ) -> Result<Tensor> {
        for (step, z) in plan.iter().zip(noise) {
            let out = model.predict_noise(&x, step.t)?;
            let x0 = model.prediction().clean_estimate(&x, &out, step.coefficients.alpha_bar)?;
            x = update(&x, &x0, step.coefficients, self.cfg.clip_sample, z.as_ref())?;
        }
        Ok(x)
    }
}

/// `a·x + b·x̂_0 + σ·z` with `x̂_0` from ε̂ (clipped to ±`clip`), z drawn from `state` only
/// when σ > 0.
pub fn apply_step(
    x: &Tensor,
    eps: &Tensor,
    c: StepCoefficients,
    clip: Option<f64>,
    state: &mut SamplerState,
) -> Result<Tensor> {
    let x0 = Prediction::Epsilon.clean_estimate(x, eps, c.alpha_bar)?;
    apply_update(x, &x0, c, clip, state)
}

/// `a·x + b·x̂_0 + σ·z` (x̂_0 clipped to ±`clip`), z drawn from `state` only when σ > 0.
pub fn apply_update(
    x: &Tensor,
    x0: &Tensor,
    c: StepCoefficients,
    clip: Option<f64>,
    state: &mut SamplerState,
) -> Result<Tensor> {
    let z = if c.sigma > 0.0 { Some(state.normal(x.dims(), x.device())?) } else { None };
    update(x, x0, c, clip, z.as_ref())
}

/// `a·x + b·x̂_0 + σ·z` (x̂_0 clipped to ±`clip`) with the step's noise `z` (used when σ > 0).
fn update(
    x: &Tensor,
    x0: &Tensor,
    c: StepCoefficients,
    clip: Option<f64>,
    z: Option<&Tensor>,
) -> Result<Tensor> {
    let mut x0 = x0.clone();
    if let Some(limit) = clip {
        x0 = x0.clamp(-limit, limit)?;
    }
    let mut out = ((x * c.a)? + (x0 * c.b)?)?;
    if c.sigma > 0.0
        && let Some(z) = z
    {
        out = (out + (z * c.sigma)?)?;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::schedule::ScheduleConfig;
    use crate::testing::MaxAbs as _;

    /// A deterministic, non-trivial stand-in denoiser.
    fn toy_model(x: &Tensor, t: usize) -> Result<Tensor> {
        (x.tanh()? * (0.3 + t as f64 / 2000.0))? + 0.01
    }

    #[test]
    fn plan_of_default_hybrid() {
        let s =
            HybridSampler::new(Schedule::new(&ScheduleConfig::default()), HybridConfig::default()).unwrap();
        let plan = s.plan();
        let ts: Vec<usize> = plan.iter().map(|p| p.t).collect();
        assert_eq!(ts, vec![999, 800, 601, 402, 203, 4, 3, 2, 1, 0]);
        assert_eq!(plan[4].to, 4);
        assert_eq!(plan[9].to, -1);
        assert!(plan[9].coefficients.sigma.abs() < 1e-15);
    }

    #[test]
    fn hybrid_with_zero_ddim_steps_is_the_ddpm_tail() {
        let schedule = Schedule::new(&ScheduleConfig::default());
        let hybrid = HybridSampler::new(
            schedule.clone(),
            HybridConfig { ddim_steps: 0, ddpm_steps: 7, eta: 0.0, clip_sample: None },
        )
        .unwrap();
        assert_eq!(hybrid.start_step(), 6);
        let dev = Device::Cpu;
        let mut st = SamplerState::new(5);
        let a = hybrid.sample(&toy_model, 3, 10, 9, &dev, &mut st).unwrap();
        // The DDPM tail by hand: same noise stream, posterior steps t = 6 … 0.
        let mut st = SamplerState::new(5);
        let mut x = st.normal(&[3, 10, 9], &dev).unwrap();
        for t in (0..7).rev() {
            let eps = toy_model(&x, t).unwrap();
            let (c0, ct, var) = schedule.posterior(t);
            let ab = schedule.alpha_bar(t as isize);
            let x0 = ((&x - (&eps * (1.0 - ab).sqrt()).unwrap()).unwrap() / ab.sqrt()).unwrap();
            let mut next = ((x0 * c0).unwrap() + (&x * ct).unwrap()).unwrap();
            if t > 0 {
                next = (next + (st.normal(&[3, 10, 9], &dev).unwrap() * var.sqrt()).unwrap()).unwrap();
            }
            x = next;
        }
        let diff: f32 = (a - x).unwrap().max_abs();
        assert!(diff < 1e-5, "{diff}");
    }

    #[test]
    fn ddim_eta_one_consecutive_run_equals_ddpm_run() {
        let schedule = Schedule::new(&ScheduleConfig { train_steps: 12, ..Default::default() });
        let ddpm = HybridSampler::new(
            schedule.clone(),
            HybridConfig { ddim_steps: 0, ddpm_steps: 12, eta: 0.0, clip_sample: None },
        )
        .unwrap();
        let ddim = HybridSampler::new(
            schedule,
            HybridConfig { ddim_steps: 12, ddpm_steps: 0, eta: 1.0, clip_sample: None },
        )
        .unwrap();
        let dev = Device::Cpu;
        let a = ddpm.sample(&toy_model, 2, 10, 9, &dev, &mut SamplerState::new(9)).unwrap();
        let b = ddim.sample(&toy_model, 2, 10, 9, &dev, &mut SamplerState::new(9)).unwrap();
        let diff: f32 = (a - b).unwrap().max_abs();
        assert!(diff < 1e-4, "{diff}");
    }

    #[test]
    fn exact_denoisers_recover_a_point_mass_for_every_prediction_type() {
        let schedule = Schedule::new(&ScheduleConfig::default());
        let dev = Device::Cpu;
        let target = Tensor::full(0.7f32, (1, 10, 9), &dev).unwrap();
        struct Oracle {
            s: Schedule,
            x0: Tensor,
            p: Prediction,
        }
        impl NoisePredictor for Oracle {
            fn predict_noise(&self, x: &Tensor, t: usize) -> Result<Tensor> {
                let ab = self.s.alpha_bar(t as isize);
                let x0 = self.x0.broadcast_as(x.dims())?;
                let eps = ((x - (&x0 * ab.sqrt())?)? / (1.0 - ab).sqrt())?;
                let (wx, we) = self.p.target_weights(ab);
                (x0 * wx)? + (eps * we)?
            }
            fn prediction(&self) -> Prediction {
                self.p
            }
        }
        for p in [Prediction::Epsilon, Prediction::Sample, Prediction::V] {
            for cfg in [HybridConfig::steps(5, 5), HybridConfig::steps(3, 0), HybridConfig::steps(0, 30)] {
                let oracle = Oracle { s: schedule.clone(), x0: target.clone(), p };
                let s = HybridSampler::new(schedule.clone(), cfg).unwrap();
                let out = s.sample(&oracle, 4, 10, 9, &dev, &mut SamplerState::new(1)).unwrap();
                let err: f32 = (out - 0.7).unwrap().max_abs();
                // A point mass is recovered exactly by DDIM; the DDPM tail from t = 29 adds no
                // error either because the posterior collapses onto x_0.
                assert!(err < 2e-3, "{p:?} {cfg:?}: {err}");
            }
        }
    }

    #[test]
    fn clipping_bounds_the_clean_estimate() {
        // A denoiser that claims huge noise drives x̂_0 far out; with clipping one DDIM jump to
        // clean data lands inside ±clip.
        let schedule = Schedule::new(&ScheduleConfig::default());
        let s = HybridSampler::new(
            schedule,
            HybridConfig { clip_sample: Some(1.5), ..HybridConfig::steps(1, 0) },
        )
        .unwrap();
        let wild = |x: &Tensor, _t: usize| -> Result<Tensor> { x * -50.0 };
        let out = s.sample(&wild, 3, 10, 9, &Device::Cpu, &mut SamplerState::new(4)).unwrap();
        let m: f32 = out.abs().unwrap().flatten_all().unwrap().max(0).unwrap().to_scalar().unwrap();
        assert!(m <= 1.5 + 1e-5, "{m}");
    }

    #[test]
    fn same_seed_same_samples_other_seed_other_samples() {
        let s =
            HybridSampler::new(Schedule::new(&ScheduleConfig::default()), HybridConfig::default()).unwrap();
        let dev = Device::Cpu;
        let a = s.sample(&toy_model, 4, 10, 9, &dev, &mut SamplerState::new(1)).unwrap();
        let b = s.sample(&toy_model, 4, 10, 9, &dev, &mut SamplerState::new(1)).unwrap();
        let c = s.sample(&toy_model, 4, 10, 9, &dev, &mut SamplerState::new(2)).unwrap();
        let va: Vec<f32> = a.flatten_all().unwrap().to_vec1().unwrap();
        assert_eq!(va, b.flatten_all().unwrap().to_vec1::<f32>().unwrap());
        assert_ne!(va, c.flatten_all().unwrap().to_vec1::<f32>().unwrap());
    }

    #[test]
    fn rejects_impossible_plans() {
        let schedule = Schedule::new(&ScheduleConfig { train_steps: 10, ..Default::default() });
        assert!(HybridSampler::new(schedule.clone(), HybridConfig::steps(0, 0)).is_err());
        assert!(HybridSampler::new(schedule.clone(), HybridConfig::steps(0, 11)).is_err());
        assert!(HybridSampler::new(schedule, HybridConfig::steps(8, 5)).is_err());
    }
}
