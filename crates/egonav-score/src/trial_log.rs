//! The field-trial log: what an operator's logger writes during a real trial, one JSON object per
//! line, so a crash leaves every line before it whole.
//!
//! ```text
//! {"kind":"header","format":"egonav-trial-log","version":1,"category":"glass","trial":"lab-a","takeover_s":3.0}
//! {"kind":"odometry","t":0.00,"x":0.0,"y":0.0}
//! {"kind":"odometry","t":0.05,"x":0.05,"y":0.0}
//! {"kind":"takeover","t":12.0,"cause":"contact","hit":"glass"}
//! {"kind":"end","t":390.0}
//! ```
//!
//! - the header comes first, once: format name, version 1, the category (`static`, `corridor`,
//!   `glass`, `dynamic`), a free trial name, and the takeover duration used when a takeover line
//!   gives none (the paper's 3.0 s);
//! - odometry lines: time (s) and planar position (m) of the robot, strictly increasing in time;
//!   the distance is their path length;
//! - takeover lines: start time, optional `duration_s`, `cause`, optional `hit`, `position` and `stage`
//!   (the pipeline stage a person put it down to: `perception`, `prediction`, `selection`, `tracking`,
//!   `dynamic`, `other`);
//! - the `end` line closes the trial; its time minus the first odometry time is the duration.
//!   A log without it was cut short and is refused.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::{Category, EpisodeScore, Takeover};

/// The `format` of the header.
pub const FORMAT_NAME: &str = "egonav-trial-log";
/// The version read.
pub const FORMAT_VERSION: u32 = 1;

/// A log that cannot be scored, naming the file, the line and the value.
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// A line is wrong.
    #[error("{path}:{line}: {reason}")]
    Line {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// What is wrong.
        reason: String,
    },
}

#[derive(Debug, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
enum Record {
    Header {
        format: String,
        version: u32,
        category: String,
        trial: String,
        takeover_s: f64,
    },
    Odometry {
        t: f64,
        x: f64,
        y: f64,
    },
    Takeover {
        t: f64,
        #[serde(default)]
        duration_s: Option<f64>,
        cause: String,
        #[serde(default)]
        hit: Option<String>,
        #[serde(default)]
        position: Option<[f64; 2]>,
        #[serde(default)]
        stage: Option<crate::Stage>,
    },
    End {
        t: f64,
    },
}

/// A parsed trial.
#[derive(Clone, Debug, PartialEq)]
pub struct TrialLog {
    /// The trial's name.
    pub trial: String,
    /// Its score.
    pub score: EpisodeScore,
}

/// Reads and scores a trial log.
pub fn read(path: &Path) -> Result<TrialLog, LogError> {
    let text =
        std::fs::read_to_string(path).map_err(|source| LogError::Io { path: path.to_owned(), source })?;
    parse(&text, path)
}

/// Parses and scores a trial log's text; `path` names it in errors.
pub fn parse(text: &str, path: &Path) -> Result<TrialLog, LogError> {
    let err = |line: usize, reason: String| LogError::Line { path: path.to_owned(), line, reason };
    let mut header: Option<(Category, String, f64)> = None;
    let mut last_odometry: Option<(f64, f64, f64)> = None;
    let mut start: Option<f64> = None;
    let mut distance_m = 0.0;
    let mut takeovers = Vec::new();
    let mut end: Option<f64> = None;
    let mut lines = 0;
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        lines = line;
        if raw.trim().is_empty() {
            continue;
        }
        if end.is_some() {
            return Err(err(line, "content after the `end` line".into()));
        }
        let record: Record =
            serde_json::from_str(raw).map_err(|e| err(line, format!("not a log record: {e}")))?;
        let finite = |name: &str, v: f64| {
            if v.is_finite() { Ok(()) } else { Err(err(line, format!("field `{name}` = {v} is not finite"))) }
        };
        match record {
            Record::Header { format, version, category, trial, takeover_s } => {
                if header.is_some() || line != 1 {
                    return Err(err(line, "the header must be the first line, once".into()));
                }
                if format != FORMAT_NAME {
                    return Err(err(line, format!("field `format` = {format:?}, expected {FORMAT_NAME:?}")));
                }
                if version != FORMAT_VERSION {
                    return Err(err(
                        line,
                        format!("field `version` = {version}, this build reads {FORMAT_VERSION}"),
                    ));
                }
                let category = Category::from_name(&category).ok_or_else(|| {
                    err(
                        line,
                        format!(
                            "field `category` = {category:?}, expected static, corridor, glass or dynamic"
                        ),
                    )
                })?;
                if !(takeover_s.is_finite() && takeover_s > 0.0) {
                    return Err(err(line, format!("field `takeover_s` = {takeover_s}, must be positive")));
                }
                header = Some((category, trial, takeover_s));
            }
            _ if header.is_none() => return Err(err(line, "the first line must be the header".into())),
            Record::Odometry { t, x, y } => {
                finite("t", t)?;
                finite("x", x)?;
                finite("y", y)?;
                if let Some((pt, px, py)) = last_odometry {
                    if t <= pt {
                        return Err(err(line, format!("field `t` = {t} does not follow {pt}")));
                    }
                    distance_m += ((x - px).powi(2) + (y - py).powi(2)).sqrt();
                }
                start.get_or_insert(t);
                last_odometry = Some((t, x, y));
            }
            Record::Takeover { t, duration_s, cause, hit, position, stage } => {
                finite("t", t)?;
                let default = header.as_ref().map_or(3.0, |h| h.2);
                let duration_s = duration_s.unwrap_or(default);
                if !(duration_s.is_finite() && duration_s >= 0.0) {
                    return Err(err(line, format!("field `duration_s` = {duration_s}, must be >= 0")));
                }
                takeovers.push(Takeover { t, duration_s, cause, hit, position, stage });
            }
            Record::End { t } => {
                finite("t", t)?;
                end = Some(t);
            }
        }
    }
    let (category, trial, _) = header.ok_or_else(|| err(1, "empty log: no header".into()))?;
    let end = end.ok_or_else(|| err(lines + 1, "no `end` line: the log was cut short".into()))?;
    let start = start.ok_or_else(|| err(lines, "no odometry line".into()))?;
    if end < start {
        return Err(err(lines, format!("`end` t = {end} is before the first odometry t = {start}")));
    }
    if let Some(t) = takeovers.iter().find(|t| t.t < start || t.t > end) {
        return Err(err(lines, format!("takeover at t = {} lies outside the trial ({start} .. {end})", t.t)));
    }
    Ok(TrialLog { trial, score: EpisodeScore { category, duration_s: end - start, distance_m, takeovers } })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn log(lines: &[&str]) -> String {
        lines.join("\n") + "\n"
    }

    const HEADER: &str = r#"{"kind":"header","format":"egonav-trial-log","version":1,"category":"glass","trial":"t1","takeover_s":3.0}"#;

    #[test]
    fn scores_a_trial() {
        let text = log(&[
            HEADER,
            r#"{"kind":"odometry","t":0.0,"x":0.0,"y":0.0}"#,
            r#"{"kind":"odometry","t":1.0,"x":3.0,"y":4.0}"#,
            r#"{"kind":"takeover","t":0.5,"cause":"contact","hit":"glass"}"#,
            r#"{"kind":"takeover","t":0.7,"duration_s":1.5,"cause":"stuck"}"#,
            r#"{"kind":"end","t":60.0}"#,
        ]);
        let trial = parse(&text, Path::new("t.jsonl")).unwrap();
        assert_eq!(trial.score.category, Category::Glass);
        assert_eq!((trial.score.duration_s, trial.score.distance_m), (60.0, 5.0));
        assert_eq!(trial.score.takeover_s(), 4.5);
        assert_eq!(trial.score.takeovers[0].hit.as_deref(), Some("glass"));
    }

    #[test]
    fn refuses_bad_logs_naming_file_line_and_value() {
        let p = Path::new("trial.jsonl");
        let e = |lines: &[&str]| parse(&log(lines), p).unwrap_err().to_string();
        let cut = e(&[HEADER, r#"{"kind":"odometry","t":0.0,"x":0.0,"y":0.0}"#]);
        assert!(cut.contains("trial.jsonl:3") && cut.contains("cut short"), "{cut}");
        let back = e(&[
            HEADER,
            r#"{"kind":"odometry","t":1.0,"x":0,"y":0}"#,
            r#"{"kind":"odometry","t":0.5,"x":0,"y":0}"#,
        ]);
        assert!(back.contains("trial.jsonl:3") && back.contains("`t` = 0.5"), "{back}");
        let cat = e(&[&HEADER.replace("glass", "glas")]);
        assert!(cat.contains(":1") && cat.contains("\"glas\""), "{cat}");
        let ver = e(&[&HEADER.replace("\"version\":1", "\"version\":2")]);
        assert!(ver.contains("`version` = 2"), "{ver}");
        let typo = e(&[HEADER, r#"{"kind":"odometry","t":0.0,"x":0.0,"yy":0.0}"#]);
        assert!(typo.contains(":2") && typo.contains("yy"), "{typo}");
        let no_header = e(&[r#"{"kind":"end","t":1.0}"#]);
        assert!(no_header.contains("header"), "{no_header}");
    }
}
