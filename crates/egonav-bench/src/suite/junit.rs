//! `junit.xml`.

use std::fmt::Write as _;

use super::{Comparison, SuiteReport};
use crate::faults::{FaultRow, SAFE_STOP_DEADLINE_S};

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
        .replace('\'', "&apos;")
}

/// `junit.xml`: a test case per episode (an error when it could not run) and per metric of the
/// comparison with a baseline (a failure when it regressed significantly beyond the tolerance).
pub fn junit(report: &SuiteReport, baseline: Option<&Comparison>) -> String {
    let late = |r: &FaultRow| r.stopped_in_time < r.went_bad;
    let checks: Vec<_> = baseline.map(|c| c.metrics().collect()).unwrap_or_default();
    let failed_checks =
        checks.iter().filter(|c| c.2.fails).count() + report.faults.iter().filter(|r| late(r)).count();
    let tests = report.episodes.len() + report.failures.len() + checks.len() + report.faults.len();
    let mut x = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
    let _ = writeln!(
        x,
        "<testsuites name=\"egonav\" tests=\"{tests}\" failures=\"{failed_checks}\" errors=\"{}\">",
        report.failures.len()
    );
    let _ = writeln!(
        x,
        "  <testsuite name=\"{}\" tests=\"{tests}\" failures=\"{failed_checks}\" errors=\"{}\">",
        xml_escape(&report.suite),
        report.failures.len()
    );
    for e in &report.episodes {
        let causes: Vec<String> = e
            .score
            .takeovers
            .iter()
            .map(|t| {
                let stage = t.stage.map(|s| format!(" ({s})")).unwrap_or_default();
                format!("{:.1} s {} {}{stage}", t.t, t.cause, t.hit.as_deref().unwrap_or(""))
            })
            .collect();
        let _ = writeln!(
            x,
            "    <testcase classname=\"episode.{}\" name=\"{}\" time=\"{:.3}\">\n      <system-out>{} interventions in {:.1} s over {:.1} m{}{}</system-out>\n    </testcase>",
            e.score.category.name(),
            xml_escape(&e.id.label()),
            e.score.duration_s,
            e.score.takeovers.len(),
            e.score.duration_s,
            e.score.distance_m,
            if causes.is_empty() { "" } else { ": " },
            xml_escape(&causes.join("; "))
        );
    }
    for f in &report.failures {
        let _ = writeln!(
            x,
            "    <testcase classname=\"episode\" name=\"{}\">\n      <error message=\"{}\"/>\n    </testcase>",
            xml_escape(&f.id.label()),
            xml_escape(&f.error)
        );
    }
    for (row, metric, d) in &checks {
        let _ = write!(x, "    <testcase classname=\"regression.{}\" name=\"{metric}\">", xml_escape(row));
        if d.fails {
            let [lo, hi] = d.interval.unwrap_or([f64::NAN; 2]);
            let _ = write!(
                x,
                "\n      <failure message=\"{} {metric}: {:.3} against the baseline's {:.3}, a change of {:+.3} \
                 (95% CI [{lo:.3}, {hi:.3}]): a significant regression beyond the tolerance\"/>\n    ",
                xml_escape(row),
                d.new,
                d.base,
                d.change,
            );
        }
        x.push_str("</testcase>\n");
    }
    for r in &report.faults {
        let _ = write!(x, "    <testcase classname=\"fault.{}\" name=\"safe_stop\">", r.kind.name());
        if late(r) {
            let _ = write!(
                x,
                "\n      <failure message=\"{}: {} of {} safe stops within {SAFE_STOP_DEADLINE_S} s\"/>\n    ",
                r.kind.name(),
                r.stopped_in_time,
                r.went_bad
            );
        }
        x.push_str("</testcase>\n");
    }
    x.push_str("  </testsuite>\n</testsuites>\n");
    x
}
