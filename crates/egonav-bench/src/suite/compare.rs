//! The check of a report against a baseline.

use serde::{Deserialize, Serialize};

use super::{SuiteReport, Tolerance};

/// One metric of one row against the baseline.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Check {
    /// Row.
    pub row: String,
    /// Metric.
    pub metric: String,
    /// Baseline value.
    pub baseline: f64,
    /// This run's value.
    pub current: f64,
    /// The worst value still accepted.
    pub limit: f64,
    /// Whether it is within the limit.
    pub passed: bool,
}

/// Compares `current` with `baseline` row by row (rows missing on either side are skipped).
pub fn compare(current: &SuiteReport, baseline: &SuiteReport, tolerance: &Tolerance) -> Vec<Check> {
    let mut out = Vec::new();
    for row in &current.table.rows {
        let Some(base) = baseline.table.row(&row.name) else { continue };
        let limit = base.interventions_per_min + tolerance.interventions_per_min;
        out.push(Check {
            row: row.name.clone(),
            metric: "interventions_per_min".into(),
            baseline: base.interventions_per_min,
            current: row.interventions_per_min,
            limit,
            passed: row.interventions_per_min <= limit + 1e-12,
        });
        let limit = base.autonomous_pct - tolerance.autonomous_pct;
        out.push(Check {
            row: row.name.clone(),
            metric: "autonomous_pct".into(),
            baseline: base.autonomous_pct,
            current: row.autonomous_pct,
            limit,
            passed: row.autonomous_pct >= limit - 1e-12,
        });
    }
    out
}
