//! A run's logs in its output folder: `steps.csv` (one row per optimizer
//! step), `log.jsonl` (one [`EpochLog`] per epoch, rewritten atomically),
//! `epochs.csv` (the same per epoch as a table: losses, the synthetic
//! validation, each check's score, the selection score, which was best),
//! `loss_curve.png` drawn from steps and epochs and `val_curve.png` (the
//! synthetic validation and each check, mm, per epoch). On resume both logs are cut back to the
//! checkpoint, so rows a stopped run wrote after it are not repeated.

use crate::error::{Error, Result};
use crate::train::select::{self, CheckScore};
use std::io::Write;
use std::path::{Path, PathBuf};

/// One epoch's log line.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct EpochLog {
    pub epoch: usize,
    pub step: u64,
    pub train_loss: f64,
    pub val_loss: f64,
    pub val_p_mpjpe_mm: f64,
    pub val_mpjpe_mm: f64,
    pub lr: f32,
    pub seconds: f64,
    /// The process's CPU time over the same span as `seconds` (user + system, all
    /// threads; [`process_cpu_seconds`]); None where the platform does not say, and
    /// in logs from before it was recorded.
    #[serde(default)]
    pub cpu_seconds: Option<f64>,
    pub windows_per_second: f64,
    /// The checks beside the synthetic validation (the real samples).
    #[serde(default)]
    pub checks: Vec<CheckScore>,
    /// What `best` is chosen by, this epoch ([`select::score`]; None when
    /// there was nothing to score: no validation windows and no checks).
    #[serde(default)]
    pub score_mm: Option<f64>,
    /// Whether this epoch's model became `best.safetensors`.
    #[serde(default)]
    pub best: bool,
    /// The run's target yaw (`TrainConfig::target_yaw`): with `free`, val_loss and
    /// val_mpjpe_mm are after each window's best yaw (logs from before it: anchored).
    #[serde(default)]
    pub target_yaw: crate::model::batch::TargetYaw,
}

/// The CPU time this process has used so far, in seconds: user + system time
/// of all its threads (`getrusage(RUSAGE_SELF)`), the figure a training budget
/// is counted in on a shared machine, where wall time depends on what else runs.
/// None on platforms without `getrusage`.
pub fn process_cpu_seconds() -> Option<f64> {
    #[cfg(unix)]
    {
        let mut u = std::mem::MaybeUninit::<libc::rusage>::zeroed();
        // SAFETY: getrusage writes a whole rusage into the pointer it is given.
        if unsafe { libc::getrusage(libc::RUSAGE_SELF, u.as_mut_ptr()) } != 0 {
            return None;
        }
        // SAFETY: initialised above (zeroed, then filled by a successful call).
        let u = unsafe { u.assume_init() };
        let secs = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
        Some(secs(u.ru_utime) + secs(u.ru_stime))
    }
    #[cfg(not(unix))]
    {
        None
    }
}

/// `steps.csv`: step, epoch (from 1), loss, learning rate.
#[derive(Debug)]
pub struct StepLog {
    file: std::fs::File,
    path: PathBuf,
}

impl StepLog {
    /// A fresh log (`resume_step` None), or the existing one cut back to its
    /// header and the rows of steps up to `resume_step`, the checkpoint's step.
    ///
    /// # Errors
    /// When the file cannot be read or written.
    pub fn open(path: &Path, resume_step: Option<u64>) -> Result<StepLog> {
        let io = |err| Error::Io {
            path: path.to_path_buf(),
            err,
        };
        let mut kept = String::from("step,epoch,loss,lr\n");
        if let Some(last) = resume_step {
            let old = match std::fs::read_to_string(path) {
                Ok(s) => s,
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
                Err(e) => return Err(io(e)),
            };
            for line in old.lines().skip(1) {
                let step = line.split(',').next().and_then(|s| s.parse::<u64>().ok());
                if step.is_some_and(|s| s <= last) {
                    kept.push_str(line);
                    kept.push('\n');
                }
            }
        }
        crate::io::write_atomic(path, kept.as_bytes())?;
        let file = std::fs::OpenOptions::new()
            .append(true)
            .open(path)
            .map_err(io)?;
        Ok(StepLog {
            file,
            path: path.to_path_buf(),
        })
    }

    /// Append one step's row.
    ///
    /// # Errors
    /// When the write fails.
    pub fn row(&mut self, step: u64, epoch: usize, loss: f32, lr: f32) -> Result<()> {
        writeln!(self.file, "{step},{epoch},{loss},{lr}").map_err(|err| Error::Io {
            path: self.path.clone(),
            err,
        })
    }
}

/// The epochs of `log.jsonl` in `dir` before `epoch` (those a resumed run keeps).
pub fn epochs_before(dir: &Path, epoch: usize) -> Vec<EpochLog> {
    read_log(&dir.join("log.jsonl"))
        .into_iter()
        .filter(|l| l.epoch < epoch)
        .collect()
}

/// Rewrite `log.jsonl` in `dir` (atomically) and redraw the loss curve.
///
/// # Errors
/// When the log cannot be written (a picture that cannot be drawn is skipped).
pub fn write_epochs(dir: &Path, log: &[EpochLog]) -> Result<()> {
    let lines: String = log
        .iter()
        .map(|l| serde_json::to_string(l).unwrap() + "\n")
        .collect();
    crate::io::write_atomic(&dir.join("log.jsonl"), lines.as_bytes())?;
    crate::io::write_atomic(&dir.join("epochs.csv"), epochs_csv(log).as_bytes())?;
    let _ = plot_losses(dir);
    let _ = plot_errors(dir, log);
    Ok(())
}

/// `epochs.csv`: one row per epoch; a column per check, named by the checks of the first epoch.
fn epochs_csv(log: &[EpochLog]) -> String {
    let names: Vec<&str> = log
        .first()
        .map(|l| l.checks.iter().map(|c| c.name.as_str()).collect())
        .unwrap_or_default();
    let mut s = String::from("epoch,step,train_loss,val_loss,val_p_mpjpe_mm,val_mpjpe_mm");
    for n in &names {
        s.push_str(&format!(",{n}_mm"));
    }
    s.push_str(",score_mm,best,seconds,cpu_seconds\n");
    for l in log {
        s.push_str(&format!(
            "{},{},{},{},{},{}",
            l.epoch + 1,
            l.step,
            l.train_loss,
            l.val_loss,
            l.val_p_mpjpe_mm,
            l.val_mpjpe_mm
        ));
        for n in &names {
            let v = l
                .checks
                .iter()
                .find(|c| c.name == *n)
                .map_or(f64::NAN, |c| c.mm);
            s.push_str(&format!(",{v}"));
        }
        s.push_str(&format!(
            ",{},{},{},{}\n",
            l.score_mm.unwrap_or(f64::NAN),
            u8::from(l.best),
            l.seconds,
            l.cpu_seconds.unwrap_or(f64::NAN)
        ));
    }
    s
}

/// Draw `val_curve.png`: the synthetic validation P-MPJPE and each check per epoch (mm).
///
/// # Errors
/// When the picture cannot be written.
pub fn plot_errors(dir: &Path, log: &[EpochLog]) -> Result<()> {
    let colours = [
        crate::viz::ORANGE,
        crate::viz::BLUE,
        crate::viz::GREEN,
        crate::viz::RED,
        crate::viz::GREY,
    ];
    let mut names: Vec<&str> = Vec::new();
    for c in log.iter().flat_map(|l| &l.checks) {
        if !names.contains(&c.name.as_str()) {
            names.push(&c.name);
        }
    }
    let labels: Vec<String> = names
        .iter()
        .map(|n| format!("{n} vs triangulation"))
        .collect();
    let mut series: Vec<crate::viz::Series> = vec![(
        "synthetic val P-MPJPE",
        colours[0],
        log.iter()
            .map(|l| ((l.epoch + 1) as f64, l.val_p_mpjpe_mm))
            .collect(),
    )];
    for (k, (n, label)) in names.iter().zip(&labels).enumerate() {
        let pts = log
            .iter()
            .filter_map(|l| {
                let c = l.checks.iter().find(|c| c.name == *n)?;
                Some(((l.epoch + 1) as f64, c.mm))
            })
            .collect();
        series.push((label, colours[(k + 1) % colours.len()], pts));
    }
    crate::viz::line_plot(&series, 900, 500, "VALIDATION ERROR PER EPOCH (MM)", false)
        .save_png(&dir.join("val_curve.png"))
}

/// The best score among `log`'s epochs (infinity when none): each epoch's
/// recorded score, or for logs written before scores were, its score under `by`.
pub fn best_score(log: &[EpochLog], by: select::SelectBy) -> f64 {
    log.iter()
        .map(|l| {
            l.score_mm
                .unwrap_or_else(|| select::score(by, l.val_p_mpjpe_mm, &l.checks))
        })
        .filter(|s| s.is_finite())
        .fold(f64::INFINITY, f64::min)
}

fn read_log(path: &Path) -> Vec<EpochLog> {
    std::fs::read_to_string(path)
        .map(|s| {
            s.lines()
                .filter_map(|l| serde_json::from_str(l).ok())
                .collect()
        })
        .unwrap_or_default()
}

/// Draw `loss_curve.png` from `steps.csv` and `log.jsonl` in `dir`.
///
/// # Errors
/// When the picture cannot be written.
pub fn plot_losses(dir: &Path) -> Result<()> {
    let steps = std::fs::read_to_string(dir.join("steps.csv")).unwrap_or_default();
    let pts: Vec<(f64, f64)> = steps
        .lines()
        .skip(1)
        .filter_map(|l| {
            let v: Vec<&str> = l.split(',').collect();
            Some((v.first()?.parse().ok()?, v.get(2)?.parse().ok()?))
        })
        .collect();
    // A running mean over 20 steps makes the trend readable.
    let smooth: Vec<(f64, f64)> = pts
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let lo = i.saturating_sub(19);
            (
                p.0,
                pts[lo..=i].iter().map(|q| q.1).sum::<f64>() / (i - lo + 1) as f64,
            )
        })
        .collect();
    let log = read_log(&dir.join("log.jsonl"));
    let val: Vec<(f64, f64)> = log
        .iter()
        .filter(|l| l.val_loss.is_finite())
        .map(|l| (l.step as f64, l.val_loss))
        .collect();
    let series = vec![
        ("train (mean of 20)", crate::viz::BLUE, smooth),
        ("validation", crate::viz::ORANGE, val),
    ];
    crate::viz::line_plot(
        &series,
        900,
        500,
        "LOSS (MPJPE + LAMBDA MPJVE) PER STEP",
        true,
    )
    .save_png(&dir.join("loss_curve.png"))
}
