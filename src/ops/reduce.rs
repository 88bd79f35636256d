//! Global reductions to a scalar: sum and sum of squares (gradient-norm
//! clipping). The GPU applies reduce_chunks.wgsl (or, in the tiled kernel set,
//! reduce_chunks_tiled.wgsl: a workgroup per chunk) repeatedly
//! (n -> n/256 -> .. -> 1), so the result stays on the device and the order
//! of summation is fixed.
//! Row sums (bias gradients) are `binary::reduce_broadcast`.

use crate::error::Result;
use crate::gpu::{groups_for, Binding, Gpu, GpuBuffer, KernelSet};
use crate::ops::check::{Checker, Pass, TOL_REDUCE};
use crate::ops::Kernel;
use crate::real::Real;
use crate::tensor::{common_gpu, Tensor};
use std::sync::Arc;

/// Elements per chunk in one reduction pass.
pub const CHUNK: usize = 256;

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    n: u32,
    chunk: u32,
    square: u32,
    out_off: u32,
}

/// sum(x) as a [1] tensor.
///
/// # Errors
/// Never (kept for a uniform API).
pub fn sum(x: &Tensor) -> Result<Tensor> {
    reduce(x, false)
}

/// sum(x^2) as a [1] tensor.
///
/// # Errors
/// Never (kept for a uniform API).
pub fn sum_sq(x: &Tensor) -> Result<Tensor> {
    reduce(x, true)
}

/// sum over all tensors of sum(x^2), as a [1] tensor: the squared global
/// gradient norm. On the GPU each tensor is reduced into one slot of a
/// partials buffer, which is then reduced, without any readback.
///
/// # Errors
/// Never (kept for a uniform API).
pub fn sum_sq_many(xs: &[&Tensor]) -> Result<Tensor> {
    if xs.is_empty() {
        return Ok(Tensor::from_cpu(&[1], vec![0.0]));
    }
    match common_gpu("sum_sq_many", xs) {
        None => Ok(Tensor::from_cpu(
            &[1],
            vec![xs.iter().map(|t| cpu::sum_sq(t.cpu())).sum()],
        )),
        Some(gpu) => {
            let partials = gpu.alloc(xs.len());
            for (i, t) in xs.iter().enumerate() {
                reduce_into(&gpu, t.buf(), t.numel(), true, &partials, i);
            }
            let out = gpu.alloc(1);
            reduce_into(&gpu, &partials, xs.len(), false, &out, 0);
            Ok(Tensor::from_gpu(&gpu, &[1], out))
        }
    }
}

fn reduce(x: &Tensor, square: bool) -> Result<Tensor> {
    match common_gpu("reduce", &[x]) {
        None => Ok(Tensor::from_cpu(
            &[1],
            vec![if square {
                cpu::sum_sq(x.cpu())
            } else {
                cpu::sum(x.cpu())
            }],
        )),
        Some(gpu) => {
            let out = gpu.alloc(1);
            reduce_into(&gpu, x.buf(), x.numel(), square, &out, 0);
            Ok(Tensor::from_gpu(&gpu, &[1], out))
        }
    }
}

/// Reduce the first `n` elements of `x` into `out[slot]` (square applies to the first pass only).
fn reduce_into(
    gpu: &Arc<Gpu>,
    x: &GpuBuffer,
    n: usize,
    square: bool,
    out: &GpuBuffer,
    slot: usize,
) {
    if n == 0 {
        gpu.dispatch(
            Kernel::ReduceChunks,
            &[Binding::range(x, 0, 1), Binding::all(out)],
            &Params {
                n: 0,
                chunk: 1,
                square: 0,
                out_off: slot as u32,
            },
            1,
        );
        return;
    }
    // Portable: one invocation per chunk; tiled: one workgroup of 64 per chunk.
    let (kernel, per_group) = match gpu.kernel_set() {
        KernelSet::Portable => (Kernel::ReduceChunks, 64),
        KernelSet::Tiled => (Kernel::ReduceChunksTiled, 1),
    };
    let mut cur: Option<GpuBuffer> = None;
    let mut len = n;
    let mut first = true;
    loop {
        let chunks = len.div_ceil(CHUNK);
        let src = cur.as_ref().unwrap_or(x);
        let last = chunks == 1;
        let dst = if last { None } else { Some(gpu.alloc(chunks)) };
        let p = Params {
            n: len as u32,
            chunk: CHUNK as u32,
            square: (square && first) as u32,
            out_off: if last { slot as u32 } else { 0 },
        };
        let dst_ref = dst.as_ref().unwrap_or(out);
        gpu.dispatch(
            kernel,
            &[Binding::range(src, 0, len), Binding::all(dst_ref)],
            &p,
            groups_for(chunks, per_group),
        );
        if last {
            return;
        }
        cur = dst;
        len = chunks;
        first = false;
    }
}

/// CPU references (chunked in the same order as the GPU, so f32 results agree closely).
pub mod cpu {
    use super::*;

    fn chunked<R: Real>(x: &[R], f: impl Fn(R) -> R) -> R {
        let mut level: Vec<R> = x
            .chunks(CHUNK)
            .map(|c| c.iter().map(|&v| f(v)).sum())
            .collect();
        while level.len() > 1 {
            level = level
                .chunks(CHUNK)
                .map(|c| c.iter().copied().sum())
                .collect();
        }
        level.first().copied().unwrap_or(R::ZERO)
    }

    /// Twin of reduce_chunks.wgsl applied to a sum (and of
    /// reduce_chunks_tiled.wgsl, which adds a chunk's terms in a tree).
    pub fn sum<R: Real>(x: &[R]) -> R {
        chunked(x, |v| v)
    }

    /// Twin of reduce_chunks.wgsl applied to a sum of squares.
    pub fn sum_sq<R: Real>(x: &[R]) -> R {
        chunked(x, |v| v * v)
    }
}

/// The selftest cases of reduce_chunks.wgsl and its tiled variant: sums and
/// sums of squares (kernel registry: `ops/mod.rs`).
pub fn selftest(c: &mut Checker) -> Result<()> {
    c.each_kernel_set(cases)
}

fn cases(c: &mut Checker) -> Result<()> {
    // 63 and 65: a chunk shorter than the tiled kernel's 64 lanes and one
    // that leaves lanes a single extra term; 70 001: three passes.
    for n in [1usize, 63, 65, 255, 257, 70_001] {
        let x = c.rand(n, -1.0, 1.0);
        let xt = c.t(&[n], &x)?;
        c.check(
            Pass::Forward,
            format!("sum [{n}]"),
            &sum(&xt)?,
            &[x.iter().sum()],
            TOL_REDUCE,
        )?;
        c.check(
            Pass::Forward,
            format!("sum_sq [{n}]"),
            &sum_sq(&xt)?,
            &[x.iter().map(|v| v * v).sum()],
            TOL_REDUCE,
        )?;
    }
    let parts: Vec<Vec<f64>> = [3usize, 300, 1]
        .iter()
        .map(|&n| c.rand(n, -1.0, 1.0))
        .collect();
    let ts: Vec<Tensor> = parts
        .iter()
        .map(|p| c.t(&[p.len()], p))
        .collect::<Result<_>>()?;
    let want: f64 = parts.iter().flatten().map(|v| v * v).sum();
    c.check(
        Pass::Forward,
        "sum_sq over 3 tensors".into(),
        &sum_sq_many(&ts.iter().collect::<Vec<_>>())?,
        &[want],
        TOL_REDUCE,
    )?;
    Ok(())
}
