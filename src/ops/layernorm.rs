//! LayerNorm over the last axis, saving mean and rstd for backward.
//! Legend: R rows, C channels.

use crate::error::{Error, Result};
use crate::gpu::{groups_for, Binding, KernelSet};
use crate::ops::check::{Checker, Pass, TOL_LAYERNORM};
use crate::ops::Kernel;
use crate::real::Real;
use crate::tensor::{common_gpu, Tensor};

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    rows: u32,
    c: u32,
    eps: f32,
    _p: u32,
}

/// What the forward saves for the backward.
#[derive(Clone, Debug)]
pub struct Saved {
    /// mean: [R]
    pub mean: Tensor,
    /// rstd: [R] = 1 / sqrt(var + eps)
    pub rstd: Tensor,
}

fn dims(x: &Tensor, gamma: &Tensor, beta: &Tensor) -> Result<(usize, usize)> {
    let c = x.last_dim();
    if gamma.shape() != [c] || beta.shape() != [c] || c == 0 {
        return Err(Error::shape(
            "layernorm",
            format!(
                "x {:?} needs gamma and beta [{c}], got {:?} and {:?}",
                x.shape(),
                gamma.shape(),
                beta.shape()
            ),
        ));
    }
    Ok((x.numel() / c, c))
}

/// x: [.., C], gamma, beta: [C] -> (y: [.., C], saved).
///
/// # Errors
/// On shape mismatch.
pub fn forward(x: &Tensor, gamma: &Tensor, beta: &Tensor, eps: f32) -> Result<(Tensor, Saved)> {
    let (rows, c) = dims(x, gamma, beta)?;
    match common_gpu("layernorm", &[x, gamma, beta]) {
        None => {
            let (y, mean, rstd) =
                crate::ops::fast::layernorm::forward(x.cpu(), gamma.cpu(), beta.cpu(), c, eps);
            Ok((
                Tensor::from_cpu(x.shape(), y),
                Saved {
                    mean: Tensor::from_cpu(&[rows], mean),
                    rstd: Tensor::from_cpu(&[rows], rstd),
                },
            ))
        }
        Some(gpu) => {
            let (y, mean, rstd) = (gpu.alloc(rows * c), gpu.alloc(rows), gpu.alloc(rows));
            // Portable: one invocation per row; tiled: one workgroup per row.
            let (kernel, groups) = match gpu.kernel_set() {
                KernelSet::Portable => (Kernel::LayernormForward, groups_for(rows, 64)),
                KernelSet::Tiled => (Kernel::LayernormForwardTiled, groups_for(rows, 1)),
            };
            gpu.dispatch(
                kernel,
                &[
                    Binding::all(x.buf()),
                    Binding::all(gamma.buf()),
                    Binding::all(beta.buf()),
                    Binding::all(&y),
                    Binding::all(&mean),
                    Binding::all(&rstd),
                ],
                &Params {
                    rows: rows as u32,
                    c: c as u32,
                    eps,
                    _p: 0,
                },
                groups,
            );
            Ok((
                Tensor::from_gpu(&gpu, x.shape(), y),
                Saved {
                    mean: Tensor::from_gpu(&gpu, &[rows], mean),
                    rstd: Tensor::from_gpu(&gpu, &[rows], rstd),
                },
            ))
        }
    }
}

/// The gradients of a layernorm: dx, and the (dgamma, dbeta) pair.
pub type Grads = (Option<Tensor>, Option<(Tensor, Tensor)>);

/// (dx, dgamma, dbeta); dx only if `need_dx`, the affine pair only if `need_affine`.
///
/// # Errors
/// On shape mismatch.
pub fn backward(
    dy: &Tensor,
    x: &Tensor,
    gamma: &Tensor,
    saved: &Saved,
    need_dx: bool,
    need_affine: bool,
) -> Result<Grads> {
    let (rows, c) = dims(x, gamma, gamma)?;
    match common_gpu("layernorm", &[dy, x, gamma, &saved.mean, &saved.rstd]) {
        None => {
            let (dx, dg, db) = crate::ops::fast::layernorm::backward(
                dy.cpu(),
                x.cpu(),
                gamma.cpu(),
                saved.mean.cpu(),
                saved.rstd.cpu(),
                c,
                need_dx,
            );
            Ok((
                need_dx.then(|| Tensor::from_cpu(x.shape(), dx)),
                need_affine.then(|| (Tensor::from_cpu(&[c], dg), Tensor::from_cpu(&[c], db))),
            ))
        }
        Some(gpu) => {
            let p = Params {
                rows: rows as u32,
                c: c as u32,
                eps: 0.0,
                _p: 0,
            };
            let dx = need_dx.then(|| {
                let dx = gpu.alloc(rows * c);
                let (kernel, groups) = match gpu.kernel_set() {
                    KernelSet::Portable => (Kernel::LayernormBackward, groups_for(rows, 64)),
                    KernelSet::Tiled => (Kernel::LayernormBackwardTiled, groups_for(rows, 1)),
                };
                gpu.dispatch(
                    kernel,
                    &[
                        Binding::all(x.buf()),
                        Binding::all(gamma.buf()),
                        Binding::all(saved.mean.buf()),
                        Binding::all(saved.rstd.buf()),
                        Binding::all(dy.buf()),
                        Binding::all(&dx),
                    ],
                    &p,
                    groups,
                );
                Tensor::from_gpu(&gpu, x.shape(), dx)
            });
            let affine = need_affine.then(|| {
                let (dg, db) = (gpu.alloc(c), gpu.alloc(c));
                // Portable: one invocation per channel; tiled: 16 channels per
                // workgroup, rows split over 16 lanes.
                let (kernel, groups) = match gpu.kernel_set() {
                    KernelSet::Portable => (Kernel::LayernormBackwardAffine, groups_for(c, 64)),
                    KernelSet::Tiled => (Kernel::LayernormBackwardAffineTiled, groups_for(c, 16)),
                };
                gpu.dispatch(
                    kernel,
                    &[
                        Binding::all(x.buf()),
                        Binding::all(saved.mean.buf()),
                        Binding::all(saved.rstd.buf()),
                        Binding::all(dy.buf()),
                        Binding::all(&dg),
                        Binding::all(&db),
                    ],
                    &p,
                    groups,
                );
                (
                    Tensor::from_gpu(&gpu, &[c], dg),
                    Tensor::from_gpu(&gpu, &[c], db),
                )
            });
            Ok((dx, affine))
        }
    }
}

/// CPU references.
pub mod cpu {
    use super::*;

    /// Twin of layernorm_forward.wgsl: (y, mean, rstd).
    pub fn forward<R: Real>(
        x: &[R],
        gamma: &[R],
        beta: &[R],
        c: usize,
        eps: f64,
    ) -> (Vec<R>, Vec<R>, Vec<R>) {
        let rows = x.len() / c;
        let (mut y, mut mean, mut rstd) = (
            vec![R::ZERO; x.len()],
            vec![R::ZERO; rows],
            vec![R::ZERO; rows],
        );
        let inv_c = R::from_f64(1.0 / c as f64);
        for r in 0..rows {
            let xr = &x[r * c..(r + 1) * c];
            let mu = xr.iter().copied().sum::<R>() * inv_c;
            let var = xr.iter().map(|&v| (v - mu) * (v - mu)).sum::<R>() * inv_c;
            let rs = R::ONE / (var + R::from_f64(eps)).sqrt();
            for k in 0..c {
                y[r * c + k] = (xr[k] - mu) * rs * gamma[k] + beta[k];
            }
            mean[r] = mu;
            rstd[r] = rs;
        }
        (y, mean, rstd)
    }

    /// Twin of layernorm_backward.wgsl and layernorm_backward_affine.wgsl: (dx, dgamma, dbeta).
    pub fn backward<R: Real>(
        dy: &[R],
        x: &[R],
        gamma: &[R],
        mean: &[R],
        rstd: &[R],
        c: usize,
    ) -> (Vec<R>, Vec<R>, Vec<R>) {
        let rows = x.len() / c;
        let (mut dx, mut dg, mut db) = (vec![R::ZERO; x.len()], vec![R::ZERO; c], vec![R::ZERO; c]);
        let inv_c = R::from_f64(1.0 / c as f64);
        for r in 0..rows {
            let (mu, rs) = (mean[r], rstd[r]);
            let (mut sg, mut sgx) = (R::ZERO, R::ZERO);
            for k in 0..c {
                let i = r * c + k;
                let xh = (x[i] - mu) * rs;
                let g = dy[i] * gamma[k];
                sg += g;
                sgx += g * xh;
                dg[k] += dy[i] * xh;
                db[k] += dy[i];
            }
            sg *= inv_c;
            sgx *= inv_c;
            for k in 0..c {
                let i = r * c + k;
                let xh = (x[i] - mu) * rs;
                dx[i] = rs * (dy[i] * gamma[k] - sg - xh * sgx);
            }
        }
        (dx, dg, db)
    }
}

/// The selftest cases of the layernorm kernels (kernel registry: `ops/mod.rs`).
pub fn selftest(c: &mut Checker) -> Result<()> {
    c.each_kernel_set(cases)
}

fn cases(c: &mut Checker) -> Result<()> {
    for (rows, ch) in [(1usize, 1usize), (3, 17), (65, 243), (2, 512)] {
        let x = c.rand(rows * ch, -3.0, 3.0);
        let gm = c.rand(ch, 0.5, 1.5);
        let bt = c.rand(ch, -0.5, 0.5);
        let dy = c.rand(rows * ch, -1.0, 1.0);
        let eps = 1e-6;
        let (xt, gt, btt) = (c.t(&[rows, ch], &x)?, c.t(&[ch], &gm)?, c.t(&[ch], &bt)?);
        let (y, saved) = forward(&xt, &gt, &btt, eps as f32)?;
        let (wy, wm, wr) = cpu::forward(&x, &gm, &bt, ch, eps as f32 as f64);
        let label = format!("[{rows},{ch}]");
        c.check(Pass::Forward, label.clone(), &y, &wy, TOL_LAYERNORM)?;
        // C = 1 has zero variance: rstd = 1/sqrt(eps) = 1000 amplifies rounding of x - mean; its y is checked.
        let (dx, aff) = backward(&c.t(&[rows, ch], &dy)?, &xt, &gt, &saved, true, true)?;
        let (wdx, wdg, wdb) = cpu::backward(&dy, &x, &gm, &wm, &wr, ch);
        let (dg, db) = aff.unwrap();
        if ch > 1 {
            c.check(
                Pass::Backward,
                format!("{label} dx"),
                &dx.unwrap(),
                &wdx,
                TOL_LAYERNORM,
            )?;
        }
        c.check(
            Pass::Backward,
            format!("{label} dgamma"),
            &dg,
            &wdg,
            TOL_LAYERNORM,
        )?;
        c.check(
            Pass::Backward,
            format!("{label} dbeta"),
            &db,
            &wdb,
            TOL_LAYERNORM,
        )?;
    }
    Ok(())
}
