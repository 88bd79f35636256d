//! Running a trained model over dataset windows, in batches, returning each
//! window's prediction in the frame of its ground truth.

use crate::autograd::Tape;
use crate::data::rig::Window;
use crate::data::skeleton::J;
use crate::error::Result;
use crate::model::{AnyModel, LoadedModel};
use crate::nn::Fwd;
use crate::tensor::{Device, Tensor};
use crate::train::batch;

/// The device a model's parameters live on.
pub fn device_of(m: &LoadedModel) -> Device {
    m.store
        .iter()
        .next()
        .map(|(_, p)| p.value.device())
        .unwrap_or(Device::Cpu)
}

/// Predictions [T, J, 3] for each window (STA-TFM, MPL: world; the target frame).
/// For a DSTformer, the prediction from view `mono_view` (camera frame).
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
    let dev = device_of(m);
    let mut out = Vec::with_capacity(ws.len());
    for chunk in ws.chunks(batch_size.max(1)) {
        let mut tape = Tape::new();
        let mut f = Fwd::new(&mut tape, &m.store);
        let y = match &m.model {
            AnyModel::StaTfm(s) => {
                let b = batch::sta_tfm(chunk, views, frames);
                let x = f.tape.leaf(Tensor::from_vec(&dev, &b.x_shape, b.x)?, false);
                s.forward(&mut f, x, &b.mask)?
            }
            AnyModel::Mpl(p) => {
                let b = batch::mpl(chunk, views, frames);
                let x = f.tape.leaf(Tensor::from_vec(&dev, &b.x_shape, b.x)?, false);
                p.forward(&mut f, x, Some(&b.mask))?
            }
            AnyModel::Dstformer(d) => {
                let n = chunk.len();
                let xs: Vec<f32> = chunk
                    .iter()
                    .flat_map(|w| {
                        w.x2d[mono_view * frames * J * 3..(mono_view + 1) * frames * J * 3]
                            .iter()
                            .copied()
                    })
                    .collect();
                let x = f
                    .tape
                    .leaf(Tensor::from_vec(&dev, &[n, frames, J, 3], xs)?, false);
                d.forward(&mut f, x)?.out
            }
        };
        let v = f.tape.value(y).to_vec()?;
        out.extend(v.chunks(frames * J * 3).map(|c| c.to_vec()));
    }
    Ok(out)
}
