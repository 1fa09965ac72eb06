//! Walking the sample windows of several recordings, as the offline evaluations do (Table I's
//! `egonav eval offline`, the hybrid-step sweep `egonav eval steps`): which windows to visit, and
//! each visited one with its own VM indexed for the collision-free score.

use std::cell::Cell;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use egonav_core::ClassSet;
use egonav_recording::RecordingReader;
use egonav_vm::{CollisionQuery, ObstacleIndex, VmPointCloud};

use crate::{DataError, Sample, SampleConfig, SampleIndex, Visit};

/// Which windows an evaluation visits.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct WindowPlan {
    /// Every `stride`-th window of all of them, in recording order.
    pub stride: usize,
    /// How many [`for_each_window`] visits with this stride and the limit it was planned for.
    pub count: usize,
}

/// The plan over `data`'s windows (each recording's [`SampleConfig::default`] windows): the
/// stride is `every` when given; otherwise, with a window limit, the smallest stride that keeps
/// within it over all of them (so the windows spread over every recording instead of filling up
/// from the first); otherwise 1. `every = 0` or a limit of 0 is a [`DataError::Config`].
pub fn window_plan(
    data: &[PathBuf],
    every: Option<usize>,
    max_windows: Option<usize>,
) -> Result<WindowPlan, DataError> {
    if every == Some(0) {
        return Err(DataError::Config { field: "every", value: "0".into() });
    }
    if every.is_none() && max_windows == Some(0) {
        return Err(DataError::Config { field: "max_windows", value: "0".into() });
    }
    let mut total = 0usize;
    for dir in data {
        let rec = RecordingReader::open(dir)?;
        total += SampleIndex::new(&rec, SampleConfig::default())?.len();
    }
    let stride = match (every, max_windows) {
        (Some(e), _) => e,
        (None, None) => 1,
        (None, Some(max)) => total.div_ceil(max).max(1),
    };
    Ok(WindowPlan { stride, count: total.div_ceil(stride).min(max_windows.unwrap_or(usize::MAX)) })
}

/// One visited window.
#[derive(Debug)]
pub struct Window<'a> {
    /// Its number among all windows of all the recordings, in order (it seeds the samplers).
    pub index: u64,
    /// The recording it is in.
    pub recording: &'a Path,
    /// The window.
    pub sample: &'a Sample,
    /// The window's own VM over the static classes with the paper's query
    /// ([`CollisionQuery::default`]): what the collision-free score is measured against.
    pub obstacles: ObstacleIndex,
}

/// Calls `f` for every `stride`-th window of `data`, at most `limit` of them, and returns how many
/// it called it for; the first error stops the walk (`f`'s own, or the data's converted).
pub fn for_each_window<E: From<DataError>>(
    data: &[PathBuf],
    stride: usize,
    limit: usize,
    mut f: impl FnMut(Window<'_>) -> Result<(), E>,
) -> Result<usize, E> {
    let stride = stride.max(1) as u64;
    // The first window of the recording walked, counted over all of them; and how many `f` saw.
    let (mut first, done) = (0u64, Cell::new(0usize));
    for dir in data {
        if done.get() >= limit {
            break;
        }
        let rec = RecordingReader::open(dir).map_err(DataError::from)?;
        let index = SampleIndex::new(&rec, SampleConfig::default())?;
        let mut failed: Option<E> = None;
        // Only the windows visited are built: the others cost their keyframes alone.
        let select = |i: usize| match first + i as u64 {
            _ if done.get() >= limit => Visit::Stop,
            w if w.is_multiple_of(stride) => Visit::Take,
            _ => Visit::Skip,
        };
        index.walk(select, |i, sample| {
            let w = first + i as u64;
            let obstacles = ObstacleIndex::new(
                &VmPointCloud::from_vm(&sample.vm),
                ClassSet::STATIC,
                CollisionQuery::default(),
            )?;
            match f(Window { index: w, recording: dir, sample: &sample, obstacles }) {
                Ok(()) => done.set(done.get() + 1),
                Err(e) => failed = Some(e),
            }
            Ok(if failed.is_some() { ControlFlow::Break(()) } else { ControlFlow::Continue(()) })
        })?;
        if let Some(e) = failed {
            return Err(e);
        }
        first += index.len() as u64;
    }
    Ok(done.get())
}
