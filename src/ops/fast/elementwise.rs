//! Fast f32 paths of the elementwise ops (the plain references are in
//! `unary::cpu` and `binary::cpu`): contiguous runs instead of an index
//! decomposition per element, vectorised GELU, outputs from the buffer pool,
//! work split over the rayon pool.

use crate::cpu::{pool, vmath};
use crate::ops::binary::{BinaryOp, Plan};
use crate::ops::unary::UnaryOp;
use rayon::prelude::*;

/// Elements per parallel chunk (a chunk is 128 KiB of f32).
pub const CHUNK: usize = 32 * 1024;

/// `y = f(x)`, f from `unary`.
pub fn unary(x: &[f32], op: UnaryOp) -> Vec<f32> {
    let mut y = pool::take(x.len());
    y.par_chunks_mut(CHUNK)
        .zip(x.par_chunks(CHUNK))
        .for_each(|(y, x)| match op {
            UnaryOp::Gelu => vmath::gelu_slice(x, y),
            UnaryOp::Tanh => vmath::tanh_slice(x, y),
            UnaryOp::Scale(s) => y.iter_mut().zip(x).for_each(|(o, &v)| *o = s * v),
            UnaryOp::Exp => y.iter_mut().zip(x).for_each(|(o, &v)| *o = v.exp()),
        });
    y
}

/// `dx = dy * f'(.)`; `saved` as for `unary::backward`.
pub fn unary_backward(dy: &[f32], saved: &[f32], op: UnaryOp) -> Vec<f32> {
    let mut dx = pool::take(dy.len());
    dx.par_chunks_mut(CHUNK)
        .zip(dy.par_chunks(CHUNK))
        .zip(saved.par_chunks(CHUNK))
        .for_each(|((d, g), s)| match op {
            UnaryOp::Gelu => vmath::gelu_backward_slice(g, s, d),
            UnaryOp::Tanh => d
                .iter_mut()
                .zip(g.iter().zip(s))
                .for_each(|(o, (&g, &y))| *o = g * (1.0 - y * y)),
            UnaryOp::Scale(k) => d.iter_mut().zip(g).for_each(|(o, &g)| *o = k * g),
            UnaryOp::Exp => d
                .iter_mut()
                .zip(g.iter().zip(s))
                .for_each(|(o, (&g, &y))| *o = g * y),
        });
    dx
}

/// Calls `f(i, run, b_off, b_contiguous)` for the runs of consecutive
/// elements `[i, i + run)` within `start..end` over which b's index either
/// advances with a's (`b_contiguous`, starting at `b_off`) or stays at `b_off`.
fn runs(pl: &Plan, start: usize, end: usize, mut f: impl FnMut(usize, usize, usize, bool)) {
    let [d0, d1, d2, d3] = pl.d;
    let _ = d0;
    let mut i = start;
    while i < end {
        let (row, col) = (i / d3, i % d3);
        let run = (d3 - col).min(end - i);
        let (i2, r1) = (row % d2, row / d2);
        let (i1, i0) = (r1 % d1, r1 / d1);
        let b_off = i0 * pl.bs[0] + i1 * pl.bs[1] + i2 * pl.bs[2];
        if pl.bs[3] == 0 {
            f(i, run, b_off, false);
        } else {
            f(i, run, b_off + col * pl.bs[3], true);
        }
        i += run;
    }
}

#[inline(always)]
fn apply(op: BinaryOp, x: f32, y: f32) -> f32 {
    match op {
        BinaryOp::Add => x + y,
        BinaryOp::Sub => x - y,
        BinaryOp::Mul => x * y,
        BinaryOp::Div => x / y,
    }
}

/// `sa*a (op) sb*b` with b broadcast by `pl` (same meaning as `binary::cpu::binary`).
pub fn binary(a: &[f32], b: &[f32], pl: &Plan, op: BinaryOp, sa: f32, sb: f32) -> Vec<f32> {
    // One loop per op, so that each vectorises; unit scales are left out
    // (1 * x is x exactly, so the values are those of the general form).
    if sa == 1.0 && sb == 1.0 {
        match op {
            BinaryOp::Add => binary_by(a, b, pl, |x, y| x + y),
            BinaryOp::Sub => binary_by(a, b, pl, |x, y| x - y),
            BinaryOp::Mul => binary_by(a, b, pl, |x, y| x * y),
            BinaryOp::Div => binary_by(a, b, pl, |x, y| x / y),
        }
    } else {
        binary_by(a, b, pl, move |x, y| apply(op, sa * x, sb * y))
    }
}

/// `f(a, b)` elementwise with b broadcast by `pl`.
fn binary_by(a: &[f32], b: &[f32], pl: &Plan, f: impl Fn(f32, f32) -> f32 + Sync) -> Vec<f32> {
    let mut y = pool::take(a.len());
    y.par_chunks_mut(CHUNK).enumerate().for_each(|(ci, yc)| {
        let start = ci * CHUNK;
        runs(pl, start, start + yc.len(), |i, run, bo, contiguous| {
            let (ar, yr) = (&a[i..i + run], &mut yc[i - start..i - start + run]);
            if contiguous {
                for ((o, &x), &v) in yr.iter_mut().zip(ar).zip(&b[bo..bo + run]) {
                    *o = f(x, v);
                }
            } else {
                let v = b[bo];
                for (o, &x) in yr.iter_mut().zip(ar) {
                    *o = f(x, v);
                }
            }
        });
    });
    y
}

/// Sum `x` over the dims that `pl` broadcasts (same meaning as `binary::cpu::reduce_broadcast`).
pub fn reduce_broadcast(x: &[f32], pl: &Plan) -> Vec<f32> {
    let n_out: usize = pl.e().iter().product();
    let add_range = |out: &mut [f32], start: usize, end: usize| {
        runs(pl, start, end, |i, run, bo, contiguous| {
            let xr = &x[i..i + run];
            if contiguous {
                for (o, &v) in out[bo..bo + run].iter_mut().zip(xr) {
                    *o += v;
                }
            } else {
                out[bo] += vmath::sum(xr);
            }
        });
    };
    let parts = rayon::current_num_threads().min(x.len() / (4 * n_out).max(CHUNK));
    if parts < 2 {
        let mut out = vec![0.0; n_out];
        add_range(&mut out, 0, x.len());
        return out;
    }
    let per = x.len().div_ceil(parts);
    (0..parts)
        .into_par_iter()
        .map(|p| {
            let mut out = vec![0.0; n_out];
            add_range(&mut out, p * per, ((p + 1) * per).min(x.len()));
            out
        })
        .reduce_with(|mut a, b| {
            a.iter_mut().zip(&b).for_each(|(u, &v)| *u += v);
            a
        })
        .unwrap_or_else(|| vec![0.0; n_out])
}

/// softmax over a row's two logits.
fn weights2(l0: f32, l1: f32) -> (f32, f32) {
    let m = l0.max(l1);
    let (e0, e1) = ((l0 - m).exp(), (l1 - m).exp());
    (e0 / (e0 + e1), e1 / (e0 + e1))
}

/// Rows per parallel block of mix2.
const MIX_ROWS: usize = 64;

/// `y = w0 a + w1 b` per row, (w0, w1) = softmax(logits[row]); same meaning as `mix2::cpu::forward`.
pub fn mix2(logits: &[f32], a: &[f32], b: &[f32], c: usize) -> Vec<f32> {
    let mut y = pool::take(a.len());
    let blk = MIX_ROWS * c.max(1);
    y.par_chunks_mut(blk).enumerate().for_each(|(bi, yb)| {
        for (k, yr) in yb.chunks_mut(c.max(1)).enumerate() {
            let r = bi * MIX_ROWS + k;
            let (w0, w1) = weights2(logits[2 * r], logits[2 * r + 1]);
            let (ar, br) = (&a[r * c..(r + 1) * c], &b[r * c..(r + 1) * c]);
            for ((o, &u), &v) in yr.iter_mut().zip(ar).zip(br) {
                *o = w0 * u + w1 * v;
            }
        }
    });
    y
}

/// (dlogits, da, db); same meaning as `mix2::cpu::backward`.
pub fn mix2_backward(
    dy: &[f32],
    logits: &[f32],
    a: &[f32],
    b: &[f32],
    c: usize,
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let c1 = c.max(1);
    let rows = a.len() / c1;
    let (mut dl, mut da, mut db) = (
        vec![0.0; 2 * rows],
        pool::take(a.len()),
        pool::take(a.len()),
    );
    let blk = MIX_ROWS * c1;
    dl.par_chunks_mut(2 * MIX_ROWS)
        .zip(da.par_chunks_mut(blk).zip(db.par_chunks_mut(blk)))
        .enumerate()
        .for_each(|(bi, (dlb, (dab, dbb)))| {
            for (k, dlr) in dlb.chunks_mut(2).enumerate() {
                let r = bi * MIX_ROWS + k;
                let (w0, w1) = weights2(logits[2 * r], logits[2 * r + 1]);
                let rng = r * c..(r + 1) * c;
                let (g0, g1) = (
                    vmath::dot(&dy[rng.clone()], &a[rng.clone()]),
                    vmath::dot(&dy[rng.clone()], &b[rng.clone()]),
                );
                let (dar, dbr) = (&mut dab[k * c..(k + 1) * c], &mut dbb[k * c..(k + 1) * c]);
                for ((u, v), &g) in dar.iter_mut().zip(dbr.iter_mut()).zip(&dy[rng]) {
                    *u = w0 * g;
                    *v = w1 * g;
                }
                let mean = w0 * g0 + w1 * g1;
                dlr[0] = w0 * (g0 - mean);
                dlr[1] = w1 * (g1 - mean);
            }
        });
    (dl, da, db)
}
