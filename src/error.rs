//! The library's error type: each variant says what kind of failure it was and carries the
//! detail a user needs to fix it (the file, the field and the value at fault).

use std::path::{Path, PathBuf};

/// Everything that can go wrong in flat360's library code.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A parameter (command-line option or configuration field) has a value that cannot work.
    #[error("{field} = {value}: {reason}")]
    Parameter {
        /// The option or field, as the user wrote it.
        field: String,
        /// The value given.
        value: String,
        /// Why it is refused.
        reason: String,
    },
    /// A configuration file that cannot be read as the schema requires.
    #[error("{path}: {reason}")]
    Config {
        /// The configuration file.
        path: PathBuf,
        /// What is wrong, with its place in the file.
        reason: String,
    },
    /// An input that cannot be decoded.
    #[error("{path}: cannot decode: {reason}")]
    Decode {
        /// The input file.
        path: PathBuf,
        /// What the decoder reported.
        reason: String,
    },
    /// An output that cannot be encoded or written.
    #[error("{path}: cannot write: {reason}")]
    Encode {
        /// The output file.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// A file system operation failed.
    #[error("{path}: {source}")]
    Io {
        /// The file concerned.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// Work that was done only in part (a recording damaged in the middle): what could be
    /// decoded was processed and recorded.
    #[error("{path}: incomplete: {reason}")]
    Incomplete {
        /// The input.
        path: PathBuf,
        /// What was missed, with frame numbers.
        reason: String,
    },
    /// A request beyond what flat360 supports (sizes, formats).
    #[error("{0}")]
    Unsupported(String),
}

/// Shorthand for results with [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// A [`Error::Parameter`] from displayable parts.
    pub fn param(field: impl Into<String>, value: impl std::fmt::Display, reason: impl Into<String>) -> Self {
        Error::Parameter { field: field.into(), value: value.to_string(), reason: reason.into() }
    }

    /// An [`Error::Io`] for `path`.
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        Error::Io { path: path.to_path_buf(), source }
    }

    /// Prefixes a parameter's field name with its context (for example the camera's name).
    pub fn in_context(self, context: &str) -> Self {
        match self {
            Error::Parameter { field, value, reason } => {
                Error::Parameter { field: format!("{context}{field}"), value, reason }
            }
            other => other,
        }
    }
}
