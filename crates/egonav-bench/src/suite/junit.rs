//! `junit.xml`.

use std::fmt::Write as _;

use super::{Check, SuiteReport};
use crate::faults::{FaultRow, SAFE_STOP_DEADLINE_S};

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
        .replace('\'', "&apos;")
}

/// `junit.xml`: a test case per episode (an error when it could not run) and per baseline check
/// (a failure when it regressed).
pub fn junit(report: &SuiteReport, checks: &[Check]) -> String {
    let late = |r: &FaultRow| r.stopped_in_time < r.went_bad;
    let failed_checks =
        checks.iter().filter(|c| !c.passed).count() + report.faults.iter().filter(|r| late(r)).count();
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
    for c in checks {
        let _ = write!(
            x,
            "    <testcase classname=\"regression.{}\" name=\"{}\">",
            xml_escape(&c.row),
            xml_escape(&c.metric)
        );
        if !c.passed {
            let _ = write!(
                x,
                "\n      <failure message=\"{} {}: {:.3} beyond the limit {:.3} (baseline {:.3})\"/>\n    ",
                xml_escape(&c.row),
                xml_escape(&c.metric),
                c.current,
                c.limit,
                c.baseline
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
