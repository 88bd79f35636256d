//! The training loop: the paper's recipe (AdamW, cosine annealing, gradient
//! clipping at 1, batch 16, loss MPJPE + lambda MPJVE), validation every epoch
//! with P-MPJPE and any further checks (select.rs: the real samples), the best
//! (by `TrainConfig::select_by`) and the latest checkpoint kept, bit-for-bit resume.
//! The concerns it calls live beside it: config.rs (what to train),
//! precision.rs (mixed precision, loss scaling), cache.rs (the frozen
//! backbone's output), checkpoint.rs, log.rs (steps.csv, log.jsonl, the plot).

use crate::autograd::{Tape, Var};
use crate::data::dataset::{Dataset, Split};
use crate::data::rig::Window;
use crate::error::{Error, Result};
use crate::io::{tensors, TensorFile};
use crate::model::batch::yaw_aligned_targets;
use crate::model::config::{MetaEnum, MetaValue};
use crate::model::fusion::VIEW_SLOTS_KEY;
use crate::model::interface::Meta;
use crate::model::sta_tfm::{INPUT_CONFIDENCE_KEY, SKIP_2D_KEY};
use crate::model::{Batch, LoadedModel, ModelConfig, StaTfmConfig, TrainSetup};
use crate::nn::Fwd;
use crate::ops::adamw::AdamWConfig;
use crate::progress::Progress;
use crate::tensor::{Device, Tensor};
use crate::train::cache::{build_rep_cache, RepCache};
use crate::train::checkpoint::{
    load_checkpoint, save_checkpoint_within, Checkpoint, EpochProgress, RunPoint,
};
use crate::train::log::{self, EpochLog, StepLog};
use crate::train::precision::{backward_and_step, LossScaler, MixedGuard};
use crate::train::schedule::Cosine;
use crate::train::select::{self, CheckScore, EpochCheck};
use crate::train::AdamW;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

// The CLI's and the tests' paths to the run's settings.
pub use crate::train::config::{
    InputConfidence, MidEpoch, Precision, RunBudget, Skip2d, TargetYaw, TrainConfig, ViewOrder,
    ViewSlots,
};

/// Where the run's files are.
#[derive(Clone, Debug)]
pub struct TrainResult {
    pub best: PathBuf,
    pub latest: PathBuf,
    pub log: Vec<EpochLog>,
    /// The run's CPU-seconds at its end, every invocation's since the fresh start
    /// (None when a checkpoint it resumed from did not record them).
    pub cpu_seconds: Option<f64>,
}

/// The model a fresh run starts from: `--init`'s (`init_file`, the file `cfg.init`
/// names, read once by the caller), or the preset's (with `--backbone`'s weights when
/// given), checked against the dataset's views.
fn model_for(
    cfg: &TrainConfig,
    init_file: Option<&TensorFile>,
    views: usize,
    frames: usize,
    device: &Device,
) -> Result<LoadedModel> {
    let setup = TrainSetup {
        views,
        frames,
        finetune_backbone: cfg.finetune_backbone,
        fresh: cfg.init.is_none(),
    };
    if let (Some(path), Some(file)) = (&cfg.init, init_file) {
        let mut m = LoadedModel::from_file(file, path, device)?;
        if m.arch() != cfg.arch {
            return Err(Error::Invalid(format!(
                "{}: --init holds a {} model; this run trains {}",
                path.display(),
                m.arch(),
                cfg.arch
            )));
        }
        m.prepare_training(&setup)?;
        if let Some(v) = m.kind().views().filter(|&v| v != views) {
            return Err(Error::Invalid(format!(
                "{}: a model with {v} view slots; the dataset has {views} views",
                path.display(),
            )));
        }
        check_fresh_only_options(cfg, &m, &path.display().to_string(), "--init")?;
        return Ok(m);
    }
    let mut m = LoadedModel::init(&cfg.arch, &cfg.preset, device, cfg.seed)?;
    if cfg.view_slots.is_some() || cfg.input_confidence.is_some() || cfg.skip_2d.is_some() {
        if cfg.arch != StaTfmConfig::ARCH {
            let flag = if cfg.view_slots.is_some() {
                "--view-slots"
            } else if cfg.input_confidence.is_some() {
                "--input-confidence"
            } else {
                "--skip-2d"
            };
            return Err(Error::Invalid(format!(
                "{flag} is an option of sta-tfm; {} has none",
                cfg.arch
            )));
        }
        // The preset with the fusion's slots and the input as asked, built from the same seed.
        let mut sc = StaTfmConfig::from_metadata(&m.model.metadata())?;
        let slots = cfg.view_slots.unwrap_or(sc.view_slots);
        let confidence = cfg.input_confidence.unwrap_or(sc.input_confidence);
        let skip = cfg.skip_2d.unwrap_or(sc.skip_2d);
        if sc.view_slots != slots || sc.input_confidence != confidence || sc.skip_2d != skip {
            sc.view_slots = slots;
            sc.input_confidence = confidence;
            sc.skip_2d = skip;
            sc.validate()?;
            let mut store = crate::nn::params::ParamStore::new();
            let model = sc.build(&mut crate::nn::Builder::new(&mut store, device, cfg.seed))?;
            m = LoadedModel { model, store };
        }
    }
    if let Some(v) = m.kind().views().filter(|&v| v != views) {
        return Err(Error::Invalid(format!(
            "the dataset has {views} views; the {} preset {} has {v}",
            cfg.arch, cfg.preset
        )));
    }
    if let Some(bb) = &cfg.backbone {
        let b = LoadedModel::load(bb, device)?;
        let rebuilt = m
            .model
            .with_backbone(&*b.model, &b.store, device, cfg.seed)
            .map_err(|e| match e {
                Error::Invalid(msg) => Error::Invalid(format!("{}: {msg}", bb.display())),
                e => e,
            })?;
        match rebuilt {
            Some((model, store)) => m = LoadedModel { model, store },
            None => eprintln!(
                "note: --backbone {} is not used: {} has no backbone",
                bb.display(),
                cfg.arch
            ),
        }
    }
    m.prepare_training(&setup)?;
    Ok(m)
}

/// A model's [`ViewSlots`], from its metadata (models without the key, other
/// archs and every file from before it, are `per-slot`).
///
/// # Errors
/// For a value that is neither.
pub fn view_slots_of(m: &LoadedModel) -> Result<ViewSlots> {
    ViewSlots::read(&m.model.metadata(), VIEW_SLOTS_KEY, ViewSlots::PerSlot)
}

/// `--view-slots`, `--input-confidence` and `--skip-2d` only shape a model created
/// fresh: a model read from `source` (`--init`'s or `--resume`'s file, named by `flag`)
/// keeps its own, and a different request is refused.
fn check_fresh_only_options(
    cfg: &TrainConfig,
    m: &LoadedModel,
    source: &str,
    flag: &str,
) -> Result<()> {
    let meta = m.model.metadata();
    check_fresh_only(
        &meta,
        cfg.view_slots,
        "--view-slots",
        VIEW_SLOTS_KEY,
        source,
        flag,
    )?;
    check_fresh_only(
        &meta,
        cfg.input_confidence,
        "--input-confidence",
        INPUT_CONFIDENCE_KEY,
        source,
        flag,
    )?;
    check_fresh_only(&meta, cfg.skip_2d, "--skip-2d", SKIP_2D_KEY, source, flag)
}

/// One option of [`check_fresh_only_options`]: `asked` on the command line (None: not
/// given) against the model's `key` (absent: the enum's default).
fn check_fresh_only<T: MetaEnum + Default>(
    meta: &Meta,
    asked: Option<T>,
    option: &str,
    key: &str,
    source: &str,
    flag: &str,
) -> Result<()> {
    let Some(asked) = asked else {
        return Ok(());
    };
    let has = T::read(meta, key, T::default())?;
    if asked != has {
        return Err(Error::Invalid(format!(
            "{source}: {option} {}, but the {flag} model has {key} = {} in its config; the option applies only to a model created fresh, so leave it out or start without {flag}",
            asked.name(),
            has.name()
        )));
    }
    Ok(())
}

/// Forward + loss on one batch, from the cached representations `rep` of its
/// windows ([N, V, T, J, R], `RepCache::gather`) when given; returns (tape, loss var, prediction var, param vars).
fn forward_loss(
    m: &LoadedModel,
    b: &Batch,
    rep: Option<Vec<f32>>,
    lambda: f32,
    yaw: TargetYaw,
    dev: &Device,
) -> Result<(Tape, Var, Var, Vec<Var>)> {
    let mut tape = Tape::new();
    let mut f = Fwd::new(&mut tape, &m.store);
    let y = match (m.model.frozen_backbone(), rep) {
        (Some(fb), Some(rep)) => fb.predict_from_rep(&mut f, rep, &b.input, dev)?,
        _ => m.model.predict(&mut f, &b.input, dev)?,
    };
    let y = if f.tape.value(y).shape() == b.target_shape.as_slice() {
        y
    } else {
        f.tape.reshape(y, &b.target_shape)?
    };
    let loss = pose_loss(f.tape, y, b, lambda, yaw, dev)?;
    let vars = f.param_vars().to_vec();
    Ok((tape, loss, y, vars))
}

/// The loss of the prediction `y` (shaped as `b.target_shape`) against the batch's
/// target: MPJPE + lambda MPJVE (no velocity term for single frames). With a
/// yaw-free target each row's target is first turned about Z onto y's current
/// values (`model::batch::yaw_aligned_targets`, read back from the tape): a
/// constant of the step, so gradients flow through y alone, as with a fixed target.
fn pose_loss(
    tape: &mut Tape,
    y: Var,
    b: &Batch,
    lambda: f32,
    yaw: TargetYaw,
    dev: &Device,
) -> Result<Var> {
    let target = match yaw {
        TargetYaw::Anchored => b.target.clone(),
        TargetYaw::Free => yaw_aligned_targets(
            &tape.value(y).to_vec()?,
            &b.target,
            &b.weights,
            b.target_shape[1],
        ),
    };
    let tg = tape.leaf(Tensor::from_vec(dev, &b.target_shape, target)?, false);
    let mut loss = tape.mpjpe(y, tg, Some(&b.weights))?;
    if lambda > 0.0 && b.target_shape[1] >= 2 {
        let ve = tape.mpjve(y, tg, Some(&b.weights))?;
        let ve = tape.scale(ve, lambda)?;
        loss = tape.add(loss, ve)?;
    }
    Ok(loss)
}

/// Validation: mean loss and metrics of the model on `ws` (an anchored target).
///
/// # Errors
/// On model errors.
pub fn validate(
    m: &LoadedModel,
    ws: &[&Window],
    cache: Option<&RepCache>,
    views: usize,
    frames: usize,
    batch_size: usize,
    lambda: f32,
) -> Result<(f64, crate::eval::metrics::Summary)> {
    validate_yaw(
        m,
        ws,
        cache,
        views,
        frames,
        batch_size,
        lambda,
        TargetYaw::Anchored,
    )
}

/// [`validate`] for a run with target yaw `yaw`: with `free` the loss is the
/// training loss's and the metrics that do not align rotations (MPJPE, PCK, MPJVE)
/// are taken after each window's best yaw (`eval::run::score_model_yaw`); the P-
/// metrics are the same either way.
///
/// # Errors
/// On model errors.
#[allow(clippy::too_many_arguments)]
pub fn validate_yaw(
    m: &LoadedModel,
    ws: &[&Window],
    cache: Option<&RepCache>,
    views: usize,
    frames: usize,
    batch_size: usize,
    lambda: f32,
    yaw: TargetYaw,
) -> Result<(f64, crate::eval::metrics::Summary)> {
    let dev = m.device();
    let (mut loss_sum, mut n) = (0.0f64, 0usize);
    let mono = m.kind().is_monocular();
    // Multi-view models: the loss pass already holds each window's prediction, in window
    // order. A monocular batch holds every valid view, so its view-0 predictions are redone.
    let mut preds = Vec::with_capacity(ws.len());
    for (k, chunk) in ws.chunks(batch_size.max(1)).enumerate() {
        let b = m.model.batch(chunk, views, frames);
        if b.rows() == 0 {
            continue;
        }
        let first = k * batch_size.max(1);
        let idx: Vec<usize> = (first..first + chunk.len()).collect();
        let rep = cache.map(|c| c.gather(&idx, None, views));
        let (tape, loss, y, _) = forward_loss(m, &b, rep, lambda, yaw, &dev)?;
        loss_sum += tape.value(loss).to_vec()?[0] as f64 * chunk.len() as f64;
        n += chunk.len();
        if !mono {
            preds.extend(
                tape.value(y)
                    .to_vec()?
                    .chunks(frames * crate::data::skeleton::J * 3)
                    .map(|c| c.to_vec()),
            );
        }
    }
    if mono {
        // Validation runs plain: one pass, as every epoch's numbers so far.
        preds = crate::eval::predict::predict(
            m,
            ws,
            views,
            frames,
            batch_size,
            0,
            yaw,
            crate::model::test_time::TestTime::Plain,
        )?;
    }
    let summary = crate::eval::run::score_model_yaw(mono, yaw, ws, &preds, frames);
    Ok((if n > 0 { loss_sum / n as f64 } else { f64::NAN }, summary))
}

/// A fresh run's starting point.
fn fresh_start(
    cfg: &TrainConfig,
    views: usize,
    frames: usize,
    device: &Device,
) -> Result<Checkpoint> {
    let init_file = cfg.init.as_deref().map(tensors::read).transpose()?;
    let mut cfg = cfg.clone();
    if let (None, Some(path), Some(file)) = (cfg.target_yaw, &cfg.init, &init_file) {
        cfg.target_yaw = Some(TargetYaw::from_metadata(&file.metadata, path)?);
    }
    let cfg = &cfg;
    cfg.check().map_err(Error::Invalid)?;
    let model = model_for(cfg, init_file.as_ref(), views, frames, device)?;
    let opt = AdamW::new(
        AdamWConfig {
            lr: cfg.lr,
            weight_decay: cfg.weight_decay,
            max_grad_norm: cfg.clip,
            ..Default::default()
        },
        &model.store,
    );
    Ok(Checkpoint {
        model,
        opt,
        epoch: 0,
        within: None,
        cfg: cfg.clone(),
        scaler: LossScaler::new(cfg.loss_scale),
        cpu_seconds: Some(0.0),
    })
}

/// CPU-seconds this process has used since `from` (a [`log::process_cpu_seconds`] reading) on top of `before`.
fn cpu_since(before: Option<f64>, from: Option<f64>) -> Option<f64> {
    Some(before? + log::process_cpu_seconds()? - from?)
}

/// Train; `resume` continues from a checkpoint (the run's config comes from
/// it); `stop_after` stops after that many epochs (tests of resuming).
///
/// # Errors
/// On data, model or I/O errors, or a diverged loss.
pub fn train(
    cfg: &TrainConfig,
    ds: &Dataset,
    out: &Path,
    device: &Device,
    resume: Option<&Path>,
    stop_after: Option<usize>,
) -> Result<TrainResult> {
    train_with_checks(cfg, ds, out, device, resume, stop_after, &mut [])
}

/// [`train`] with `checks` run on the model after every epoch's validation,
/// logged beside it and used by `select_by` to choose `best`.
///
/// # Errors
/// As [`train`], and when a check fails.
pub fn train_with_checks(
    cfg: &TrainConfig,
    ds: &Dataset,
    out: &Path,
    device: &Device,
    resume: Option<&Path>,
    stop_after: Option<usize>,
    checks: &mut [Box<dyn EpochCheck>],
) -> Result<TrainResult> {
    let started = std::time::Instant::now();
    let started_cpu = log::process_cpu_seconds();
    std::fs::create_dir_all(out).map_err(|err| Error::Io {
        path: out.to_path_buf(),
        err,
    })?;
    let (views, frames) = (ds.manifest.rig.views, ds.manifest.rig.window);
    let asked = cfg.clone();
    let Checkpoint {
        mut model,
        mut opt,
        epoch: start_epoch,
        mut within,
        mut cfg,
        mut scaler,
        cpu_seconds: cpu_before,
    } = match resume {
        Some(p) => load_checkpoint(p, device)?,
        None => fresh_start(cfg, views, frames, device)?,
    };
    if cfg.target_yaw() == TargetYaw::Free && model.kind().is_monocular() {
        return Err(Error::Invalid(format!(
            "--target-yaw free: {} is a monocular model, whose target is in its camera's frame (a stated yaw); the option is for multi-view models",
            cfg.arch
        )));
    }
    if let Some(p) = resume {
        check_fresh_only_options(&asked, &model, &p.display().to_string(), "--resume")?;
    }
    // A resumed run given another length: the checkpoint's schedule is remade over it.
    let lengthened = match (resume, asked.resume_epochs) {
        (Some(p), Some(n)) if n != cfg.epochs => {
            // Epochs begun: a run cannot end before the one it is inside.
            let partial = within.is_some_and(|w| w.batches > 0);
            let least = (start_epoch + usize::from(partial)).max(1);
            if n < least {
                return Err(Error::Invalid(format!(
                    "--epochs {n} with --resume {}: the checkpoint has done {start_epoch} of its {} epochs{}, so the run cannot end at epoch {n}; give at least {least}",
                    p.display(),
                    cfg.epochs,
                    if partial { " and part of the next" } else { "" },
                )));
            }
            let was = cfg.epochs;
            cfg.epochs = n;
            Some(was)
        }
        _ => None,
    };
    if view_slots_of(&model)? == ViewSlots::Shared && cfg.target_yaw() == TargetYaw::Anchored {
        return Err(Error::Invalid(
            "view_slots shared needs --target-yaw free: a shared-slot model has no per-slot parameters, so it cannot tell which view is first, and an anchored target (the first view's camera on +X) cannot be learned by it".into(),
        ));
    }
    for c in checks.iter_mut() {
        c.set_target_yaw(cfg.target_yaw());
    }
    let _mixed = MixedGuard::new(cfg.precision, device)?;
    let mixed = cfg.precision == Precision::Mixed;
    let mut train_ws = ds.load(Split::Train)?;
    let mut val_ws = ds.load(Split::Val)?;
    if let Some(n) = cfg.max_train {
        train_ws.truncate(n);
    }
    if let Some(n) = cfg.max_val {
        val_ws.truncate(n);
    }
    if train_ws.is_empty() {
        return Err(Error::Invalid(format!(
            "{}: no training windows",
            ds.dir.display()
        )));
    }
    let steps_per_epoch = train_ws.len().div_ceil(cfg.batch) as u64;
    let sched = Cosine {
        lr: cfg.lr,
        min_lr: cfg.min_lr,
        total_steps: steps_per_epoch * cfg.epochs as u64,
    };
    if let Some(was) = lengthened {
        let before = Cosine {
            total_steps: steps_per_epoch * was as u64,
            ..sched
        };
        eprintln!(
            "note: the run goes on for {} epochs instead of its checkpoint's {was} (--epochs): the cosine now ends at step {} instead of {}; the rate at step {} goes from {:.4e} to {:.4e}",
            cfg.epochs,
            sched.total_steps,
            before.total_steps,
            opt.step,
            before.at(opt.step),
            sched.at(opt.step)
        );
    }
    let (best, latest) = (out.join("best.safetensors"), out.join("latest.safetensors"));
    let mut log = log::epochs_before(out, start_epoch);
    let mut best_val = log::best_score(&log, cfg.select_by);
    let mut steps_csv = StepLog::open(&out.join("steps.csv"), resume.map(|_| opt.step))?;
    let val_refs: Vec<&Window> = val_ws.iter().collect();
    let train_refs: Vec<&Window> = train_ws.iter().collect();
    let cache_for = |ws: &[&Window], what: &str| {
        build_rep_cache(
            &model,
            ws,
            views,
            frames,
            cfg.batch,
            cfg.cache_backbone_gib,
            cfg.cache_precision,
            what,
        )
    };
    let train_cache = cache_for(&train_refs, "training windows")?;
    let val_cache = match train_cache {
        Some(_) => cache_for(&val_refs, "validation windows")?,
        None => None,
    };
    let end_epoch = stop_after.map_or(cfg.epochs, |s| (start_epoch + s).min(cfg.epochs));
    // The run's own setting (a resumed run's config comes from its checkpoint, which has none).
    let (mid_epoch, budget) = (asked.mid_epoch, asked.stop_after);
    // Minutes from the invocation's start (loading and caching included), steps from the checkpoint's.
    let first_step = opt.step;
    let budget_spent = |step: u64| match budget {
        None => false,
        Some(RunBudget::Minutes(m)) => started.elapsed().as_secs_f64() >= m * 60.0,
        Some(RunBudget::Steps(n)) => step - first_step >= n,
    };
    let mut last_save = std::time::Instant::now();
    // The run's CPU-seconds so far, every invocation's (None once any part is unknown).
    let run_cpu = || cpu_since(cpu_before, started_cpu);
    for epoch in start_epoch..end_epoch {
        let t0 = std::time::Instant::now();
        let t0_cpu = log::process_cpu_seconds();
        // Resumed inside this epoch: its first batches are done, their loss counted.
        let done = within.take().unwrap_or_default();
        let done_cpu = if done.batches == 0 {
            Some(0.0)
        } else {
            done.cpu_seconds
        };
        let epoch_cpu = || cpu_since(done_cpu, t0_cpu);
        let mut order: Vec<usize> = (0..train_ws.len()).collect();
        order.shuffle(&mut ChaCha8Rng::seed_from_u64(
            cfg.seed.wrapping_mul(1_000_003).wrapping_add(epoch as u64),
        ));
        let mut prog = Progress::new(
            &format!("epoch {}/{}", epoch + 1, cfg.epochs),
            steps_per_epoch as usize,
            "steps",
        )
        .starting_at(done.batches);
        let (mut loss_sum, mut seen) = (done.loss_sum, done.seen);
        let mut view_rng = ChaCha8Rng::seed_from_u64(
            (cfg.seed ^ 0x5649_4557)
                .wrapping_mul(1_000_003)
                .wrapping_add(epoch as u64),
        );
        for (k, idx) in order.chunks(cfg.batch).enumerate() {
            // Each window's views in the run's view order, its cached backbone output with them.
            let perms: Vec<Vec<usize>> = idx
                .iter()
                .map(|_| cfg.view_order.draw(views, &mut view_rng))
                .collect();
            if k < done.batches {
                // Done before the checkpoint: its view orders are drawn above, so the
                // stream of orders goes on as it did.
                continue;
            }
            let reordered: Vec<Window> = match cfg.view_order {
                ViewOrder::Given => vec![],
                _ => idx
                    .iter()
                    .zip(&perms)
                    .map(|(&i, p)| train_ws[i].with_view_order(p))
                    .collect(),
            };
            let ws: Vec<&Window> = match cfg.view_order {
                ViewOrder::Given => idx.iter().map(|&i| &train_ws[i]).collect(),
                _ => reordered.iter().collect(),
            };
            let b = model.model.batch(&ws, views, frames);
            if b.rows() == 0 {
                continue;
            }
            opt.cfg.lr = sched.at(opt.step);
            let rep = train_cache.as_ref().map(|c| match cfg.view_order {
                ViewOrder::Given => c.gather(idx, None, views),
                ViewOrder::Ring | ViewOrder::Shuffle => c.gather(idx, Some(&perms), views),
            });
            let (tape, loss, _, vars) =
                forward_loss(&model, &b, rep, cfg.lambda, cfg.target_yaw(), device)?;
            let scaling = mixed.then_some(&mut scaler);
            backward_and_step(&tape, loss, &mut opt, &mut model.store, &vars, scaling)?;
            let l = tape.value(loss).to_vec()?[0]; // the one readback per step
            if !l.is_finite() {
                return Err(Error::Invalid(format!("training diverged: loss {l} at step {} (epoch {}); the last good checkpoint is {}", opt.step, epoch + 1, latest.display())));
            }
            loss_sum += l as f64 * ws.len() as f64;
            seen += ws.len();
            steps_csv.row(opt.step, epoch + 1, l, opt.cfg.lr)?;
            prog.info = format!("loss {:.4}", loss_sum / seen as f64);
            if mixed {
                let _ = write!(
                    prog.info,
                    ", loss scale {} ({} steps skipped)",
                    scaler.scale, scaler.skipped
                );
            }
            prog.set(k + 1);
            let stop = budget_spent(opt.step);
            let due = stop
                || match mid_epoch {
                    MidEpoch::Never => false,
                    MidEpoch::Minutes(m) => last_save.elapsed().as_secs_f64() >= m * 60.0,
                    MidEpoch::Steps(n) => n > 0 && (k + 1) % n == 0,
                };
            // The epoch's last batch is followed by its own checkpoint (and, when the
            // budget is spent, by the epoch's validation before the run ends).
            if due && k + 1 < steps_per_epoch as usize {
                let at = EpochProgress {
                    batches: k + 1,
                    loss_sum,
                    seen,
                    seconds: done.seconds + t0.elapsed().as_secs_f64(),
                    cpu_seconds: epoch_cpu(),
                };
                let point = RunPoint {
                    epoch,
                    within: Some(at),
                    cpu_seconds: run_cpu(),
                };
                save_checkpoint_within(&latest, &model, &opt, point, &cfg, &scaler)?;
                last_save = std::time::Instant::now();
                if stop {
                    eprintln!(
                        "\nstopped at step {} ({} of epoch {}'s {} batches), as --stop-after asked; continue with --resume {}",
                        opt.step,
                        k + 1,
                        epoch + 1,
                        steps_per_epoch,
                        latest.display()
                    );
                    return Ok(TrainResult {
                        best,
                        latest,
                        log,
                        cpu_seconds: run_cpu(),
                    });
                }
            }
        }
        let train_secs = done.seconds + t0.elapsed().as_secs_f64();
        let (val_loss, summary) = if val_refs.is_empty() {
            (f64::NAN, Default::default())
        } else {
            validate_yaw(
                &model,
                &val_refs,
                val_cache.as_ref(),
                views,
                frames,
                cfg.batch,
                cfg.lambda,
                cfg.target_yaw(),
            )?
        };
        let mut scores = Vec::new();
        for c in checks.iter_mut() {
            let t = std::time::Instant::now();
            let (m, r) = c.measure(model);
            model = m;
            match r? {
                Some(mm) => scores.push(CheckScore {
                    name: c.name().to_string(),
                    mm,
                    seconds: t.elapsed().as_secs_f64(),
                }),
                None if epoch == start_epoch => eprintln!(
                    "note: the check {} does not apply to a {} model: not measured",
                    c.name(),
                    cfg.arch
                ),
                None => {}
            }
        }
        // No validation windows: nothing synthetic to select by.
        let synthetic = if val_refs.is_empty() {
            f64::NAN
        } else {
            summary.p_mpjpe.mean
        };
        let score_mm = select::score(cfg.select_by, synthetic, &scores);
        let is_best = score_mm < best_val || !best.exists();
        let entry = EpochLog {
            epoch,
            step: opt.step,
            train_loss: loss_sum / seen.max(1) as f64,
            val_loss,
            val_p_mpjpe_mm: summary.p_mpjpe.mean,
            val_mpjpe_mm: summary.mpjpe.mean,
            lr: opt.cfg.lr,
            seconds: done.seconds + t0.elapsed().as_secs_f64(),
            cpu_seconds: epoch_cpu(),
            windows_per_second: seen as f64 / train_secs,
            checks: scores,
            score_mm: score_mm.is_finite().then_some(score_mm),
            best: is_best,
            target_yaw: cfg.target_yaw(),
        };
        let real: String = entry
            .checks
            .iter()
            .map(|c| format!(", {} {:.1} mm ({:.1} s)", c.name, c.mm, c.seconds))
            .collect();
        let cpu = entry
            .cpu_seconds
            .map_or(String::new(), |c| format!(", {c:.0} CPU-s"));
        eprintln!(
            "epoch {}: train loss {:.4}, val loss {:.4}, val P-MPJPE {:.1} mm, val MPJPE {:.1} mm{real} ({:.0} s{cpu}){}",
            epoch + 1,
            entry.train_loss,
            entry.val_loss,
            entry.val_p_mpjpe_mm,
            entry.val_mpjpe_mm,
            entry.seconds,
            if is_best { ", best" } else { "" }
        );
        let point = RunPoint {
            epoch: epoch + 1,
            within: None,
            cpu_seconds: run_cpu(),
        };
        save_checkpoint_within(&latest, &model, &opt, point, &cfg, &scaler)?;
        last_save = std::time::Instant::now();
        if is_best {
            if score_mm.is_finite() {
                best_val = score_mm.min(best_val);
            }
            save_checkpoint_within(&best, &model, &opt, point, &cfg, &scaler)?;
        }
        log.push(entry);
        log::write_epochs(out, &log)?;
        if budget_spent(opt.step) && epoch + 1 < end_epoch {
            eprintln!(
                "stopped after epoch {} (step {}), as --stop-after asked; continue with --resume {}",
                epoch + 1,
                opt.step,
                latest.display()
            );
            break;
        }
    }
    Ok(TrainResult {
        best,
        latest,
        log,
        cpu_seconds: run_cpu(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::skeleton::J;
    use crate::model::batch::{turn_about_z, Input};
    use crate::ops::loss;

    const B: usize = 2;
    const T: usize = 3;

    /// Two windows of T frames: distinct poses, the last frame of window 2 padding.
    fn batch() -> Batch {
        let target: Vec<f32> = (0..B * T * J * 3)
            .map(|i| ((i * 7919 + 5) % 97) as f32 / 48.0 - 1.0)
            .collect();
        Batch {
            input: Input::default(),
            target_shape: vec![B, T, J, 3],
            target,
            weights: vec![1.0, 1.0, 1.0, 1.0, 0.5, 0.0],
        }
    }

    /// Each window's target turned about Z by its own angle (radians).
    fn turned(b: &Batch, yaws: [f64; B]) -> Vec<f32> {
        b.target
            .chunks(T * J * 3)
            .zip(yaws)
            .flat_map(|(t, a)| turn_about_z(t, a))
            .collect()
    }

    /// (loss, dloss/dpred) of `pose_loss` at the prediction `pred`.
    fn loss_and_grad(b: &Batch, pred: &[f32], yaw: TargetYaw) -> (f32, Vec<f32>) {
        let dev = Device::Cpu;
        let mut tape = Tape::new();
        let y = tape.leaf(
            Tensor::from_vec(&dev, &b.target_shape, pred.to_vec()).unwrap(),
            true,
        );
        let l = pose_loss(&mut tape, y, b, 1.0, yaw, &dev).unwrap();
        let g = tape.backward(l).unwrap();
        (
            tape.value(l).to_vec().unwrap()[0],
            g.get(y).unwrap().to_vec().unwrap(),
        )
    }

    #[test]
    fn a_yaw_free_loss_does_not_see_a_turn_about_z() {
        let b = batch();
        for yaws in [[0.0, 0.0], [0.4, -2.0], [3.1, 1.6], [-0.7, 0.0]] {
            let pred = turned(&b, yaws);
            let (free, _) = loss_and_grad(&b, &pred, TargetYaw::Free);
            // The recovered yaw is within ~1e-6 rad of the turn (f32 points of
            // size ~1), so the turned target sits within ~1e-6 of the prediction; the
            // loss is a mean distance in the target's units (poses span ~2): 1e-5.
            assert!(free.abs() < 1e-5, "{yaws:?}: yaw-free loss {free}");
            let (anchored, _) = loss_and_grad(&b, &pred, TargetYaw::Anchored);
            if yaws != [0.0, 0.0] {
                assert!(anchored > 0.1, "{yaws:?}: anchored loss {anchored}");
            }
        }
    }

    #[test]
    fn the_anchored_loss_is_mpjpe_plus_lambda_mpjve_of_the_target_as_given() {
        let b = batch();
        let pred = turned(&b, [0.3, -0.2]);
        let (got, _) = loss_and_grad(&b, &pred, TargetYaw::Anchored);
        let p = Tensor::from_vec(&Device::Cpu, &b.target_shape, pred).unwrap();
        let t = Tensor::from_vec(&Device::Cpu, &b.target_shape, b.target.clone()).unwrap();
        let pe = loss::mpjpe(&p, &t, Some(&b.weights))
            .unwrap()
            .0
            .to_vec()
            .unwrap()[0];
        let ve = loss::mpjve(&p, &t, Some(&b.weights))
            .unwrap()
            .0
            .to_vec()
            .unwrap()[0];
        // The same ops in the same order: the same bits (today's loss).
        assert_eq!(got.to_bits(), (pe + ve).to_bits());
    }

    #[test]
    fn yaw_free_gradients_match_finite_differences_with_the_yaw_held() {
        let b = batch();
        // A prediction that is neither turned nor exact: the target turned, then moved.
        let pred: Vec<f32> = turned(&b, [0.8, -1.3])
            .iter()
            .enumerate()
            .map(|(i, &v)| v + ((i * 31 % 17) as f32 - 8.0) / 40.0)
            .collect();
        let (_, analytic) = loss_and_grad(&b, &pred, TargetYaw::Free);
        // The target the step holds: turned onto this prediction once.
        let held = yaw_aligned_targets(&pred, &b.target, &b.weights, T);
        let held64: Vec<f64> = held.iter().map(|&v| v as f64).collect();
        let w64: Vec<f64> = b.weights.iter().map(|&v| v as f64).collect();
        let inv_pe = 1.0 / (J as f64 * w64.iter().sum::<f64>());
        let pairs: f64 = (0..B)
            .flat_map(|r| (0..T - 1).map(move |t| (r, t)))
            .map(|(r, t)| w64[r * T + t] * w64[r * T + t + 1])
            .sum();
        let inv_ve = 1.0 / (J as f64 * pairs);
        let f = |p: &[f64]| {
            loss::cpu::mpjpe(p, &held64, &b.weights, J) * inv_pe
                + loss::cpu::mpjve(p, &held64, &b.weights, B, T, J) * inv_ve
        };
        let p64: Vec<f64> = pred.iter().map(|&v| v as f64).collect();
        let h = 1e-5;
        for i in (0..p64.len()).step_by(7) {
            let (mut plus, mut minus) = (p64.clone(), p64.clone());
            plus[i] += h;
            minus[i] -= h;
            let fd = (f(&plus) - f(&minus)) / (2.0 * h);
            // f32 analytic gradient of means of ~100 terms against f64 central
            // differences (truncation ~h^2): the f32 tolerance of tests/finite_diff.rs.
            let a = analytic[i] as f64;
            assert!(
                (a - fd).abs() <= 1e-4 + 1e-3 * fd.abs(),
                "coordinate {i}: analytic {a}, finite difference {fd}"
            );
        }
    }
}
