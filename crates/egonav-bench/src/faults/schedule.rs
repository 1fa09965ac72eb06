//! When the events of a kind happen: explicit onsets or a seeded Poisson process and how long each
//! lasts (the keys every scheduled kind shares, declared once by [`scheduled!`]), and the checks of
//! those keys and of a kind's own values, with errors that name the file, the key and the value.

use std::path::Path;

use rand::Rng as _;
use rand_chacha::ChaCha8Rng;

use super::Event;
use crate::{BenchError, Result};

/// Each event's length when `duration_s` is unset, s.
pub const DEFAULT_DURATION_S: f64 = 1.0;

/// The shared keys of a scheduled kind, borrowed.
#[derive(Clone, Copy, Debug)]
pub struct Timing<'a> {
    /// Onsets, s.
    pub at_s: &'a [f64],
    /// Mean time between onsets of a Poisson process, s.
    pub every_s: Option<f64>,
    /// Start of the Poisson window, s.
    pub from_s: f64,
    /// End of the Poisson window, s.
    pub until_s: Option<f64>,
    /// Each event's length, s.
    pub duration_s: Option<f64>,
    /// Longest length when drawn, s.
    pub duration_max_s: Option<f64>,
}

impl Timing<'_> {
    /// Each event's length (the default when unset), s.
    pub fn duration(&self) -> f64 {
        self.duration_s.unwrap_or(DEFAULT_DURATION_S)
    }

    /// The `(start, end)` of each event: explicit onsets (sorted) or a Poisson process, each
    /// length drawn after its onset; onsets at or after the episode's end are dropped. Instant
    /// events (`lasts` false) end at their onset.
    pub fn events(&self, lasts: bool, duration_s: f64, rng: &mut ChaCha8Rng) -> Vec<(f64, f64)> {
        let mut onsets: Vec<f64> = self.at_s.to_vec();
        onsets.sort_by(f64::total_cmp);
        if let Some(mean) = self.every_s {
            let until = self.until_s.unwrap_or(duration_s).min(duration_s);
            let mut s = self.from_s;
            loop {
                let u: f64 = rng.random_range(f64::EPSILON..=1.0);
                s += -u.ln() * mean;
                if s >= until {
                    break;
                }
                onsets.push(s);
            }
        }
        onsets
            .into_iter()
            .filter(|s| *s < duration_s)
            .map(|s| {
                if !lasts {
                    return (s, s);
                }
                let d = self.duration();
                let d = match self.duration_max_s {
                    Some(m) if m > d => rng.random_range(d..=m),
                    _ => d,
                };
                (s, s + d)
            })
            .collect()
    }

    /// One event per scheduled `(start, end)`, its parameters drawn by `event` after its times.
    pub fn plan(
        &self,
        lasts: bool,
        duration_s: f64,
        rng: &mut ChaCha8Rng,
        mut event: impl FnMut(&mut ChaCha8Rng) -> Box<dyn Event>,
    ) -> Vec<(f64, f64, Box<dyn Event>)> {
        self.events(lasts, duration_s, rng).into_iter().map(|(s, e)| (s, e, event(rng))).collect()
    }
}

/// Declares a scheduled kind's settings: the shared timing keys (`at_s`, `every_s`, `from_s`,
/// `until_s`, `duration_s`, `duration_max_s`) and the kind's own, with their defaults.
macro_rules! scheduled {
    ($(#[$meta:meta])* $name:ident { $($(#[$fmeta:meta])* $field:ident: $ty:ty = $default:expr,)* }) => {
        $(#[$meta])*
        #[derive(Clone, Debug, PartialEq, serde::Deserialize)]
        #[serde(deny_unknown_fields, default)]
        pub struct $name {
            /// Onsets, s: one event each (or `every_s`).
            pub at_s: Vec<f64>,
            /// Mean time between onsets, s: a seeded Poisson process in `from_s..until_s`.
            pub every_s: Option<f64>,
            /// Start of the `every_s` window, s (`0`).
            pub from_s: f64,
            /// End of the `every_s` window, s (the episode's end).
            pub until_s: Option<f64>,
            /// How long each event lasts, s (`1`); not for instant faults.
            pub duration_s: Option<f64>,
            /// Each event's length drawn uniformly from `duration_s..=duration_max_s`, s.
            pub duration_max_s: Option<f64>,
            $($(#[$fmeta])* pub $field: $ty,)*
        }

        impl Default for $name {
            fn default() -> Self {
                Self {
                    at_s: Vec::new(),
                    every_s: None,
                    from_s: 0.0,
                    until_s: None,
                    duration_s: None,
                    duration_max_s: None,
                    $($field: $default,)*
                }
            }
        }

        impl $name {
            /// The shared timing keys.
            pub fn timing(&self) -> $crate::faults::schedule::Timing<'_> {
                $crate::faults::schedule::Timing {
                    at_s: &self.at_s,
                    every_s: self.every_s,
                    from_s: self.from_s,
                    until_s: self.until_s,
                    duration_s: self.duration_s,
                    duration_max_s: self.duration_max_s,
                }
            }
        }
    };
}
pub(crate) use scheduled;

/// What a kind's checks need: the file and the kind for errors (`faults.<kind>.<field>`), and
/// the number of doors in the scene.
#[derive(Clone, Copy, Debug)]
pub struct Check<'a> {
    /// The scenario file.
    pub file: &'a Path,
    /// The kind's name.
    pub kind: &'static str,
    /// Doors in the scene.
    pub doors: usize,
}

impl Check<'_> {
    /// The error for `faults.<kind>.<field> = value`.
    pub fn bad(&self, field: &str, value: String, expected: &str) -> BenchError {
        BenchError::invalid(self.file, &format!("faults.{}.{field}", self.kind), value, expected)
    }

    /// `Ok` when `v` is finite and `ok`, else the error for `field`.
    pub fn value(&self, field: &str, v: f64, ok: bool, expected: &str) -> Result<()> {
        if v.is_finite() && ok { Ok(()) } else { Err(self.bad(field, v.to_string(), expected)) }
    }

    /// Checks a `from_s..until_s` window.
    pub fn window(&self, from_s: f64, until_s: Option<f64>) -> Result<()> {
        if !(from_s.is_finite() && from_s >= 0.0) {
            return Err(self.bad("from_s", from_s.to_string(), "seconds >= 0"));
        }
        if let Some(u) = until_s
            && !(u.is_finite() && u > from_s)
        {
            return Err(self.bad("until_s", u.to_string(), &format!("seconds after from_s = {from_s}")));
        }
        Ok(())
    }

    /// Checks the shared timing keys: exactly one way of timing the events (`at_s`, `every_s`, or
    /// the kind's own `trigger` key when it names one and says whether it is set), lengths for
    /// lasting kinds and none for instant ones.
    pub fn timing(&self, t: &Timing<'_>, lasts: bool, trigger: Option<(&str, bool)>) -> Result<()> {
        self.window(t.from_s, t.until_s)?;
        if let Some(v) = t.at_s.iter().find(|v| !(v.is_finite() && **v >= 0.0)) {
            return Err(self.bad("at_s", v.to_string(), "onsets in seconds >= 0"));
        }
        if let Some(e) = t.every_s
            && !(e.is_finite() && e >= 0.1)
        {
            return Err(self.bad("every_s", e.to_string(), "a mean interval of at least 0.1 s"));
        }
        let triggered = trigger.is_some_and(|(_, set)| set);
        let ways =
            usize::from(!t.at_s.is_empty()) + usize::from(t.every_s.is_some()) + usize::from(triggered);
        if ways != 1 {
            let what = match trigger {
                Some((key, _)) => format!("exactly one of at_s, every_s and {key}"),
                None => "exactly one of at_s and every_s".to_string(),
            };
            return Err(self.bad("at_s", format!("{:?}", t.at_s), &what));
        }
        if lasts {
            let d = t.duration();
            if !(d.is_finite() && d > 0.0 && d <= 3600.0) {
                return Err(self.bad("duration_s", d.to_string(), "seconds in (0, 3600]"));
            }
            if let Some(m) = t.duration_max_s
                && !(m.is_finite() && m >= d && m <= 3600.0)
            {
                return Err(self.bad(
                    "duration_max_s",
                    m.to_string(),
                    &format!("seconds in [duration_s = {d}, 3600]"),
                ));
            }
        } else if let Some(d) = t.duration_s.or(t.duration_max_s) {
            return Err(self.bad(
                "duration_s",
                d.to_string(),
                "no duration: this fault happens at an instant",
            ));
        }
        Ok(())
    }
}
