//! Training checkpoints: a model file (readable by anything that loads
//! weights) that also carries the optimizer's moments under `optim.`, the step,
//! the epochs done (and, for one written inside an epoch, how far into the next
//! it got), the loss scale and the run's configs, written atomically.
//! This module alone knows those keys; the model loader only learns, from the
//! file's `state_prefix`, which tensors are not the model's.

use crate::error::{Error, Result};
use crate::io::tensors;
use crate::model::batch::TARGET_YAW_KEY;
use crate::model::file::STATE_PREFIX_KEY;
use crate::model::LoadedModel;
use crate::ops::adamw::AdamWConfig;
use crate::tensor::{Device, Tensor};
use crate::train::config::TrainConfig;
use crate::train::precision::LossScaler;
use crate::train::AdamW;
use std::path::Path;

/// The prefix of every tensor that is training state, not model.
const STATE_PREFIX: &str = "optim.";
/// Adam's first and second moments, by parameter name.
const MOMENT_M: &str = "optim.m.";
const MOMENT_V: &str = "optim.v.";

/// A loaded checkpoint: everything a resumed run continues from.
#[derive(Debug)]
pub struct Checkpoint {
    pub model: LoadedModel,
    pub opt: AdamW,
    /// Epochs done.
    pub epoch: usize,
    /// For a checkpoint written inside an epoch: how far into epoch `epoch` (counted from 0) it got.
    pub within: Option<EpochProgress>,
    pub cfg: TrainConfig,
    pub scaler: LossScaler,
    /// The CPU-seconds the run had used when the checkpoint was written, over
    /// every invocation that led to it (loading and caching included); None for a
    /// checkpoint from before this was recorded or from a platform that does not say.
    pub cpu_seconds: Option<f64>,
}

/// The metadata key of [`Checkpoint::cpu_seconds`], kept in exported models as
/// part of their training record.
pub const CPU_SECONDS_KEY: &str = "cpu_seconds";

/// Where a checkpoint stands in its run.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RunPoint {
    /// Epochs done.
    pub epoch: usize,
    /// For a checkpoint written inside an epoch: how far into the next it got.
    pub within: Option<EpochProgress>,
    /// [`Checkpoint::cpu_seconds`] at this point; None writes none.
    pub cpu_seconds: Option<f64>,
}

/// How far a run got into an epoch when a mid-epoch checkpoint was written (default: its start).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EpochProgress {
    /// Batches of the epoch's order done (the resumed run starts at the next one).
    pub batches: usize,
    /// The sum over those batches of loss x windows, and the windows: the epoch's train loss so far.
    pub loss_sum: f64,
    pub seen: usize,
    /// Seconds the epoch had run.
    pub seconds: f64,
    /// CPU-seconds the epoch had used (None: not measured, or a checkpoint from before).
    pub cpu_seconds: Option<f64>,
}

/// The metadata key of [`EpochProgress`]: "batches loss_sum seen seconds [cpu_seconds]".
const EPOCH_PROGRESS_KEY: &str = "epoch_progress";

impl EpochProgress {
    fn to_meta(self) -> String {
        // f64's Display is the shortest string that parses back to the same value.
        let mut s = format!(
            "{} {} {} {}",
            self.batches, self.loss_sum, self.seen, self.seconds
        );
        if let Some(c) = self.cpu_seconds {
            s.push_str(&format!(" {c}"));
        }
        s
    }

    fn from_meta(v: &str) -> Option<EpochProgress> {
        let f: Vec<&str> = v.split(' ').collect();
        let (b, l, n, t, c) = match f[..] {
            [b, l, n, t] => (b, l, n, t, None),
            [b, l, n, t, c] => (b, l, n, t, Some(c.parse().ok()?)),
            _ => return None,
        };
        Some(EpochProgress {
            batches: b.parse().ok()?,
            loss_sum: l.parse().ok()?,
            seen: n.parse().ok()?,
            seconds: t.parse().ok()?,
            cpu_seconds: c,
        })
    }
}

/// Save a checkpoint after `epoch` epochs: model, optimizer moments, step, epoch and configs (atomic).
///
/// # Errors
/// On readback or write failures.
pub fn save_checkpoint(
    path: &Path,
    m: &LoadedModel,
    opt: &AdamW,
    epoch: usize,
    cfg: &TrainConfig,
    scaler: &LossScaler,
) -> Result<()> {
    let at = RunPoint {
        epoch,
        ..RunPoint::default()
    };
    save_checkpoint_within(path, m, opt, at, cfg, scaler)
}

/// [`save_checkpoint`] at `at`: epochs done, how far into the next one (None: at
/// its start) and the run's CPU-seconds so far.
///
/// # Errors
/// As [`save_checkpoint`].
pub fn save_checkpoint_within(
    path: &Path,
    m: &LoadedModel,
    opt: &AdamW,
    at: RunPoint,
    cfg: &TrainConfig,
    scaler: &LossScaler,
) -> Result<()> {
    let RunPoint {
        epoch,
        within,
        cpu_seconds,
    } = at;
    let mut tensors = m.store.export()?;
    for (id, p) in m.store.iter() {
        if let (Some(mm), Some(vv)) = (&opt.m[id.0], &opt.v[id.0]) {
            for (pre, t) in [(MOMENT_M, mm), (MOMENT_V, vv)] {
                tensors.push((format!("{pre}{}", p.name), t.shape().to_vec(), t.to_vec()?));
            }
        }
    }
    let refs: Vec<(String, Vec<usize>, &[f32])> = tensors
        .iter()
        .map(|(n, s, d)| (n.clone(), s.clone(), d.as_slice()))
        .collect();
    let mut meta = m.metadata();
    meta.insert("checkpoint".into(), "true".into());
    meta.insert(STATE_PREFIX_KEY.into(), STATE_PREFIX.into());
    meta.insert("step".into(), opt.step.to_string());
    meta.insert("epoch".into(), epoch.to_string());
    if let Some(w) = within {
        meta.insert(EPOCH_PROGRESS_KEY.into(), w.to_meta());
    }
    if let Some(c) = cpu_seconds {
        meta.insert(CPU_SECONDS_KEY.into(), format!("{c:.3}"));
    }
    meta.insert(
        "loss_scale".into(),
        format!("{} {} {}", scaler.scale, scaler.good_steps, scaler.skipped),
    );
    meta.insert("train_config".into(), to_json(cfg)?);
    // Beside the config, for readers of weights that do not parse it (eval, infer).
    meta.insert(TARGET_YAW_KEY.into(), cfg.target_yaw().name().into());
    meta.insert("adamw".into(), to_json(&opt.cfg)?);
    tensors::write(path, &refs, &meta)
}

fn to_json<T: serde::Serialize>(v: &T) -> Result<String> {
    serde_json::to_string(v).map_err(|e| Error::Invalid(e.to_string()))
}

/// Load a checkpoint.
///
/// # Errors
/// When the file is not a checkpoint, does not parse, or holds a training
/// config the loop cannot run (e.g. `batch: 0`).
pub fn load_checkpoint(path: &Path, device: &Device) -> Result<Checkpoint> {
    let file = tensors::read(path)?;
    let meta_err = |k: &str, msg: String| Error::Parse {
        path: path.to_path_buf(),
        position: format!("metadata {k}"),
        msg,
    };
    let missing = |k: &str| {
        meta_err(
            k,
            "missing or malformed (is this a training checkpoint?)".into(),
        )
    };
    let get = |k: &str| file.metadata.get(k).ok_or_else(|| missing(k));
    let step: u64 = get("step")?.parse().map_err(|_| missing("step"))?;
    let epoch: usize = get("epoch")?.parse().map_err(|_| missing("epoch"))?;
    let within = match file.metadata.get(EPOCH_PROGRESS_KEY) {
        None => None,
        Some(v) => Some(EpochProgress::from_meta(v).ok_or_else(|| {
            meta_err(
                EPOCH_PROGRESS_KEY,
                format!("{v:?}: expected \"batches loss_sum windows seconds [cpu_seconds]\""),
            )
        })?),
    };
    let cpu_seconds = match file.metadata.get(CPU_SECONDS_KEY) {
        None => None,
        Some(v) => Some(
            v.parse::<f64>()
                .ok()
                .filter(|c| c.is_finite() && *c >= 0.0)
                .ok_or_else(|| {
                    meta_err(
                        CPU_SECONDS_KEY,
                        format!("{v:?}: expected a number of seconds, 0 or more"),
                    )
                })?,
        ),
    };
    let cfg: TrainConfig =
        serde_json::from_str(get("train_config")?).map_err(|_| missing("train_config"))?;
    cfg.check().map_err(|msg| meta_err("train_config", msg))?;
    let acfg: AdamWConfig = serde_json::from_str(get("adamw")?).map_err(|_| missing("adamw"))?;
    // Checkpoints from before mixed precision have no loss scale: start from the config's.
    let scaler = match file.metadata.get("loss_scale") {
        None => LossScaler::new(cfg.loss_scale),
        Some(v) => {
            let f: Vec<&str> = v.split(' ').collect();
            match (
                f.first().and_then(|x| x.parse().ok()),
                f.get(1).and_then(|x| x.parse().ok()),
                f.get(2).and_then(|x| x.parse().ok()),
            ) {
                (Some(scale), Some(good_steps), Some(skipped)) if f.len() == 3 => LossScaler {
                    scale,
                    good_steps,
                    skipped,
                },
                _ => return Err(missing("loss_scale")),
            }
        }
    };
    let model = LoadedModel::from_file(&file, path, device)?;
    let mut opt = AdamW::new(acfg, &model.store);
    opt.step = step;
    for (id, p) in model.store.iter() {
        for (pre, slot) in [(MOMENT_M, &mut opt.m[id.0]), (MOMENT_V, &mut opt.v[id.0])] {
            if let Some(t) = file.tensors.get(&format!("{pre}{}", p.name)) {
                *slot = Some(Tensor::from_vec(device, &t.shape, t.data.clone())?);
            }
        }
    }
    Ok(Checkpoint {
        model,
        opt,
        epoch,
        within,
        cfg,
        scaler,
        cpu_seconds,
    })
}

/// The metadata of a checkpoint that only a resumed run reads: [`export_model`] leaves it out.
const RESUME_ONLY_KEYS: [&str; 5] = [
    "checkpoint",
    STATE_PREFIX_KEY,
    "adamw",
    "loss_scale",
    EPOCH_PROGRESS_KEY,
];

/// What [`export_model`] wrote.
#[derive(Debug)]
pub struct Exported {
    pub arch: &'static str,
    /// Model tensors written.
    pub tensors: usize,
    /// Training-state tensors (the optimizer's moments) left out.
    pub dropped: usize,
    /// Epochs done and optimizer steps taken, as the checkpoint says.
    pub epoch: Option<usize>,
    pub step: Option<u64>,
    /// For a checkpoint written inside an epoch: how far it got.
    pub within: Option<EpochProgress>,
    /// The CPU-seconds of the run that trained it, when the checkpoint records them.
    pub cpu_seconds: Option<f64>,
}

/// Write the model of the training checkpoint `checkpoint` to `out` as a plain
/// weights file (atomically): the model's tensors bit for bit, the optimizer's
/// moments and the resume-only metadata left out, the rest of the metadata
/// (config, data and training record) kept, and each `notes` entry (key, value)
/// added to it. A note may not touch the model's configuration.
///
/// # Errors
/// When `checkpoint` cannot be read, is not a training checkpoint or not a
/// loadable model, when `out` is `checkpoint` itself, for a note whose key is
/// empty, part of the model's configuration or resume-only, or when `out`
/// cannot be written.
pub fn export_model(checkpoint: &Path, out: &Path, notes: &[(String, String)]) -> Result<Exported> {
    if let (Ok(a), Ok(b)) = (
        std::fs::canonicalize(checkpoint),
        std::fs::canonicalize(out),
    ) {
        if a == b {
            return Err(Error::Invalid(format!(
                "--out {} is the checkpoint itself: exporting over it would lose its optimizer state",
                out.display()
            )));
        }
    }
    let file = tensors::read(checkpoint)?;
    let is_checkpoint = file.metadata.get("checkpoint").map(String::as_str) == Some("true")
        || file.metadata.contains_key(STATE_PREFIX_KEY);
    if !is_checkpoint {
        return Err(Error::Parse {
            path: checkpoint.to_path_buf(),
            position: "metadata checkpoint".into(),
            msg: "not a training checkpoint (no `checkpoint` or `state_prefix` entry): it already is a weights file".into(),
        });
    }
    let model = LoadedModel::from_file(&file, checkpoint, &Device::Cpu)?;
    let config = model.metadata();
    for (k, _) in notes {
        let why = if k.is_empty() {
            Some("an empty key")
        } else if config.contains_key(k) || k == TARGET_YAW_KEY {
            Some("part of the model's configuration, which export does not change")
        } else if RESUME_ONLY_KEYS.contains(&k.as_str()) {
            Some("a checkpoint-only entry, which export leaves out")
        } else {
            None
        };
        if let Some(why) = why {
            return Err(Error::Invalid(format!("--note {k:?}: {why}")));
        }
    }
    let out_tensors = model.store.export()?;
    let refs: Vec<(String, Vec<usize>, &[f32])> = out_tensors
        .iter()
        .map(|(n, s, d)| (n.clone(), s.clone(), d.as_slice()))
        .collect();
    let mut meta = file.metadata.clone();
    for k in RESUME_ONLY_KEYS {
        meta.remove(k);
    }
    for (k, v) in notes {
        meta.insert(k.clone(), v.clone());
    }
    tensors::write(out, &refs, &meta)?;
    let within = file
        .metadata
        .get(EPOCH_PROGRESS_KEY)
        .and_then(|v| EpochProgress::from_meta(v));
    Ok(Exported {
        arch: model.arch(),
        tensors: out_tensors.len(),
        dropped: file.tensors.len().saturating_sub(out_tensors.len()),
        epoch: file.metadata.get("epoch").and_then(|v| v.parse().ok()),
        step: file.metadata.get("step").and_then(|v| v.parse().ok()),
        within,
        cpu_seconds: file
            .metadata
            .get(CPU_SECONDS_KEY)
            .and_then(|v| v.parse().ok()),
    })
}
