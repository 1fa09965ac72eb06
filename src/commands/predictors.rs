//! The binary's [`PredictorFactory`]: the constant-velocity baseline, and the learned model
//! (the shipped default model unless a scenario names one).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use egonav_bench::{BaselineFactory, PredictorFactory, PredictorKind, Scenario};
use egonav_model::ModelBundle;
use egonav_policy::{LearnedPredictor, PredictorOverrides};
use egonav_stack::Predictor;

/// Where the shipped default model lives, relative to the repository root (the working directory
/// of the README's commands); `EGONAV_MODEL` overrides it.
pub const DEFAULT_MODEL_DIR: &str = "models/default";

/// The default model folder.
pub fn default_model_dir() -> PathBuf {
    std::env::var_os("EGONAV_MODEL").map_or_else(|| PathBuf::from(DEFAULT_MODEL_DIR), PathBuf::from)
}

/// Builds the predictors the binary knows; each model directory is loaded once per process and
/// shared by the episodes that use it.
#[derive(Debug, Default)]
pub struct Factory {
    models: Mutex<BTreeMap<PathBuf, Arc<ModelBundle>>>,
}

impl PredictorFactory for Factory {
    fn predictor(&self, scenario: &Scenario, seed: u64) -> Result<Box<dyn Predictor>, String> {
        match scenario.stack.predictor {
            PredictorKind::ConstantVelocity => BaselineFactory.predictor(scenario, seed),
            PredictorKind::Model => {
                let dir = scenario.stack.model.clone().unwrap_or_else(default_model_dir);
                self.learned(&dir, scenario, seed)
            }
        }
    }
}

impl Factory {
    fn bundle(&self, dir: &Path) -> Result<Arc<ModelBundle>, String> {
        let mut models = self.models.lock().map_err(|_| "the model cache was poisoned".to_string())?;
        if let Some(b) = models.get(dir) {
            return Ok(b.clone());
        }
        let bundle = Arc::new(ModelBundle::load(dir).map_err(|e| {
            format!(
                "{e} (the learned predictor needs a model directory: train the shipped one with \
                 ci/train-default, name one with stack.model or EGONAV_MODEL, or run the baseline with \
                 stack.predictor = \"constant-velocity\")"
            )
        })?);
        models.insert(dir.to_path_buf(), bundle.clone());
        Ok(bundle)
    }

    fn learned(&self, dir: &Path, scenario: &Scenario, seed: u64) -> Result<Box<dyn Predictor>, String> {
        let s = &scenario.stack;
        let overrides = PredictorOverrides {
            samples: s.samples,
            ddim_steps: s.ddim_steps,
            ddpm_steps: s.ddpm_steps,
            guidance: s.guidance.map(Some),
            video: s.video,
        };
        let predictor =
            LearnedPredictor::new(self.bundle(dir)?, &overrides, seed).map_err(|e| e.to_string())?;
        Ok(Box::new(predictor))
    }
}
