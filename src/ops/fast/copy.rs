//! Fast f32 strided copy (the reference is `copy::cpu::strided_copy`): the
//! index space is walked with a counter over all dims but the last, and the
//! last dim is copied as a run (a `copy_from_slice` when both sides are
//! contiguous there, as in every permute that keeps the channel axis last).
//! Outer indices are split over the rayon pool; they write disjoint outputs.

use crate::ops::copy::CopyPlan;
use rayon::prelude::*;

#[derive(Clone, Copy)]
struct Shared(*mut f32);
// SAFETY: distinct outer indices of one copy write distinct destination elements.
unsafe impl Send for Shared {}
unsafe impl Sync for Shared {}

impl Shared {
    /// The pointer (a method, so closures capture the whole Send wrapper).
    fn ptr(self) -> *mut f32 {
        self.0
    }
}

/// `y[dst(i)] = x[src(i)]` over the index space of `c`.
///
/// # Panics
/// When an index falls outside `x` or `y` (an engine bug: copies are planned from shapes).
pub fn strided_copy(x: &[f32], y: &mut [f32], c: &CopyPlan) {
    let nd = c.dims.len();
    if nd == 0 || c.dims.contains(&0) {
        if nd == 0 {
            y[c.dst_off] = x[c.src_off];
        }
        return;
    }
    let inner = c.dims[nd - 1];
    let (ss, ds) = (c.src_strides[nd - 1], c.dst_strides[nd - 1]);
    let outer: usize = c.dims[..nd - 1].iter().product();
    // Bounds of the whole copy, checked once so the runs can use raw pointers.
    let last = |strides: &[usize], off: usize| {
        off + c
            .dims
            .iter()
            .zip(strides)
            .map(|(&d, &s)| (d - 1) * s)
            .sum::<usize>()
    };
    assert!(
        last(&c.src_strides, c.src_off) < x.len(),
        "strided copy: source out of bounds"
    );
    assert!(
        last(&c.dst_strides, c.dst_off) < y.len(),
        "strided copy: destination out of bounds"
    );
    let yp = Shared(y.as_mut_ptr());
    let per = (16 * 1024 / inner).max(1);
    (0..outer.div_ceil(per)).into_par_iter().for_each(|blk| {
        let o0 = blk * per;
        let o1 = (o0 + per).min(outer);
        // Multi-index of o0 over dims[..nd-1].
        let mut idx = vec![0usize; nd - 1];
        let mut rem = o0;
        for k in (0..nd - 1).rev() {
            idx[k] = rem % c.dims[k];
            rem /= c.dims[k];
        }
        let off = |strides: &[usize], base: usize, idx: &[usize]| {
            base + idx.iter().zip(strides).map(|(&i, &s)| i * s).sum::<usize>()
        };
        for _ in o0..o1 {
            let si = off(&c.src_strides, c.src_off, &idx);
            let di = off(&c.dst_strides, c.dst_off, &idx);
            // SAFETY: indices are within the bounds asserted above; this outer index's
            // destination elements are written by this task only.
            unsafe {
                if ss == 1 && ds == 1 {
                    std::ptr::copy_nonoverlapping(x.as_ptr().add(si), yp.ptr().add(di), inner);
                } else {
                    for l in 0..inner {
                        *yp.ptr().add(di + l * ds) = x[si + l * ss];
                    }
                }
            }
            for k in (0..nd - 1).rev() {
                idx[k] += 1;
                if idx[k] < c.dims[k] {
                    break;
                }
                idx[k] = 0;
            }
        }
    });
}
