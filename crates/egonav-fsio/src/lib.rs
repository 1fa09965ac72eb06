//! Crash-safe file writes, written once: every file a command reports as written goes through
//! [`write_atomic`], so a reader (or a resumed run) sees the old bytes or the new ones, never half.
//!
//! The one guarantee: the bytes go to [`temp_path`] (`FILE.tmp` beside the file), the temporary
//! file is fsynced, renamed over the file, and the folder is fsynced, so the rename survives a
//! power cut, not only a crash of the process. Where a file system cannot fsync a folder (it says
//! so with `EINVAL` or "unsupported"), the rename alone stands, which is still atomic.
//!
//! Invariant: depends on no other egonav crate and only on std's file system; no global state.

#![forbid(unsafe_code)]

use std::fs::File;
use std::io::{ErrorKind, Write as _};
use std::path::{Path, PathBuf};

/// A failed write, naming the file the failing step touched (the temporary file, the target or
/// its folder).
#[derive(Debug, thiserror::Error)]
#[error("{}: {source}", path.display())]
pub struct WriteError {
    /// The file or folder.
    pub path: PathBuf,
    /// The cause.
    #[source]
    pub source: std::io::Error,
}

fn at(path: &Path) -> impl FnOnce(std::io::Error) -> WriteError + '_ {
    move |source| WriteError { path: path.to_path_buf(), source }
}

/// Where [`write_atomic`] puts the bytes before the rename: `FILE.tmp` beside `path`. A run that
/// resumes after a crash may find one and remove it.
pub fn temp_path(path: &Path) -> PathBuf {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    PathBuf::from(tmp)
}

/// Writes `bytes` to `path` atomically and durably: the folder is created if missing, then
/// [`temp_path`], fsync, rename, fsync of the folder.
pub fn write_atomic(path: &Path, bytes: &(impl AsRef<[u8]> + ?Sized)) -> Result<(), WriteError> {
    write(path, bytes.as_ref(), true)
}

/// [`write_atomic`] without the two fsyncs: atomic against a crash of the process, not a power
/// cut. Only for callers whose user opted out of durability (`egonav record --no-sync`, tests).
pub fn write_atomic_unsynced(path: &Path, bytes: &(impl AsRef<[u8]> + ?Sized)) -> Result<(), WriteError> {
    write(path, bytes.as_ref(), false)
}

fn write(path: &Path, bytes: &[u8], sync: bool) -> Result<(), WriteError> {
    let dir = folder(path);
    std::fs::create_dir_all(dir).map_err(at(dir))?;
    let tmp = temp_path(path);
    let mut file = File::create(&tmp).map_err(at(&tmp))?;
    file.write_all(bytes).map_err(at(&tmp))?;
    if sync {
        file.sync_all().map_err(at(&tmp))?;
    }
    drop(file);
    std::fs::rename(&tmp, path).map_err(at(path))?;
    if sync {
        sync_dir(dir)?;
    }
    Ok(())
}

/// The folder holding `path` (`.` for a bare file name).
fn folder(path: &Path) -> &Path {
    path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."))
}

/// Fsyncs a folder, so the renames and creations inside it are durable. A file system that cannot
/// fsync folders is not an error (see the crate doc).
pub fn sync_dir(dir: &Path) -> Result<(), WriteError> {
    match File::open(dir).and_then(|d| d.sync_all()) {
        Err(e) if !matches!(e.kind(), ErrorKind::Unsupported | ErrorKind::InvalidInput) => {
            Err(WriteError { path: dir.to_path_buf(), source: e })
        }
        _ => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_replaces_and_leaves_no_temporary_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sub/report.json");
        write_atomic(&path, "one").unwrap();
        write_atomic(&path, b"two").unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "two");
        assert!(!temp_path(&path).exists());
        write_atomic_unsynced(&path, "three").unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "three");
        assert_eq!(temp_path(Path::new("a/b.png")), Path::new("a/b.png.tmp"));
    }

    #[test]
    fn an_error_names_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let blocker = dir.path().join("file");
        std::fs::write(&blocker, "x").unwrap();
        let e = write_atomic(&blocker.join("inside.json"), "y").unwrap_err();
        assert!(e.to_string().contains("file"), "{e}");
    }
}
