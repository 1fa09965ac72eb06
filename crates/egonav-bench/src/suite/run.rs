//! Running a suite's episodes on a thread pool, catching panics.

use rayon::prelude::*;

use super::{EpisodeFailure, PANIC_PREFIX, Shard, Suite, SuiteReport};
use crate::episode::{
    EpisodeId, EpisodeResult, EpisodeTiming, ObserverFactory, PredictorFactory, Unobserved,
    run_episode_observed,
};
use crate::{BenchError, Result};

/// Runs the episodes of `suite` in `shard` (all when `None`) on a pool of `jobs` threads,
/// calling `done` as each finishes.
pub fn run_suite(
    suite: &Suite,
    shard: Option<Shard>,
    jobs: usize,
    factory: &dyn PredictorFactory,
    done: &(dyn Fn(&EpisodeId, std::result::Result<&EpisodeTiming, &str>) + Sync),
) -> Result<(SuiteReport, Vec<(EpisodeId, EpisodeTiming)>)> {
    run_suite_observed(suite, shard, jobs, factory, &Unobserved, done)
}

/// [`run_suite`] with an observer from `observers` watching each episode.
pub fn run_suite_observed(
    suite: &Suite,
    shard: Option<Shard>,
    jobs: usize,
    factory: &dyn PredictorFactory,
    observers: &dyn ObserverFactory,
    done: &(dyn Fn(&EpisodeId, std::result::Result<&EpisodeTiming, &str>) + Sync),
) -> Result<(SuiteReport, Vec<(EpisodeId, EpisodeTiming)>)> {
    let selected: Vec<(usize, EpisodeId)> =
        suite.episodes().into_iter().filter(|(_, id)| shard.is_none_or(|s| s.contains(id.index))).collect();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs.max(1))
        .build()
        .map_err(|e| BenchError::Episode { episode: "pool".into(), message: e.to_string() })?;
    type Outcome = (EpisodeId, std::result::Result<(EpisodeResult, EpisodeTiming), String>);
    let outcomes: Vec<Outcome> = pool.install(|| {
        selected
            .par_iter()
            .with_max_len(1)
            .map(|(entry, id)| {
                let scenario = &suite.entries[*entry].scenario;
                let caught = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                    let mut observer = observers.observer(id)?;
                    run_episode_observed(scenario, id.clone(), factory, observer.as_mut())
                        .map_err(|e| e.to_string())
                }));
                let out = match caught {
                    Ok(out) => out,
                    Err(payload) => {
                        let message = payload
                            .downcast_ref::<&str>()
                            .map(|s| (*s).to_string())
                            .or_else(|| payload.downcast_ref::<String>().cloned())
                            .unwrap_or_else(|| "(no message)".into());
                        Err(format!("{PANIC_PREFIX}{message}"))
                    }
                };
                done(id, out.as_ref().map(|(_, t)| t).map_err(String::as_str));
                (id.clone(), out)
            })
            .collect()
    });
    let (mut episodes, mut failures, mut timings) = (Vec::new(), Vec::new(), Vec::new());
    for (id, out) in outcomes {
        match out {
            Ok((result, timing)) => {
                timings.push((id, timing));
                episodes.push(result);
            }
            Err(error) => failures.push(EpisodeFailure { id, error }),
        }
    }
    Ok((SuiteReport::new(suite, shard, episodes, failures), timings))
}
