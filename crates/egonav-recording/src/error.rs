use std::path::PathBuf;

/// Everything that can be wrong with a recording; each error names the file and, where there is
/// one, the field or line and the value.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    /// An I/O error on a file.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// A manifest field has a value this reader does not accept.
    #[error("{path}: field `{field}` = {value}: {reason}")]
    Manifest {
        /// The manifest file.
        path: PathBuf,
        /// The field, dotted.
        field: String,
        /// The value found.
        value: String,
        /// What was expected.
        reason: String,
    },
    /// A table row is malformed.
    #[error("{path}:{line}: {reason}")]
    Table {
        /// The table file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        reason: String,
    },
    /// Time stamps must increase strictly.
    #[error("{path}:{line}: time stamp t = {t} s does not follow t = {previous} s")]
    NonMonotonic {
        /// The table file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// The offending stamp.
        t: f64,
        /// The preceding stamp.
        previous: f64,
    },
    /// An image is missing, truncated, corrupt, or does not match the manifest.
    #[error("{path}: {reason}")]
    Image {
        /// The image file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The recording was not finished (its writer crashed or is still running).
    #[error(
        "{path}: recording is not finished (`complete` is false); read its complete rows with \
         open_unfinished, or resume it"
    )]
    Unfinished {
        /// The manifest file.
        path: PathBuf,
    },
    /// A value handed to the writer is invalid.
    #[error("{path}: {reason}")]
    InvalidInput {
        /// The recording directory.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
}

/// Result alias of this crate.
pub type Result<T, E = RecordingError> = std::result::Result<T, E>;

pub(crate) fn io(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> RecordingError {
    let path = path.into();
    move |source| RecordingError::Io { path, source }
}
