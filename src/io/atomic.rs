//! Files written atomically: under a temporary name beside the target, then
//! synced and renamed, so a crash never leaves a half-written file under the
//! real name.

use crate::error::{Error, Result};
use std::path::Path;

/// Write bytes to `path` through a temporary file in the same folder and a rename.
///
/// # Errors
/// When writing or renaming fails.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let mut f = AtomicFile::create(path)?;
    f.write_all(bytes)?;
    f.commit()
}

/// A file written in pieces under a temporary name beside `path` and renamed
/// onto it by [`AtomicFile::commit`]; dropped uncommitted (an error, a panic),
/// the temporary file is removed and `path` is left as it was.
#[derive(Debug)]
pub struct AtomicFile {
    path: std::path::PathBuf,
    tmp: std::path::PathBuf,
    w: Option<std::io::BufWriter<std::fs::File>>,
}

impl AtomicFile {
    /// Start writing `path` (its folder is created).
    ///
    /// # Errors
    /// When the folder or the temporary file cannot be created.
    pub fn create(path: &Path) -> Result<AtomicFile> {
        let io = |source| Error::Io {
            path: path.to_path_buf(),
            err: source,
        };
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
        let mut tmp = path.as_os_str().to_owned();
        tmp.push(format!(".tmp{}", std::process::id()));
        let tmp = std::path::PathBuf::from(tmp);
        let f = std::fs::File::create(&tmp).map_err(io)?;
        Ok(AtomicFile {
            path: path.to_path_buf(),
            tmp,
            w: Some(std::io::BufWriter::with_capacity(1 << 16, f)),
        })
    }

    /// Append bytes.
    ///
    /// # Errors
    /// On a write failure.
    pub fn write_all(&mut self, bytes: &[u8]) -> Result<()> {
        use std::io::Write;
        let w = self.w.as_mut().expect("AtomicFile used after commit");
        w.write_all(bytes).map_err(|err| Error::Io {
            path: self.path.clone(),
            err,
        })
    }

    /// Flush, sync and rename onto the final path.
    ///
    /// # Errors
    /// When flushing, syncing or renaming fails (the temporary file is then removed).
    pub fn commit(mut self) -> Result<()> {
        let io = |err| Error::Io {
            path: self.path.clone(),
            err,
        };
        let w = self.w.take().expect("AtomicFile committed twice");
        let f = w.into_inner().map_err(|e| io(e.into_error()))?;
        f.sync_all().map_err(io)?;
        drop(f);
        let r = std::fs::rename(&self.tmp, &self.path).map_err(io);
        if r.is_err() {
            let _ = std::fs::remove_file(&self.tmp);
        }
        r
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if self.w.take().is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}
