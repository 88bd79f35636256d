//! What a trained model is run on at test time: the input as given, or the input
//! and its mirror image, averaged (MotionBERT's flip augmentation at evaluation,
//! carried over to several uncalibrated views).
//!
//! Why a mirrored input has a known answer: flipping every view's image left to
//! right and swapping the left and right joint labels shows an ordinary person, the
//! mirror image of the real one, filmed by the mirror image of the rig (each camera
//! reflected in a vertical plane and its x axis turned back, which keeps it upright
//! and right-handed; the 2D normalisation is centred on the hips, so where the flip
//! puts the principal point does not matter). Reflecting the model's answer back
//! and swapping the labels again gives a second estimate of the real pose:
//! - a monocular model answers in its camera's frame, where the flip negates X;
//! - a multi-view model answers in the anchored frame (Z up, the first camera on
//!   +X), which the reflection in the vertical plane through that camera and the
//!   subject keeps, negating Y;
//! - a yaw-free model's horizontal axes point anywhere, so its mirrored answer is
//!   further turned about Z onto the plain one ([`best_yaw`]) before the average.
//!
//! The average costs a second forward pass. Training mirrors its 3D data
//! (`data::augment::mirror`), so a mirrored input is as likely as the real one.

use crate::autograd::Tape;
use crate::data::skeleton::{mirror_joint, J};
use crate::error::Result;
use crate::model::batch::{best_yaw, turn_about_z, Input, TargetYaw};
use crate::model::config::MetaEnum;
use crate::model::LoadedModel;
use crate::nn::Fwd;

/// How a model's input is used at test time.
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
#[serde(rename_all = "kebab-case")]
pub enum TestTime {
    /// One forward pass on the input as given.
    Plain,
    /// The mean of the plain answer and the reflected-back answer to the mirrored input.
    #[default]
    Flip,
}

impl MetaEnum for TestTime {
    const NAMES: &'static [(Self, &'static str)] =
        &[(TestTime::Plain, "plain"), (TestTime::Flip, "flip")];
    const UNWRITTEN: Option<Self> = None;
}

/// `kp` ([..., J, 3]: x, y, confidence per joint) seen in a mirror: x negated
/// (the normalised 2D is centred, so this flips the image) and each left joint
/// swapped with its right one.
pub fn mirror_keypoints(kp: &[f32]) -> Vec<f32> {
    let mut out = vec![0.0f32; kp.len()];
    for (o, i) in out.chunks_mut(J * 3).zip(kp.chunks(J * 3)) {
        for j in 0..J {
            let s = mirror_joint(j);
            o[3 * j] = -i[3 * s];
            o[3 * j + 1] = i[3 * s + 1];
            o[3 * j + 2] = i[3 * s + 2];
        }
    }
    out
}

/// `pose` ([..., J, 3]) reflected in the plane `axis` = 0 (axis 0: X, 1: Y) with
/// left and right swapped: the pose whose mirror image `pose` is.
pub fn mirror_pose(pose: &[f32], axis: usize) -> Vec<f32> {
    let mut out = vec![0.0f32; pose.len()];
    for (o, i) in out.chunks_mut(J * 3).zip(pose.chunks(J * 3)) {
        for j in 0..J {
            let s = mirror_joint(j);
            o[3 * j..3 * j + 3].copy_from_slice(&i[3 * s..3 * s + 3]);
            o[3 * j + axis] = -o[3 * j + axis];
        }
    }
    out
}

/// One forward pass: the model's output values for `input` ([N, T, J, 3], or
/// whatever layout its `predict` gives).
fn forward(m: &LoadedModel, input: &Input) -> Result<Vec<f32>> {
    let mut tape = Tape::new();
    let mut f = Fwd::new(&mut tape, &m.store);
    let y = m.model.predict(&mut f, input, &m.device())?;
    f.tape.value(y).to_vec()
}

/// `m`'s poses for `input` ([N, T, J, 3] for a window model), run as `test_time`
/// says; `yaw` is the frame its weights answer in (`TargetYaw::from_metadata`).
/// Frames of a window are T = `input.frames` (1 for a frame model's rows).
///
/// # Errors
/// On model errors.
pub fn predict(
    m: &LoadedModel,
    input: &Input,
    yaw: TargetYaw,
    test_time: TestTime,
) -> Result<Vec<f32>> {
    let plain = forward(m, input)?;
    if test_time == TestTime::Plain {
        return Ok(plain);
    }
    let mirrored = Input {
        x: mirror_keypoints(&input.x),
        ..input.clone()
    };
    let axis = if m.kind().is_monocular() { 0 } else { 1 };
    let back = mirror_pose(&forward(m, &mirrored)?, axis);
    // Rows of the output: one window each (the output is n rows of equal size).
    let row = plain.len() / input.n.max(1);
    let frames = row / (J * 3);
    let mut out = Vec::with_capacity(plain.len());
    for (p, b) in plain.chunks(row.max(1)).zip(back.chunks(row.max(1))) {
        let b = if yaw == TargetYaw::Free && !m.kind().is_monocular() {
            turn_about_z(b, best_yaw(p, b, &vec![1.0; frames]))
        } else {
            b.to_vec()
        };
        out.extend(p.iter().zip(&b).map(|(u, v)| 0.5 * (u + v)));
    }
    Ok(out)
}
