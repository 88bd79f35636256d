//! Attention on the CPU as blocked matrix products (the fast path of
//! `attention::forward` / `backward` for f32; `attention::cpu` is the plain
//! reference it is tested against, see src/selftest.rs).
//!
//! One task per (token group o, inner index i, head h): the `len` tokens
//! attending to each other are rows of the fused qkv buffer at a fixed stride
//! (inner * qkv_stride), so Q, K and V are read in place by strided gemm calls
//! without a copy. Queries go in blocks of [`QB`] rows; a block's scores
//! [QB, len] (62 KiB at len 243) stay in L1/L2 for the softmax and the
//! product that follows. Tasks run in parallel; each gemm call is serial.
//!
//! Forward: S = scale Q Kᵀ; row softmax in place over valid keys (lse = max +
//! ln sum, saved as the reference does); O = E V / sum.
//! Backward (flash-attention-2 algebra): P = exp(S - lse), dP = dO Vᵀ,
//! dS = P ∘ (dP - δ) with δ = rowsum(dO ∘ O), dQ = scale dS K,
//! dK = scale dSᵀ Q, dV = Pᵀ dO, dK and dV accumulated over query blocks.

use crate::cpu::vmath;
use crate::ops::attention::{Geometry, MASKED_LSE};
use rayon::prelude::*;

/// Query rows per block.
pub const QB: usize = 64;

/// A raw pointer that tasks writing disjoint parts of one buffer can share.
#[derive(Clone, Copy)]
struct Shared(*mut f32);
// SAFETY: every task writes only its own (rows, head columns) of the buffer.
unsafe impl Send for Shared {}
unsafe impl Sync for Shared {}

impl Shared {
    /// The pointer (a method, so closures capture the whole Send wrapper).
    fn ptr(self) -> *mut f32 {
        self.0
    }
}

/// `dst[m, n] (+)= beta * lhs[m, k] rhs[k, n]` through gemm with element strides
/// (rs = row stride, cs = column stride), serial.
///
/// # Safety
/// Every pointer and stride must describe an in-bounds view, and dst must not overlap lhs or rhs.
#[allow(clippy::too_many_arguments)]
unsafe fn mm(
    (m, n, k): (usize, usize, usize),
    dst: *mut f32,
    dst_rs: usize,
    accumulate: bool,
    lhs: *const f32,
    (lhs_rs, lhs_cs): (usize, usize),
    rhs: *const f32,
    (rhs_rs, rhs_cs): (usize, usize),
    beta: f32,
) {
    gemm::gemm(
        m,
        n,
        k,
        dst,
        1,
        dst_rs as isize,
        accumulate,
        lhs,
        lhs_cs as isize,
        lhs_rs as isize,
        rhs,
        rhs_cs as isize,
        rhs_rs as isize,
        1.0,
        beta,
        false,
        false,
        false,
        gemm::Parallelism::None,
    );
}

/// One (group, inner, head) task: where its tokens and columns are.
struct Task {
    /// First token row.
    r0: usize,
    /// Token row stride between consecutive l.
    step: usize,
    h: usize,
}

fn tasks(g: &Geometry) -> impl IndexedParallelIterator<Item = Task> + '_ {
    let (inner, heads) = (g.inner, g.heads);
    (0..g.outer * inner * heads).into_par_iter().map(move |t| {
        let h = t % heads;
        let gi = t / heads;
        let (o, i) = (gi / inner, gi % inner);
        Task {
            r0: o * g.len * inner + i,
            step: inner,
            h,
        }
    })
}

/// Keys of a task that the mask marks valid (all when there is no mask).
fn key_valid(mask: Option<&[f32]>, t: &Task, len: usize, out: &mut Vec<bool>) {
    out.clear();
    out.extend((0..len).map(|l| mask.is_none_or(|m| m[t.r0 + l * t.step] != 0.0)));
}

/// (o [rows, C], lse [rows, H]); same meaning as `attention::cpu::forward`.
pub fn forward(qkv: &[f32], mask: Option<&[f32]>, g: &Geometry) -> (Vec<f32>, Vec<f32>) {
    let (rows, c, len, hd) = (g.rows(), g.channels(), g.len, g.head_dim);
    let mut o = crate::cpu::pool::take(rows * c);
    let mut lse = crate::cpu::pool::take(rows * g.heads);
    let (op, lp) = (Shared(o.as_mut_ptr()), Shared(lse.as_mut_ptr()));
    let qs = g.qkv_stride;
    tasks(g).for_each_init(
        || (vec![0.0f32; QB.min(len) * len], Vec::new()),
        |(s, valid), t| {
            key_valid(mask, &t, len, valid);
            let any_valid = valid.iter().any(|&v| v);
            let ld = t.step * qs;
            let base = t.r0 * qs + t.h * hd;
            let (q, k, v) = (
                qkv[base + g.q_off..].as_ptr(),
                qkv[base + g.k_off..].as_ptr(),
                qkv[base + g.v_off..].as_ptr(),
            );
            let o_ld = t.step * c;
            for b0 in (0..len).step_by(QB) {
                let qb = QB.min(len - b0);
                let s = &mut s[..qb * len];
                // SAFETY: rows r0 + l*step (l < len) of qkv and o exist (checked by
                // `attention::check`), columns h*hd.. +hd of each part lie within the row.
                let out = unsafe { op.ptr().add((t.r0 + b0 * t.step) * c + t.h * hd) };
                if !any_valid {
                    for l in 0..qb {
                        // SAFETY: as above; this task owns these output rows' head columns.
                        unsafe {
                            std::ptr::write_bytes(out.add(l * o_ld), 0, hd);
                            *lp.ptr().add((t.r0 + (b0 + l) * t.step) * g.heads + t.h) = MASKED_LSE;
                        }
                    }
                    continue;
                }
                // SAFETY: see above; s is this task's scratch.
                unsafe {
                    mm(
                        (qb, len, hd),
                        s.as_mut_ptr(),
                        len,
                        false,
                        q.add(b0 * ld),
                        (ld, 1),
                        k,
                        (1, ld),
                        g.scale,
                    );
                }
                let mut inv = [0.0f32; QB];
                for (l, row) in s.chunks_exact_mut(len).enumerate() {
                    if mask.is_some() {
                        for (x, &ok) in row.iter_mut().zip(valid.iter()) {
                            if !ok {
                                *x = f32::NEG_INFINITY;
                            }
                        }
                    }
                    let mx = vmath::max(row);
                    let mut sum = vmath::exp_scaled_sub_sum(row, 1.0, mx);
                    if mask.is_some() {
                        for (x, &ok) in row.iter_mut().zip(valid.iter()) {
                            if !ok {
                                sum -= *x;
                                *x = 0.0;
                            }
                        }
                    }
                    inv[l] = 1.0 / sum;
                    // SAFETY: this task's lse entry.
                    unsafe {
                        *lp.ptr().add((t.r0 + (b0 + l) * t.step) * g.heads + t.h) = mx + sum.ln()
                    };
                }
                // SAFETY: see above.
                unsafe {
                    mm(
                        (qb, hd, len),
                        out,
                        o_ld,
                        false,
                        s.as_ptr(),
                        (len, 1),
                        v,
                        (ld, 1),
                        1.0,
                    );
                    for (l, &iv) in inv.iter().enumerate().take(qb) {
                        let row = std::slice::from_raw_parts_mut(out.add(l * o_ld), hd);
                        row.iter_mut().for_each(|x| *x *= iv);
                    }
                }
            }
        },
    );
    (o, lse)
}

/// dqkv [rows, qkv_stride]; same meaning as `attention::cpu::backward`.
pub fn backward(
    d_o: &[f32],
    qkv: &[f32],
    mask: Option<&[f32]>,
    lse: &[f32],
    o: &[f32],
    g: &Geometry,
) -> Vec<f32> {
    let (c, len, hd, qs) = (g.channels(), g.len, g.head_dim, g.qkv_stride);
    let covers_all = g.q_off == 0 && g.k_off == c && g.v_off == 2 * c && qs == 3 * c;
    let mut dqkv = if covers_all {
        crate::cpu::pool::take(qkv.len())
    } else {
        crate::cpu::pool::take_zeroed(qkv.len())
    };
    let dp_ = Shared(dqkv.as_mut_ptr());
    tasks(g).for_each_init(
        || {
            let n = QB.min(len) * len;
            (vec![0.0f32; n], vec![0.0f32; n], Vec::new())
        },
        |(p, dp, valid), t| {
            key_valid(mask, &t, len, valid);
            let ld = t.step * qs;
            let base = t.r0 * qs + t.h * hd;
            let (q, k, v) = (
                qkv[base + g.q_off..].as_ptr(),
                qkv[base + g.k_off..].as_ptr(),
                qkv[base + g.v_off..].as_ptr(),
            );
            // SAFETY: this task's head columns of its rows; in bounds as in `forward`.
            let (dq, dk, dv) = unsafe {
                (
                    dp_.ptr().add(base + g.q_off),
                    dp_.ptr().add(base + g.k_off),
                    dp_.ptr().add(base + g.v_off),
                )
            };
            let o_ld = t.step * c;
            let obase = t.r0 * c + t.h * hd;
            for b0 in (0..len).step_by(QB) {
                let qb = QB.min(len - b0);
                let (p, dp) = (&mut p[..qb * len], &mut dp[..qb * len]);
                let dob = d_o[obase + b0 * o_ld..].as_ptr();
                // SAFETY: in-bounds strided views as in `forward`; p, dp are scratch.
                unsafe {
                    mm(
                        (qb, len, hd),
                        p.as_mut_ptr(),
                        len,
                        false,
                        q.add(b0 * ld),
                        (ld, 1),
                        k,
                        (1, ld),
                        g.scale,
                    );
                    mm(
                        (qb, len, hd),
                        dp.as_mut_ptr(),
                        len,
                        false,
                        dob,
                        (o_ld, 1),
                        v,
                        (1, ld),
                        1.0,
                    );
                }
                for l in 0..qb {
                    let r = t.r0 + (b0 + l) * t.step;
                    let lq = lse[r * g.heads + t.h];
                    let (pr, dpr) = (&mut p[l * len..][..len], &mut dp[l * len..][..len]);
                    if lq == MASKED_LSE {
                        pr.fill(0.0);
                        dpr.fill(0.0);
                        continue;
                    }
                    vmath::exp_scaled_sub_sum(pr, 1.0, lq);
                    if mask.is_some() {
                        for (x, &ok) in pr.iter_mut().zip(valid.iter()) {
                            if !ok {
                                *x = 0.0;
                            }
                        }
                    }
                    let delta =
                        vmath::dot(&d_o[r * c + t.h * hd..][..hd], &o[r * c + t.h * hd..][..hd]);
                    for (d, &pv) in dpr.iter_mut().zip(pr.iter()) {
                        *d = pv * (*d - delta);
                    }
                }
                let acc = b0 > 0;
                // SAFETY: as above; dq, dk, dv are this task's columns of dqkv.
                unsafe {
                    mm(
                        (qb, hd, len),
                        dq.add(b0 * ld),
                        ld,
                        false,
                        dp.as_ptr(),
                        (len, 1),
                        k,
                        (ld, 1),
                        g.scale,
                    );
                    mm(
                        (len, hd, qb),
                        dk,
                        ld,
                        acc,
                        dp.as_ptr(),
                        (1, len),
                        q.add(b0 * ld),
                        (ld, 1),
                        g.scale,
                    );
                    mm(
                        (len, hd, qb),
                        dv,
                        ld,
                        acc,
                        p.as_ptr(),
                        (1, len),
                        dob,
                        (o_ld, 1),
                        1.0,
                    );
                }
            }
        },
    );
    dqkv
}
