//! Reading the text of motion files. BVH, ASF, AMC and CSV declare no
//! encoding, and real files are not all UTF-8 (HDM05's ASF/AMC comments are
//! latin-1): a file is read as bytes and decoded as UTF-8 when it is valid
//! UTF-8, else as latin-1 (every byte is one character, so nothing fails; the
//! keywords and numbers these formats use are ASCII either way).

use crate::error::{Error, Result};
use std::path::Path;

/// The largest motion text file read (1 GiB): the readers hold the text and
/// its numbers in memory, so a file past this is refused before it is read.
pub const MAX_TEXT_BYTES: u64 = 1 << 30;

/// The text of `path`, UTF-8 or else latin-1.
///
/// # Errors
/// When the file cannot be read or is larger than [`MAX_TEXT_BYTES`].
pub fn read_text(path: &Path) -> Result<String> {
    let io = |err| Error::Io {
        path: path.to_path_buf(),
        err,
    };
    let len = std::fs::metadata(path).map_err(io)?.len();
    if len > MAX_TEXT_BYTES {
        return Err(Error::Parse {
            path: path.to_path_buf(),
            position: "file size".into(),
            msg: format!(
                "{len} bytes; motion text files are read whole and may be at most {MAX_TEXT_BYTES} bytes (split the clip)"
            ),
        });
    }
    let bytes = std::fs::read(path).map_err(io)?;
    Ok(decode(bytes))
}

/// UTF-8 when valid, else latin-1.
pub fn decode(bytes: Vec<u8>) -> String {
    match String::from_utf8(bytes) {
        Ok(s) => s,
        Err(e) => e.into_bytes().iter().map(|&b| b as char).collect(),
    }
}
