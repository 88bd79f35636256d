//! Files written atomically: under a temporary name beside the target
//! (`<name>.tmp<PID>`), then synced and renamed, so a crash never leaves a
//! half-written file under the real name. Temporaries do not pile up:
//!
//! - on an error or a panic, the dropped [`AtomicFile`] removes its temporary;
//! - on Ctrl-C, SIGTERM or SIGHUP, the hook that [`cleanup_on_signal`]
//!   installs removes every live temporary of the process before it exits;
//! - after a kill that no hook sees (SIGKILL, a power cut), the next
//!   [`AtomicFile::create`] for the same target deletes the temporaries beside
//!   it whose process is gone.

use crate::error::{Error, Result};
use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard};

/// The temporaries this process is writing, by [`AtomicFile`] id.
static LIVE: Mutex<Vec<(u64, PathBuf)>> = Mutex::new(Vec::new());
static NEXT_ID: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

fn live() -> MutexGuard<'static, Vec<(u64, PathBuf)>> {
    LIVE.lock().unwrap_or_else(|p| p.into_inner())
}

/// Install a Ctrl-C / SIGTERM / SIGHUP hook that removes the live temporary
/// files and exits with status 130. Call it once, early, from a program
/// (the `sta-tfm` binary does); a library never installs it by itself.
///
/// # Errors
/// When another handler is already installed.
pub fn cleanup_on_signal() -> Result<()> {
    ctrlc::set_handler(|| {
        // The lock is kept until exit: no temporary can be created after this.
        let mut l = live();
        let n = l.len();
        for (_, tmp) in l.drain(..) {
            let _ = std::fs::remove_file(&tmp);
        }
        if n > 0 {
            eprintln!("interrupted: removed {n} unfinished output file(s)");
        }
        std::process::exit(130);
    })
    .map_err(|e| Error::Invalid(format!("cannot install the signal hook: {e}")))
}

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
    path: PathBuf,
    tmp: PathBuf,
    id: u64,
    w: Option<std::io::BufWriter<std::fs::File>>,
}

/// Whether process `pid` exists (conservatively true where that cannot be told).
fn alive(pid: u32) -> bool {
    if pid == 0 {
        return true;
    }
    if Path::new("/proc/self").exists() {
        return Path::new("/proc").join(pid.to_string()).exists();
    }
    if cfg!(unix) {
        return std::process::Command::new("kill")
            .args(["-0", &pid.to_string()])
            .stderr(std::process::Stdio::null())
            .status()
            .map_or(true, |s| s.success());
    }
    true
}

/// Delete `<name>.tmp<PID>` files beside `path` left by processes that are gone.
fn remove_stale(path: &Path) {
    let (Some(dir), Some(name)) = (path.parent(), path.file_name()) else {
        return;
    };
    let dir = if dir.as_os_str().is_empty() {
        Path::new(".")
    } else {
        dir
    };
    let mut prefix = name.to_owned();
    prefix.push(".tmp");
    let prefix = prefix.to_string_lossy().into_owned();
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let me = std::process::id();
    for e in entries.flatten() {
        let f = e.file_name();
        let Some(pid) = f
            .to_str()
            .and_then(|f| f.strip_prefix(&prefix))
            .filter(|d| !d.is_empty() && d.bytes().all(|b| b.is_ascii_digit()))
            .and_then(|d| d.parse::<u32>().ok())
        else {
            continue;
        };
        if pid != me && !alive(pid) {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

impl AtomicFile {
    /// Start writing `path` (its folder is created); stale temporaries of
    /// `path` from dead processes are removed first.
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
        remove_stale(path);
        let mut tmp = path.as_os_str().to_owned();
        tmp.push(format!(".tmp{}", std::process::id()));
        let tmp = PathBuf::from(tmp);
        let id = NEXT_ID.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        // Created and registered under the lock, so the signal hook sees it.
        let mut l = live();
        let f = std::fs::File::create(&tmp).map_err(io)?;
        l.push((id, tmp.clone()));
        Ok(AtomicFile {
            path: path.to_path_buf(),
            tmp,
            id,
            w: Some(std::io::BufWriter::with_capacity(1 << 16, f)),
        })
    }

    /// The temporary file being written.
    pub fn temp_path(&self) -> &Path {
        &self.tmp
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
        let r = w
            .into_inner()
            .map_err(|e| io(e.into_error()))
            .and_then(|f| f.sync_all().map_err(io));
        let mut l = live();
        let r = r.and_then(|()| std::fs::rename(&self.tmp, &self.path).map_err(io));
        if r.is_err() {
            let _ = std::fs::remove_file(&self.tmp);
        }
        l.retain(|(id, _)| *id != self.id);
        r
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if let Some(w) = self.w.take() {
            drop(w);
            let mut l = live();
            let _ = std::fs::remove_file(&self.tmp);
            l.retain(|(id, _)| *id != self.id);
        }
    }
}
