//! Masked multi-head softmax attention along one axis of a token grid.
//!
//! Tokens are the rows of a `[outer, len, inner]` grid (row r = (o*len + l)*inner + i)
//! and attention runs over `l` for each (o, i). The three uses:
//! - joint axis of x: [B, T, J, C]: outer = B*T, len = J, inner = 1;
//! - time axis of x: [B, T, J, C]:  outer = B, len = T, inner = J (no permute needed);
//! - view axis of tokens [B, T, V, D]: outer = B*T, len = V, inner = 1, with a
//!   per-view validity mask.
//!
//! q, k and v are read from one fused `qkv` buffer [rows, 3C] (the output of the
//! `qkv` Linear), and the backward writes dqkv in the same layout.
//! Legend: H heads, hd head dim, C = H*hd.

use crate::error::{Error, Result};
use crate::gpu::{groups_for, Binding};
use crate::ops::check::{Checker, Pass, TOL_ATTENTION};
use crate::ops::Kernel;
use crate::real::Real;
use crate::tensor::{common_gpu, Tensor};
use rand::Rng;

/// Log-sum-exp stored for a row whose keys are all masked; exp(s - it) = 0.
pub const MASKED_LSE: f32 = 1.0e30;

/// Where the tokens and the q/k/v columns are.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Geometry {
    pub outer: usize,
    pub len: usize,
    pub inner: usize,
    pub heads: usize,
    pub head_dim: usize,
    pub qkv_stride: usize,
    pub q_off: usize,
    pub k_off: usize,
    pub v_off: usize,
    /// Score scale, 1/sqrt(head_dim) by default (MotionBERT's qk_scale None).
    pub scale: f32,
}

impl Geometry {
    /// The fused layout of a `qkv` Linear(C -> 3C): per token [q (C), k (C), v (C)],
    /// head h at columns h*hd .. (h+1)*hd of each part (MotionBERT's reshape).
    ///
    /// # Errors
    /// When `channels` is not a multiple of `heads`.
    pub fn fused(
        outer: usize,
        len: usize,
        inner: usize,
        heads: usize,
        channels: usize,
    ) -> Result<Geometry> {
        if heads == 0 || channels % heads != 0 {
            return Err(Error::shape(
                "attention",
                format!("{channels} channels do not split into {heads} heads"),
            ));
        }
        let hd = channels / heads;
        Ok(Geometry {
            outer,
            len,
            inner,
            heads,
            head_dim: hd,
            qkv_stride: 3 * channels,
            q_off: 0,
            k_off: channels,
            v_off: 2 * channels,
            scale: 1.0 / (hd as f32).sqrt(),
        })
    }
    /// Number of token rows.
    pub fn rows(&self) -> usize {
        self.outer * self.len * self.inner
    }
    /// Output channels H*hd.
    pub fn channels(&self) -> usize {
        self.heads * self.head_dim
    }
    fn params(&self, has_mask: bool) -> Params {
        Params {
            outer: self.outer as u32,
            len: self.len as u32,
            inner: self.inner as u32,
            heads: self.heads as u32,
            hd: self.head_dim as u32,
            qkv_stride: self.qkv_stride as u32,
            q_off: self.q_off as u32,
            k_off: self.k_off as u32,
            v_off: self.v_off as u32,
            has_mask: has_mask as u32,
            scale: self.scale,
            _p: 0,
        }
    }
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    outer: u32,
    len: u32,
    inner: u32,
    heads: u32,
    hd: u32,
    qkv_stride: u32,
    q_off: u32,
    k_off: u32,
    v_off: u32,
    has_mask: u32,
    scale: f32,
    _p: u32,
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct DotParams {
    rows: u32,
    heads: u32,
    hd: u32,
    _p: u32,
}

fn check(qkv: &Tensor, mask: Option<&Tensor>, g: &Geometry) -> Result<()> {
    let rows = g.rows();
    if qkv.numel() != rows * g.qkv_stride || qkv.last_dim() != g.qkv_stride {
        return Err(Error::shape(
            "attention",
            format!(
                "qkv {:?} does not hold {rows} rows of {}",
                qkv.shape(),
                g.qkv_stride
            ),
        ));
    }
    if g.q_off.max(g.k_off).max(g.v_off) + g.channels() > g.qkv_stride {
        return Err(Error::shape(
            "attention",
            format!("{g:?}: q/k/v columns run past the row"),
        ));
    }
    if let Some(m) = mask {
        if m.numel() != rows {
            return Err(Error::shape(
                "attention",
                format!("mask {:?} needs one value per token ({rows})", m.shape()),
            ));
        }
    }
    Ok(())
}

/// Shortest axis the tiled kernels run on: each of their workgroups owns 64
/// positions of one sequence, so the joint (17) and view (up to 8) axes would
/// leave most invocations idle; those keep the portable kernels, whose
/// invocations each take one (row, head) and whose keys stay in cache.
pub const TILED_MIN_LEN: usize = 32;

/// Workgroups of the tiled kernels (one per sequence, head and block of 64
/// positions, see prelude_attention_tiled.wgsl) when the device's kernel set
/// is tiled and the axis is long enough, else None (the portable kernels).
fn tiled_groups(gpu: &crate::gpu::Gpu, g: &Geometry) -> Option<u32> {
    (gpu.kernel_set() == crate::gpu::KernelSet::Tiled && g.len >= TILED_MIN_LEN)
        .then(|| groups_for(g.outer * g.inner * g.heads * g.len.div_ceil(64), 1))
}

fn out_shape(qkv: &Tensor, g: &Geometry) -> Vec<usize> {
    let mut s = qkv.shape().to_vec();
    *s.last_mut().unwrap() = g.channels();
    s
}

/// qkv: [.., qkv_stride], mask: [rows] or None -> (o: [.., C], lse: [rows, H]).
///
/// # Errors
/// On shape mismatch.
pub fn forward(qkv: &Tensor, mask: Option<&Tensor>, g: &Geometry) -> Result<(Tensor, Tensor)> {
    check(qkv, mask, g)?;
    let rows = g.rows();
    let mut ts = vec![qkv];
    ts.extend(mask);
    match common_gpu("attention", &ts) {
        None => {
            let (o, lse) =
                crate::ops::fast::attention::forward(qkv.cpu(), mask.map(|m| m.cpu()), g);
            Ok((
                Tensor::from_cpu(&out_shape(qkv, g), o),
                Tensor::from_cpu(&[rows, g.heads], lse),
            ))
        }
        Some(gpu) => {
            let o = gpu.alloc(rows * g.channels());
            let lse = gpu.alloc(rows * g.heads);
            let mask_b = mask
                .map(|m| Binding::all(m.buf()))
                .unwrap_or(Binding::range(qkv.buf(), 0, 1));
            let (kernel, groups) = match tiled_groups(&gpu, g) {
                Some(n) => (Kernel::AttentionForwardTiled, n),
                None => (Kernel::AttentionForward, groups_for(rows * g.heads, 64)),
            };
            gpu.dispatch(
                kernel,
                &[
                    Binding::all(qkv.buf()),
                    mask_b,
                    Binding::all(&o),
                    Binding::all(&lse),
                ],
                &g.params(mask.is_some()),
                groups,
            );
            Ok((
                Tensor::from_gpu(&gpu, &out_shape(qkv, g), o),
                Tensor::from_gpu(&gpu, &[rows, g.heads], lse),
            ))
        }
    }
}

/// dqkv: [.., qkv_stride] from dO: [.., C] and the forward's o and lse.
///
/// # Errors
/// On shape mismatch.
pub fn backward(
    d_o: &Tensor,
    qkv: &Tensor,
    mask: Option<&Tensor>,
    o: &Tensor,
    lse: &Tensor,
    g: &Geometry,
) -> Result<Tensor> {
    check(qkv, mask, g)?;
    let rows = g.rows();
    let mut ts = vec![d_o, qkv, o, lse];
    ts.extend(mask);
    match common_gpu("attention", &ts) {
        None => Ok(Tensor::from_cpu(
            qkv.shape(),
            crate::ops::fast::attention::backward(
                d_o.cpu(),
                qkv.cpu(),
                mask.map(|m| m.cpu()),
                lse.cpu(),
                o.cpu(),
                g,
            ),
        )),
        Some(gpu) => {
            let delta = gpu.alloc(rows * g.heads);
            gpu.dispatch(
                Kernel::AttentionBackwardDot,
                &[
                    Binding::all(o.buf()),
                    Binding::all(d_o.buf()),
                    Binding::all(&delta),
                ],
                &DotParams {
                    rows: rows as u32,
                    heads: g.heads as u32,
                    hd: g.head_dim as u32,
                    _p: 0,
                },
                groups_for(rows * g.heads, 64),
            );
            // Columns of dqkv outside q/k/v (none in the fused layout) must read as zero.
            let dqkv = if g.q_off == 0
                && g.k_off == g.channels()
                && g.v_off == 2 * g.channels()
                && g.qkv_stride == 3 * g.channels()
            {
                gpu.alloc(qkv.numel())
            } else {
                gpu.zeros(qkv.numel())
            };
            let mask_b = mask
                .map(|m| Binding::all(m.buf()))
                .unwrap_or(Binding::range(qkv.buf(), 0, 1));
            let bind = [
                Binding::all(qkv.buf()),
                mask_b,
                Binding::all(d_o.buf()),
                Binding::all(lse.buf()),
                Binding::all(&delta),
                Binding::all(&dqkv),
            ];
            let p = g.params(mask.is_some());
            let (q, kv, groups) = match tiled_groups(&gpu, g) {
                Some(n) => (
                    Kernel::AttentionBackwardQTiled,
                    Kernel::AttentionBackwardKvTiled,
                    n,
                ),
                None => (
                    Kernel::AttentionBackwardQ,
                    Kernel::AttentionBackwardKv,
                    groups_for(rows * g.heads, 64),
                ),
            };
            gpu.dispatch(q, &bind, &p, groups);
            gpu.dispatch(kv, &bind, &p, groups);
            Ok(Tensor::from_gpu(&gpu, qkv.shape(), dqkv))
        }
    }
}

/// CPU references.
pub mod cpu {
    use super::*;

    fn key_row0(g: &Geometry, r: usize) -> usize {
        (r / (g.len * g.inner)) * g.len * g.inner + r % g.inner
    }

    fn valid<R: Real>(mask: Option<&[R]>, row: usize) -> bool {
        mask.is_none_or(|m| m[row] != R::ZERO)
    }

    fn dot<R: Real>(a: &[R], b: &[R]) -> R {
        a.iter().zip(b).map(|(&x, &y)| x * y).sum()
    }

    /// Twin of attention_forward.wgsl: (o [rows, C], lse [rows, H]).
    /// Token groups (one `outer` index: `len * inner` consecutive rows) are
    /// independent, so they run in parallel; within a group it is plain loops.
    pub fn forward<R: Real>(qkv: &[R], mask: Option<&[R]>, g: &Geometry) -> (Vec<R>, Vec<R>) {
        use rayon::prelude::*;
        let (rows, c) = (g.rows(), g.channels());
        let group = g.len * g.inner;
        let mut o = vec![R::ZERO; rows * c];
        let mut lse = vec![R::ZERO; rows * g.heads];
        o.par_chunks_mut(group * c)
            .zip(lse.par_chunks_mut(group * g.heads))
            .enumerate()
            .for_each(|(oi, (o, lse))| {
                forward_group(qkv, mask, g, oi * group, o, lse);
            });
        (o, lse)
    }

    /// One token group starting at row `r0`; `o`, `lse` are that group's slices.
    fn forward_group<R: Real>(
        qkv: &[R],
        mask: Option<&[R]>,
        g: &Geometry,
        r0: usize,
        o: &mut [R],
        lse: &mut [R],
    ) {
        let (hd, c) = (g.head_dim, g.channels());
        let scale = R::from_f64(g.scale as f64);
        let mut s = vec![R::ZERO; g.len];
        for lr in 0..g.len * g.inner {
            let r = r0 + lr;
            let k0 = key_row0(g, r);
            for h in 0..g.heads {
                let q = &qkv[r * g.qkv_stride + g.q_off + h * hd..][..hd];
                let mut mx: Option<R> = None;
                for (l, sl) in s.iter_mut().enumerate() {
                    let kr = k0 + l * g.inner;
                    if valid(mask, kr) {
                        *sl = scale * dot(q, &qkv[kr * g.qkv_stride + g.k_off + h * hd..][..hd]);
                        mx = Some(mx.map_or(*sl, |m: R| m.max(*sl)));
                    }
                }
                let Some(mx) = mx else {
                    lse[lr * g.heads + h] = R::from_f64(MASKED_LSE as f64);
                    continue;
                };
                let mut sum = R::ZERO;
                let out = &mut o[lr * c + h * hd..][..hd];
                for (l, &sl) in s.iter().enumerate() {
                    let kr = k0 + l * g.inner;
                    if !valid(mask, kr) {
                        continue;
                    }
                    let e = (sl - mx).exp();
                    sum += e;
                    let v = &qkv[kr * g.qkv_stride + g.v_off + h * hd..][..hd];
                    for d in 0..hd {
                        out[d] += e * v[d];
                    }
                }
                for v in out.iter_mut() {
                    *v /= sum;
                }
                lse[lr * g.heads + h] = mx + sum.ln();
            }
        }
    }

    /// Twin of attention_backward_{dot,q,kv}.wgsl: dqkv [rows, qkv_stride].
    /// Parallel over token groups, whose dqkv rows are disjoint.
    pub fn backward<R: Real>(
        d_o: &[R],
        qkv: &[R],
        mask: Option<&[R]>,
        lse: &[R],
        o: &[R],
        g: &Geometry,
    ) -> Vec<R> {
        use rayon::prelude::*;
        let group = g.len * g.inner;
        let mut dqkv = vec![R::ZERO; qkv.len()];
        dqkv.par_chunks_mut(group * g.qkv_stride)
            .enumerate()
            .for_each(|(oi, d)| backward_group(d_o, qkv, mask, lse, o, g, oi * group, d));
        dqkv
    }

    #[allow(clippy::too_many_arguments)]
    fn backward_group<R: Real>(
        d_o: &[R],
        qkv: &[R],
        mask: Option<&[R]>,
        lse: &[R],
        o: &[R],
        g: &Geometry,
        r0: usize,
        dqkv: &mut [R],
    ) {
        let (hd, c) = (g.head_dim, g.channels());
        let scale = R::from_f64(g.scale as f64);
        let base = r0 * g.qkv_stride; // dqkv holds this group's rows only
        for r in r0..r0 + g.len * g.inner {
            let k0 = key_row0(g, r);
            for h in 0..g.heads {
                let qb = r * g.qkv_stride + g.q_off + h * hd;
                let gr = &d_o[r * c + h * hd..][..hd];
                let delta = dot(gr, &o[r * c + h * hd..][..hd]);
                let lq = lse[r * g.heads + h];
                for l in 0..g.len {
                    let kr = k0 + l * g.inner;
                    if !valid(mask, kr) {
                        continue;
                    }
                    let kb = kr * g.qkv_stride + g.k_off + h * hd;
                    let vb = kr * g.qkv_stride + g.v_off + h * hd;
                    let p = (scale * dot(&qkv[qb..qb + hd], &qkv[kb..kb + hd]) - lq).exp();
                    let dp = dot(gr, &qkv[vb..vb + hd]);
                    let w = p * (dp - delta);
                    for d in 0..hd {
                        dqkv[qb - base + d] += scale * w * qkv[kb + d];
                        dqkv[kb - base + d] += scale * w * qkv[qb + d];
                        dqkv[vb - base + d] += p * gr[d];
                    }
                }
            }
        }
    }
}

/// The selftest cases of the attention kernels (kernel registry: `ops/mod.rs`):
/// the view axis (masked, with fully masked groups), the joint axis and the
/// time axis (inner > 1), forward and backward.
pub fn selftest(c: &mut Checker) -> Result<()> {
    c.each_kernel_set(|c| {
        for axis in ["view", "joint", "time"] {
            cases(c, axis)?;
        }
        Ok(())
    })
}

fn cases(c: &mut Checker, axis: &str) -> Result<()> {
    // (outer, len, inner, heads, channels, masked)
    let cases: Vec<(usize, usize, usize, usize, usize, bool)> = match axis {
        "view" => vec![
            (6, 4, 1, 2, 16, true),
            (3, 1, 1, 1, 3, true),
            (4, 8, 1, 4, 68, true),
        ],
        "joint" => vec![
            (3, 17, 1, 4, 64, false),
            (2, 17, 1, 1, 65, false),
            (1, 3, 1, 8, 16, false),
        ],
        _ => vec![
            (2, 27, 17, 2, 16, false),
            (1, 243, 3, 1, 8, false),
            (2, 5, 3, 2, 6, true),
            // Long enough for the tiled kernels (TILED_MIN_LEN): two blocks of
            // 64 queries, partial key blocks, hd = 68 > one 64-wide chunk, and
            // the first group fully masked.
            (1, 70, 2, 2, 136, true),
        ],
    };
    for (outer, len, inner, heads, ch, masked) in cases {
        let g = Geometry::fused(outer, len, inner, heads, ch)?;
        let rows = g.rows();
        let qkv = c.rand(rows * 3 * ch, -1.5, 1.5);
        let mask: Option<Vec<f64>> = masked.then(|| {
            (0..rows)
                .map(|r| {
                    let o = r / (len * inner);
                    // The first group is fully masked (its rows must come out zero); elsewhere ~30% masked.
                    if (o == 0 && r % inner == 0) || c.rng().random_bool(0.3) {
                        0.0
                    } else {
                        1.0
                    }
                })
                .collect()
        });
        let shape = [rows, 3 * ch];
        let qt = c.t(&shape, &qkv)?;
        let mt = mask.as_ref().map(|m| c.t(&[rows], m)).transpose()?;
        let (o, lse) = forward(&qt, mt.as_ref(), &g)?;
        let (wo, wl) = cpu::forward(&qkv, mask.as_deref(), &g);
        let label = format!(
            "{axis} [{outer},{len},{inner}] H={heads} hd={}{}",
            g.head_dim,
            if masked { " masked" } else { "" }
        );
        c.check(Pass::Forward, label.clone(), &o, &wo, TOL_ATTENTION)?;
        let d_o = c.rand(rows * ch, -1.0, 1.0);
        let dq = backward(&c.t(&[rows, ch], &d_o)?, &qt, mt.as_ref(), &o, &lse, &g)?;
        let wd = cpu::backward(&d_o, &qkv, mask.as_deref(), &wl, &wo, &g);
        c.check(
            Pass::Backward,
            format!("{label} dqkv"),
            &dq,
            &wd,
            TOL_ATTENTION,
        )?;
    }
    Ok(())
}
