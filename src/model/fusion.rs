//! STA-TFM's fusion over views: the mask-aware weighted mean over the view
//! axis, in place of the Conv1d(V -> 1, kernel 1) an MPL-style fusion uses.
//!
//! weights a[r, v] = m[r, v] exp(theta_v) / sum_v' m[r, v'] exp(theta_v'), so
//! each view slot has one learned weight, the weights are renormalised over
//! the valid views (a missing camera contributes exactly nothing), and with
//! all views valid it is a Conv1d with positive weights summing to one.
//! theta starts at 0: the plain mean over valid views.
//! Legend: R = B*T rows, V views, D token channels.

use crate::autograd::Var;
use crate::error::{Error, Result};
use crate::nn::layers::{join, Builder, Fwd, Init};
use crate::nn::params::ParamId;
use crate::tensor::Tensor;

/// `weighted_mean.weight` [V] (log-weights theta), `weighted_mean.bias` [1].
#[derive(Clone, Copy, Debug)]
pub struct MaskedViewMean {
    pub weight: ParamId,
    pub bias: ParamId,
    pub views: usize,
}

impl MaskedViewMean {
    /// Register under `prefix`.
    ///
    /// # Errors
    /// When a name is taken.
    pub fn new(b: &mut Builder, prefix: &str, views: usize) -> Result<Self> {
        Ok(MaskedViewMean {
            weight: b.param(&join(prefix, "weight"), &[views], Init::Zeros)?,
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
        let theta = f.p(self.weight);
        let e = f.tape.unary(theta, crate::ops::unary::UnaryOp::Exp)?; // [V]
        let m = f.tape.leaf(mask.clone(), false);
        let em = f.tape.mul(m, e)?; // [R, V]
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
