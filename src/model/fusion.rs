//! STA-TFM's fusion over views: the mask-aware weighted mean over the view
//! axis, in place of the Conv1d(V -> 1, kernel 1) an MPL-style fusion uses.
//!
//! weights a[r, v] = m[r, v] exp(theta_v) / sum_v' m[r, v'] exp(theta_v'), so
//! each view slot has one learned weight, the weights are renormalised over
//! the valid views (a missing camera contributes exactly nothing), and with
//! all views valid it is a Conv1d with positive weights summing to one.
//! theta starts at 0: the plain mean over valid views.
//!
//! With [`ViewSlots::Shared`] there is no theta: a[r, v] = m[r, v] / sum_v' m[r, v'],
//! the plain mean over the valid views, the same for every slot, so the mean
//! does not change when the views are permuted (only the order of the float sum does).
//! Legend: R = B*T rows, V views, D token channels.

use crate::autograd::Var;
use crate::error::{Error, Result};
use crate::model::config::MetaEnum;
use crate::nn::layers::{join, Builder, Fwd, Init};
use crate::nn::params::ParamId;
use crate::tensor::Tensor;

/// Whether the fusion's parameters depend on the view slot a camera is given in.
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
pub enum ViewSlots {
    /// A learned embedding per view slot added to the fusion tokens and a learned
    /// log-weight per slot in the mean over views (the paper's; every checkpoint
    /// from before this option). The output depends on the order the views come in.
    #[default]
    PerSlot,
    /// No per-slot parameters: no view embedding, and the plain mean over the valid
    /// views. The model is permutation-equivariant over views by construction, so it
    /// cannot tell which view is first and needs a yaw-free target (`--target-yaw free`).
    Shared,
}

/// Metadata key of [`ViewSlots`] (absent: `per-slot`).
pub const VIEW_SLOTS_KEY: &str = "view_slots";

/// In metadata: `shared`, or nothing for `per-slot`, so a per-slot model's file
/// holds exactly the entries every file from before the option does.
impl MetaEnum for ViewSlots {
    const NAMES: &'static [(Self, &'static str)] = &[
        (ViewSlots::PerSlot, "per-slot"),
        (ViewSlots::Shared, "shared"),
    ];
    const UNWRITTEN: Option<Self> = Some(ViewSlots::PerSlot);
}

/// `weighted_mean.weight` [V] (log-weights theta; none with shared slots),
/// `weighted_mean.bias` [1].
#[derive(Clone, Copy, Debug)]
pub struct MaskedViewMean {
    pub weight: Option<ParamId>,
    pub bias: ParamId,
    pub views: usize,
}

impl MaskedViewMean {
    /// Register under `prefix`; `slots` says whether there is a theta per slot.
    ///
    /// # Errors
    /// When a name is taken.
    pub fn new(b: &mut Builder, prefix: &str, views: usize, slots: ViewSlots) -> Result<Self> {
        let weight = match slots {
            ViewSlots::PerSlot => Some(b.param(&join(prefix, "weight"), &[views], Init::Zeros)?),
            ViewSlots::Shared => None,
        };
        Ok(MaskedViewMean {
            weight,
            bias: b.param(&join(prefix, "bias"), &[1], Init::Zeros)?,
            views,
        })
    }

    /// x: [R, V, D], mask: [R, V] (1 valid) -> [R, D].
    ///
    /// # Errors
    /// On shape mismatch.
    pub fn forward(&self, f: &mut Fwd, x: Var, mask: &Tensor) -> Result<Var> {
        let s = f.tape.value(x).shape().to_vec();
        if s.len() != 3 || s[1] != self.views || mask.shape() != [s[0], s[1]] {
            return Err(Error::shape(
                "view mean",
                format!(
                    "x {s:?} and mask {:?} must be [R, {v}, D] and [R, {v}]",
                    mask.shape(),
                    v = self.views
                ),
            ));
        }
        let (r, d) = (s[0], s[2]);
        let m = f.tape.leaf(mask.clone(), false);
        let em = match self.weight {
            Some(w) => {
                let theta = f.p(w);
                let e = f.tape.unary(theta, crate::ops::unary::UnaryOp::Exp)?; // [V]
                f.tape.mul(m, e)? // [R, V]
            }
            None => m, // [R, V]: every valid view weighs the same
        };
        let den = f.tape.sum_to(em, &[r, 1])?;
        let tiny = f
            .tape
            .leaf(Tensor::full(&mask.device(), &[1], 1e-12), false);
        let den = f.tape.add(den, tiny)?; // a frame with no valid view gets weights 0, not NaN
        let a = f.tape.div(em, den)?;
        let a = f.tape.reshape(a, &[r, 1, self.views])?;
        let y = f.tape.matmul(a, x, None, false, false)?; // [R, 1, D]
        let y = f.tape.reshape(y, &[r, d])?;
        let bias = f.p(self.bias);
        f.tape.add(y, bias)
    }
}
