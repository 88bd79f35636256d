//! Mixed precision: f16 products in every matmul (switched on per GPU for a
//! run's lifetime by [`MixedGuard`]) and dynamic loss scaling ([`LossScaler`]),
//! which [`backward_and_step`] applies: the backward runs on S * loss so small
//! gradients survive f16, the optimizer divides by S and skips a step whose
//! gradients overflowed.

use crate::autograd::{Tape, Var};
use crate::error::{Error, Result};
use crate::nn::ParamStore;
use crate::tensor::{Device, Tensor};
use crate::train::config::Precision;
use crate::train::AdamW;

/// Good steps after which the loss scale doubles.
pub const LOSS_SCALE_GROWTH: u32 = 500;

/// Dynamic loss scaling: halve on overflow (that step is skipped), double
/// after LOSS_SCALE_GROWTH good steps, within [1, 2^24].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LossScaler {
    pub scale: f32,
    pub good_steps: u32,
    pub skipped: u64,
}

impl LossScaler {
    /// A scaler starting at `scale`.
    pub fn new(scale: f32) -> LossScaler {
        LossScaler {
            scale,
            good_steps: 0,
            skipped: 0,
        }
    }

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
pub struct MixedGuard(Option<std::sync::Arc<crate::gpu::Gpu>>);

impl MixedGuard {
    /// Mixed precision on `device`'s GPU when `p` asks for it.
    ///
    /// # Errors
    /// Mixed precision on the CPU backend or on a GPU without SHADER_F16.
    pub fn new(p: Precision, device: &Device) -> Result<MixedGuard> {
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

/// Backward from the scalar `loss` and one optimizer step: plainly, or with
/// `scaler` (mixed precision) on the gradients of `scaler.scale * loss`, whose
/// overflow the optimizer reports as a skipped step and the scaler answers by
/// halving the scale.
///
/// # Errors
/// Propagates kernel errors.
pub fn backward_and_step(
    tape: &Tape,
    loss: Var,
    opt: &mut AdamW,
    store: &mut ParamStore,
    vars: &[Var],
    scaler: Option<&mut LossScaler>,
) -> Result<()> {
    match scaler {
        None => {
            let grads = tape.backward(loss)?;
            opt.step(store, vars, &grads)?;
        }
        Some(scaler) => {
            let dev = tape.value(loss).device();
            let grads = tape.backward_with(&[(loss, Tensor::full(&dev, &[1], scaler.scale))])?;
            let step = opt.step_scaled(store, vars, &grads, scaler.scale)?;
            scaler.update(step.grad_sq_norm);
        }
    }
    Ok(())
}
