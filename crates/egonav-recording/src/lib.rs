//! The recording format: the one on-disk format for a walk with a chest rig, real or synthetic.
//!
//! A recording is a directory:
//!
//! ```text
//! manifest.json        format name and version, source, units, rates, camera intrinsics,
//!                      rig_from_camera and rig_from_odometry, and, once finished, the counts
//! poses.csv            t,x,y,z,qx,qy,qz,qw: the rig's pose in the odometry frame, 20 Hz
//! frames.csv           index,t,rgb,depth,semantic: one row per complete frame
//! rgb/000000.png       8-bit RGB
//! depth/000000.png     16-bit grey, optical z-depth in millimetres, 0 = no return
//! semantic/000000.png  8-bit grey, semantic class index (0..8)
//! ```
//!
//! Crash safety: the manifest is replaced atomically (temp file, fsync, rename); every image is
//! written to a temp file, synced and renamed into place before its row is appended to
//! `frames.csv`; so whatever a crash leaves, every row names three whole images, and at most the
//! last line of a table is cut short. [`RecordingReader::open`] refuses an unfinished recording;
//! [`RecordingReader::open_unfinished`] reads its complete rows; [`RecordingWriter::resume`] cuts
//! the partial tail, removes orphaned files and carries on.
//!
//! Invariant: this crate is the serialization boundary for recordings: core types stay free of
//! serde and are converted here; it knows nothing of the VM, the model or the bench.

#![forbid(unsafe_code)]

mod error;
mod manifest;
mod reader;
mod tables;
mod writer;

pub use self::error::{RecordingError, Result};
pub use self::manifest::{FORMAT_NAME, FORMAT_VERSION, Manifest, RecordingInfo, SourceKind};
pub use self::reader::{RecordingReader, decode_frame};
pub use self::tables::{parse_frame_table, parse_pose_table};
pub use self::writer::{RecordingWriter, WriterOptions};

/// File names inside a recording directory.
pub mod layout {
    /// The manifest.
    pub const MANIFEST: &str = "manifest.json";
    /// The pose table.
    pub const POSES: &str = "poses.csv";
    /// The frame table.
    pub const FRAMES: &str = "frames.csv";
    /// Colour images.
    pub const RGB_DIR: &str = "rgb";
    /// Depth images.
    pub const DEPTH_DIR: &str = "depth";
    /// Semantic images.
    pub const SEMANTIC_DIR: &str = "semantic";
    /// Header of the pose table.
    pub const POSES_HEADER: &str = "t,x,y,z,qx,qy,qz,qw";
    /// Header of the frame table.
    pub const FRAMES_HEADER: &str = "index,t,rgb,depth,semantic";

    /// The three image paths of frame `index`, relative to the recording.
    pub fn frame_files(index: u64) -> [String; 3] {
        [
            format!("{RGB_DIR}/{index:06}.png"),
            format!("{DEPTH_DIR}/{index:06}.png"),
            format!("{SEMANTIC_DIR}/{index:06}.png"),
        ]
    }
}
