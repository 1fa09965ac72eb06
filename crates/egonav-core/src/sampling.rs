//! The sampler's settings as every configuration names them (`samples`, `ddim_steps`,
//! `ddpm_steps`, `guidance`: a model's manifest, a scenario's `[stack]`, a predictor's overrides),
//! and the one set of limits they are checked against wherever they are set.

/// Most futures per cycle.
pub const MAX_SAMPLES: usize = 1024;
/// Most steps of either kind of the hybrid sampler.
pub const MAX_STEPS: usize = 1000;

/// A sampler setting out of its limits: the field, its value and what is allowed.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{field} = {value}: expected {expected}")]
pub struct SamplingError {
    /// `samples`, `ddim_steps`, `ddpm_steps` or `guidance`.
    pub field: &'static str,
    /// The value.
    pub value: String,
    /// What is allowed.
    pub expected: &'static str,
}

/// Checks the settings given (`None`: not set here; the steps' sum only when both are given):
/// 1..=[`MAX_SAMPLES`] futures, at most [`MAX_STEPS`] steps of each kind and at least one in
/// all, a finite guidance scale of at least 0.
pub fn check(
    samples: Option<usize>,
    ddim_steps: Option<usize>,
    ddpm_steps: Option<usize>,
    guidance: Option<f64>,
) -> Result<(), SamplingError> {
    let bad = |field, value: String, expected| Err(SamplingError { field, value, expected });
    if let Some(n) = samples
        && !(1..=MAX_SAMPLES).contains(&n)
    {
        return bad("samples", n.to_string(), "1..=1024 futures");
    }
    for (field, steps) in [("ddim_steps", ddim_steps), ("ddpm_steps", ddpm_steps)] {
        if let Some(n) = steps
            && n > MAX_STEPS
        {
            return bad(field, n.to_string(), "at most 1000 steps");
        }
    }
    if let (Some(0), Some(0)) = (ddim_steps, ddpm_steps) {
        return bad("ddim_steps", "0".into(), "at least one step in all (ddim_steps + ddpm_steps)");
    }
    if let Some(g) = guidance
        && !(g.is_finite() && g >= 0.0)
    {
        return bad("guidance", g.to_string(), "a finite scale >= 0");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_limits_and_what_is_left_unset() {
        assert!(check(Some(64), Some(5), Some(5), Some(2.0)).is_ok());
        assert!(check(None, Some(0), None, None).is_ok(), "the other kind's default may be > 0");
        for (args, field) in [
            ((Some(0), None, None, None), "samples"),
            ((Some(2000), None, None, None), "samples"),
            ((None, Some(1001), None, None), "ddim_steps"),
            ((None, None, Some(5000), None), "ddpm_steps"),
            ((None, Some(0), Some(0), None), "ddim_steps"),
            ((None, None, None, Some(f64::NAN)), "guidance"),
            ((None, None, None, Some(-1.0)), "guidance"),
        ] {
            let e = check(args.0, args.1, args.2, args.3).unwrap_err();
            assert_eq!(e.field, field, "{e}");
        }
    }
}
