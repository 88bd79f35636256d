//! Running a trained model over dataset windows, in batches, returning each
//! window's prediction in the frame of its ground truth.

use crate::autograd::Tape;
use crate::data::rig::Window;
use crate::data::skeleton::J;
use crate::error::Result;
use crate::model::{Input, LoadedModel};
use crate::nn::Fwd;

/// Predictions [T, J, 3] for each window (multi-view models: world, the
/// target's frame). A monocular model lifts view `mono_view` (camera frame).
///
/// # Errors
/// On model errors.
pub fn predict(
    m: &LoadedModel,
    ws: &[&Window],
    views: usize,
    frames: usize,
    batch_size: usize,
    mono_view: usize,
) -> Result<Vec<Vec<f32>>> {
    let dev = m.device();
    let mono = m.kind().is_monocular();
    let mut out = Vec::with_capacity(ws.len());
    for chunk in ws.chunks(batch_size.max(1)) {
        let mut input = Input::from_windows(chunk, views, frames);
        if mono {
            input = input.view(mono_view);
        }
        let mut tape = Tape::new();
        let mut f = Fwd::new(&mut tape, &m.store);
        let y = m.model.predict(&mut f, &input, &dev)?;
        let v = f.tape.value(y).to_vec()?;
        out.extend(v.chunks(frames * J * 3).map(|c| c.to_vec()));
    }
    Ok(out)
}
