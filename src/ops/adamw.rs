//! AdamW (Loshchilov & Hutter, "Decoupled Weight Decay Regularization"), the
//! update PyTorch's `torch.optim.AdamW` performs, in place, with optional
//! global gradient-norm clipping read on the device.

use crate::error::{Error, Result};
use crate::gpu::{groups_for, Binding};
use crate::ops::check::{Checker, Pass, Tolerance};
use crate::ops::Kernel;
use crate::real::Real;
use crate::tensor::{common_gpu, Tensor};

/// Optimizer hyper-parameters (defaults: the STA-TFM paper's lr, PyTorch's betas/eps/decay).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AdamWConfig {
    pub lr: f32,
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
    pub weight_decay: f32,
    /// Clip the global gradient norm to this value (None: no clipping).
    pub max_grad_norm: Option<f32>,
}

impl Default for AdamWConfig {
    fn default() -> Self {
        AdamWConfig {
            lr: 1e-4,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 0.01,
            max_grad_norm: Some(1.0),
        }
    }
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    n: u32,
    clip: u32,
    lr: f32,
    b1: f32,
    b2: f32,
    eps: f32,
    wd: f32,
    bc1: f32,
    bc2: f32,
    max_norm: f32,
    inv_scale: f32,
    skip_nonfinite: u32,
}

/// One AdamW step at `step` (1-based) on `param`, `m`, `v` in place.
/// `grad_sq_norm` is the [1] global sum of squared gradients (used when clipping).
///
/// # Errors
/// On shape mismatch or step 0.
pub fn step(
    param: &mut Tensor,
    grad: &Tensor,
    m: &mut Tensor,
    v: &mut Tensor,
    grad_sq_norm: &Tensor,
    step: u64,
    cfg: &AdamWConfig,
) -> Result<()> {
    step_scaled(param, grad, m, v, grad_sq_norm, step, cfg, None)
}

/// [`step`] for gradients of a loss multiplied by a loss scale S (mixed
/// precision): `unscale` = Some(1 / S) divides the gradients (and their norm)
/// by S, and a non-finite `grad_sq_norm` (an f16 overflow somewhere) skips the
/// step, leaving param, m and v as they were.
///
/// # Errors
/// As [`step`].
#[allow(clippy::too_many_arguments)]
pub fn step_scaled(
    param: &mut Tensor,
    grad: &Tensor,
    m: &mut Tensor,
    v: &mut Tensor,
    grad_sq_norm: &Tensor,
    step: u64,
    cfg: &AdamWConfig,
    unscale: Option<f32>,
) -> Result<()> {
    if grad.shape() != param.shape() || m.shape() != param.shape() || v.shape() != param.shape() {
        return Err(Error::shape(
            "adamw",
            format!(
                "param {:?}, grad {:?}, m {:?}, v {:?} differ",
                param.shape(),
                grad.shape(),
                m.shape(),
                v.shape()
            ),
        ));
    }
    if step == 0 {
        return Err(Error::Invalid("adamw: steps count from 1".into()));
    }
    let bc1 = 1.0 - (cfg.beta1 as f64).powi(step as i32);
    let bc2 = 1.0 - (cfg.beta2 as f64).powi(step as i32);
    match common_gpu("adamw", &[param, grad, m, v, grad_sq_norm]) {
        None => {
            let gsq = grad_sq_norm.cpu()[0];
            if unscale.is_some() && !gsq.is_finite() {
                return Ok(());
            }
            cpu::step_unscaled(
                param.cpu_mut(),
                grad.cpu(),
                m.cpu_mut(),
                v.cpu_mut(),
                gsq,
                bc1,
                bc2,
                cfg,
                unscale.unwrap_or(1.0),
            );
            Ok(())
        }
        Some(gpu) => {
            let n = param.numel();
            let p = Params {
                n: n as u32,
                clip: cfg.max_grad_norm.is_some() as u32,
                lr: cfg.lr,
                b1: cfg.beta1,
                b2: cfg.beta2,
                eps: cfg.eps,
                wd: cfg.weight_decay,
                bc1: bc1 as f32,
                bc2: bc2 as f32,
                max_norm: cfg.max_grad_norm.unwrap_or(0.0),
                inv_scale: unscale.unwrap_or(1.0),
                skip_nonfinite: unscale.is_some() as u32,
            };
            gpu.dispatch(
                Kernel::Adamw,
                &[
                    Binding::all(grad.buf()),
                    Binding::all(grad_sq_norm.buf()),
                    Binding::all(param.buf()),
                    Binding::all(m.buf()),
                    Binding::all(v.buf()),
                ],
                &p,
                groups_for(n, 256),
            );
            Ok(())
        }
    }
}

/// CPU reference.
pub mod cpu {
    use super::*;

    /// Clip factor min(1, max_norm / (||g|| + 1e-6)), as torch.nn.utils.clip_grad_norm_.
    pub fn clip_factor<R: Real>(grad_sq_norm: R, max_norm: Option<f32>) -> R {
        match max_norm {
            Some(mn) => {
                (R::from_f64(mn as f64) / (grad_sq_norm.sqrt() + R::from_f64(1e-6))).min(R::ONE)
            }
            None => R::ONE,
        }
    }

    /// Twin of adamw.wgsl.
    #[allow(clippy::too_many_arguments)]
    pub fn step<R: Real>(
        p: &mut [R],
        g: &[R],
        m: &mut [R],
        v: &mut [R],
        grad_sq_norm: R,
        bc1: f64,
        bc2: f64,
        cfg: &AdamWConfig,
    ) {
        step_unscaled(p, g, m, v, grad_sq_norm, bc1, bc2, cfg, 1.0)
    }

    /// Twin of adamw.wgsl with gradients multiplied by `inv_scale` (1: plain AdamW).
    #[allow(clippy::too_many_arguments)]
    pub fn step_unscaled<R: Real>(
        p: &mut [R],
        g: &[R],
        m: &mut [R],
        v: &mut [R],
        grad_sq_norm: R,
        bc1: f64,
        bc2: f64,
        cfg: &AdamWConfig,
        inv_scale: f32,
    ) {
        let s = R::from_f64(inv_scale as f64);
        let c = clip_factor(grad_sq_norm * s * s, cfg.max_grad_norm);
        let f = |x: f32| R::from_f64(x as f64);
        let (lr, b1, b2, eps, wd) = (
            f(cfg.lr),
            f(cfg.beta1),
            f(cfg.beta2),
            f(cfg.eps),
            f(cfg.weight_decay),
        );
        let (bc1, sbc2) = (R::from_f64(bc1), R::from_f64(bc2).sqrt());
        for i in 0..p.len() {
            let gi = c * s * g[i];
            let pi = p[i] * (R::ONE - lr * wd);
            m[i] = b1 * m[i] + (R::ONE - b1) * gi;
            v[i] = b2 * v[i] + (R::ONE - b2) * gi * gi;
            p[i] = pi - (lr / bc1) * m[i] / (v[i].sqrt() / sbc2 + eps);
        }
    }
}

/// The selftest cases of adamw.wgsl (kernel registry: `ops/mod.rs`).
pub fn selftest(c: &mut Checker) -> Result<()> {
    for (n, clip, step) in [
        (1usize, None, 1u64),
        (1000, Some(1.0f32), 3),
        (4099, Some(0.01), 10),
    ] {
        let p = c.rand(n, -1.0, 1.0);
        let g = c.rand(n, -2.0, 2.0);
        let m = c.rand(n, -0.1, 0.1);
        let v = c.rand(n, 0.0, 0.1);
        let gsq: f64 = g.iter().map(|x| x * x).sum::<f64>() as f32 as f64;
        let cfg = AdamWConfig {
            lr: 1e-2,
            weight_decay: 0.05,
            max_grad_norm: clip,
            ..Default::default()
        };
        let (bc1, bc2) = (
            1.0 - (cfg.beta1 as f64).powi(step as i32),
            1.0 - (cfg.beta2 as f64).powi(step as i32),
        );
        let (mut wp, mut wm, mut wv) = (p.clone(), m.clone(), v.clone());
        cpu::step(&mut wp, &g, &mut wm, &mut wv, gsq, bc1, bc2, &cfg);
        let (mut pt, gt, mut mt, mut vt) = (
            c.t(&[n], &p)?,
            c.t(&[n], &g)?,
            c.t(&[n], &m)?,
            c.t(&[n], &v)?,
        );
        let gsq_t = Tensor::from_vec(c.dev(), &[1], vec![gsq as f32])?;
        self::step(&mut pt, &gt, &mut mt, &mut vt, &gsq_t, step, &cfg)?;
        let label = format!("[{n}] step {step} clip {clip:?}");
        // sqrt and division per element; v near 0 makes the update sensitive, hence 1e-5.
        let tol = Tolerance {
            atol: 1e-6,
            rtol: 1e-5,
        };
        c.check(Pass::Forward, format!("{label} param"), &pt, &wp, tol)?;
        c.check(Pass::Forward, format!("{label} m"), &mt, &wm, tol)?;
        c.check(Pass::Forward, format!("{label} v"), &vt, &wv, tol)?;
    }
    Ok(())
}
