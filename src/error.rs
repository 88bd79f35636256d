//! The library's one error type. Every message names the operation, the file
//! or tensor, and the shapes or values involved.

use std::path::PathBuf;

/// Errors a user can cause (bad files, flags, shapes, devices).
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A tensor shape does not fit the operation.
    #[error("{op}: {msg}")]
    Shape { op: &'static str, msg: String },
    /// The GPU could not be initialised or a GPU operation failed.
    #[error("gpu: {0}")]
    Gpu(String),
    /// A file could not be parsed; `position` says where (line, tensor name, ...).
    #[error("{path}: {position}: {msg}")]
    Parse {
        path: PathBuf,
        position: String,
        msg: String,
    },
    /// Reading or writing a file failed.
    #[error("{path}: {err}")]
    Io { path: PathBuf, err: std::io::Error },
    /// A flag or configuration value is invalid.
    #[error("invalid argument: {0}")]
    Invalid(String),
}

/// Result alias used across the crate.
pub type Result<T> = std::result::Result<T, Error>;

/// What kind of failure an [`Error`] is, for callers that react differently
/// (the command line's exit status: [`crate::cli::exit`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ErrorClass {
    /// The input is at fault: a file missing, unreadable or malformed, or a
    /// value (flag, configuration, data) that does not fit.
    Input,
    /// The engine is at fault: a shape mismatch inside it, or a GPU failure.
    Internal,
}

impl Error {
    /// Whether the input or the engine is at fault.
    pub fn class(&self) -> ErrorClass {
        match self {
            Error::Parse { .. } | Error::Io { .. } | Error::Invalid(_) => ErrorClass::Input,
            Error::Shape { .. } | Error::Gpu(_) => ErrorClass::Internal,
        }
    }

    pub(crate) fn shape(op: &'static str, msg: impl Into<String>) -> Self {
        Error::Shape {
            op,
            msg: msg.into(),
        }
    }
}
