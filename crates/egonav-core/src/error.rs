/// Errors of the core types: inconsistent sizes, invalid values, non-monotonic time.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum CoreError {
    /// A buffer's length does not match the image size it claims.
    #[error("{what}: expected {expected} elements for a {width}x{height} image, got {actual}")]
    BufferSize {
        /// Which buffer.
        what: &'static str,
        /// Image width in pixels.
        width: u32,
        /// Image height in pixels.
        height: u32,
        /// Expected element count.
        expected: usize,
        /// Actual element count.
        actual: usize,
    },
    /// A value is outside its valid range.
    #[error("invalid {what}: {value}")]
    InvalidValue {
        /// Which value.
        what: &'static str,
        /// The offending value, formatted.
        value: String,
    },
    /// Time stamps must increase strictly.
    #[error("time stamps must increase: entry {index} has t = {t} s after t = {previous} s")]
    NonMonotonicTime {
        /// Index of the offending entry.
        index: usize,
        /// Its time stamp.
        t: f64,
        /// The preceding time stamp.
        previous: f64,
    },
    /// A trajectory tensor has the wrong shape.
    #[error("trajectory tensor must have 9 columns per step: got {len} values")]
    TrajectoryShape {
        /// Number of values given.
        len: usize,
    },
}

/// Result alias of this crate.
pub type Result<T, E = CoreError> = std::result::Result<T, E>;
