//! Driver noise: Vulkan drivers and layers print to the process's stderr from
//! C while adapters are probed (Mesa's device-select layer: `error:
//! XDG_RUNTIME_DIR is invalid or not set` on a machine without a desktop
//! session; lavapipe: `WARNING: lavapipe is not a conformant vulkan
//! implementation`). None of it is ours to report, and it reads like our
//! errors, so the probe runs with stderr sent to /dev/null unless `--verbose`.
//! Errors of the probe itself come back as `Result`s and are still shown.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;

static VERBOSE: AtomicBool = AtomicBool::new(false);
/// One silenced section at a time: two overlapping ones would restore each other's /dev/null.
static SILENCING: Mutex<()> = Mutex::new(());

/// Show the drivers' own messages during the probe (`--verbose`).
pub fn set_verbose(on: bool) {
    VERBOSE.store(on, Ordering::Relaxed);
}

/// Whether `--verbose` was given.
pub fn verbose() -> bool {
    VERBOSE.load(Ordering::Relaxed)
}

/// Run `f` with file descriptor 2 pointed at /dev/null (unless verbose), restored after.
pub(crate) fn quietly<T>(f: impl FnOnce() -> T) -> T {
    if verbose() {
        return f();
    }
    #[cfg(unix)]
    {
        use std::io::Write;
        use std::os::fd::AsRawFd;
        let _lock = SILENCING.lock().unwrap_or_else(|e| e.into_inner());
        let _ = std::io::stderr().flush();
        let Ok(null) = std::fs::OpenOptions::new().write(true).open("/dev/null") else {
            return f();
        };
        // SAFETY: dup/dup2/close on descriptor 2 and on descriptors this
        // function owns; `saved` is restored onto 2 before it is closed.
        let saved = unsafe { libc::dup(2) };
        if saved < 0 || unsafe { libc::dup2(null.as_raw_fd(), 2) } < 0 {
            if saved >= 0 {
                unsafe { libc::close(saved) };
            }
            return f();
        }
        struct Restore(i32);
        impl Drop for Restore {
            fn drop(&mut self) {
                // SAFETY: as above.
                unsafe {
                    libc::dup2(self.0, 2);
                    libc::close(self.0);
                }
            }
        }
        let _restore = Restore(saved);
        f()
    }
    #[cfg(not(unix))]
    {
        f()
    }
}
