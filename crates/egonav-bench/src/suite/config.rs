//! Suite files: their schema, the overrides they apply to their scenarios, and the episodes
//! they expand into.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::episode::EpisodeId;
use crate::paths::AllowedRoots;
use crate::scenario::{Scenario, merge, parse_value, read_toml, set_key};
use crate::{BenchError, Result};

/// `[tolerance]`: the smallest change against a baseline that matters. A run fails its baseline
/// check only where a metric *significantly* got worse (the paired 95% interval of the change,
/// [`super::compare()`], lies wholly on the worse side of 0) *and* the estimated change is larger
/// than this; a significant change below it is reported, not failed, and a large change within
/// the noise is neither. Checked per category and in total.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Tolerance {
    /// A rise of interventions per minute larger than this matters (`0.5`).
    pub interventions_per_min: f64,
    /// A fall of autonomous time larger than this many percentage points matters (`2.0`).
    pub autonomous_pct: f64,
}

impl Default for Tolerance {
    fn default() -> Self {
        Self { interventions_per_min: 0.5, autonomous_pct: 2.0 }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SuiteFile {
    name: String,
    #[serde(default)]
    description: String,
    #[serde(default = "one")]
    repeats: u32,
    #[serde(default)]
    overrides: toml::Table,
    episodes: Vec<EntryFile>,
    #[serde(default)]
    tolerance: Tolerance,
}

fn one() -> u32 {
    1
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct EntryFile {
    scenario: PathBuf,
    #[serde(default)]
    seeds: Option<Vec<u64>>,
    #[serde(default)]
    overrides: toml::Table,
}

/// One scenario of a suite with its seeds.
#[derive(Clone, Debug)]
pub struct SuiteEntry {
    /// The scenario with every override applied.
    pub scenario: Scenario,
    /// Layout seeds (the scenario's own when the suite names none).
    pub seeds: Vec<u64>,
    /// The resolved value tree (hashed into the suite's identity).
    pub tree: toml::Value,
}

/// A loaded suite.
#[derive(Clone, Debug)]
pub struct Suite {
    /// The file.
    pub file: PathBuf,
    /// Its name.
    pub name: String,
    /// Description.
    pub description: String,
    /// Repeats of every (scenario, seed).
    pub repeats: u32,
    /// Scenarios.
    pub entries: Vec<SuiteEntry>,
    /// Regression tolerances.
    pub tolerance: Tolerance,
}

/// `KEY=VALUE` overrides from the command line (sweeps, one-off changes).
pub type Params = [(String, String)];

/// Applies a table of overrides (nested tables or dotted keys) to a scenario tree.
fn apply_overrides(tree: &mut toml::Value, overrides: &toml::Table, file: &Path) -> Result<()> {
    for (key, value) in overrides {
        if key.contains('.') {
            set_key(tree, key, value.clone(), file)?;
        } else {
            let mut one = toml::Table::new();
            one.insert(key.clone(), value.clone());
            merge(tree, &toml::Value::Table(one));
        }
    }
    Ok(())
}

impl Suite {
    /// Loads a suite file; `params` (`stack.rhc.momentum_weight`, `0.8`) override every scenario last.
    /// Paths inside the suite and its scenarios may reach its bench folder only
    /// ([`AllowedRoots::for_file`]).
    pub fn load(path: &Path, params: &Params) -> Result<Self> {
        Self::load_in(path, params, &AllowedRoots::for_file(path))
    }

    /// Loads a suite file whose paths (and its scenarios' paths) may reach `roots`.
    pub fn load_in(path: &Path, params: &Params, roots: &AllowedRoots) -> Result<Self> {
        let raw: SuiteFile = serde_path_to_error::deserialize(read_toml(path)?).map_err(|e| {
            let key = e.path().to_string();
            BenchError::Schema { file: path.to_path_buf(), key, message: e.into_inner().to_string() }
        })?;
        if raw.episodes.is_empty() {
            return Err(BenchError::invalid(
                path,
                "episodes",
                "[]".into(),
                "at least one [[episodes]] entry",
            ));
        }
        if !(1..=1000).contains(&raw.repeats) {
            return Err(BenchError::invalid(path, "repeats", raw.repeats.to_string(), "1..=1000"));
        }
        let mut entries = Vec::with_capacity(raw.episodes.len());
        for (i, entry) in raw.episodes.iter().enumerate() {
            let key = format!("episodes[{i}].scenario");
            let file = roots.resolve(path, &key, &entry.scenario)?;
            if !file.is_file() {
                return Err(BenchError::invalid(
                    path,
                    &key,
                    entry.scenario.display().to_string(),
                    "an existing scenario file",
                ));
            }
            let mut tree = read_toml(&file)?;
            apply_overrides(&mut tree, &raw.overrides, path)?;
            apply_overrides(&mut tree, &entry.overrides, path)?;
            for (key, value) in params {
                set_key(&mut tree, key, parse_value(value), Path::new("--param"))?;
            }
            let scenario = Scenario::from_value_in(tree.clone(), &file, roots)?;
            let seeds = entry.seeds.clone().unwrap_or_else(|| vec![scenario.seed]);
            if seeds.is_empty() {
                return Err(BenchError::invalid(
                    path,
                    &format!("episodes[{i}].seeds"),
                    "[]".into(),
                    "at least one seed",
                ));
            }
            entries.push(SuiteEntry { scenario, seeds, tree });
        }
        Ok(Self {
            file: path.to_path_buf(),
            name: raw.name,
            description: raw.description,
            repeats: raw.repeats,
            entries,
            tolerance: raw.tolerance,
        })
    }

    /// Every episode in suite order: entries, then seeds, then repeats.
    pub fn episodes(&self) -> Vec<(usize, EpisodeId)> {
        let mut out = Vec::new();
        for (e, entry) in self.entries.iter().enumerate() {
            for &seed in &entry.seeds {
                for repeat in 0..self.repeats {
                    let index = out.len();
                    out.push((e, EpisodeId { index, scenario: entry.scenario.name.clone(), seed, repeat }));
                }
            }
        }
        out
    }

    /// A hash of everything that decides the results: resolved scenario trees, seeds, repeats.
    pub fn identity(&self) -> String {
        let mut text = format!("{}\nrepeats={}\n", self.name, self.repeats);
        for entry in &self.entries {
            let _ = writeln!(text, "{}\nseeds={:?}", entry.tree, entry.seeds);
        }
        format!("{:016x}", egonav_core::hash::fnv1a(text.as_bytes()))
    }
}
