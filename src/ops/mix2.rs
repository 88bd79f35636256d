//! Softmax over two logits mixing two streams, DSTformer's fusion of its
//! spatial-temporal and temporal-spatial branches:
//! `w = softmax(logits[r]); y[r] = w0 * a[r] + w1 * b[r]`.
//! Legend: R rows (B*T*J), C channels.

use crate::error::{Error, Result};
use crate::gpu::{groups_for, Binding};
use crate::ops::check::{Checker, Pass, TOL_LAYERNORM, TOL_TRANSCENDENTAL};
use crate::ops::Kernel;
use crate::real::Real;
use crate::tensor::{common_gpu, Tensor};

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    rows: u32,
    c: u32,
    _p: [u32; 2],
}

fn check(logits: &Tensor, a: &Tensor, b: &Tensor) -> Result<(usize, usize)> {
    let c = a.last_dim();
    let rows = a.numel() / c.max(1);
    if a.shape() != b.shape() || logits.numel() != 2 * rows || logits.last_dim() != 2 {
        return Err(Error::shape(
            "mix2",
            format!(
                "need logits [R, 2] and a, b [R, C]; got {:?}, {:?}, {:?}",
                logits.shape(),
                a.shape(),
                b.shape()
            ),
        ));
    }
    Ok((rows, c))
}

/// logits: [.., 2], a, b: [.., C] -> y: [.., C].
///
/// # Errors
/// On shape mismatch.
pub fn forward(logits: &Tensor, a: &Tensor, b: &Tensor) -> Result<Tensor> {
    let (rows, c) = check(logits, a, b)?;
    match common_gpu("mix2", &[logits, a, b]) {
        None => Ok(Tensor::from_cpu(
            a.shape(),
            crate::ops::fast::elementwise::mix2(logits.cpu(), a.cpu(), b.cpu(), c),
        )),
        Some(gpu) => {
            let y = gpu.alloc(rows * c);
            gpu.dispatch(
                Kernel::Mix2Forward,
                &[
                    Binding::all(logits.buf()),
                    Binding::all(a.buf()),
                    Binding::all(b.buf()),
                    Binding::all(&y),
                ],
                &Params {
                    rows: rows as u32,
                    c: c as u32,
                    _p: [0; 2],
                },
                groups_for(rows * c, 256),
            );
            Ok(Tensor::from_gpu(&gpu, a.shape(), y))
        }
    }
}

/// (dlogits, da, db).
///
/// # Errors
/// On shape mismatch.
pub fn backward(dy: &Tensor, logits: &Tensor, a: &Tensor, b: &Tensor) -> Result<[Tensor; 3]> {
    let (rows, c) = check(logits, a, b)?;
    match common_gpu("mix2", &[dy, logits, a, b]) {
        None => {
            let (dl, da, db) = crate::ops::fast::elementwise::mix2_backward(
                dy.cpu(),
                logits.cpu(),
                a.cpu(),
                b.cpu(),
                c,
            );
            Ok([
                Tensor::from_cpu(logits.shape(), dl),
                Tensor::from_cpu(a.shape(), da),
                Tensor::from_cpu(a.shape(), db),
            ])
        }
        Some(gpu) => {
            let dl = gpu.alloc(rows * 2);
            let da = gpu.alloc(rows * c);
            let db = gpu.alloc(rows * c);
            gpu.dispatch(
                Kernel::Mix2Backward,
                &[
                    Binding::all(logits.buf()),
                    Binding::all(a.buf()),
                    Binding::all(b.buf()),
                    Binding::all(dy.buf()),
                    Binding::all(&dl),
                    Binding::all(&da),
                    Binding::all(&db),
                ],
                &Params {
                    rows: rows as u32,
                    c: c as u32,
                    _p: [0; 2],
                },
                groups_for(rows, 64),
            );
            Ok([
                Tensor::from_gpu(&gpu, logits.shape(), dl),
                Tensor::from_gpu(&gpu, a.shape(), da),
                Tensor::from_gpu(&gpu, a.shape(), db),
            ])
        }
    }
}

/// CPU references.
pub mod cpu {
    use super::*;

    fn weights<R: Real>(l0: R, l1: R) -> (R, R) {
        let m = l0.max(l1);
        let (e0, e1) = ((l0 - m).exp(), (l1 - m).exp());
        (e0 / (e0 + e1), e1 / (e0 + e1))
    }

    /// Twin of mix2_forward.wgsl.
    pub fn forward<R: Real>(logits: &[R], a: &[R], b: &[R], c: usize) -> Vec<R> {
        let mut y = vec![R::ZERO; a.len()];
        for (r, yr) in y.chunks_mut(c).enumerate() {
            let (w0, w1) = weights(logits[2 * r], logits[2 * r + 1]);
            for (k, v) in yr.iter_mut().enumerate() {
                *v = w0 * a[r * c + k] + w1 * b[r * c + k];
            }
        }
        y
    }

    /// Twin of mix2_backward.wgsl: (dlogits, da, db).
    pub fn backward<R: Real>(
        dy: &[R],
        logits: &[R],
        a: &[R],
        b: &[R],
        c: usize,
    ) -> (Vec<R>, Vec<R>, Vec<R>) {
        let rows = a.len() / c.max(1);
        let (mut dl, mut da, mut db) = (
            vec![R::ZERO; 2 * rows],
            vec![R::ZERO; a.len()],
            vec![R::ZERO; a.len()],
        );
        for r in 0..rows {
            let (w0, w1) = weights(logits[2 * r], logits[2 * r + 1]);
            let (mut g0, mut g1) = (R::ZERO, R::ZERO);
            for k in r * c..(r + 1) * c {
                g0 += dy[k] * a[k];
                g1 += dy[k] * b[k];
                da[k] = w0 * dy[k];
                db[k] = w1 * dy[k];
            }
            let mean = w0 * g0 + w1 * g1;
            dl[2 * r] = w0 * (g0 - mean);
            dl[2 * r + 1] = w1 * (g1 - mean);
        }
        (dl, da, db)
    }
}

/// The selftest cases of mix2_forward.wgsl and mix2_backward.wgsl (kernel registry: `ops/mod.rs`).
pub fn selftest(c: &mut Checker) -> Result<()> {
    for (rows, ch) in [(1usize, 1usize), (51, 65), (17, 512)] {
        let l = c.rand(rows * 2, -4.0, 4.0);
        let a = c.rand(rows * ch, -1.0, 1.0);
        let b = c.rand(rows * ch, -1.0, 1.0);
        let dy = c.rand(rows * ch, -1.0, 1.0);
        let (lt, at, bt) = (
            c.t(&[rows, 2], &l)?,
            c.t(&[rows, ch], &a)?,
            c.t(&[rows, ch], &b)?,
        );
        let got = forward(&lt, &at, &bt)?;
        c.check(
            Pass::Forward,
            format!("[{rows},2],[{rows},{ch}]"),
            &got,
            &cpu::forward(&l, &a, &b, ch),
            TOL_TRANSCENDENTAL,
        )?;
        let [dl, da, db] = backward(&c.t(&[rows, ch], &dy)?, &lt, &at, &bt)?;
        let (wl, wa, wb) = cpu::backward(&dy, &l, &a, &b, ch);
        c.check(
            Pass::Backward,
            format!("[{rows},{ch}] dlogits"),
            &dl,
            &wl,
            TOL_LAYERNORM,
        )?;
        c.check(
            Pass::Backward,
            format!("[{rows},{ch}] da"),
            &da,
            &wa,
            TOL_TRANSCENDENTAL,
        )?;
        c.check(
            Pass::Backward,
            format!("[{rows},{ch}] db"),
            &db,
            &wb,
            TOL_TRANSCENDENTAL,
        )?;
    }
    Ok(())
}
