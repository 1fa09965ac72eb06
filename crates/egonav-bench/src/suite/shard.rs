//! Shards: a part of a suite's episodes, from the arguments or the batch scheduler.

use serde::{Deserialize, Serialize};

/// A part of a suite: the episodes whose index modulo `count` is `index`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Shard {
    /// This shard, from 0.
    pub index: usize,
    /// Shards in all.
    pub count: usize,
}

impl Shard {
    /// Parses `I/N` (0-based index), `N` (count only: the index from the environment), or
    /// `auto` (both from the environment). The environment: Kubernetes Indexed Jobs
    /// (`JOB_COMPLETION_INDEX`, count from `EGONAV_SHARD_COUNT`), Slurm job arrays
    /// (`SLURM_ARRAY_TASK_ID` less `SLURM_ARRAY_TASK_MIN`, `SLURM_ARRAY_TASK_COUNT`).
    pub fn parse(text: &str, env: &dyn Fn(&str) -> Option<String>) -> std::result::Result<Self, String> {
        let number = |name: &str, v: &str| -> std::result::Result<usize, String> {
            v.trim().parse::<usize>().map_err(|_| format!("{name} = {v:?} is not a whole number"))
        };
        let env_index = || -> std::result::Result<usize, String> {
            if let Some(v) = env("JOB_COMPLETION_INDEX") {
                return number("JOB_COMPLETION_INDEX", &v);
            }
            if let Some(v) = env("SLURM_ARRAY_TASK_ID") {
                let id = number("SLURM_ARRAY_TASK_ID", &v)?;
                let min =
                    env("SLURM_ARRAY_TASK_MIN").map_or(Ok(0), |m| number("SLURM_ARRAY_TASK_MIN", &m))?;
                return id
                    .checked_sub(min)
                    .ok_or_else(|| format!("SLURM_ARRAY_TASK_ID {id} < SLURM_ARRAY_TASK_MIN {min}"));
            }
            Err("no shard index: set JOB_COMPLETION_INDEX (Kubernetes) or SLURM_ARRAY_TASK_ID (Slurm), or pass I/N".into())
        };
        let env_count = || -> std::result::Result<usize, String> {
            for name in ["EGONAV_SHARD_COUNT", "SLURM_ARRAY_TASK_COUNT"] {
                if let Some(v) = env(name) {
                    return number(name, &v);
                }
            }
            Err("no shard count: set EGONAV_SHARD_COUNT or SLURM_ARRAY_TASK_COUNT, or pass I/N".into())
        };
        let (index, count) = match text.trim() {
            "auto" => (env_index()?, env_count()?),
            t => match t.split_once('/') {
                Some((i, n)) => (number("shard index", i)?, number("shard count", n)?),
                None => (env_index()?, number("shard count", t)?),
            },
        };
        if count == 0 || index >= count {
            return Err(format!("shard {index}/{count}: the index must be below a count of at least 1"));
        }
        Ok(Self { index, count })
    }

    /// Whether episode `index` belongs to this shard.
    pub fn contains(&self, index: usize) -> bool {
        index % self.count == self.index
    }
}
