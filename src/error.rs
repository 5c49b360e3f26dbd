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
        /// What is wrong with it, in words.
        reason: String,
        /// The decoder's own error, where there is one.
        #[source]
        source: Option<BoxError>,
    },
    /// An output that cannot be encoded or written.
    #[error("{path}: cannot write: {reason}")]
    Encode {
        /// The output file.
        path: PathBuf,
        /// What went wrong, in words.
        reason: String,
        /// The encoder's or the system's own error, where there is one.
        #[source]
        source: Option<BoxError>,
    },
    /// A file system operation failed (a missing file says "not found").
    #[error("{path}: {}", io_words(source))]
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
    /// The operating system refused something the program needs (threads, signals, randomness).
    #[error("{what}: {source}")]
    System {
        /// What was asked for.
        what: String,
        /// The system's error.
        source: std::io::Error,
    },
    /// A stage of flat360 itself failed (a worker thread stopped, a lock was poisoned): a bug,
    /// not a problem with the input; what was recorded before it stays valid.
    #[error("internal error: {0}")]
    Internal(String),
    /// A request beyond what flat360 supports (formats, channel counts, codecs).
    #[error("{0}")]
    Unsupported(String),
}

/// The underlying error of a decoder, encoder or library.
pub type BoxError = Box<dyn std::error::Error + Send + Sync + 'static>;

fn io_words(e: &std::io::Error) -> String {
    match e.kind() {
        std::io::ErrorKind::NotFound => "not found".into(),
        _ => e.to_string(),
    }
}

/// Shorthand for results with [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// True when `words` (an error told as text, as FFmpeg's are) say the disk or quota was full.
pub fn out_of_space_words(words: &str) -> bool {
    words.contains("No space left on device") || words.contains("Disk quota exceeded")
}

impl Error {
    /// A [`Error::Parameter`] from displayable parts.
    pub fn param(field: impl Into<String>, value: impl std::fmt::Display, reason: impl Into<String>) -> Self {
        Error::Parameter { field: field.into(), value: value.to_string(), reason: reason.into() }
    }

    /// An [`Error::Io`] for `path`.
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        Error::Io { path: path.to_path_buf(), source }
    }

    /// An [`Error::Decode`] without an underlying error.
    pub fn decode(path: impl Into<PathBuf>, reason: impl Into<String>) -> Self {
        Error::Decode { path: path.into(), reason: reason.into(), source: None }
    }

    /// An [`Error::Decode`] that keeps the decoder's error as its source.
    pub fn decode_from(
        path: impl Into<PathBuf>,
        reason: impl Into<String>,
        source: impl std::error::Error + Send + Sync + 'static,
    ) -> Self {
        let reason = format!("{}: {source}", reason.into());
        Error::Decode { path: path.into(), reason, source: Some(Box::new(source)) }
    }

    /// An [`Error::Encode`] without an underlying error.
    pub fn encode(path: impl Into<PathBuf>, reason: impl Into<String>) -> Self {
        Error::Encode { path: path.into(), reason: reason.into(), source: None }
    }

    /// An [`Error::Encode`] that keeps the encoder's or the system's error as its source.
    pub fn encode_from(
        path: impl Into<PathBuf>,
        reason: impl Into<String>,
        source: impl std::error::Error + Send + Sync + 'static,
    ) -> Self {
        let reason = format!("{}: {source}", reason.into());
        Error::Encode { path: path.into(), reason, source: Some(Box::new(source)) }
    }

    /// An [`Error::System`].
    pub fn system(what: impl Into<String>, source: std::io::Error) -> Self {
        Error::System { what: what.into(), source }
    }

    /// True when the failure was a full disk or an exhausted quota, seen in the error or any
    /// error it came from (or, for errors that arrive as text from FFmpeg, in its words): a
    /// reason to pause and try again when space returns, not a fault of the input.
    pub fn out_of_space(&self) -> bool {
        use std::io::ErrorKind::{QuotaExceeded, StorageFull};
        let mut cur: Option<&(dyn std::error::Error + 'static)> = Some(self);
        while let Some(e) = cur {
            if let Some(io) = e.downcast_ref::<std::io::Error>() {
                if matches!(io.kind(), StorageFull | QuotaExceeded) {
                    return true;
                }
            }
            cur = e.source();
        }
        out_of_space_words(&self.to_string())
    }

    /// The same failure told again with `context` (one error can answer several waiting
    /// callers): the path and the kind of an I/O error are kept, so [`Error::out_of_space`]
    /// still sees a full disk.
    pub fn again(&self, context: &str) -> Self {
        match self {
            Error::Io { path, source } => {
                Error::io(path, std::io::Error::new(source.kind(), format!("{context}: {source}")))
            }
            Error::System { what, source } => {
                Error::system(what.clone(), std::io::Error::new(source.kind(), format!("{context}: {source}")))
            }
            other => Error::Internal(format!("{context}: {other}")),
        }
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
