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

impl Error {
    pub(crate) fn shape(op: &'static str, msg: impl Into<String>) -> Self {
        Error::Shape {
            op,
            msg: msg.into(),
        }
    }
}
