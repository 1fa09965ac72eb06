//! Learning works: on the T-junction toy (left / right chosen by a condition in the VM-latent
//! slot) the trained model's samples cover both modes, follow the condition and beat the
//! constant-velocity baseline on minADE-20.
//!
//! The default run is short (a tiny model, 450 steps, ≈1 min in the dev profile): the loss falls,
//! samples follow the condition, minADE-20 beats constant velocity. `EGONAV_SLOW_TESTS=1` trains
//! 2000 steps (≈5 min in release) and checks both modes are covered where both branches are
//! open, in proportions within 0.15 of the data's 70/30, one-sided branches ≥ 85% one way, and
//! minADE-20 below 0.3 × the constant-velocity baseline.

#![allow(clippy::unwrap_used, reason = "test code")]

use egonav_model::external::candle_core::Device;
use egonav_model::model::ModelConfig;
use egonav_model::toy::{self, Junction};
use egonav_model::train::{DiffusionTrainer, TrainConfig};

fn toy_model_config() -> ModelConfig {
    let mut cfg = ModelConfig::bench();
    cfg.name = "toy".into();
    cfg.unet.down_dims = vec![16, 32];
    cfg.unet.time_dim = 16;
    cfg.unet.cond_dim = 32;
    cfg.condition.past_hidden = 64;
    cfg.condition.past_dim = 32;
    cfg.condition.out_dim = 32;
    cfg.vm_adapter = Some(egonav_model::adapter::AdapterConfig::vm_latent(16));
    cfg.video_adapter = None;
    cfg
}

#[test]
fn toy_tjunction_two_modes_are_learned() {
    let slow = std::env::var_os("EGONAV_SLOW_TESTS").is_some();
    let dev = Device::Cpu;
    let p_left_both = 0.7;
    let cases = toy::tjunction_cases(600, p_left_both, 1);
    let cache = toy::cache_of(&cases, &dev).unwrap();
    let train = TrainConfig {
        steps: if slow { 2000 } else { 450 },
        batch_size: 64,
        lr: 2e-3,
        warmup_steps: 20,
        weight_decay: 0.0,
        ema_decay: 0.99,
        seed: 3,
        checkpoint_every: 0,
    };
    let mut trainer = DiffusionTrainer::new(&toy_model_config(), &train).unwrap();
    let start = std::time::Instant::now();
    let mut losses = Vec::new();
    for _ in 0..train.steps {
        losses.push(trainer.step(&cache).unwrap().loss);
    }
    let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len() as f32;
    let (first, last) = (mean(&losses[..20]), mean(&losses[losses.len() - 20..]));
    eprintln!(
        "trained {} steps in {:.1}s, loss {first:.3} -> {last:.3}",
        train.steps,
        start.elapsed().as_secs_f64()
    );
    assert!(last < first * 0.6, "loss did not fall: {first} -> {last}");

    let model = trainer.inference_model().unwrap();
    let test_cases = toy::tjunction_cases(12, p_left_both, 99);
    let report = toy::evaluate(&model, &test_cases, if slow { 100 } else { 40 }, Some(1.0), 0).unwrap();
    eprintln!("{report:?}");
    let (bl, br) = report.shares(Junction::Both);
    let (ll, lr) = report.shares(Junction::LeftOnly);
    let (rl, rr) = report.shares(Junction::RightOnly);
    if slow {
        assert!(bl > 0.1 && br > 0.1, "both open: one mode missing ({bl} left, {br} right)");
        assert!(ll > 0.85 && lr < 0.1, "left-only: {ll} left, {lr} right");
        assert!(rr > 0.85 && rl < 0.1, "right-only: {rl} left, {rr} right");
        assert!((bl - p_left_both).abs() < 0.15, "both open: {bl} left, expected {p_left_both}");
        assert!(
            report.min_ade_20 < 0.3 * report.cv_ade,
            "minADE-20 {} vs CV {}",
            report.min_ade_20,
            report.cv_ade
        );
    } else {
        // 450 steps already follow the condition (an untrained model turns either way ≈ half
        // of the time) and beat constant velocity; coverage of both modes needs the long run.
        assert!(ll > 0.7 && rr > 0.7, "condition not followed: left-only {ll}/{lr}, right-only {rl}/{rr}");
        assert!(
            report.min_ade_20 < 0.9 * report.cv_ade,
            "minADE-20 {} vs CV {}",
            report.min_ade_20,
            report.cv_ade
        );
    }
}
