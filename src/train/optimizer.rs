//! AdamW over a parameter store, with global gradient-norm clipping computed
//! on the device (no readback: the squared norm stays in a [1] tensor that the
//! AdamW kernel reads).

use crate::autograd::{Grads, Var};
use crate::error::Result;
use crate::nn::params::ParamStore;
use crate::ops::adamw::{self, AdamWConfig};
use crate::ops::reduce;
use crate::tensor::Tensor;

/// Optimizer state: first and second moments per parameter, and the step count.
#[derive(Clone, Debug)]
pub struct AdamW {
    pub cfg: AdamWConfig,
    /// Steps taken so far (the next step is `step + 1`).
    pub step: u64,
    pub m: Vec<Option<Tensor>>,
    pub v: Vec<Option<Tensor>>,
}

impl AdamW {
    /// Fresh state for `store`.
    pub fn new(cfg: AdamWConfig, store: &ParamStore) -> Self {
        AdamW {
            cfg,
            step: 0,
            m: vec![None; store.len()],
            v: vec![None; store.len()],
        }
    }

    /// One step for every trainable parameter whose var (by param id in
    /// `vars`) received a gradient. Returns the [1] squared global gradient
    /// norm (before clipping) as a device tensor.
    ///
    /// # Errors
    /// Propagates kernel errors.
    pub fn step(&mut self, store: &mut ParamStore, vars: &[Var], grads: &Grads) -> Result<Tensor> {
        self.apply(store, vars, grads, None)
    }

    /// [`AdamW::step`] on the gradients of a loss scaled by `scale` (mixed
    /// precision): the kernels divide by it, and when the gradients overflowed
    /// (a non-finite norm) every parameter skips the step. Reads the norm back
    /// to tell; a skipped step leaves the step count as it was.
    ///
    /// # Errors
    /// Propagates kernel errors.
    pub fn step_scaled(
        &mut self,
        store: &mut ParamStore,
        vars: &[Var],
        grads: &Grads,
        scale: f32,
    ) -> Result<ScaledStep> {
        let gsq = self.apply(store, vars, grads, Some(1.0 / scale))?;
        let grad_sq_norm = gsq.to_vec()?[0];
        let applied = grad_sq_norm.is_finite();
        if !applied {
            self.step -= 1;
        }
        Ok(ScaledStep {
            grad_sq_norm,
            applied,
        })
    }

    /// Record the AdamW kernels; `unscale` = Some(1 / S) undoes a loss scale S.
    fn apply(
        &mut self,
        store: &mut ParamStore,
        vars: &[Var],
        grads: &Grads,
        unscale: Option<f32>,
    ) -> Result<Tensor> {
        let ids: Vec<usize> = (0..store.len())
            .filter(|&i| {
                store.get(crate::nn::ParamId(i)).requires_grad && grads.get(vars[i]).is_some()
            })
            .collect();
        let gs: Vec<&Tensor> = ids.iter().map(|&i| grads.get(vars[i]).unwrap()).collect();
        let gsq = reduce::sum_sq_many(&gs)?;
        self.step += 1;
        for (&i, g) in ids.iter().zip(&gs) {
            let p = store.get_mut(crate::nn::ParamId(i));
            let dev = p.value.device();
            let shape = p.value.shape().to_vec();
            let m = self.m[i].get_or_insert_with(|| Tensor::zeros(&dev, &shape));
            let v = self.v[i].get_or_insert_with(|| Tensor::zeros(&dev, &shape));
            adamw::step_scaled(&mut p.value, g, m, v, &gsq, self.step, &self.cfg, unscale)?;
        }
        Ok(gsq)
    }
}

/// What a step on scaled gradients did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScaledStep {
    /// The squared global norm of the scaled gradients (not finite on overflow).
    pub grad_sq_norm: f32,
    /// False when the gradients overflowed and every parameter kept its value.
    pub applied: bool,
}
