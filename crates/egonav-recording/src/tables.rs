//! The two append-only CSV tables: reading with line-accurate errors, and row formatting.

use std::path::Path;

use egonav_core::math::{Isometry3, Translation3, UnitQuaternion};
use egonav_core::{PoseTrack, StampedPose};

use crate::error::io;
use crate::{RecordingError, Result, layout};

/// A table's complete rows, with their 1-based line numbers.
pub(crate) struct TableText {
    pub rows: Vec<(usize, String)>,
    /// Byte length of the header and the complete rows: where a resumed writer cuts the file.
    pub complete_len: u64,
    /// Whether a partial last line was dropped.
    pub partial_tail: bool,
}

/// Reads a table. A last line without its newline is a write cut short by a crash: refused unless
/// `allow_partial_tail`, in which case it is dropped.
pub(crate) fn read_table(path: &Path, header: &str, allow_partial_tail: bool) -> Result<TableText> {
    let bytes = std::fs::read(path).map_err(io(path))?;
    table_from_bytes(&bytes, path, header, allow_partial_tail)
}

/// Splits a table's bytes (read from `path`, which names it in errors) into its complete rows, as
/// [`read_table`] does for a file.
pub(crate) fn table_from_bytes(
    bytes: &[u8],
    path: &Path,
    header: &str,
    allow_partial_tail: bool,
) -> Result<TableText> {
    let text = std::str::from_utf8(bytes).map_err(|e| RecordingError::Table {
        path: path.to_owned(),
        line: 0,
        reason: format!("not UTF-8 text (byte {})", e.valid_up_to()),
    })?;
    let mut rows = Vec::new();
    let mut complete_len = 0u64;
    let mut partial_tail = false;
    let mut rest = text;
    let mut line = 0;
    while !rest.is_empty() {
        line += 1;
        let Some(end) = rest.find('\n') else {
            if !allow_partial_tail {
                return Err(RecordingError::Table {
                    path: path.to_owned(),
                    line,
                    reason: format!("line is cut short (no newline; {:?}): the file is truncated", rest),
                });
            }
            partial_tail = true;
            break;
        };
        let content = &rest[..end];
        if line == 1 {
            if content != header {
                return Err(RecordingError::Table {
                    path: path.to_owned(),
                    line,
                    reason: format!("header is {content:?}, expected {header:?}"),
                });
            }
        } else {
            rows.push((line, content.to_owned()));
        }
        complete_len += end as u64 + 1;
        rest = &rest[end + 1..];
    }
    if line == 0 || (line == 1 && partial_tail) {
        return Err(RecordingError::Table {
            path: path.to_owned(),
            line: 1,
            reason: "missing header".into(),
        });
    }
    Ok(TableText { rows, complete_len, partial_tail })
}

fn fields<'a>(path: &Path, line: usize, row: &'a str, names: &[&str]) -> Result<Vec<&'a str>> {
    let fields: Vec<&str> = row.split(',').collect();
    if fields.len() != names.len() {
        return Err(RecordingError::Table {
            path: path.to_owned(),
            line,
            reason: format!("{} fields, expected {} ({})", fields.len(), names.len(), names.join(",")),
        });
    }
    Ok(fields)
}

fn number<T: std::str::FromStr>(path: &Path, line: usize, name: &str, text: &str) -> Result<T> {
    text.parse().map_err(|_| RecordingError::Table {
        path: path.to_owned(),
        line,
        reason: format!("field `{name}` = {text:?} is not a valid number"),
    })
}

fn finite(path: &Path, line: usize, name: &str, v: f64) -> Result<()> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(RecordingError::Table {
            path: path.to_owned(),
            line,
            reason: format!("field `{name}` = {v} is not finite"),
        })
    }
}

/// Parses pose rows, checking strictly increasing time.
pub(crate) fn parse_poses(path: &Path, table: &TableText) -> Result<Vec<StampedPose>> {
    const NAMES: [&str; 8] = ["t", "x", "y", "z", "qx", "qy", "qz", "qw"];
    let mut poses: Vec<StampedPose> = Vec::with_capacity(table.rows.len());
    for (line, row) in &table.rows {
        let f = fields(path, *line, row, &NAMES)?;
        let t: f64 = number(path, *line, "t", f[0])?;
        finite(path, *line, "t", t)?;
        let mut v = [0f32; 7];
        for (k, (value, name)) in v.iter_mut().zip(&NAMES[1..]).enumerate() {
            *value = number(path, *line, name, f[k + 1])?;
            finite(path, *line, name, f64::from(*value))?;
        }
        let [x, y, z, qx, qy, qz, qw] = v;
        let norm = (qx * qx + qy * qy + qz * qz + qw * qw).sqrt();
        if (norm - 1.0).abs() > 1e-3 {
            return Err(RecordingError::Table {
                path: path.to_owned(),
                line: *line,
                reason: format!("quaternion ({qx}, {qy}, {qz}, {qw}) has norm {norm}, expected 1"),
            });
        }
        if let Some(prev) = poses.last()
            && t <= prev.t
        {
            return Err(RecordingError::NonMonotonic {
                path: path.to_owned(),
                line: *line,
                t,
                previous: prev.t,
            });
        }
        let q = unit_quaternion([qx, qy, qz, qw]);
        poses.push(StampedPose { t, world_from_rig: Isometry3::from_parts(Translation3::new(x, y, z), q) });
    }
    Ok(poses)
}

/// Parses the bytes of a pose table (`poses.csv`) as [`crate::RecordingReader::open`] does: header,
/// complete rows (a partial last line is refused unless `allow_partial_tail`), eight finite
/// fields, unit quaternions, strictly increasing time. `path` names the table in errors.
pub fn parse_pose_table(bytes: &[u8], path: &Path, allow_partial_tail: bool) -> Result<PoseTrack> {
    let table = table_from_bytes(bytes, path, layout::POSES_HEADER, allow_partial_tail)?;
    let poses = parse_poses(path, &table)?;
    pose_track(path, poses)
}

/// The pose track of parsed rows (a table with no row is refused, naming the file).
pub(crate) fn pose_track(path: &Path, poses: Vec<StampedPose>) -> Result<PoseTrack> {
    PoseTrack::new(poses).map_err(|e| RecordingError::Table {
        path: path.to_owned(),
        line: 0,
        reason: e.to_string(),
    })
}

/// Parses the bytes of a frame table (`frames.csv`) as [`crate::RecordingReader::open`] does
/// (consecutive indices from 0, strictly increasing time, the prescribed image names) and returns
/// the frames' time stamps. `path` names the table in errors.
pub fn parse_frame_table(bytes: &[u8], path: &Path, allow_partial_tail: bool) -> Result<Vec<f64>> {
    let table = table_from_bytes(bytes, path, layout::FRAMES_HEADER, allow_partial_tail)?;
    Ok(parse_frames(path, &table)?.into_iter().map(|f| f.t).collect())
}

/// One row of the frame table.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct FrameRow {
    pub index: u64,
    pub t: f64,
}

/// Parses frame rows: consecutive indices from 0, increasing time, and exactly the file names the
/// format prescribes (so no row can point outside the recording).
pub(crate) fn parse_frames(path: &Path, table: &TableText) -> Result<Vec<FrameRow>> {
    const NAMES: [&str; 5] = ["index", "t", "rgb", "depth", "semantic"];
    let mut frames: Vec<FrameRow> = Vec::with_capacity(table.rows.len());
    for (line, row) in &table.rows {
        let f = fields(path, *line, row, &NAMES)?;
        let index: u64 = number(path, *line, "index", f[0])?;
        if index != frames.len() as u64 {
            return Err(RecordingError::Table {
                path: path.to_owned(),
                line: *line,
                reason: format!("field `index` = {index}, expected {}", frames.len()),
            });
        }
        let t: f64 = number(path, *line, "t", f[1])?;
        finite(path, *line, "t", t)?;
        if let Some(prev) = frames.last()
            && t <= prev.t
        {
            return Err(RecordingError::NonMonotonic {
                path: path.to_owned(),
                line: *line,
                t,
                previous: prev.t,
            });
        }
        for ((name, got), want) in NAMES[2..].iter().zip(&f[2..]).zip(layout::frame_files(index)) {
            if *got != want {
                return Err(RecordingError::Table {
                    path: path.to_owned(),
                    line: *line,
                    reason: format!("field `{name}` = {got:?}, expected {want:?}"),
                });
            }
        }
        frames.push(FrameRow { index, t });
    }
    Ok(frames)
}

/// A quaternion read from a file: kept bit for bit when it is unit to f32 precision (so a round
/// trip is exact), renormalised otherwise.
pub(crate) fn unit_quaternion([x, y, z, w]: [f32; 4]) -> UnitQuaternion {
    let q = nalgebra::Quaternion::new(w, x, y, z);
    if (q.norm() - 1.0).abs() <= 4.0 * f32::EPSILON {
        UnitQuaternion::new_unchecked(q)
    } else {
        UnitQuaternion::new_normalize(q)
    }
}

pub(crate) fn pose_row(pose: &StampedPose) -> String {
    let p = pose.world_from_rig.translation.vector;
    let q = pose.world_from_rig.rotation.quaternion();
    format!("{},{},{},{},{},{},{},{}\n", pose.t, p.x, p.y, p.z, q.i, q.j, q.k, q.w)
}

pub(crate) fn frame_row(index: u64, t: f64) -> String {
    let [rgb, depth, semantic] = layout::frame_files(index);
    format!("{index},{t},{rgb},{depth},{semantic}\n")
}
