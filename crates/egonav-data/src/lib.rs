//! Training samples from recordings (paper §III-A): overlapping windows of 100 past and 100 future
//! poses at 20 Hz, expressed in the egocentric frame at the window's present, with the visual
//! memory built from the keyframes seen up to that present and the latest RGB frame resized for the
//! video branch (240 × 432).
//!
//! [`SampleIndex::new`] lists the windows of a recording (every `window_stride` steps where the
//! whole window lies inside the pose table and a frame exists); [`SampleIndex::for_each`] streams
//! them in time order in one pass over the frames (each frame decoded and cleaned once);
//! [`SampleIndex::sample`] builds any one of them on its own. Left-right mirroring is the one
//! augmentation offered: a walk mirrored about the heading is as plausible a walk (doors and
//! corridors have no handedness), unlike rotations or time reversal, which would change gravity
//! or gait.
//!
//! Invariant: knows recordings and the VM only; no simulator, no model (the trainer adapts these
//! samples to its tensors).

#![forbid(unsafe_code)]

mod samples;
pub mod windows;

pub use self::samples::{
    DataError, Sample, SampleConfig, SampleIndex, Visit, buffer_up_to, mirror_sample, resize_rgb,
};
