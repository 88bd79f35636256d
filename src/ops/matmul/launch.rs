//! The matmul launcher: one dispatch of matmul.wgsl (or matmul_f16.wgsl, or
//! their `_tiled` variants when the device's [`KernelSet`] is tiled, told
//! which operands to stage with vec4 loads: [`Vec4Staging`]), or
//! several when an operand is larger than the largest binding the adapter
//! allows (split over the batch, then rows of M, then K with accumulation).

use super::Geometry;
use crate::error::{Error, Result};
use crate::gpu::{groups_for, Binding, Gpu, GpuBuffer, KernelSet};
use crate::ops::Kernel;
use std::sync::Arc;

/// Parameters of matmul.wgsl (mirrors its `Params`).
#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    m: u32,
    n: u32,
    k: u32,
    batch: u32,
    a_rs: u32,
    a_cs: u32,
    b_rs: u32,
    b_cs: u32,
    a_bs: u32,
    b_bs: u32,
    c_bs: u32,
    flags: u32,
    _p: u32,
    a_off: u32,
    b_off: u32,
    c_off: u32,
}

/// Record the matmul on the GPU, splitting it into several dispatches when an
/// operand would exceed the largest allowed binding: over the batch, then over
/// rows of M (when A's rows are contiguous), then over K with accumulation.
/// `f16`: f16 products (matmul_f16.wgsl) instead of f32.
///
/// # Errors
/// When an operand cannot be split to fit one binding.
#[allow(clippy::too_many_arguments)]
pub(super) fn launch_as(
    gpu: &Arc<Gpu>,
    g: &Geometry,
    a: &GpuBuffer,
    b: &GpuBuffer,
    bias: Option<&GpuBuffer>,
    c: &GpuBuffer,
    accumulate: bool,
    f16: bool,
) -> Result<()> {
    let part = Part {
        batch: g.batch,
        m: g.m,
        k: g.k,
        a_off: 0,
        b_off: 0,
        c_off: 0,
        accumulate,
        bias: true,
        f16,
    };
    launch_part(gpu, g, g.strides(), a, b, bias, c, part)
}

/// Which operands the tiled kernels stage with vec4 loads
/// (prelude_matmul_tiled.wgsl's flags 4, 8 and 16).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(super) struct Vec4Staging {
    /// A read along k (a_cs = 1).
    pub a_k: bool,
    /// B read along k (b_rs = 1: a Linear weight [N, K]).
    pub b_k: bool,
    /// B read along n (b_cs = 1: B [K, N] row-major).
    pub b_n: bool,
}

impl Vec4Staging {
    /// For one dispatch: an operand is read as vec4 along its unit-stride
    /// axis when that axis's length, its other strides (where they are
    /// used) and its offset inside the bound window are multiples of 4, so
    /// every vec4 is aligned and wholly inside or outside the operand.
    /// Everything else (K or N not a multiple of 4, transposed A, strided
    /// views) keeps the scalar loads.
    fn of(p: &Part, n: usize, s: [usize; 7], a_rem: usize, b_rem: usize) -> Vec4Staging {
        let [a_rs, a_cs, b_rs, b_cs, a_bs, b_bs, _] = s;
        let x4 = |v: usize| v % 4 == 0;
        let batch_ok = |bs: usize| p.batch == 1 || x4(bs);
        let a_k = a_cs == 1 && x4(p.k) && (p.m == 1 || x4(a_rs)) && batch_ok(a_bs) && x4(a_rem);
        let b_ok = batch_ok(b_bs) && x4(b_rem);
        let b_k = b_rs == 1 && x4(p.k) && (n == 1 || x4(b_cs)) && b_ok;
        let b_n = !b_k && b_cs == 1 && x4(n) && (p.k == 1 || x4(b_rs)) && b_ok;
        Vec4Staging { a_k, b_k, b_n }
    }

    fn flags(self) -> u32 {
        (self.a_k as u32) << 2 | (self.b_k as u32) << 3 | (self.b_n as u32) << 4
    }
}

#[derive(Clone, Copy, Debug)]
struct Part {
    batch: usize,
    m: usize,
    k: usize,
    a_off: usize,
    b_off: usize,
    c_off: usize,
    accumulate: bool,
    bias: bool,
    /// f16 arithmetic (matmul_f16.wgsl).
    f16: bool,
}

#[allow(clippy::too_many_arguments)]
fn launch_part(
    gpu: &Arc<Gpu>,
    g: &Geometry,
    s: [usize; 7],
    a: &GpuBuffer,
    b: &GpuBuffer,
    bias: Option<&GpuBuffer>,
    c: &GpuBuffer,
    p: Part,
) -> Result<()> {
    let [a_rs, a_cs, b_rs, b_cs, a_bs, b_bs, c_bs] = s;
    let n = g.n;
    let span = |bs: usize, r: usize, rs: usize, cc: usize, cs: usize| {
        (p.batch - 1) * bs + (r - 1) * rs + (cc - 1) * cs + 1
    };
    let a_span = span(a_bs, p.m, a_rs, p.k, a_cs);
    let b_span = span(b_bs, p.k, b_rs, n, b_cs);
    let c_span = (p.batch - 1) * c_bs + p.m * n;
    let max = (gpu.max_binding_bytes() / 4) as usize;
    let align = gpu.offset_align_elems();
    if a_span <= max && b_span <= max && c_span <= max {
        // Bind each operand from an aligned offset and pass the remainder.
        let win = |off: usize, span: usize| {
            let base = off / align * align;
            (base, off - base, span + (off - base))
        };
        let (ab, ar, al) = win(p.a_off, a_span);
        let (bb, br, bl) = win(p.b_off, b_span);
        let (cb, cr, cl) = win(p.c_off, c_span);
        let use_bias = p.bias && bias.is_some();
        let tiled = gpu.kernel_set() == KernelSet::Tiled;
        let staging = if tiled {
            Vec4Staging::of(&p, n, s, ar, br)
        } else {
            Vec4Staging::default()
        };
        let flags = (use_bias as u32) | ((p.accumulate as u32) << 1) | staging.flags();
        let params = Params {
            m: p.m as u32,
            n: n as u32,
            k: p.k as u32,
            batch: p.batch as u32,
            a_rs: a_rs as u32,
            a_cs: a_cs as u32,
            b_rs: b_rs as u32,
            b_cs: b_cs as u32,
            a_bs: a_bs as u32,
            b_bs: b_bs as u32,
            c_bs: c_bs as u32,
            flags,
            _p: 0,
            a_off: ar as u32,
            b_off: br as u32,
            c_off: cr as u32,
        };
        let bias_b = match bias {
            Some(t) if use_bias => Binding::all(t),
            _ => Binding::range(a, ab, 1),
        };
        // Portable kernels: 32x32 tiles of C; tiled ones: 64x64.
        let (kernel, tile) = match (gpu.kernel_set(), p.f16) {
            (KernelSet::Portable, false) => (Kernel::Matmul, 32),
            (KernelSet::Portable, true) => (Kernel::MatmulF16, 32),
            (KernelSet::Tiled, false) => (Kernel::MatmulTiled, 64),
            (KernelSet::Tiled, true) => (Kernel::MatmulF16Tiled, 64),
        };
        let tiles = p.batch * p.m.div_ceil(tile) * n.div_ceil(tile);
        let (a_win, b_win) = (Binding::range(a, ab, al), Binding::range(b, bb, bl));
        if tiled {
            // The tiled kernels also bind each operand's window as vec4 (read
            // only where `staging` says so).
            gpu.dispatch(
                kernel,
                &[
                    a_win,
                    b_win,
                    Binding::range(a, ab, al),
                    Binding::range(b, bb, bl),
                    bias_b,
                    Binding::range(c, cb, cl),
                ],
                &params,
                groups_for(tiles, 1),
            );
        } else {
            gpu.dispatch(
                kernel,
                &[a_win, b_win, bias_b, Binding::range(c, cb, cl)],
                &params,
                groups_for(tiles, 1),
            );
        }
        return Ok(());
    }
    if p.batch > 1 {
        let h = p.batch / 2;
        let first = Part { batch: h, ..p };
        let second = Part {
            batch: p.batch - h,
            a_off: p.a_off + h * a_bs,
            b_off: p.b_off + h * b_bs,
            c_off: p.c_off + h * c_bs,
            ..p
        };
        launch_part(gpu, g, s, a, b, bias, c, first)?;
        return launch_part(gpu, g, s, a, b, bias, c, second);
    }
    let a_rows_contiguous = a_rs >= a_cs;
    if p.m > 1 && (c_span > max || (a_span > max && a_rows_contiguous)) {
        let h = p.m / 2;
        let first = Part { m: h, ..p };
        let second = Part {
            m: p.m - h,
            a_off: p.a_off + h * a_rs,
            c_off: p.c_off + h * n,
            ..p
        };
        launch_part(gpu, g, s, a, b, bias, c, first)?;
        return launch_part(gpu, g, s, a, b, bias, c, second);
    }
    let k_contiguous = a_cs >= a_rs && b_rs >= b_cs;
    if p.k > 1 && (k_contiguous || b_span > max && a_span <= max) {
        let h = p.k / 2;
        let first = Part { k: h, ..p };
        let second = Part {
            k: p.k - h,
            a_off: p.a_off + h * a_cs,
            b_off: p.b_off + h * b_rs,
            accumulate: true,
            bias: false,
            ..p
        };
        launch_part(gpu, g, s, a, b, bias, c, first)?;
        return launch_part(gpu, g, s, a, b, bias, c, second);
    }
    Err(Error::Gpu(format!(
        "matmul {g:?}: an operand needs more than one binding ({} MiB max) and cannot be split along this layout",
        (max * 4) >> 20
    )))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The staging each selftest case of the tiled kernels gets, so the
    /// selftest is known to cover the vec4 paths and the scalar ones
    /// (non-multiples of 4, transposed and strided operands).
    #[test]
    fn vec4_staging_is_chosen_for_aligned_contiguous_operands_only() {
        let staging = |a: &[usize], b: &[usize], ta: bool, tb: bool| {
            let (g, _) = super::super::geometry(a, b, ta, tb).unwrap();
            let p = Part {
                batch: g.batch,
                m: g.m,
                k: g.k,
                a_off: 0,
                b_off: 0,
                c_off: 0,
                accumulate: false,
                bias: false,
                f16: false,
            };
            Vec4Staging::of(&p, g.n, g.strides(), 0, 0)
        };
        let v = |a_k, b_k, b_n| Vec4Staging { a_k, b_k, b_n };
        // (A shape, B shape, trans_a, trans_b, expected)
        let cases = [
            (vec![70, 20], vec![20, 36], false, false, v(true, false, true)),
            (vec![2, 67, 44], vec![100, 44], false, true, v(true, true, false)),
            (vec![40, 30], vec![30, 68], false, false, v(false, false, true)),
            (vec![4, 17, 16], vec![16, 17], false, false, v(true, false, false)),
            (vec![3, 64, 33], vec![3, 31, 64], true, true, v(false, true, false)),
            (vec![2, 32, 128], vec![2, 32, 64], true, false, v(false, false, true)),
            // K or N not a multiple of 4, transposed A: scalar loads.
            (vec![3, 65], vec![65, 17], false, false, v(false, false, false)),
            (vec![243, 17], vec![65, 17], false, true, v(false, false, false)),
            (vec![17, 65], vec![17, 3], true, false, v(false, false, false)),
            (vec![1, 1], vec![1, 1], false, false, v(false, false, false)),
        ];
        for (a, b, ta, tb, want) in cases {
            assert_eq!(staging(&a, &b, ta, tb), want, "{a:?} x {b:?} ta={ta} tb={tb}");
        }
        // An operand starting 2 elements into its window (a split part) stays scalar.
        let (g, _) = super::super::geometry(&[8, 16], &[16, 8], false, false).unwrap();
        let p = Part {
            batch: 1,
            m: 8,
            k: 16,
            a_off: 2,
            b_off: 0,
            c_off: 0,
            accumulate: false,
            bias: false,
            f16: false,
        };
        assert_eq!(Vec4Staging::of(&p, 8, g.strides(), 2, 0), v(false, false, true));
    }
}
