//! Atomic output files leave no temporaries behind: on an error, on
//! SIGTERM/SIGINT (the signal hook), and after a SIGKILL (the next writer of
//! the same target removes the dead process's temporary). The killed writers
//! are child processes running this test binary's `child_writer` helper.

use sta_tfm::io::AtomicFile;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sta-atomic-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn temporaries(d: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(d)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(".tmp"))
        .collect();
    v.sort();
    v
}

/// Start a child that opens an AtomicFile on `target` and waits; returns
/// once its temporary exists.
fn start_writer(target: &Path) -> Child {
    let child = Command::new(std::env::current_exe().unwrap())
        .args([
            "--ignored",
            "--exact",
            "child_writer",
            "--nocapture",
            "--test-threads=1",
        ])
        .env("STA_TFM_ATOMIC_CHILD", target)
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let tmp = PathBuf::from(format!("{}.tmp{}", target.display(), child.id()));
    let t0 = Instant::now();
    while !tmp.exists() {
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "the child never created {}",
            tmp.display()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    child
}

/// Helper process (run by the tests above, not on its own): hold an
/// uncommitted AtomicFile with the signal hook installed.
#[test]
#[ignore = "helper process for the atomic-file tests"]
fn child_writer() {
    let Some(target) = std::env::var_os("STA_TFM_ATOMIC_CHILD") else {
        return;
    };
    sta_tfm::io::atomic::cleanup_on_signal().unwrap();
    let mut f = AtomicFile::create(Path::new(&target)).unwrap();
    f.write_all(b"partial").unwrap();
    std::thread::sleep(Duration::from_secs(120));
    drop(f);
}

#[test]
fn an_error_leaves_the_target_and_no_temporary() {
    let d = dir("error");
    let target = d.join("out.json");
    std::fs::write(&target, "old").unwrap();
    {
        let mut f = AtomicFile::create(&target).unwrap();
        f.write_all(b"new, unfinished").unwrap();
        assert!(f.temp_path().exists());
        // Dropped without commit, as on an error path.
    }
    assert_eq!(std::fs::read_to_string(&target).unwrap(), "old");
    assert!(temporaries(&d).is_empty(), "{:?}", temporaries(&d));
    let _ = std::fs::remove_dir_all(&d);
}

#[cfg(unix)]
#[test]
fn sigterm_and_sigint_remove_the_live_temporary() {
    for sig in ["-TERM", "-INT"] {
        let d = dir(&sig[1..]);
        let target = d.join("poses.json");
        let mut child = start_writer(&target);
        let ok = Command::new("kill")
            .args([sig, &child.id().to_string()])
            .status()
            .unwrap();
        assert!(ok.success());
        let status = child.wait().unwrap();
        assert_eq!(status.code(), Some(130), "{sig}: {status:?}");
        assert!(temporaries(&d).is_empty(), "{sig}: {:?}", temporaries(&d));
        assert!(!target.exists());
        let _ = std::fs::remove_dir_all(&d);
    }
}

#[test]
fn the_next_writer_removes_a_killed_writers_temporary() {
    let d = dir("kill");
    let target = d.join("latest.safetensors");
    let mut child = start_writer(&target);
    let pid = child.id();
    child.kill().unwrap(); // SIGKILL: no hook runs
    child.wait().unwrap();
    let stale = format!("latest.safetensors.tmp{pid}");
    assert_eq!(temporaries(&d), std::slice::from_ref(&stale));
    // A temporary of another target and one of a live process (this one) stay.
    let other = d.join(format!("loss_curve.png.tmp{pid}"));
    std::fs::write(&other, "x").unwrap();
    let mine = d.join(format!("latest.safetensors.tmp{}", std::process::id()));
    let f = AtomicFile::create(&target).unwrap();
    assert!(mine.exists());
    assert!(
        !d.join(&stale).exists(),
        "stale temporary kept: {:?}",
        temporaries(&d)
    );
    assert!(other.exists());
    f.commit().unwrap();
    assert!(target.exists());
    assert_eq!(temporaries(&d), [format!("loss_curve.png.tmp{pid}")]);
    let _ = std::fs::remove_dir_all(&d);
}
