//! The binary's [`PredictorFactory`]: the constant-velocity baseline, and the learned model
//! (the shipped default model unless a scenario names one).

use std::path::{Path, PathBuf};

use egonav_bench::{BaselineFactory, PredictorFactory, PredictorKind, Scenario};
use egonav_stack::Predictor;

/// Where the shipped default model lives, relative to the repository root (the working directory
/// of the README's commands); `EGONAV_MODEL` overrides it.
pub const DEFAULT_MODEL_DIR: &str = "models/default";

/// The default model folder.
pub fn default_model_dir() -> PathBuf {
    std::env::var_os("EGONAV_MODEL").map_or_else(|| PathBuf::from(DEFAULT_MODEL_DIR), PathBuf::from)
}

/// Builds the predictors the binary knows.
#[derive(Debug, Default)]
pub struct Factory;

impl PredictorFactory for Factory {
    fn predictor(&self, scenario: &Scenario, seed: u64) -> Result<Box<dyn Predictor>, String> {
        match scenario.stack.predictor {
            PredictorKind::ConstantVelocity => BaselineFactory.predictor(scenario, seed),
            PredictorKind::Model => {
                let dir = scenario.stack.model.clone().unwrap_or_else(default_model_dir);
                learned(&dir, scenario)
            }
        }
    }
}

fn learned(dir: &Path, _scenario: &Scenario) -> Result<Box<dyn Predictor>, String> {
    Err(format!(
        "{}: no learned model yet in this build; run the scenario with stack.predictor = \"constant-velocity\"",
        dir.display()
    ))
}
