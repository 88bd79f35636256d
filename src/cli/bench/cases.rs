//! The model-level benchmark cases, defined once: `sta-tfm bench` times them
//! on its device and `examples/bench_cpu.rs` on the CPU backend beside
//! PyTorch (tools/bench_torch.py), so both measure the same work under the
//! same names. A case is built into a [`Work`] closure (model, inputs and
//! optimizer made once, outside the timing); each call runs the work and
//! waits for the device.
//! Legend: B batch (windows), V views, T frames, J = 17 joints.

use crate::autograd::Tape;
use crate::error::{Error, Result};
use crate::model::{Dstformer, LoadedModel, StaTfm};
use crate::nn::Fwd;
use crate::ops::adamw::AdamWConfig;
use crate::train::AdamW;
use crate::{Device, Tensor};

/// One timed unit of work; it has finished on the device when it returns.
pub type Work = Box<dyn FnMut() -> Result<()>>;

/// What a case runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ModelCase {
    /// DSTformer forward (representation and head) of `seqs` sequences of `frames` frames.
    DstForward {
        preset: &'static str,
        seqs: usize,
        frames: usize,
    },
    /// STA-TFM forward at B windows of V = 4 views x T = 36 frames.
    StaForward { preset: &'static str, batch: usize },
    /// One STA-TFM training step as `train` takes it without the backbone
    /// cache: forward (frozen backbone included), MPJPE + MPJVE, backward, AdamW.
    StaTrainStep { preset: &'static str, batch: usize },
    /// One step of the DSTformer's monocular pretraining (`train --arch
    /// dstformer`): `windows` x 4 views as sequences of 36 frames, every
    /// parameter trained.
    DstTrainStep {
        preset: &'static str,
        windows: usize,
    },
}

/// Views and frames of the STA-TFM cases (the paper's setting).
pub const VIEWS: usize = 4;
/// Frames per window of every STA-TFM case.
pub const FRAMES: usize = 36;

/// Every model case, by its short name (the one `bench_cpu` and
/// `bench_torch.py` take), in the order both run them: each model's
/// forwards from the smallest, then the training steps, so that `sta-tfm
/// bench` can estimate each case from the ones before it.
pub const MODEL_CASES: &[(&str, ModelCase)] = &[
    ("dst-mb-lite-4x36", dst_fwd("mb-lite", 4, 36)),
    ("dst-mb-lite-1x243", dst_fwd("mb-lite", 1, 243)),
    ("dst-mb-4x36", dst_fwd("mb", 4, 36)),
    ("dst-mb-1x243", dst_fwd("mb", 1, 243)),
    // The pretraining step's forward alone (and the estimate of its time).
    ("dst-small-16x4x36", dst_fwd("small", 64, 36)),
    ("small-fwd-b1", sta_fwd("small", 1)),
    ("small-fwd-b16", sta_fwd("small", 16)),
    ("paper-fwd-b1", sta_fwd("paper", 1)),
    ("paper-fwd-b16", sta_fwd("paper", 16)),
    ("small-train-b16", sta_train("small", 16)),
    ("paper-train-b16", sta_train("paper", 16)),
    (
        "dst-small-train-b16",
        ModelCase::DstTrainStep {
            preset: "small",
            windows: 16,
        },
    ),
];

const fn dst_fwd(preset: &'static str, seqs: usize, frames: usize) -> ModelCase {
    ModelCase::DstForward {
        preset,
        seqs,
        frames,
    }
}

const fn sta_fwd(preset: &'static str, batch: usize) -> ModelCase {
    ModelCase::StaForward { preset, batch }
}

const fn sta_train(preset: &'static str, batch: usize) -> ModelCase {
    ModelCase::StaTrainStep { preset, batch }
}

/// The case of a short name.
///
/// # Errors
/// When no case has that name (the message lists them).
pub fn find(name: &str) -> Result<ModelCase> {
    MODEL_CASES
        .iter()
        .find(|(n, _)| *n == name)
        .map(|c| c.1)
        .ok_or_else(|| {
            let names: Vec<&str> = MODEL_CASES.iter().map(|c| c.0).collect();
            Error::Invalid(format!(
                "bench: no case {name:?}; cases: {}",
                names.join(", ")
            ))
        })
}

impl ModelCase {
    /// The architecture and preset it runs.
    pub fn model(self) -> (&'static str, &'static str) {
        match self {
            ModelCase::DstForward { preset, .. } | ModelCase::DstTrainStep { preset, .. } => {
                ("dstformer", preset)
            }
            ModelCase::StaForward { preset, .. } | ModelCase::StaTrainStep { preset, .. } => {
                ("sta-tfm", preset)
            }
        }
    }

    /// Frames it processes per call (sequences x frames, or windows x views
    /// x frames): a forward's time scales about with it, so a larger case's
    /// time is estimated from a smaller one of the same model.
    pub fn frames(self) -> usize {
        match self {
            ModelCase::DstForward { seqs, frames, .. } => seqs * frames,
            ModelCase::StaForward { batch, .. } | ModelCase::StaTrainStep { batch, .. } => {
                batch * VIEWS * FRAMES
            }
            ModelCase::DstTrainStep { windows, .. } => windows * VIEWS * FRAMES,
        }
    }

    /// True for a training step (about three forwards' work).
    pub fn is_training(self) -> bool {
        matches!(
            self,
            ModelCase::StaTrainStep { .. } | ModelCase::DstTrainStep { .. }
        )
    }

    /// A description for tables: the model, its shape and what is timed.
    pub fn label(self) -> String {
        match self {
            ModelCase::DstForward {
                preset,
                seqs,
                frames,
            } => format!("dstformer {preset} forward, {seqs} x {frames} frames"),
            ModelCase::StaForward { preset, batch } => {
                format!("sta-tfm {preset} forward, B={batch} (V={VIEWS}, T={FRAMES})")
            }
            ModelCase::StaTrainStep { preset, batch } => format!(
                "sta-tfm {preset} training step, B={batch} (forward, loss, backward, AdamW)"
            ),
            ModelCase::DstTrainStep { preset, windows } => format!(
                "dstformer {preset} pretraining step, {} x {FRAMES} (forward, loss, backward, AdamW)",
                windows * VIEWS
            ),
        }
    }

    /// Build the case on `dev`: model (seed 0), inputs and optimizer.
    ///
    /// # Errors
    /// When the model cannot be made or the device fails.
    pub fn build(self, dev: &Device) -> Result<Work> {
        match self {
            ModelCase::DstForward {
                preset,
                seqs,
                frames,
            } => dst_forward(dev, preset, seqs, frames),
            ModelCase::StaForward { preset, batch } => sta_forward(dev, preset, batch),
            ModelCase::StaTrainStep { preset, batch } => sta_train_step(dev, preset, batch),
            ModelCase::DstTrainStep { preset, windows } => dst_train_step(dev, preset, windows),
        }
    }
}

/// Deterministic inputs in [-1, 1) (keypoints and confidences alike; the
/// values do not change the work).
pub fn input(dev: &Device, shape: &[usize]) -> Result<Tensor> {
    let n: usize = shape.iter().product();
    let data = (0..n)
        .map(|i| ((i * 7919) % 1000) as f32 / 500.0 - 1.0)
        .collect();
    Tensor::from_vec(dev, shape, data)
}

fn not_a(what: &str) -> Error {
    Error::Invalid(format!("bench: the preset is not a {what}"))
}

fn dst_forward(dev: &Device, preset: &str, seqs: usize, frames: usize) -> Result<Work> {
    let m = LoadedModel::init("dstformer", preset, dev, 0)?;
    let d = m
        .get::<Dstformer>()
        .ok_or_else(|| not_a("dstformer"))?
        .clone();
    let x = input(dev, &[seqs, frames, 17, 3])?;
    let dev = dev.clone();
    Ok(Box::new(move || {
        let mut tape = Tape::new();
        let mut f = Fwd::new(&mut tape, &m.store);
        let xv = f.tape.leaf(x.clone(), false);
        let o = d.forward(&mut f, xv)?;
        std::hint::black_box(f.tape.value(o.out));
        dev.sync()
    }))
}

/// An STA-TFM model of `preset` with 36-frame windows.
fn sta_model(dev: &Device, preset: &str) -> Result<(LoadedModel, StaTfm)> {
    let mut m = LoadedModel::init("sta-tfm", preset, dev, 0)?;
    m.get_mut::<StaTfm>()
        .ok_or_else(|| not_a("sta-tfm"))?
        .cfg
        .frames = FRAMES;
    // The layers hold parameter ids only; a copy leaves the store free to borrow mutably.
    let s = m.get::<StaTfm>().ok_or_else(|| not_a("sta-tfm"))?.clone();
    Ok((m, s))
}

fn sta_forward(dev: &Device, preset: &str, b: usize) -> Result<Work> {
    let (m, s) = sta_model(dev, preset)?;
    let x = input(dev, &[b, VIEWS, FRAMES, 17, 3])?;
    let mask = vec![1.0f32; b * VIEWS * FRAMES];
    let dev = dev.clone();
    Ok(Box::new(move || {
        let mut tape = Tape::new();
        let mut f = Fwd::new(&mut tape, &m.store);
        let xv = f.tape.leaf(x.clone(), false);
        let y = s.forward(&mut f, xv, &mask)?;
        std::hint::black_box(f.tape.value(y));
        dev.sync()
    }))
}

fn sta_train_step(dev: &Device, preset: &str, b: usize) -> Result<Work> {
    let (mut m, s) = sta_model(dev, preset)?;
    let mut opt = AdamW::new(AdamWConfig::default(), &m.store);
    let x = input(dev, &[b, VIEWS, FRAMES, 17, 3])?;
    let target = input(dev, &[b, FRAMES, 17, 3])?;
    let mask = vec![1.0f32; b * VIEWS * FRAMES];
    let dev = dev.clone();
    Ok(Box::new(move || {
        let mut tape = Tape::new();
        let mut f = Fwd::new(&mut tape, &m.store);
        let xv = f.tape.leaf(x.clone(), false);
        let y = s.forward(&mut f, xv, &mask)?;
        let tg = f.tape.leaf(target.clone(), false);
        let l1 = f.tape.mpjpe(y, tg, None)?;
        let l2 = f.tape.mpjve(y, tg, None)?;
        let l = f.tape.add(l1, l2)?;
        let vars = f.param_vars().to_vec();
        let grads = tape.backward(l)?;
        opt.step(&mut m.store, &vars, &grads)?;
        std::hint::black_box(tape.value(l));
        dev.sync()
    }))
}

fn dst_train_step(dev: &Device, preset: &str, windows: usize) -> Result<Work> {
    let mut m = LoadedModel::init("dstformer", preset, dev, 0)?;
    let d = m
        .get::<Dstformer>()
        .ok_or_else(|| not_a("dstformer"))?
        .clone();
    let mut opt = AdamW::new(AdamWConfig::default(), &m.store);
    let rows = windows * VIEWS;
    let x = input(dev, &[rows, FRAMES, 17, 3])?;
    let target = input(dev, &[rows, FRAMES, 17, 3])?;
    let dev = dev.clone();
    Ok(Box::new(move || {
        let mut tape = Tape::new();
        let mut f = Fwd::new(&mut tape, &m.store);
        let xv = f.tape.leaf(x.clone(), false);
        let y = d.forward(&mut f, xv)?.out;
        let tg = f.tape.leaf(target.clone(), false);
        let l1 = f.tape.mpjpe(y, tg, None)?;
        let l2 = f.tape.mpjve(y, tg, None)?;
        let l = f.tape.add(l1, l2)?;
        let vars = f.param_vars().to_vec();
        let grads = tape.backward(l)?;
        opt.step(&mut m.store, &vars, &grads)?;
        std::hint::black_box(tape.value(l));
        dev.sync()
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn case_names_are_unique_and_found() {
        for (i, (name, case)) in MODEL_CASES.iter().enumerate() {
            assert_eq!(find(name).unwrap(), *case, "{name}");
            assert!(
                MODEL_CASES[i + 1..].iter().all(|c| c.0 != *name),
                "{name} is listed twice"
            );
        }
        let e = find("paper-fwd-b17").unwrap_err().to_string();
        assert!(
            e.contains("paper-fwd-b16") && e.contains("small-train-b16"),
            "{e}"
        );
    }
}
