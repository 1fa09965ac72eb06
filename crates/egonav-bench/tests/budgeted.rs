//! The budgeted latency mode in whole episodes: the predictor's measured compute time decides
//! when its plan reaches the controller, so a slow predictor gets fewer plans per simulated
//! second than the same predictor in lockstep with zero latency.

#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::time::Duration;

use egonav_bench::episode::{EpisodeId, PredictorFactory, run_episode};
use egonav_bench::scenario::Scenario;
use egonav_core::Trajectory;
use egonav_stack::{ConstantVelocity, PredictionInput, Predictor, PredictorError};

/// The constant-velocity baseline taking at least `delay` per prediction.
struct Slow {
    inner: ConstantVelocity,
    delay: Duration,
}

impl Predictor for Slow {
    fn predict(&mut self, input: &PredictionInput<'_>) -> Result<Vec<Trajectory>, PredictorError> {
        std::thread::sleep(self.delay);
        self.inner.predict(input)
    }

    fn name(&self) -> &str {
        "slow-cv"
    }
}

struct SlowFactory(Duration);

impl PredictorFactory for SlowFactory {
    fn predictor(&self, _: &Scenario, seed: u64) -> Result<Box<dyn Predictor>, String> {
        Ok(Box::new(Slow { inner: ConstantVelocity::new(seed), delay: self.0 }))
    }
}

fn scenario(latency: &str) -> Scenario {
    let scene: PathBuf = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../scenes/corridor_straight.toml")
        .canonicalize()
        .unwrap();
    let text = format!(
        "name = \"budget\"\nscene = \"{}\"\nduration_s = 4.0\n[latency]\n{latency}\n\
         [stack]\npredictor = \"constant-velocity\"\n",
        scene.display()
    );
    Scenario::from_value(toml::from_str(&text).unwrap(), Path::new("budget.toml")).unwrap()
}

fn id() -> EpisodeId {
    EpisodeId { index: 0, scenario: "budget".into(), seed: 0, repeat: 0 }
}

#[test]
fn budgeted_mode_lets_measured_compute_time_delay_each_plan() {
    // 120 ms per prediction: a plan arrives no earlier than 0.12 s after its observation, so it
    // is taken 3 control ticks (0.15 s) later at the earliest and the next prediction starts on
    // the tick after: at most one plan per 0.2 s of simulated time.
    let slow = SlowFactory(Duration::from_millis(120));
    let (budgeted, timing) = run_episode(&scenario("model = \"budgeted\""), id(), &slow).unwrap();
    let (lockstep, _) = run_episode(&scenario("model = \"fixed\"\nseconds = 0.0"), id(), &slow).unwrap();
    assert!(timing.predictor_s >= 0.12 * timing.predictions as f64, "{timing:?}");
    assert!(budgeted.batches > 0, "{budgeted:?}");
    assert!(budgeted.batches <= 4 * 5 + 1, "budgeted: {} plans in 4 s", budgeted.batches);
    // Lockstep with zero latency ignores the compute time: a plan every other tick.
    assert!(lockstep.batches >= 33, "lockstep: {} plans in 4 s", lockstep.batches);
    assert!(lockstep.batches > 2 * budgeted.batches);
}
