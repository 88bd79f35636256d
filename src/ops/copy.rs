//! Strided copies: permute ([B,T,J,C] <-> [B,J,T,C]), concatenation and
//! slicing along any axis, all through strided_copy.wgsl. The backward of a
//! permute is the inverse permute; of a concat, the slices; of a slice, a
//! zero-padded copy.

use crate::error::{Error, Result};
use crate::gpu::{groups_for, Binding, Gpu, GpuBuffer};
use crate::ops::check::{Checker, Pass, Tolerance};
use crate::ops::Kernel;
use crate::real::Real;
use crate::tensor::{common_gpu, Tensor};
use std::sync::Arc;

/// Most dims one strided copy handles.
pub const MAX_DIMS: usize = 8;

/// One copy: an index space `dims`, source/destination strides and offsets (elements).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CopyPlan {
    pub dims: Vec<usize>,
    pub src_strides: Vec<usize>,
    pub dst_strides: Vec<usize>,
    pub src_off: usize,
    pub dst_off: usize,
}

fn contiguous_strides(shape: &[usize]) -> Vec<usize> {
    let mut s = vec![1; shape.len()];
    for k in (0..shape.len().saturating_sub(1)).rev() {
        s[k] = s[k + 1] * shape[k + 1];
    }
    s
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    d: [u32; 8],
    ss: [u32; 8],
    ds: [u32; 8],
    n: u32,
    src_off: u32,
    dst_off: u32,
    _p: u32,
}

fn run_gpu(gpu: &Arc<Gpu>, src: &GpuBuffer, dst: &GpuBuffer, c: &CopyPlan) {
    let n: usize = c.dims.iter().product();
    let pad = MAX_DIMS - c.dims.len();
    let mut p = Params {
        d: [1; 8],
        ss: [0; 8],
        ds: [0; 8],
        n: n as u32,
        src_off: c.src_off as u32,
        dst_off: c.dst_off as u32,
        _p: 0,
    };
    for k in 0..c.dims.len() {
        p.d[pad + k] = c.dims[k] as u32;
        p.ss[pad + k] = c.src_strides[k] as u32;
        p.ds[pad + k] = c.dst_strides[k] as u32;
    }
    gpu.dispatch(
        Kernel::StridedCopy,
        &[Binding::all(src), Binding::all(dst)],
        &p,
        groups_for(n, 256),
    );
}

/// Apply copies from `x` into a new tensor of `out_shape` (zero-filled first when `zero`).
fn apply(xs: &[(&Tensor, CopyPlan)], out_shape: &[usize], zero: bool) -> Result<Tensor> {
    let n: usize = out_shape.iter().product();
    let ts: Vec<&Tensor> = xs.iter().map(|(t, _)| *t).collect();
    match common_gpu("copy", &ts) {
        None => {
            let mut y = if zero {
                crate::cpu::pool::take_zeroed(n)
            } else {
                crate::cpu::pool::take(n)
            };
            for (t, c) in xs {
                crate::ops::fast::copy::strided_copy(t.cpu(), &mut y, c);
            }
            Ok(Tensor::from_cpu(out_shape, y))
        }
        Some(gpu) => {
            let y = if zero { gpu.zeros(n) } else { gpu.alloc(n) };
            for (t, c) in xs {
                run_gpu(&gpu, t.buf(), &y, c);
            }
            Ok(Tensor::from_gpu(&gpu, out_shape, y))
        }
    }
}

/// `y = x.permute(perm)`: y's axis k is x's axis perm[k].
///
/// # Errors
/// When perm is not a permutation of x's axes or there are more than 8 axes.
pub fn permute(x: &Tensor, perm: &[usize]) -> Result<Tensor> {
    let r = x.shape().len();
    let mut seen = vec![false; r];
    if perm.len() != r
        || r > MAX_DIMS
        || perm
            .iter()
            .any(|&p| p >= r || std::mem::replace(&mut seen[p], true))
    {
        return Err(Error::shape(
            "permute",
            format!(
                "{perm:?} is not a permutation of the axes of {:?}",
                x.shape()
            ),
        ));
    }
    let xs = contiguous_strides(x.shape());
    let out: Vec<usize> = perm.iter().map(|&p| x.shape()[p]).collect();
    let c = CopyPlan {
        dims: out.clone(),
        src_strides: perm.iter().map(|&p| xs[p]).collect(),
        dst_strides: contiguous_strides(&out),
        src_off: 0,
        dst_off: 0,
    };
    apply(&[(x, c)], &out, false)
}

/// The inverse permutation.
pub fn inverse_perm(perm: &[usize]) -> Vec<usize> {
    let mut inv = vec![0; perm.len()];
    for (k, &p) in perm.iter().enumerate() {
        inv[p] = k;
    }
    inv
}

/// Concatenate along `axis` (all other dims equal).
///
/// # Errors
/// On mismatched shapes.
pub fn concat(xs: &[&Tensor], axis: usize) -> Result<Tensor> {
    let first = xs
        .first()
        .ok_or_else(|| Error::shape("concat", "no tensors"))?
        .shape()
        .to_vec();
    if axis >= first.len() || first.len() > MAX_DIMS {
        return Err(Error::shape(
            "concat",
            format!("axis {axis} out of range for {first:?}"),
        ));
    }
    let mut out = first.clone();
    out[axis] = 0;
    for t in xs {
        let s = t.shape();
        if s.len() != first.len()
            || s.iter()
                .enumerate()
                .any(|(k, &d)| k != axis && d != first[k])
        {
            return Err(Error::shape(
                "concat",
                format!("{s:?} does not match {first:?} off axis {axis}"),
            ));
        }
        out[axis] += s[axis];
    }
    let ds = contiguous_strides(&out);
    let mut at = 0;
    let mut copies = Vec::new();
    for t in xs {
        let c = CopyPlan {
            dims: t.shape().to_vec(),
            src_strides: contiguous_strides(t.shape()),
            dst_strides: ds.clone(),
            src_off: 0,
            dst_off: at * ds[axis],
        };
        at += t.shape()[axis];
        copies.push((*t, c));
    }
    apply(&copies, &out, false)
}

/// `x[.., start..start+len, ..]` along `axis`.
///
/// # Errors
/// When the range runs past the axis.
pub fn slice(x: &Tensor, axis: usize, start: usize, len: usize) -> Result<Tensor> {
    let s = x.shape();
    if axis >= s.len() || start + len > s[axis] || s.len() > MAX_DIMS {
        return Err(Error::shape(
            "slice",
            format!("{start}..{} along axis {axis} of {s:?}", start + len),
        ));
    }
    let mut out = s.to_vec();
    out[axis] = len;
    let xs = contiguous_strides(s);
    let c = CopyPlan {
        dims: out.clone(),
        src_strides: xs.clone(),
        dst_strides: contiguous_strides(&out),
        src_off: start * xs[axis],
        dst_off: 0,
    };
    apply(&[(x, c)], &out, false)
}

/// The adjoint of `slice`: `dy` placed at `start` along `axis` of zeros of `full`.
///
/// # Errors
/// When the shapes do not fit.
pub fn unslice(dy: &Tensor, full: &[usize], axis: usize, start: usize) -> Result<Tensor> {
    let s = dy.shape();
    if s.len() != full.len() || axis >= s.len() || start + s[axis] > full[axis] {
        return Err(Error::shape(
            "unslice",
            format!("{s:?} at {start} along axis {axis} of {full:?}"),
        ));
    }
    let fs = contiguous_strides(full);
    let c = CopyPlan {
        dims: s.to_vec(),
        src_strides: contiguous_strides(s),
        dst_strides: fs.clone(),
        src_off: 0,
        dst_off: start * fs[axis],
    };
    apply(&[(dy, c)], full, true)
}

/// CPU reference.
pub mod cpu {
    use super::*;

    /// Twin of strided_copy.wgsl.
    pub fn strided_copy<R: Real>(x: &[R], y: &mut [R], c: &CopyPlan) {
        let n: usize = c.dims.iter().product();
        for i in 0..n {
            let (mut rem, mut si, mut di) = (i, c.src_off, c.dst_off);
            for k in (0..c.dims.len()).rev() {
                let idx = rem % c.dims[k];
                rem /= c.dims[k];
                si += idx * c.src_strides[k];
                di += idx * c.dst_strides[k];
            }
            y[di] = x[si];
        }
    }
}

/// The selftest cases of strided_copy.wgsl: permute, concat, slice, unslice (kernel registry: `ops/mod.rs`).
pub fn selftest(c: &mut Checker) -> Result<()> {
    let shape = [2usize, 3, 17, 5];
    let n = shape.iter().product();
    let x = c.rand(n, -1.0, 1.0);
    let xt = c.t(&shape, &x)?;
    let exact = Tolerance {
        atol: 0.0,
        rtol: 0.0,
    };
    for perm in [[0usize, 2, 1, 3], [3, 2, 1, 0], [0, 1, 2, 3]] {
        let got = permute(&xt, &perm)?;
        let out: Vec<usize> = perm.iter().map(|&p| shape[p]).collect();
        let mut want = vec![0.0; n];
        for (i, w) in want.iter_mut().enumerate() {
            let mut rem = i;
            let mut idx = [0usize; 4];
            for k in (0..4).rev() {
                idx[k] = rem % out[k];
                rem /= out[k];
            }
            let mut src = [0usize; 4];
            for k in 0..4 {
                src[perm[k]] = idx[k];
            }
            *w = x[((src[0] * shape[1] + src[1]) * shape[2] + src[2]) * shape[3] + src[3]];
        }
        c.check(
            Pass::Forward,
            format!("{shape:?} perm {perm:?}"),
            &got,
            &want,
            exact,
        )?;
        // Backward = inverse permute: restores x.
        let back = permute(&got, &inverse_perm(&perm))?;
        c.check(
            Pass::Backward,
            format!("{shape:?} perm {perm:?}"),
            &back,
            &x,
            exact,
        )?;
    }
    // Concatenation along the last axis and its backward (slices).
    let y = c.rand(2 * 3 * 17 * 2, -1.0, 1.0);
    let yt = c.t(&[2, 3, 17, 2], &y)?;
    let cat = concat(&[&xt, &yt], 3)?;
    let want: Vec<f64> = (0..2 * 3 * 17)
        .flat_map(|r| {
            x[r * 5..r * 5 + 5]
                .iter()
                .chain(&y[r * 2..r * 2 + 2])
                .copied()
                .collect::<Vec<_>>()
        })
        .collect();
    c.check(
        Pass::Forward,
        "concat [2,3,17,5]+[2,3,17,2] axis 3".into(),
        &cat,
        &want,
        exact,
    )?;
    let back = slice(&cat, 3, 5, 2)?;
    c.check(
        Pass::Backward,
        "slice [2,3,17,7] axis 3 5..7".into(),
        &back,
        &y,
        exact,
    )?;
    let un = unslice(&back, &[2, 3, 17, 7], 3, 5)?;
    let want_un: Vec<f64> = (0..2 * 3 * 17)
        .flat_map(|r| {
            [0.0; 5]
                .iter()
                .chain(&y[r * 2..r * 2 + 2])
                .copied()
                .collect::<Vec<_>>()
        })
        .collect();
    c.check(
        Pass::Backward,
        "unslice into [2,3,17,7]".into(),
        &un,
        &want_un,
        exact,
    )?;
    Ok(())
}
