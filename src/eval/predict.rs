//! Running a trained model over dataset windows, in batches, returning each
//! window's prediction in the frame of its ground truth.

use crate::data::rig::Window;
use crate::data::skeleton::J;
use crate::error::Result;
use crate::model::batch::TargetYaw;
use crate::model::test_time::{self, TestTime};
use crate::model::{Input, LoadedModel};

/// Predictions [T, J, 3] for each window (multi-view models: world, the
/// target's frame; `yaw`: the frame the weights answer in). A monocular model
/// lifts view `mono_view` (camera frame). Each batch runs as `test_time` says.
///
/// # Errors
/// On model errors.
#[allow(clippy::too_many_arguments)]
pub fn predict(
    m: &LoadedModel,
    ws: &[&Window],
    views: usize,
    frames: usize,
    batch_size: usize,
    mono_view: usize,
    yaw: TargetYaw,
    test_time: TestTime,
) -> Result<Vec<Vec<f32>>> {
    let mono = m.kind().is_monocular();
    let mut out = Vec::with_capacity(ws.len());
    for chunk in ws.chunks(batch_size.max(1)) {
        let mut input = Input::from_windows(chunk, views, frames);
        if mono {
            input = input.view(mono_view);
        }
        let v = test_time::predict(m, &input, yaw, test_time)?;
        out.extend(v.chunks(frames * J * 3).map(|c| c.to_vec()));
    }
    Ok(out)
}
