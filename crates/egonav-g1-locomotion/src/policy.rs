//! The network: one LSTM cell carried between calls, then the actor MLP.
//!
//! Sums are taken in f64 and rounded once to f32, so the result is the exact f32 rounding of each
//! dot product whatever the summation order (PyTorch's own sums differ from it by an ulp or two);
//! the state is kept in f32, as the TorchScript module keeps it in its buffers.

use std::sync::Arc;

use crate::{ACTOR_HIDDEN_DIM, HIDDEN_DIM, JOINTS, OBSERVATION_DIM, PolicyWeights};

/// One observation, laid out as [`crate::observation`] builds it.
pub type Observation = [f32; OBSERVATION_DIM];
/// One raw action: joint offsets from the default pose, before × [`crate::ACTION_SCALE`].
pub type RawAction = [f32; JOINTS];

/// The LSTM's carried state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LstmState {
    /// h, after the last call.
    pub hidden: [f32; HIDDEN_DIM],
    /// c, after the last call.
    pub cell: [f32; HIDDEN_DIM],
}

impl LstmState {
    /// The state before the first call, and after a reset.
    pub const ZERO: Self = Self { hidden: [0.0; HIDDEN_DIM], cell: [0.0; HIDDEN_DIM] };
}

/// Unitree's walking policy with its recurrent state.
#[derive(Clone, Debug)]
pub struct WalkingPolicy {
    weights: Arc<PolicyWeights>,
    state: LstmState,
}

fn dot(row: &[f32], x: &[f32]) -> f64 {
    row.iter().zip(x).map(|(&w, &v)| f64::from(w) * f64::from(v)).sum()
}

fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

impl WalkingPolicy {
    /// A policy with a zero state.
    pub fn new(weights: Arc<PolicyWeights>) -> Self {
        Self { weights, state: LstmState::ZERO }
    }

    /// Zeroes the recurrent state (as at an episode's start).
    pub fn reset(&mut self) {
        self.state = LstmState::ZERO;
    }

    /// The state after the last call.
    pub fn state(&self) -> &LstmState {
        &self.state
    }

    /// One call: advances the LSTM by `obs` and returns the raw action.
    pub fn act(&mut self, obs: &Observation) -> RawAction {
        let w = &*self.weights;
        let h_prev = self.state.hidden;
        let gate = |k: usize| {
            let x = dot(&w.w_ih[k * OBSERVATION_DIM..(k + 1) * OBSERVATION_DIM], obs);
            let h = dot(&w.w_hh[k * HIDDEN_DIM..(k + 1) * HIDDEN_DIM], &h_prev);
            // Rounded to f32 as PyTorch's gate pre-activations are.
            f64::from((x + f64::from(w.b_ih[k]) + h + f64::from(w.b_hh[k])) as f32)
        };
        for j in 0..HIDDEN_DIM {
            let i = sigmoid(gate(j)) as f32;
            let f = sigmoid(gate(HIDDEN_DIM + j)) as f32;
            let g = gate(2 * HIDDEN_DIM + j).tanh() as f32;
            let o = sigmoid(gate(3 * HIDDEN_DIM + j)) as f32;
            let c = f * self.state.cell[j] + i * g;
            self.state.cell[j] = c;
            self.state.hidden[j] = o * c.tanh();
        }

        let mut hidden = [0.0f32; ACTOR_HIDDEN_DIM];
        for (k, out) in hidden.iter_mut().enumerate() {
            let z = dot(&w.w1[k * HIDDEN_DIM..(k + 1) * HIDDEN_DIM], &self.state.hidden) + f64::from(w.b1[k]);
            // ELU with α = 1.
            *out = if z > 0.0 { z as f32 } else { z.exp_m1() as f32 };
        }
        let mut action = [0.0f32; JOINTS];
        for (k, out) in action.iter_mut().enumerate() {
            *out = (dot(&w.w2[k * ACTOR_HIDDEN_DIM..(k + 1) * ACTOR_HIDDEN_DIM], &hidden)
                + f64::from(w.b2[k])) as f32;
        }
        action
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, reason = "tests may panic")]

    use super::*;

    /// A hand-made network: every weight zero but the biases, so each gate is a constant and the
    /// state follows c' = σ(b_f) c + σ(b_i) tanh(b_g), h = σ(b_o) tanh(c), computed here by hand.
    #[test]
    fn a_bias_only_network_follows_the_lstm_equations() {
        let gates = 4 * HIDDEN_DIM;
        let mut b_ih = vec![0.0f32; gates];
        for j in 0..HIDDEN_DIM {
            b_ih[j] = 0.5; // i
            b_ih[HIDDEN_DIM + j] = 1.0; // f
            b_ih[2 * HIDDEN_DIM + j] = 0.25; // g
            b_ih[3 * HIDDEN_DIM + j] = -0.5; // o
        }
        let mut b1 = vec![0.0f32; ACTOR_HIDDEN_DIM];
        b1[0] = -1.0; // ELU(-1) = e^-1 - 1
        b1[1] = 2.0;
        let mut w2 = vec![0.0f32; JOINTS * ACTOR_HIDDEN_DIM];
        w2[0] = 1.0; // action[0] = ELU(b1[0])
        w2[ACTOR_HIDDEN_DIM + 1] = 1.0; // action[1] = b1[1]
        let weights = PolicyWeights {
            w_ih: vec![0.0; gates * OBSERVATION_DIM],
            w_hh: vec![0.0; gates * HIDDEN_DIM],
            b_ih,
            b_hh: vec![0.0; gates],
            w1: vec![0.0; ACTOR_HIDDEN_DIM * HIDDEN_DIM],
            b1,
            w2,
            b2: vec![0.0; JOINTS],
        };
        let mut policy = WalkingPolicy::new(Arc::new(weights));
        let s = |x: f64| 1.0 / (1.0 + (-x).exp());
        let mut c = 0.0f64;
        for _ in 0..3 {
            let action = policy.act(&[0.3; OBSERVATION_DIM]);
            c = s(1.0) * c + s(0.5) * 0.25f64.tanh();
            let h = s(-0.5) * c.tanh();
            assert!((f64::from(policy.state().cell[7]) - c).abs() < 1e-6);
            assert!((f64::from(policy.state().hidden[63]) - h).abs() < 1e-6);
            assert!((f64::from(action[0]) - ((-1.0f64).exp() - 1.0)).abs() < 1e-7);
            assert!((action[1] - 2.0).abs() < 1e-7);
            assert_eq!(action[2], 0.0);
        }
        policy.reset();
        assert_eq!(*policy.state(), LstmState::ZERO);
    }
}
