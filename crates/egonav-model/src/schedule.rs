//! Noise schedule and the DDPM / DDIM update rules (Ho et al. 2020; Song et al. 2021).
//!
//! Time steps are indexed `0 ..= T−1` (`t = 0` is the least noisy); `ᾱ_{−1} = 1` stands for clean
//! data. All coefficients are computed in `f64`.

use serde::{Deserialize, Serialize};

/// A linear β schedule, the one the paper requires (skip-step DDIM assumes it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScheduleConfig {
    /// Number of training time steps T (1000: "5 + 5 steps is 100× fewer than DDPM").
    pub train_steps: usize,
    /// β at t = 0.
    pub beta_start: f64,
    /// β at t = T − 1.
    pub beta_end: f64,
}

impl Default for ScheduleConfig {
    fn default() -> Self {
        Self { train_steps: 1000, beta_start: 1e-4, beta_end: 0.02 }
    }
}

/// Precomputed schedule coefficients.
#[derive(Debug, Clone)]
pub struct Schedule {
    betas: Vec<f64>,
    alpha_bars: Vec<f64>,
}

/// Coefficients of one update `x_s = a·x_t + b·x̂_0 + σ·z`, where
/// `x̂_0 = (x_t − sqrt(1 − ᾱ_t)·ε̂) / sqrt(ᾱ_t)` (optionally clipped by the sampler).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepCoefficients {
    /// Weight of the current sample.
    pub a: f64,
    /// Weight of the predicted clean sample.
    pub b: f64,
    /// Standard deviation of the fresh noise.
    pub sigma: f64,
    /// ᾱ_t of the step's start, to turn ε̂ into x̂_0.
    pub alpha_bar: f64,
}

impl StepCoefficients {
    /// The update written on (x_t, ε̂) instead: `(weight of x_t, weight of ε̂)` (no clipping).
    pub fn on_noise(&self) -> (f64, f64) {
        let s = self.alpha_bar.sqrt();
        (self.a + self.b / s, -self.b * (1.0 - self.alpha_bar).sqrt() / s)
    }
}

impl Schedule {
    /// The linear schedule of `cfg`.
    pub fn new(cfg: &ScheduleConfig) -> Self {
        let n = cfg.train_steps.max(1);
        let betas: Vec<f64> = (0..n)
            .map(|i| {
                let f = if n == 1 { 0.0 } else { i as f64 / (n - 1) as f64 };
                cfg.beta_start + f * (cfg.beta_end - cfg.beta_start)
            })
            .collect();
        let mut alpha_bars = Vec::with_capacity(n);
        let mut acc = 1.0;
        for b in &betas {
            acc *= 1.0 - b;
            alpha_bars.push(acc);
        }
        Self { betas, alpha_bars }
    }

    /// T.
    pub fn train_steps(&self) -> usize {
        self.betas.len()
    }

    /// β_t.
    pub fn beta(&self, t: usize) -> f64 {
        self.betas.get(t).copied().unwrap_or(0.0)
    }

    /// ᾱ_t, with ᾱ_{−1} = 1.
    pub fn alpha_bar(&self, t: isize) -> f64 {
        if t < 0 { 1.0 } else { self.alpha_bars.get(t as usize).copied().unwrap_or(0.0) }
    }

    /// Forward process: `x_t = sqrt(ᾱ_t)·x_0 + sqrt(1 − ᾱ_t)·ε` → (signal, noise) weights.
    pub fn q_sample_coefficients(&self, t: usize) -> (f64, f64) {
        let ab = self.alpha_bar(t as isize);
        (ab.sqrt(), (1.0 - ab).sqrt())
    }

    /// Posterior q(x_{t−1} | x_t, x_0): mean = `c0·x_0 + ct·x_t`, variance → `(c0, ct, var)`.
    pub fn posterior(&self, t: usize) -> (f64, f64, f64) {
        let ab = self.alpha_bar(t as isize);
        let ab_prev = self.alpha_bar(t as isize - 1);
        let beta = self.beta(t);
        let c0 = ab_prev.sqrt() * beta / (1.0 - ab);
        let ct = (1.0 - beta).sqrt() * (1.0 - ab_prev) / (1.0 - ab);
        let var = beta * (1.0 - ab_prev) / (1.0 - ab);
        (c0, ct, var)
    }

    /// One ancestral DDPM step t → t−1: the posterior mean `c_t·x_t + c_0·x̂_0` plus its noise
    /// (none at t = 0).
    pub fn ddpm_step(&self, t: usize) -> StepCoefficients {
        let (c0, ct, var) = self.posterior(t);
        let sigma = if t == 0 { 0.0 } else { var.sqrt() };
        StepCoefficients { a: ct, b: c0, sigma, alpha_bar: self.alpha_bar(t as isize) }
    }

    /// One DDIM step t → s (s < t, s = −1 for clean data) with stochasticity η:
    /// `x_s = sqrt(ᾱ_s)·x̂_0 + sqrt(1 − ᾱ_s − σ²)·ε' + σ·z` with `ε'` the noise implied by x̂_0.
    pub fn ddim_step(&self, t: usize, s: isize, eta: f64) -> StepCoefficients {
        let ab = self.alpha_bar(t as isize);
        let ab_s = self.alpha_bar(s);
        let sigma = eta * ((1.0 - ab_s) / (1.0 - ab)).sqrt() * (1.0 - ab / ab_s).max(0.0).sqrt();
        let dir = (1.0 - ab_s - sigma * sigma).max(0.0).sqrt();
        // ε' = (x_t − sqrt(ᾱ_t)·x̂_0) / sqrt(1 − ᾱ_t)
        let a = dir / (1.0 - ab).sqrt();
        let b = ab_s.sqrt() - dir * ab.sqrt() / (1.0 - ab).sqrt();
        StepCoefficients { a, b, sigma, alpha_bar: ab }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn linear_betas_and_alpha_bar() {
        let s = Schedule::new(&ScheduleConfig::default());
        assert_eq!(s.train_steps(), 1000);
        assert!((s.beta(0) - 1e-4).abs() < 1e-15);
        assert!((s.beta(999) - 0.02).abs() < 1e-15);
        assert!((s.beta(500) - (1e-4 + 500.0 / 999.0 * (0.02 - 1e-4))).abs() < 1e-15);
        assert!((s.alpha_bar(1) - (1.0 - 1e-4) * (1.0 - s.beta(1))).abs() < 1e-15);
        assert!((s.alpha_bar(-1) - 1.0).abs() < 1e-15);
        // ᾱ_T of the standard linear schedule is ≈ 4e-5.
        assert!(s.alpha_bar(999) < 1e-4 && s.alpha_bar(999) > 1e-5);
    }

    #[test]
    fn posterior_matches_hand_computed_values() {
        // T = 3, β = 0.1, 0.2, 0.3: ᾱ = 0.9, 0.72, 0.504.
        let s = Schedule::new(&ScheduleConfig { train_steps: 3, beta_start: 0.1, beta_end: 0.3 });
        assert!((s.alpha_bar(2) - 0.504).abs() < 1e-12);
        // t = 2: c0 = sqrt(0.72)·0.3/0.496, ct = sqrt(0.7)·0.28/0.496, var = 0.3·0.28/0.496.
        let (c0, ct, var) = s.posterior(2);
        assert!((c0 - 0.848_528_137_423_857 * 0.3 / 0.496).abs() < 1e-12);
        assert!((ct - 0.836_660_026_534_075_6 * 0.28 / 0.496).abs() < 1e-12);
        assert!((var - 0.169_354_838_709_677_4).abs() < 1e-12);
        // t = 0: the posterior is x_0 itself, zero variance.
        let (c0, ct, var) = s.posterior(0);
        assert!((c0 - 1.0).abs() < 1e-12 && ct.abs() < 1e-12 && var.abs() < 1e-12);
        // DDPM step with x_t = 1, ε̂ = 0.5 at t = 1 (ᾱ = 0.72, ᾱ_prev = 0.9, β = 0.2):
        // x̂0 = (1 − sqrt(0.28)·0.5)/sqrt(0.72); mean = c0·x̂0 + ct·1.
        let st = s.ddpm_step(1);
        let x0 = (1.0 - 0.28f64.sqrt() * 0.5) / 0.72f64.sqrt();
        let mean = 0.9f64.sqrt() * 0.2 / 0.28 * x0 + 0.8f64.sqrt() * 0.1 / 0.28;
        assert!((st.a + st.b * x0 - mean).abs() < 1e-12);
        let (wx, we) = st.on_noise();
        assert!((wx + we * 0.5 - mean).abs() < 1e-12);
        assert!((st.sigma - (0.2f64 * 0.1 / 0.28).sqrt()).abs() < 1e-12);
    }

    #[test]
    fn ddim_eta_one_on_consecutive_steps_is_ddpm() {
        let s = Schedule::new(&ScheduleConfig::default());
        for t in [1usize, 10, 500, 999] {
            let p = s.ddpm_step(t);
            let d = s.ddim_step(t, t as isize - 1, 1.0);
            assert!((p.a - d.a).abs() < 1e-9, "a at {t}: {} vs {}", p.a, d.a);
            assert!((p.b - d.b).abs() < 1e-9, "b at {t}: {} vs {}", p.b, d.b);
            assert!((p.sigma - d.sigma).abs() < 1e-9, "sigma at {t}");
        }
        // η = 0 is deterministic; a jump to clean data returns x̂_0.
        let d = s.ddim_step(400, -1, 0.0);
        assert!(d.sigma.abs() < 1e-15);
        assert!(d.a.abs() < 1e-12 && (d.b - 1.0).abs() < 1e-12);
    }
}
