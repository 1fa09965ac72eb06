//! Unitree's policy in Rust against the TorchScript module itself: the reference rollout of
//! `../shared/assets/unitree_g1_locomotion/` (400 consecutive calls in MuJoCo, the observation fed
//! to `motion.pt` and what it answered). Skipped where `../shared` is absent.

#![allow(clippy::unwrap_used, reason = "test helpers may panic")]

use std::path::PathBuf;
use std::sync::Arc;

use egonav_core::VelocityCommand;
use egonav_g1_locomotion::{
    BaseState, DEFAULT_ANGLES, JOINTS, JointState, OBSERVATION_DIM, POLICY_DT, PolicyWeights, WalkingPolicy,
    observation,
};
use safetensors::SafeTensors;

fn shared_file(name: &str) -> Option<PathBuf> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/assets/unitree_g1_locomotion")
        .join(name);
    if p.exists() {
        Some(p)
    } else {
        eprintln!("SKIPPED: Unitree's locomotion files are not at {} (../shared/assets absent)", p.display());
        None
    }
}

/// The rollout's tensors, flat: observations, actions, and the LSTM state after each call.
struct Rollout {
    obs: Vec<f32>,
    actions: Vec<f32>,
    hidden: Vec<f32>,
    cell: Vec<f32>,
}

fn rollout() -> Option<Rollout> {
    let path = shared_file("motion_reference_rollout.safetensors")?;
    let bytes = std::fs::read(&path).unwrap();
    let file = SafeTensors::deserialize(&bytes).unwrap();
    let tensor = |name: &str, width: usize| -> Vec<f32> {
        let view = file.tensor(name).unwrap();
        assert_eq!(view.shape(), [400, width], "{name}");
        view.data().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect()
    };
    Some(Rollout {
        obs: tensor("obs", OBSERVATION_DIM),
        actions: tensor("action", JOINTS),
        hidden: tensor("hidden_after", 64),
        cell: tensor("cell_after", 64),
    })
}

/// The rollout's command schedule (SOURCE.md): (0.5, 0, 0) for 0–2 s, (0, 0, 0.6) 2–4 s,
/// (0.8, 0, −0.5) 4–6 s, (0, 0, 0) 6–8 s.
fn command_at(t: f64) -> VelocityCommand {
    match t {
        t if t < 2.0 => VelocityCommand::new(0.5, 0.0, 0.0),
        t if t < 4.0 => VelocityCommand::new(0.0, 0.0, 0.6),
        t if t < 6.0 => VelocityCommand::new(0.8, 0.0, -0.5),
        _ => VelocityCommand::STOP,
    }
}

#[test]
fn the_rust_policy_reproduces_the_torchscript_rollout() {
    let Some(Rollout { obs, actions, hidden, cell }) = rollout() else { return };
    let calls = obs.len() / OBSERVATION_DIM;

    // The weights that ship in the repository, not the ones beside the rollout: this is the check
    // that they are Unitree's.
    let mut policy = WalkingPolicy::new(Arc::new(PolicyWeights::shipped().unwrap()));
    let (mut worst_action, mut worst_state) = (0.0f32, 0.0f32);
    for k in 0..calls {
        let o: [f32; OBSERVATION_DIM] =
            obs[k * OBSERVATION_DIM..(k + 1) * OBSERVATION_DIM].try_into().unwrap();
        let action = policy.act(&o);
        for j in 0..JOINTS {
            worst_action = worst_action.max((action[j] - actions[k * JOINTS + j]).abs());
        }
        for j in 0..64 {
            worst_state = worst_state.max((policy.state().hidden[j] - hidden[k * 64 + j]).abs());
            worst_state = worst_state.max((policy.state().cell[j] - cell[k * 64 + j]).abs());
        }
    }
    eprintln!(
        "400 calls: largest action difference {worst_action:.2e}, largest LSTM state difference {worst_state:.2e}"
    );
    assert!(worst_action <= 1e-5, "action differs by {worst_action}");
    assert!(worst_state <= 1e-5, "LSTM state differs by {worst_state}");
}

/// The observation builder against the observations Unitree's deploy loop made: the command, the
/// previous action and the gait phase terms exactly, and the state terms back from the recorded
/// values (joint positions are offsets from the default pose; gravity is a unit vector).
#[test]
fn the_observation_is_laid_out_as_unitrees_deploy_loop_lays_it_out() {
    let Some(Rollout { obs, actions, .. }) = rollout() else { return };
    for k in 0..400 {
        let rec = &obs[k * OBSERVATION_DIM..(k + 1) * OBSERVATION_DIM];
        // The k-th call comes after 10 (k + 1) physics steps of 2 ms.
        let t = (k as f64 + 1.0) * POLICY_DT;
        if (t % 2.0) < 0.03 {
            continue; // the step at a switch of command may see either side of it
        }
        let last: [f32; JOINTS] =
            if k == 0 { [0.0; JOINTS] } else { actions[(k - 1) * JOINTS..k * JOINTS].try_into().unwrap() };
        let joints = JointState {
            q: std::array::from_fn(|j| f64::from(rec[9 + j]) + DEFAULT_ANGLES[j]),
            qd: std::array::from_fn(|j| f64::from(rec[21 + j]) / 0.05),
        };
        let base = BaseState {
            quat_wxyz: [1.0, 0.0, 0.0, 0.0],
            ang_vel_body: std::array::from_fn(|j| f64::from(rec[j]) / 0.25),
        };
        let ours = observation(&base, &joints, command_at(t), &last, t);
        for i in (0..3).chain(6..OBSERVATION_DIM) {
            assert!(
                (ours[i] - rec[i]).abs() <= 2e-6,
                "call {k} (t = {t:.2} s), entry {i}: ours {} against {}",
                ours[i],
                rec[i]
            );
        }
        let g = &rec[3..6];
        let norm = g.iter().map(|v| v * v).sum::<f32>().sqrt();
        assert!((norm - 1.0).abs() < 1e-5 && g[2] < -0.9, "call {k}: gravity {g:?}");
    }
}
