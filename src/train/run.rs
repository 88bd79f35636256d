//! The training loop: the paper's recipe (AdamW, cosine annealing, gradient
//! clipping at 1, batch 16, loss MPJPE + lambda MPJVE), validation every epoch
//! with P-MPJPE, checkpoints (model, optimizer moments, step, epoch, configs)
//! written atomically, the best and the latest kept, bit-for-bit resume,
//! a progress line, a JSON-lines log and a loss-curve picture.

use crate::autograd::Tape;
use crate::autograd::Var;
use crate::data::dataset::{Dataset, Split};
use crate::data::rig::Window;
use crate::error::{Error, Result};
use crate::io::tensors;
use crate::model::{Batch, Input, LoadedModel, TrainSetup};
use crate::nn::Fwd;
use crate::ops::adamw::AdamWConfig;
use crate::progress::Progress;
use crate::tensor::{Device, Tensor};
use crate::train::schedule::Cosine;
use crate::train::AdamW;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::fmt::Write as _;
use std::io::Write;
use std::path::{Path, PathBuf};

/// What to train and how (defaults: the paper's recipe).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrainConfig {
    /// dstformer (monocular backbone pretraining), sta-tfm or mpl.
    pub arch: String,
    pub preset: String,
    pub epochs: usize,
    pub batch: usize,
    pub lr: f32,
    pub min_lr: f32,
    pub weight_decay: f32,
    /// Global gradient-norm clipping.
    pub clip: Option<f32>,
    /// Weight of MPJVE in the loss (0: the MPJPE-only ablation). Ignored for MPL (single frames).
    pub lambda: f32,
    pub seed: u64,
    /// A DSTformer weights file for STA-TFM's backbone.
    pub backbone: Option<PathBuf>,
    /// Train the backbone too (default: frozen, as the paper).
    pub finetune_backbone: bool,
    /// Use at most this many training / validation windows (quick runs).
    pub max_train: Option<usize>,
    pub max_val: Option<usize>,
    /// STA-TFM with a frozen backbone: compute the backbone's representation
    /// of every window once and train the fusion stage from it, when the cache
    /// fits in this many GiB (0 disables). Exact: a frozen backbone's output
    /// does not change during training.
    #[serde(default = "default_cache_gib")]
    pub cache_backbone_gib: f64,
    /// f32, or mixed precision on a GPU with SHADER_F16.
    #[serde(default)]
    pub precision: Precision,
    /// Mixed precision: the first loss scale (halved on each overflow, doubled
    /// after `LOSS_SCALE_GROWTH` good steps).
    #[serde(default = "default_loss_scale")]
    pub loss_scale: f32,
    /// Start from this trained model of the same arch (its config, not the
    /// preset's, and its weights; a fresh optimizer), e.g. to fine-tune the
    /// backbone of a trained STA-TFM.
    #[serde(default)]
    pub init: Option<PathBuf>,
}

/// Arithmetic of the training run.
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    Eq,
    serde::Serialize,
    serde::Deserialize,
    clap::ValueEnum,
)]
pub enum Precision {
    /// f32 everywhere (the default; the only choice on the CPU backend and on adapters without f16).
    #[default]
    F32,
    /// f16 products in every matmul (matmul_f16.wgsl) with f32 accumulation,
    /// f32 master weights, optimizer state and other kernels, and dynamic loss scaling.
    #[value(alias = "f16")]
    Mixed,
}

/// Good steps after which the loss scale doubles.
pub const LOSS_SCALE_GROWTH: u32 = 500;

fn default_loss_scale() -> f32 {
    4096.0
}

/// Dynamic loss scaling: halve on overflow (that step is skipped), double
/// after LOSS_SCALE_GROWTH good steps, within [1, 2^24].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LossScaler {
    pub scale: f32,
    pub good_steps: u32,
    pub skipped: u64,
}

impl LossScaler {
    /// Record one step's squared gradient norm (of the scaled loss); returns
    /// whether the step was applied.
    pub fn update(&mut self, grad_sq_norm: f32) -> bool {
        if grad_sq_norm.is_finite() {
            self.good_steps += 1;
            if self.good_steps >= LOSS_SCALE_GROWTH {
                self.scale = (self.scale * 2.0).min(16_777_216.0);
                self.good_steps = 0;
            }
            true
        } else {
            self.scale = (self.scale * 0.5).max(1.0);
            self.good_steps = 0;
            self.skipped += 1;
            false
        }
    }
}

/// Switches a GPU's mixed precision on for its lifetime (off again on drop,
/// error or not, so a shared device is left as it was).
struct MixedGuard(Option<std::sync::Arc<crate::gpu::Gpu>>);

impl MixedGuard {
    fn new(p: Precision, device: &Device) -> Result<MixedGuard> {
        if p == Precision::F32 {
            return Ok(MixedGuard(None));
        }
        let gpu = device.gpu().ok_or_else(|| {
            Error::Invalid(
                "mixed precision runs on a GPU with SHADER_F16; the CPU backend trains in f32"
                    .into(),
            )
        })?;
        gpu.set_mixed_precision(true)?;
        Ok(MixedGuard(Some(gpu.clone())))
    }
}

impl Drop for MixedGuard {
    fn drop(&mut self) {
        if let Some(g) = &self.0 {
            let _ = g.set_mixed_precision(false);
        }
    }
}

fn default_cache_gib() -> f64 {
    8.0
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            arch: "sta-tfm".into(),
            preset: "small".into(),
            epochs: 5,
            batch: 16,
            lr: 1e-4,
            min_lr: 0.0,
            weight_decay: 0.01,
            clip: Some(1.0),
            lambda: 1.0,
            seed: 0,
            backbone: None,
            finetune_backbone: false,
            max_train: None,
            max_val: None,
            cache_backbone_gib: default_cache_gib(),
            precision: Precision::F32,
            loss_scale: default_loss_scale(),
            init: None,
        }
    }
}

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
    pub windows_per_second: f64,
}

/// Where the run's files are.
#[derive(Clone, Debug)]
pub struct TrainResult {
    pub best: PathBuf,
    pub latest: PathBuf,
    pub log: Vec<EpochLog>,
}

fn model_for(
    cfg: &TrainConfig,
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
    if let Some(path) = &cfg.init {
        let mut m = LoadedModel::load(path, device)?;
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
        return Ok(m);
    }
    let mut m = LoadedModel::init(&cfg.arch, &cfg.preset, device, cfg.seed)?;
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

/// Frozen-backbone representations, one [V, T, J, R] vector per window, in window order.
pub type RepCache = Vec<Vec<f32>>;

/// The cache for `ws` when `m` has a frozen first stage and the cache fits
/// in `budget_gib`; None otherwise (with the reason printed).
///
/// # Errors
/// On model errors.
pub fn build_rep_cache(
    m: &LoadedModel,
    ws: &[&Window],
    views: usize,
    frames: usize,
    batch_size: usize,
    budget_gib: f64,
    what: &str,
) -> Result<Option<RepCache>> {
    let Some(fb) = m.model.frozen_backbone() else {
        return Ok(None);
    };
    if budget_gib <= 0.0 || ws.is_empty() {
        return Ok(None);
    }
    let per = fb.rep_len(views, frames);
    let gib = (per * ws.len() * 4) as f64 / (1u64 << 30) as f64;
    if gib > budget_gib {
        eprintln!("backbone cache for {what}: {gib:.1} GiB exceeds the {budget_gib} GiB budget; running the frozen backbone every step instead");
        return Ok(None);
    }
    let dev = m.device();
    let mut prog = Progress::new(
        &format!("backbone cache ({what}, {gib:.2} GiB)"),
        ws.len(),
        "windows",
    );
    let mut out = Vec::with_capacity(ws.len());
    for chunk in ws.chunks(batch_size.max(1)) {
        let input = Input::from_windows(chunk, views, frames);
        let mut tape = Tape::new();
        let mut f = Fwd::new(&mut tape, &m.store);
        let rep = fb.representation(&mut f, &input, &dev)?; // [B*V, T, J, R]
        out.extend(f.tape.value(rep).to_vec()?.chunks(per).map(|c| c.to_vec()));
        prog.set(out.len());
    }
    Ok(Some(out))
}

/// Forward + loss on one batch, from the cached representations `rep` of its
/// windows when given; returns (tape, loss var, prediction var, param vars).
fn forward_loss(
    m: &LoadedModel,
    b: &Batch,
    rep: Option<&[&Vec<f32>]>,
    lambda: f32,
    dev: &Device,
) -> Result<(Tape, Var, Var, Vec<Var>)> {
    let mut tape = Tape::new();
    let mut f = Fwd::new(&mut tape, &m.store);
    let y = match (m.model.frozen_backbone(), rep) {
        (Some(fb), Some(rep)) => {
            let data: Vec<f32> = rep.iter().flat_map(|r| r.iter().copied()).collect();
            fb.predict_from_rep(&mut f, data, &b.input, dev)?
        }
        _ => m.model.predict(&mut f, &b.input, dev)?,
    };
    let y = if f.tape.value(y).shape() == b.target_shape.as_slice() {
        y
    } else {
        f.tape.reshape(y, &b.target_shape)?
    };
    let tg = f.tape.leaf(
        Tensor::from_vec(dev, &b.target_shape, b.target.clone())?,
        false,
    );
    let mut loss = f.tape.mpjpe(y, tg, Some(&b.weights))?;
    if lambda > 0.0 && b.target_shape[1] >= 2 {
        let ve = f.tape.mpjve(y, tg, Some(&b.weights))?;
        let ve = f.tape.scale(ve, lambda)?;
        loss = f.tape.add(loss, ve)?;
    }
    let vars = f.param_vars().to_vec();
    Ok((tape, loss, y, vars))
}

/// Save a checkpoint: model, optimizer moments, step, epoch and configs (atomic).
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
    let mut tensors = m.store.export()?;
    for (id, p) in m.store.iter() {
        if let (Some(mm), Some(vv)) = (&opt.m[id.0], &opt.v[id.0]) {
            tensors.push((
                format!("optim.m.{}", p.name),
                mm.shape().to_vec(),
                mm.to_vec()?,
            ));
            tensors.push((
                format!("optim.v.{}", p.name),
                vv.shape().to_vec(),
                vv.to_vec()?,
            ));
        }
    }
    let refs: Vec<(String, Vec<usize>, &[f32])> = tensors
        .iter()
        .map(|(n, s, d)| (n.clone(), s.clone(), d.as_slice()))
        .collect();
    let mut meta = m.metadata();
    meta.insert("checkpoint".into(), "true".into());
    meta.insert("step".into(), opt.step.to_string());
    meta.insert("epoch".into(), epoch.to_string());
    meta.insert(
        "loss_scale".into(),
        format!("{} {} {}", scaler.scale, scaler.good_steps, scaler.skipped),
    );
    meta.insert(
        "train_config".into(),
        serde_json::to_string(cfg).map_err(|e| Error::Invalid(e.to_string()))?,
    );
    meta.insert(
        "adamw".into(),
        serde_json::to_string(&opt.cfg).map_err(|e| Error::Invalid(e.to_string()))?,
    );
    tensors::write(path, &refs, &meta)
}

/// Load a checkpoint: (model, optimizer, epochs done, train config, loss scaler).
///
/// # Errors
/// When the file is not a checkpoint or does not parse.
pub fn load_checkpoint(
    path: &Path,
    device: &Device,
) -> Result<(LoadedModel, AdamW, usize, TrainConfig, LossScaler)> {
    let file = tensors::read(path)?;
    let meta_err = |k: &str| Error::Parse {
        path: path.to_path_buf(),
        position: format!("metadata {k}"),
        msg: "missing or malformed (is this a training checkpoint?)".into(),
    };
    let get = |k: &str| file.metadata.get(k).ok_or_else(|| meta_err(k));
    let step: u64 = get("step")?.parse().map_err(|_| meta_err("step"))?;
    let epoch: usize = get("epoch")?.parse().map_err(|_| meta_err("epoch"))?;
    let cfg: TrainConfig =
        serde_json::from_str(get("train_config")?).map_err(|_| meta_err("train_config"))?;
    let acfg: AdamWConfig = serde_json::from_str(get("adamw")?).map_err(|_| meta_err("adamw"))?;
    // Checkpoints from before mixed precision have no loss scale: start from the config's.
    let scaler = match file.metadata.get("loss_scale") {
        None => LossScaler {
            scale: cfg.loss_scale,
            good_steps: 0,
            skipped: 0,
        },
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
                _ => return Err(meta_err("loss_scale")),
            }
        }
    };
    let m = LoadedModel::load(path, device)?;
    let mut opt = AdamW::new(acfg, &m.store);
    opt.step = step;
    for (id, p) in m.store.iter() {
        for (slot, pre) in [(0, "optim.m."), (1, "optim.v.")] {
            if let Some(t) = file.tensors.get(&format!("{pre}{}", p.name)) {
                let tt = Tensor::from_vec(device, &t.shape, t.data.clone())?;
                if slot == 0 {
                    opt.m[id.0] = Some(tt);
                } else {
                    opt.v[id.0] = Some(tt);
                }
            }
        }
    }
    Ok((m, opt, epoch, cfg, scaler))
}

/// Validation: mean loss and metrics of the model on `ws`.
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
        let rep: Option<Vec<&Vec<f32>>> =
            cache.map(|c| c[k * batch_size.max(1)..][..chunk.len()].iter().collect());
        let (tape, loss, y, _) = forward_loss(m, &b, rep.as_deref(), lambda, &dev)?;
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
        preds = crate::eval::predict::predict(m, ws, views, frames, batch_size, 0)?;
    }
    let summary = crate::eval::run::score_model(mono, ws, &preds, frames);
    Ok((if n > 0 { loss_sum / n as f64 } else { f64::NAN }, summary))
}

/// Train; `resume` continues from a checkpoint (the run's config comes from it).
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
    std::fs::create_dir_all(out).map_err(|err| Error::Io {
        path: out.to_path_buf(),
        err,
    })?;
    let (views, frames) = (ds.manifest.rig.views, ds.manifest.rig.window);
    let (mut model, mut opt, start_epoch, cfg, mut scaler) = match resume {
        Some(p) => load_checkpoint(p, device)?,
        None => {
            let m = model_for(cfg, views, frames, device)?;
            let o = AdamW::new(
                AdamWConfig {
                    lr: cfg.lr,
                    weight_decay: cfg.weight_decay,
                    max_grad_norm: cfg.clip,
                    ..Default::default()
                },
                &m.store,
            );
            (
                m,
                o,
                0,
                cfg.clone(),
                LossScaler {
                    scale: cfg.loss_scale,
                    good_steps: 0,
                    skipped: 0,
                },
            )
        }
    };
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
    let (best, latest) = (out.join("best.safetensors"), out.join("latest.safetensors"));
    let log_path = out.join("log.jsonl");
    let mut log: Vec<EpochLog> = read_log(&log_path)
        .into_iter()
        .filter(|l| l.epoch < start_epoch)
        .collect();
    let mut best_val = log
        .iter()
        .map(|l| l.val_p_mpjpe_mm)
        .fold(f64::INFINITY, f64::min);
    let mut steps_csv = open_append(&out.join("steps.csv"), start_epoch == 0)?;
    let val_refs: Vec<&Window> = val_ws.iter().collect();
    let train_refs: Vec<&Window> = train_ws.iter().collect();
    let train_cache = build_rep_cache(
        &model,
        &train_refs,
        views,
        frames,
        cfg.batch,
        cfg.cache_backbone_gib,
        "training windows",
    )?;
    let val_cache = if train_cache.is_some() {
        build_rep_cache(
            &model,
            &val_refs,
            views,
            frames,
            cfg.batch,
            cfg.cache_backbone_gib,
            "validation windows",
        )?
    } else {
        None
    };
    let end_epoch = stop_after.map_or(cfg.epochs, |s| (start_epoch + s).min(cfg.epochs));
    for epoch in start_epoch..end_epoch {
        let t0 = std::time::Instant::now();
        let mut order: Vec<usize> = (0..train_ws.len()).collect();
        order.shuffle(&mut ChaCha8Rng::seed_from_u64(
            cfg.seed.wrapping_mul(1_000_003).wrapping_add(epoch as u64),
        ));
        let mut prog = Progress::new(
            &format!("epoch {}/{}", epoch + 1, cfg.epochs),
            steps_per_epoch as usize,
            "steps",
        );
        let (mut loss_sum, mut seen) = (0.0f64, 0usize);
        for (k, idx) in order.chunks(cfg.batch).enumerate() {
            let ws: Vec<&Window> = idx.iter().map(|&i| &train_ws[i]).collect();
            let b = model.model.batch(&ws, views, frames);
            if b.rows() == 0 {
                continue;
            }
            opt.cfg.lr = sched.at(opt.step);
            let rep: Option<Vec<&Vec<f32>>> = train_cache
                .as_ref()
                .map(|c| idx.iter().map(|&i| &c[i]).collect());
            let (tape, loss, _, vars) =
                forward_loss(&model, &b, rep.as_deref(), cfg.lambda, device)?;
            let l = if mixed {
                // Gradients of S * loss, so small ones survive f16; the optimizer divides by S.
                let grads =
                    tape.backward_with(&[(loss, Tensor::full(device, &[1], scaler.scale))])?;
                let gsq =
                    opt.step_scaled(&mut model.store, &vars, &grads, Some(1.0 / scaler.scale))?;
                let l = tape.value(loss).to_vec()?[0];
                if !scaler.update(gsq.to_vec()?[0]) {
                    opt.step -= 1; // the kernels skipped this step
                }
                l
            } else {
                let grads = tape.backward(loss)?;
                opt.step(&mut model.store, &vars, &grads)?;
                tape.value(loss).to_vec()?[0] // the one readback per step
            };
            if !l.is_finite() {
                return Err(Error::Invalid(format!("training diverged: loss {l} at step {} (epoch {}); the last good checkpoint is {}", opt.step, epoch + 1, latest.display())));
            }
            loss_sum += l as f64 * ws.len() as f64;
            seen += ws.len();
            let _ = writeln!(steps_csv, "{},{},{l},{}", opt.step, epoch + 1, opt.cfg.lr);
            prog.info = format!("loss {:.4}", loss_sum / seen as f64);
            if mixed {
                let _ = write!(
                    prog.info,
                    ", loss scale {} ({} steps skipped)",
                    scaler.scale, scaler.skipped
                );
            }
            prog.set(k + 1);
        }
        let _ = steps_csv.flush();
        let train_secs = t0.elapsed().as_secs_f64();
        let (val_loss, summary) = if val_refs.is_empty() {
            (f64::NAN, Default::default())
        } else {
            validate(
                &model,
                &val_refs,
                val_cache.as_ref(),
                views,
                frames,
                cfg.batch,
                cfg.lambda,
            )?
        };
        let entry = EpochLog {
            epoch,
            step: opt.step,
            train_loss: loss_sum / seen.max(1) as f64,
            val_loss,
            val_p_mpjpe_mm: summary.p_mpjpe.mean,
            val_mpjpe_mm: summary.mpjpe.mean,
            lr: opt.cfg.lr,
            seconds: t0.elapsed().as_secs_f64(),
            windows_per_second: seen as f64 / train_secs,
        };
        eprintln!(
            "epoch {}: train loss {:.4}, val loss {:.4}, val P-MPJPE {:.1} mm, val MPJPE {:.1} mm ({:.0} s)",
            epoch + 1,
            entry.train_loss,
            entry.val_loss,
            entry.val_p_mpjpe_mm,
            entry.val_mpjpe_mm,
            entry.seconds
        );
        save_checkpoint(&latest, &model, &opt, epoch + 1, &cfg, &scaler)?;
        if entry.val_p_mpjpe_mm < best_val || !best.exists() {
            best_val = entry.val_p_mpjpe_mm.min(best_val);
            save_checkpoint(&best, &model, &opt, epoch + 1, &cfg, &scaler)?;
        }
        log.push(entry);
        let lines: String = log
            .iter()
            .map(|l| serde_json::to_string(l).unwrap() + "\n")
            .collect();
        crate::io::write_atomic(&log_path, lines.as_bytes())?;
        let _ = plot_losses(out);
    }
    Ok(TrainResult { best, latest, log })
}

fn open_append(path: &Path, fresh: bool) -> Result<std::fs::File> {
    let io = |err| Error::Io {
        path: path.to_path_buf(),
        err,
    };
    if fresh {
        let mut f = std::fs::File::create(path).map_err(io)?;
        writeln!(f, "step,epoch,loss,lr").map_err(io)?;
        Ok(f)
    } else {
        std::fs::OpenOptions::new()
            .append(true)
            .create(true)
            .open(path)
            .map_err(io)
    }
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
