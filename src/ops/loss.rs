//! Pose losses: MPJPE (mean per-joint position error) and MPJVE (mean
//! per-joint velocity error, V_t = X_{t+1} - X_t), with per-frame weights
//! so padded frames of a window count for nothing.
//! Legend: B batch, T frames, J joints, F = B*T.

use crate::error::{Error, Result};
use crate::gpu::{groups_for, Binding};
use crate::ops::check::{Checker, Pass, TOL_ATTENTION};
use crate::ops::Kernel;
use crate::ops::{reduce, unary};
use crate::real::Real;
use crate::tensor::{common_gpu, Tensor};

/// What the backward needs besides pred and target.
#[derive(Clone, Debug)]
pub struct Saved {
    /// w: [B, T] frame weights (on the loss's device).
    pub weights: Tensor,
    /// 1 / (J * sum of weights) (MPJPE) or 1 / (J * sum_t w_t w_{t+1}) (MPJVE).
    pub inv_norm: f32,
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct PeParams {
    frames: u32,
    joints: u32,
    inv_norm: f32,
    _p: u32,
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct VeParams {
    batch: u32,
    frames: u32,
    joints: u32,
    inv_norm: f32,
}

/// pred, target: [B, T, J, 3]; returns (B, T, J).
fn dims(op: &'static str, pred: &Tensor, target: &Tensor) -> Result<(usize, usize, usize)> {
    let s = pred.shape();
    if s.len() != 4 || s[3] != 3 || target.shape() != s {
        return Err(Error::shape(
            op,
            format!(
                "pred and target must both be [B, T, J, 3]; got {:?} and {:?}",
                s,
                target.shape()
            ),
        ));
    }
    Ok((s[0], s[1], s[2]))
}

fn weights_tensor(
    op: &'static str,
    pred: &Tensor,
    weights: Option<&[f32]>,
    b: usize,
    t: usize,
) -> Result<(Vec<f32>, Tensor)> {
    let w = match weights {
        Some(w) if w.len() == b * t => w.to_vec(),
        Some(w) => {
            return Err(Error::shape(
                op,
                format!(
                    "frame weights need {b}x{t} = {} values, got {}",
                    b * t,
                    w.len()
                ),
            ))
        }
        None => vec![1.0; b * t],
    };
    let wt = Tensor::from_vec(&pred.device(), &[b, t], w.clone())?;
    Ok((w, wt))
}

/// MPJPE = sum_{f,j} w_f ||pred - target|| / (J sum_f w_f), as a [1] tensor.
///
/// # Errors
/// On shape mismatch.
pub fn mpjpe(pred: &Tensor, target: &Tensor, weights: Option<&[f32]>) -> Result<(Tensor, Saved)> {
    let (b, t, j) = dims("mpjpe", pred, target)?;
    let (w, wt) = weights_tensor("mpjpe", pred, weights, b, t)?;
    let wsum: f64 = w.iter().map(|&v| v as f64).sum();
    let inv_norm = if wsum > 0.0 {
        (1.0 / (j as f64 * wsum)) as f32
    } else {
        0.0
    };
    let saved = Saved {
        weights: wt,
        inv_norm,
    };
    let loss = match common_gpu("mpjpe", &[pred, target]) {
        None => Tensor::from_cpu(
            &[1],
            vec![cpu::mpjpe(pred.cpu(), target.cpu(), &w, j) * inv_norm],
        ),
        Some(gpu) => {
            let n = b * t * j;
            let dist = gpu.alloc(n);
            gpu.dispatch(
                Kernel::MpjpeForward,
                &[
                    Binding::all(pred.buf()),
                    Binding::all(target.buf()),
                    Binding::all(saved.weights.buf()),
                    Binding::all(&dist),
                ],
                &PeParams {
                    frames: (b * t) as u32,
                    joints: j as u32,
                    inv_norm,
                    _p: 0,
                },
                groups_for(n, 256),
            );
            let s = reduce::sum(&Tensor::from_gpu(&gpu, &[n], dist))?;
            unary::forward(&s, unary::UnaryOp::Scale(inv_norm))?
        }
    };
    Ok((loss, saved))
}

/// dpred of MPJPE given the upstream gradient g: [1].
///
/// # Errors
/// On shape mismatch.
pub fn mpjpe_backward(g: &Tensor, pred: &Tensor, target: &Tensor, saved: &Saved) -> Result<Tensor> {
    let (b, t, j) = dims("mpjpe", pred, target)?;
    match common_gpu("mpjpe", &[g, pred, target, &saved.weights]) {
        None => Ok(Tensor::from_cpu(
            pred.shape(),
            cpu::mpjpe_backward(
                g.cpu()[0],
                pred.cpu(),
                target.cpu(),
                saved.weights.cpu(),
                j,
                saved.inv_norm,
            ),
        )),
        Some(gpu) => {
            let d = gpu.alloc(pred.numel());
            gpu.dispatch(
                Kernel::MpjpeBackward,
                &[
                    Binding::all(pred.buf()),
                    Binding::all(target.buf()),
                    Binding::all(saved.weights.buf()),
                    Binding::all(g.buf()),
                    Binding::all(&d),
                ],
                &PeParams {
                    frames: (b * t) as u32,
                    joints: j as u32,
                    inv_norm: saved.inv_norm,
                    _p: 0,
                },
                groups_for(b * t * j, 256),
            );
            Ok(Tensor::from_gpu(&gpu, pred.shape(), d))
        }
    }
}

/// MPJVE = sum w_t w_{t+1} ||Vpred_t - Vtarget_t|| / (J sum w_t w_{t+1}), as a [1] tensor.
///
/// # Errors
/// On shape mismatch or T < 2.
pub fn mpjve(pred: &Tensor, target: &Tensor, weights: Option<&[f32]>) -> Result<(Tensor, Saved)> {
    let (b, t, j) = dims("mpjve", pred, target)?;
    if t < 2 {
        return Err(Error::shape(
            "mpjve",
            format!("velocities need at least 2 frames, got T = {t}"),
        ));
    }
    let (w, wt) = weights_tensor("mpjve", pred, weights, b, t)?;
    let pair_sum: f64 = (0..b)
        .flat_map(|bb| (0..t - 1).map(move |tt| (bb, tt)))
        .map(|(bb, tt)| w[bb * t + tt] as f64 * w[bb * t + tt + 1] as f64)
        .sum();
    let inv_norm = if pair_sum > 0.0 {
        (1.0 / (j as f64 * pair_sum)) as f32
    } else {
        0.0
    };
    let saved = Saved {
        weights: wt,
        inv_norm,
    };
    let loss = match common_gpu("mpjve", &[pred, target]) {
        None => Tensor::from_cpu(
            &[1],
            vec![cpu::mpjve(pred.cpu(), target.cpu(), &w, b, t, j) * inv_norm],
        ),
        Some(gpu) => {
            let n = b * (t - 1) * j;
            let dist = gpu.alloc(n);
            gpu.dispatch(
                Kernel::MpjveForward,
                &[
                    Binding::all(pred.buf()),
                    Binding::all(target.buf()),
                    Binding::all(saved.weights.buf()),
                    Binding::all(&dist),
                ],
                &VeParams {
                    batch: b as u32,
                    frames: t as u32,
                    joints: j as u32,
                    inv_norm,
                },
                groups_for(n, 256),
            );
            let s = reduce::sum(&Tensor::from_gpu(&gpu, &[n], dist))?;
            unary::forward(&s, unary::UnaryOp::Scale(inv_norm))?
        }
    };
    Ok((loss, saved))
}

/// dpred of MPJVE given the upstream gradient g: [1].
///
/// # Errors
/// On shape mismatch.
pub fn mpjve_backward(g: &Tensor, pred: &Tensor, target: &Tensor, saved: &Saved) -> Result<Tensor> {
    let (b, t, j) = dims("mpjve", pred, target)?;
    match common_gpu("mpjve", &[g, pred, target, &saved.weights]) {
        None => Ok(Tensor::from_cpu(
            pred.shape(),
            cpu::mpjve_backward(
                g.cpu()[0],
                pred.cpu(),
                target.cpu(),
                saved.weights.cpu(),
                b,
                t,
                j,
                saved.inv_norm,
            ),
        )),
        Some(gpu) => {
            let d = gpu.alloc(pred.numel());
            gpu.dispatch(
                Kernel::MpjveBackward,
                &[
                    Binding::all(pred.buf()),
                    Binding::all(target.buf()),
                    Binding::all(saved.weights.buf()),
                    Binding::all(g.buf()),
                    Binding::all(&d),
                ],
                &VeParams {
                    batch: b as u32,
                    frames: t as u32,
                    joints: j as u32,
                    inv_norm: saved.inv_norm,
                },
                groups_for(b * t * j, 256),
            );
            Ok(Tensor::from_gpu(&gpu, pred.shape(), d))
        }
    }
}

/// CPU references.
pub mod cpu {
    use super::*;

    fn norm3<R: Real>(e: [R; 3]) -> R {
        (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt()
    }

    /// Twin of mpjpe_forward.wgsl + reduce: sum_{f,j} w_f ||e|| (not yet normalised).
    pub fn mpjpe<R: Real>(pred: &[R], target: &[R], w: &[f32], joints: usize) -> R {
        let dist: Vec<R> = (0..pred.len() / 3)
            .map(|i| {
                let e = [
                    pred[3 * i] - target[3 * i],
                    pred[3 * i + 1] - target[3 * i + 1],
                    pred[3 * i + 2] - target[3 * i + 2],
                ];
                R::from_f64(w[i / joints] as f64) * norm3(e)
            })
            .collect();
        crate::ops::reduce::cpu::sum(&dist)
    }

    /// Twin of mpjpe_backward.wgsl.
    pub fn mpjpe_backward<R: Real>(
        g: R,
        pred: &[R],
        target: &[R],
        w: &[R],
        joints: usize,
        inv_norm: f32,
    ) -> Vec<R> {
        let mut d = vec![R::ZERO; pred.len()];
        for i in 0..pred.len() / 3 {
            let e = [
                pred[3 * i] - target[3 * i],
                pred[3 * i + 1] - target[3 * i + 1],
                pred[3 * i + 2] - target[3 * i + 2],
            ];
            let n = norm3(e);
            if n > R::ZERO {
                let s = g * R::from_f64(inv_norm as f64) * w[i / joints] / n;
                for c in 0..3 {
                    d[3 * i + c] = s * e[c];
                }
            }
        }
        d
    }

    fn vel_err<R: Real>(
        pred: &[R],
        target: &[R],
        t_len: usize,
        j_len: usize,
        b: usize,
        t: usize,
        j: usize,
    ) -> [R; 3] {
        let a0 = ((b * t_len + t) * j_len + j) * 3;
        let a1 = a0 + j_len * 3;
        let mut e = [R::ZERO; 3];
        for c in 0..3 {
            e[c] = (pred[a1 + c] - pred[a0 + c]) - (target[a1 + c] - target[a0 + c]);
        }
        e
    }

    /// Twin of mpjve_forward.wgsl + reduce (not yet normalised).
    pub fn mpjve<R: Real>(
        pred: &[R],
        target: &[R],
        w: &[f32],
        b_len: usize,
        t_len: usize,
        j_len: usize,
    ) -> R {
        let mut dist = Vec::with_capacity(b_len * (t_len - 1) * j_len);
        for b in 0..b_len {
            for t in 0..t_len - 1 {
                let wt = R::from_f64(w[b * t_len + t] as f64 * w[b * t_len + t + 1] as f64);
                for j in 0..j_len {
                    dist.push(wt * norm3(vel_err(pred, target, t_len, j_len, b, t, j)));
                }
            }
        }
        crate::ops::reduce::cpu::sum(&dist)
    }

    /// Twin of mpjve_backward.wgsl.
    #[allow(clippy::too_many_arguments)]
    pub fn mpjve_backward<R: Real>(
        g: R,
        pred: &[R],
        target: &[R],
        w: &[R],
        b_len: usize,
        t_len: usize,
        j_len: usize,
        inv_norm: f32,
    ) -> Vec<R> {
        let mut d = vec![R::ZERO; pred.len()];
        for b in 0..b_len {
            for t in 0..t_len - 1 {
                for j in 0..j_len {
                    let e = vel_err(pred, target, t_len, j_len, b, t, j);
                    let n = norm3(e);
                    if n <= R::ZERO {
                        continue;
                    }
                    let s =
                        g * R::from_f64(inv_norm as f64) * w[b * t_len + t] * w[b * t_len + t + 1]
                            / n;
                    let a0 = ((b * t_len + t) * j_len + j) * 3;
                    let a1 = a0 + j_len * 3;
                    for c in 0..3 {
                        d[a1 + c] += s * e[c];
                        d[a0 + c] -= s * e[c];
                    }
                }
            }
        }
        d
    }
}

/// The selftest cases of mpjpe_forward.wgsl and mpjpe_backward.wgsl (kernel registry: `ops/mod.rs`).
pub fn selftest_mpjpe(c: &mut Checker) -> Result<()> {
    cases(c, false)
}

/// The selftest cases of mpjve_forward.wgsl and mpjve_backward.wgsl (kernel registry: `ops/mod.rs`).
pub fn selftest_mpjve(c: &mut Checker) -> Result<()> {
    cases(c, true)
}

/// Sequences with padded (weight 0) frames, forward and backward.
fn cases(c: &mut Checker, velocity: bool) -> Result<()> {
    for (b, t, j, pad) in [
        (1usize, 2usize, 1usize, 0usize),
        (2, 27, 17, 5),
        (3, 36, 17, 0),
    ] {
        let n = b * t * j * 3;
        let p = c.rand(n, -1.0, 1.0);
        let q = c.rand(n, -1.0, 1.0);
        // The last `pad` frames of each sequence are padding (weight 0).
        let w: Vec<f32> = (0..b * t)
            .map(|i| if i % t >= t - pad { 0.0 } else { 1.0 })
            .collect();
        let shape = [b, t, j, 3];
        let (pt, qt) = (c.t(&shape, &p)?, c.t(&shape, &q)?);
        let (got, saved) = if velocity {
            mpjve(&pt, &qt, Some(&w))?
        } else {
            mpjpe(&pt, &qt, Some(&w))?
        };
        let w64: Vec<f64> = w.iter().map(|&v| v as f64).collect();
        let raw = if velocity {
            cpu::mpjve(&p, &q, &w, b, t, j)
        } else {
            cpu::mpjpe(&p, &q, &w, j)
        };
        let label = format!("{shape:?} pad {pad}");
        c.check(
            Pass::Forward,
            label.clone(),
            &got,
            &[raw * saved.inv_norm as f64],
            TOL_ATTENTION,
        )?;
        let g = Tensor::from_vec(c.dev(), &[1], vec![0.7])?;
        let (gd, wd) = if velocity {
            (
                mpjve_backward(&g, &pt, &qt, &saved)?,
                cpu::mpjve_backward(0.7f32 as f64, &p, &q, &w64, b, t, j, saved.inv_norm),
            )
        } else {
            (
                mpjpe_backward(&g, &pt, &qt, &saved)?,
                cpu::mpjpe_backward(0.7f32 as f64, &p, &q, &w64, j, saved.inv_norm),
            )
        };
        c.check(Pass::Backward, label, &gd, &wd, TOL_ATTENTION)?;
    }
    Ok(())
}
