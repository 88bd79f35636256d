//! Batched matmul with transpose flags and a fused bias.
//! `C[b] = op(A[b]) @ op(B[b]) + bias`, op(X) = X or X^T.
//! Legend: M, N, K the matrix sizes, B the batch.
//!
//! Backward is matmul again (dA = dC op(B)^T, dB = op(A)^T dC, with the
//! transposes arranged so no data is moved) plus a row sum for dbias, so the
//! WGSL backward is the same kernel.
//!
//! The GPU launcher, which splits operands larger than one binding, is in
//! `matmul/launch.rs`.

use crate::error::{Error, Result};
use crate::ops::binary;
use crate::ops::check::{Checker, Pass, Tolerance, TOL_MATMUL};
use crate::real::Real;
use crate::tensor::{common_gpu, Tensor};

mod launch;
use launch::launch_as;

/// The geometry of one matmul call (resolved from shapes and flags).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Geometry {
    pub batch: usize,
    pub m: usize,
    pub n: usize,
    pub k: usize,
    pub trans_a: bool,
    pub trans_b: bool,
    /// False when B is one matrix shared by every batch entry.
    pub b_batched: bool,
}

impl Geometry {
    /// Element strides: (a_rs, a_cs, b_rs, b_cs, a_bs, b_bs, c_bs).
    pub fn strides(&self) -> [usize; 7] {
        let (m, n, k) = (self.m, self.n, self.k);
        let (a_rs, a_cs) = if self.trans_a { (1, m) } else { (k, 1) };
        let (b_rs, b_cs) = if self.trans_b { (1, k) } else { (n, 1) };
        let b_bs = if self.b_batched { k * n } else { 0 };
        [a_rs, a_cs, b_rs, b_cs, m * k, b_bs, m * n]
    }
}

/// Resolve shapes: a is [.., M, K] ([.., K, M] if trans_a); b is [K, N]
/// ([N, K] if trans_b), shared over a's batch, or has a's leading dims.
/// When b is shared and a is not transposed, a's leading dims fold into M.
///
/// # Errors
/// On rank or inner-dimension mismatch.
pub fn geometry(
    a: &[usize],
    b: &[usize],
    trans_a: bool,
    trans_b: bool,
) -> Result<(Geometry, Vec<usize>)> {
    let err = |msg: String| Error::shape("matmul", msg);
    if a.len() < 2 || b.len() < 2 {
        return Err(err(format!("operands need rank >= 2: {a:?} x {b:?}")));
    }
    let (ar, ac) = (a[a.len() - 2], a[a.len() - 1]);
    let (br, bc) = (b[b.len() - 2], b[b.len() - 1]);
    let (m, ka) = if trans_a { (ac, ar) } else { (ar, ac) };
    let (kb, n) = if trans_b { (bc, br) } else { (br, bc) };
    if ka != kb {
        return Err(err(format!(
            "inner dimensions differ: {a:?}{} x {b:?}{}",
            if trans_a { "^T" } else { "" },
            if trans_b { "^T" } else { "" }
        )));
    }
    let lead = &a[..a.len() - 2];
    let batch: usize = lead.iter().product();
    let b_batched = if b.len() == 2 {
        false
    } else if &b[..b.len() - 2] == lead {
        true
    } else {
        return Err(err(format!("batch dimensions differ: {a:?} x {b:?}")));
    };
    let mut out: Vec<usize> = lead.to_vec();
    out.extend([m, n]);
    if !b_batched && !trans_a {
        return Ok((
            Geometry {
                batch: 1,
                m: m * batch,
                n,
                k: ka,
                trans_a,
                trans_b,
                b_batched,
            },
            out,
        ));
    }
    Ok((
        Geometry {
            batch,
            m,
            n,
            k: ka,
            trans_a,
            trans_b,
            b_batched,
        },
        out,
    ))
}

/// `op(a) @ op(b) (+ bias)`; on a GPU in mixed precision, with f16 products.
///
/// # Errors
/// On shape mismatch (see [`geometry`]) or a bias that is not [N].
pub fn forward(
    a: &Tensor,
    b: &Tensor,
    bias: Option<&Tensor>,
    trans_a: bool,
    trans_b: bool,
) -> Result<Tensor> {
    forward_as(a, b, bias, trans_a, trans_b, false)
}

/// `op(a) @ op(b) (+ bias)` with f16 products and f32 accumulation whatever
/// the device's precision setting: matmul_f16.wgsl on a GPU (which needs
/// SHADER_F16), its twin [`cpu::matmul_f16`] on the CPU. For tests and benchmarks.
///
/// # Errors
/// On shape mismatch, or a GPU without f16.
pub fn forward_f16(
    a: &Tensor,
    b: &Tensor,
    bias: Option<&Tensor>,
    trans_a: bool,
    trans_b: bool,
) -> Result<Tensor> {
    forward_as(a, b, bias, trans_a, trans_b, true)
}

/// The matmul with f16 arithmetic when `f16` is set, else the device's setting.
fn forward_as(
    a: &Tensor,
    b: &Tensor,
    bias: Option<&Tensor>,
    trans_a: bool,
    trans_b: bool,
    f16: bool,
) -> Result<Tensor> {
    let (g, out_shape) = geometry(a.shape(), b.shape(), trans_a, trans_b)?;
    if let Some(bias) = bias {
        if bias.shape() != [g.n] {
            return Err(Error::shape(
                "matmul",
                format!("bias must be [{}], got {:?}", g.n, bias.shape()),
            ));
        }
    }
    let mut ts = vec![a, b];
    ts.extend(bias);
    match common_gpu("matmul", &ts) {
        None => {
            let mut c = crate::cpu::pool::take(g.batch * g.m * g.n);
            if f16 {
                cpu::matmul_f16(&g, a.cpu(), b.cpu(), bias.map(|t| t.cpu()), &mut c, false);
            } else {
                cpu::matmul(&g, a.cpu(), b.cpu(), bias.map(|t| t.cpu()), &mut c, false);
            }
            Ok(Tensor::from_cpu(&out_shape, c))
        }
        Some(gpu) => {
            if f16 && !gpu.has_f16() {
                return Err(Error::Gpu(format!(
                    "{}: no SHADER_F16, so no f16 matmul",
                    gpu.describe()
                )));
            }
            let c = gpu.alloc(g.batch * g.m * g.n);
            launch_as(
                &gpu,
                &g,
                a.buf(),
                b.buf(),
                bias.map(|t| t.buf()),
                &c,
                false,
                f16 || gpu.mixed_precision(),
            )?;
            Ok(Tensor::from_gpu(&gpu, &out_shape, c))
        }
    }
}

/// Gradients of `c = op(a) @ op(b) + bias` given dc; entries are computed only where `need` is set.
///
/// # Errors
/// Propagates launch errors.
pub fn backward(
    dc: &Tensor,
    a: &Tensor,
    b: &Tensor,
    has_bias: bool,
    trans_a: bool,
    trans_b: bool,
    need: [bool; 3],
) -> Result<[Option<Tensor>; 3]> {
    let (g, _) = geometry(a.shape(), b.shape(), trans_a, trans_b)?;
    // View dc with the same batching as the forward resolved.
    let lead: Vec<usize> = if g.batch == 1 {
        vec![]
    } else {
        a.shape()[..a.shape().len() - 2].to_vec()
    };
    let with_lead =
        |r: usize, c: usize| -> Vec<usize> { lead.iter().copied().chain([r, c]).collect() };
    let dc3 = dc.reshape(&with_lead(g.m, g.n))?;
    let a3 = a.reshape(&if trans_a {
        with_lead(g.k, g.m)
    } else {
        with_lead(g.m, g.k)
    })?;
    let da = if need[0] {
        let d = if !trans_a {
            forward(&dc3, b, None, false, !trans_b)?
        } else {
            forward_any(b, &dc3, trans_b, true, &g)?
        };
        Some(d.reshape(a.shape())?)
    } else {
        None
    };
    let db = if need[1] {
        let d = if g.b_batched || g.batch == 1 {
            if !trans_b {
                forward(&a3, &dc3, None, !trans_a, false)?
            } else {
                forward(&dc3, &a3, None, true, trans_a)?
            }
        } else {
            // b shared over a batched, transposed a: per-batch products summed over the batch.
            let per = if !trans_b {
                forward(&a3, &dc3, None, !trans_a, false)?
            } else {
                forward(&dc3, &a3, None, true, trans_a)?
            };
            binary::reduce_broadcast(&per, b.shape())?
        };
        Some(d.reshape(b.shape())?)
    } else {
        None
    };
    let dbias = if need[2] && has_bias {
        Some(binary::reduce_broadcast(dc, &[g.n])?)
    } else {
        None
    };
    Ok([da, db, dbias])
}

/// `op(x) @ op(y)` where y may be batched over x's batch (x shared) or the
/// reverse; used by backward when the forward's shared operand moves sides.
fn forward_any(x: &Tensor, y: &Tensor, tx: bool, ty: bool, g: &Geometry) -> Result<Tensor> {
    if g.batch == 1 || (x.shape().len() > 2 && y.shape().len() > 2) {
        return forward(x, y, None, tx, ty);
    }
    // x is the shared [.., ..] matrix, y batched: compute per batch with x broadcast.
    let xb = broadcast_batch(x, g.batch)?;
    forward(&xb, y, None, tx, ty)
}

fn broadcast_batch(x: &Tensor, batch: usize) -> Result<Tensor> {
    let mut shape = vec![batch];
    shape.extend_from_slice(x.shape());
    let zeros = Tensor::zeros(&x.device(), &shape);
    binary::forward(&zeros, x, binary::BinaryOp::Add)
}

/// CPU reference (the specification of matmul.wgsl).
pub mod cpu {
    use super::*;
    use rayon::prelude::*;

    /// Largest right-hand side (K x N values, 256 KiB of f32) for which
    /// [`matmul`] splits a tall product into row blocks itself.
    pub const ROW_SPLIT_MAX_RHS: usize = 64 * 1024;
    /// Fewest rows in one of those blocks.
    const ROW_BLOCK_MIN: usize = 64;
    /// Most rows in one block (a 512-row block of C with N <= 256 is <= 512 KiB, L2-sized).
    const ROW_BLOCK_MAX: usize = 512;
    /// Products below this many multiply-adds run on one thread.
    const PARALLEL_MIN_WORK: usize = 1 << 18;

    /// `c = op(a) @ op(b) + bias` (`+ c` when accumulate), over g.batch matrices.
    /// Uses the `gemm` crate (tuned, multithreaded) for f32 and f64.
    ///
    /// How the work is split over the rayon pool: a tall product with a small
    /// right-hand side (the model's Linear layers on thousands of token rows,
    /// K x N <= [`ROW_SPLIT_MAX_RHS`]) is cut into row blocks, each a
    /// single-threaded gemm followed by its bias while the block is in cache,
    /// and the blocks run in parallel (work stealing balances them; B's
    /// packing repeats per block, a few percent of the block's work). Other
    /// large products use gemm's own threading; many small ones (a batch of
    /// per-row products) run in parallel over the batch. The bias is added
    /// in parallel row blocks.
    pub fn matmul<R: Real>(
        g: &Geometry,
        a: &[R],
        b: &[R],
        bias: Option<&[R]>,
        c: &mut [R],
        accumulate: bool,
    ) {
        let strides = g.strides();
        let [a_rs, _, _, _, a_bs, b_bs, c_bs] = strides;
        let threads = rayon::current_num_threads();
        let work = g.m * g.n * g.k;
        let c = &mut c[..g.batch * c_bs];
        if g.m * g.n == 0 {
            return;
        }
        if threads > 1
            && g.batch == 1
            && g.k * g.n <= ROW_SPLIT_MAX_RHS
            && work >= PARALLEL_MIN_WORK
            && g.m >= 2 * ROW_BLOCK_MIN
        {
            let rows = (g.m / (4 * threads))
                .clamp(ROW_BLOCK_MIN, ROW_BLOCK_MAX)
                .next_multiple_of(16);
            c.par_chunks_mut(rows * g.n)
                .enumerate()
                .for_each(|(blk, cb)| {
                    let r0 = blk * rows;
                    let m = cb.len() / g.n;
                    // Row r of op(A) starts at r * a_rs whether or not A is transposed.
                    one((m, g.n, g.k), strides, &a[r0 * a_rs..], b, cb, accumulate, false);
                    if let Some(bias) = bias {
                        add_bias(cb, bias);
                    }
                });
            return;
        }
        let parallel = threads > 1 && g.batch * work >= PARALLEL_MIN_WORK;
        if parallel && g.batch > 1 && work < PARALLEL_MIN_WORK {
            c.par_chunks_mut(c_bs).enumerate().for_each(|(bt, cp)| {
                let (a, b) = (&a[bt * a_bs..], &b[bt * b_bs..]);
                one((g.m, g.n, g.k), strides, a, b, cp, accumulate, false);
                if let Some(bias) = bias {
                    add_bias(cp, bias);
                }
            });
            return;
        }
        for (bt, cp) in c.chunks_mut(c_bs).enumerate() {
            one(
                (g.m, g.n, g.k),
                strides,
                &a[bt * a_bs..],
                &b[bt * b_bs..],
                cp,
                accumulate,
                work >= PARALLEL_MIN_WORK,
            );
        }
        if let Some(bias) = bias {
            let rows = (PARALLEL_MIN_WORK / g.n).max(1);
            if parallel {
                c.par_chunks_mut(rows * g.n)
                    .for_each(|cb| add_bias(cb, bias));
            } else {
                add_bias(c, bias);
            }
        }
    }

    /// `c += bias` on each row of c.
    fn add_bias<R: Real>(c: &mut [R], bias: &[R]) {
        for row in c.chunks_mut(bias.len()) {
            for (v, bv) in row.iter_mut().zip(bias) {
                *v += *bv;
            }
        }
    }

    /// One [m, n] block: c = op(a) op(b) (+ c), with the element strides of
    /// [`Geometry::strides`], a and b starting at this block's first row and
    /// matrix; on gemm's threads when `parallel`.
    fn one<R: Real>(
        (m, n, k): (usize, usize, usize),
        [a_rs, a_cs, b_rs, b_cs, ..]: [usize; 7],
        a: &[R],
        b: &[R],
        c: &mut [R],
        accumulate: bool,
        parallel: bool,
    ) {
        let cp = &mut c[..m * n];
        if k == 0 {
            if !accumulate {
                cp.iter_mut().for_each(|v| *v = R::ZERO);
            }
            return;
        }
        let last_a = (m - 1) * a_rs + (k - 1) * a_cs;
        let last_b = (k - 1) * b_rs + (n - 1) * b_cs;
        assert!(last_a < a.len() && last_b < b.len(), "matmul operand out of range");
        let par = if parallel {
            gemm::Parallelism::Rayon(0)
        } else {
            gemm::Parallelism::None
        };
        // SAFETY: the last elements the strides reach lie in the slices (asserted
        // above), and c does not alias a or b (distinct borrows).
        unsafe {
            gemm::gemm(
                m,
                n,
                k,
                cp.as_mut_ptr(),
                1,
                n as isize,
                accumulate,
                a.as_ptr(),
                a_cs as isize,
                a_rs as isize,
                b.as_ptr(),
                b_cs as isize,
                b_rs as isize,
                R::ONE,
                R::ONE,
                false,
                false,
                false,
                par,
            );
        }
    }

    /// The specification of matmul_f16.wgsl: operands rounded to f16, each
    /// product rounded to f16 (the exact product of two f16 values fits in an
    /// f32, so rounding it once is the f16 multiply), accumulated in f32 in k
    /// order; bias and accumulation in f32.
    pub fn matmul_f16(
        g: &Geometry,
        a: &[f32],
        b: &[f32],
        bias: Option<&[f32]>,
        c: &mut [f32],
        accumulate: bool,
    ) {
        use half::f16;
        let [a_rs, a_cs, b_rs, b_cs, a_bs, b_bs, c_bs] = g.strides();
        let h = |x: f32| f16::from_f32(x).to_f32();
        for bt in 0..g.batch {
            for i in 0..g.m {
                for j in 0..g.n {
                    let mut s = 0.0f32;
                    for kk in 0..g.k {
                        s += h(h(a[bt * a_bs + i * a_rs + kk * a_cs])
                            * h(b[bt * b_bs + kk * b_rs + j * b_cs]));
                    }
                    if let Some(bias) = bias {
                        s += bias[j];
                    }
                    let ci = bt * c_bs + i * g.n + j;
                    c[ci] = if accumulate { s + c[ci] } else { s };
                }
            }
        }
    }

    /// Plain triple loop, used only to test the gemm-backed reference.
    pub fn matmul_naive<R: Real>(g: &Geometry, a: &[R], b: &[R], bias: Option<&[R]>) -> Vec<R> {
        let [a_rs, a_cs, b_rs, b_cs, a_bs, b_bs, c_bs] = g.strides();
        let mut c = vec![R::ZERO; g.batch * g.m * g.n];
        for bt in 0..g.batch {
            for i in 0..g.m {
                for j in 0..g.n {
                    let mut s = R::ZERO;
                    for kk in 0..g.k {
                        s += a[bt * a_bs + i * a_rs + kk * a_cs]
                            * b[bt * b_bs + kk * b_rs + j * b_cs];
                    }
                    if let Some(bias) = bias {
                        s += bias[j];
                    }
                    c[bt * c_bs + i * g.n + j] = s;
                }
            }
        }
        c
    }

    /// Gradients of C = op(A) op(B) + bias by direct summation (f64).
    pub fn backward_naive(
        g: &Geometry,
        a: &[f64],
        b: &[f64],
        dc: &[f64],
    ) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let [a_rs, a_cs, b_rs, b_cs, a_bs, b_bs, c_bs] = g.strides();
        let (mut da, mut db, mut dbias) = (vec![0.0; a.len()], vec![0.0; b.len()], vec![0.0; g.n]);
        for bt in 0..g.batch {
            for i in 0..g.m {
                for j in 0..g.n {
                    let d = dc[bt * c_bs + i * g.n + j];
                    dbias[j] += d;
                    for kk in 0..g.k {
                        da[bt * a_bs + i * a_rs + kk * a_cs] +=
                            d * b[bt * b_bs + kk * b_rs + j * b_cs];
                        db[bt * b_bs + kk * b_rs + j * b_cs] +=
                            d * a[bt * a_bs + i * a_rs + kk * a_cs];
                    }
                }
            }
        }
        (da, db, dbias)
    }
}

/// The selftest cases of matmul.wgsl (kernel registry: `ops/mod.rs`).
pub fn selftest(c: &mut Checker) -> Result<()> {
    c.each_kernel_set(cases)
}

fn cases(c: &mut Checker) -> Result<()> {
    // (batch, m, n, k, trans_a, trans_b, bias, b shared over the batch)
    let cases = [
        (1, 1, 1, 1, false, false, false, false),
        (1, 3, 17, 65, false, false, true, false),
        (1, 65, 3, 17, true, false, false, false),
        (2, 17, 243, 5, false, true, false, true),
        (3, 33, 31, 64, true, true, true, true),
        (1, 243, 65, 17, false, true, true, false),
        (4, 17, 17, 16, false, false, false, true),
        // Whole 64x64 tiles and K blocks of the tiled kernel (no edge handling).
        (2, 128, 64, 32, true, false, true, true),
        // The tiled kernel's vec4 staging (matmul/launch.rs's Vec4Staging,
        // whose test lists each case's path) on edge tiles in m, n and k:
        // A and B both along their rows (K 20: a vec4 block past K; N 36),
        (1, 70, 36, 20, false, false, true, false),
        // a Linear layer (A along k, the weight [N, K] along k),
        (2, 67, 100, 44, false, true, true, false),
        // B along n while K = 30 keeps A scalar.
        (1, 40, 68, 30, false, false, false, false),
        (66000, 2, 2, 3, false, false, false, true), // 66000 tiles: more than 65535 workgroups
    ];
    for (batch, m, n, k, ta, tb, has_bias, batched) in cases {
        let a_shape: Vec<usize> = if batch > 1 { vec![batch] } else { vec![] }
            .into_iter()
            .chain(if ta { [k, m] } else { [m, k] })
            .collect();
        let b_shape: Vec<usize> = if batched && batch > 1 {
            vec![batch]
        } else {
            vec![]
        }
        .into_iter()
        .chain(if tb { [n, k] } else { [k, n] })
        .collect();
        let na: usize = a_shape.iter().product();
        let nb: usize = b_shape.iter().product();
        let a = c.rand(na, -1.0, 1.0);
        let b = c.rand(nb, -1.0, 1.0);
        let bias = c.rand(n, -1.0, 1.0);
        let (g, out_shape) = geometry(&a_shape, &b_shape, ta, tb)?;
        let want = cpu::matmul_naive(&g, &a, &b, has_bias.then_some(&bias[..]));
        let (ta_t, tb_t, bias_t) = (c.t(&a_shape, &a)?, c.t(&b_shape, &b)?, c.t(&[n], &bias)?);
        let got = forward(&ta_t, &tb_t, has_bias.then_some(&bias_t), ta, tb)?;
        let label = format!(
            "{}{a_shape:?}x{b_shape:?}{}",
            if ta || tb {
                format!("ta={} tb={} ", ta as u8, tb as u8)
            } else {
                String::new()
            },
            if has_bias { "+bias" } else { "" }
        );
        c.check(Pass::Forward, label.clone(), &got, &want, TOL_MATMUL)?;
        if batch > 100 {
            continue; // the backward of the huge-batch case repeats the small ones
        }
        // Backward: dA, dB, dbias from the f64 reference of the same transposed products.
        let dc = c.rand(out_shape.iter().product(), -1.0, 1.0);
        let dc_t = c.t(&out_shape, &dc)?;
        let [da, db, dbias] = backward(
            &dc_t,
            &ta_t,
            &tb_t,
            has_bias,
            ta,
            tb,
            [true, true, has_bias],
        )?;
        let (wa, wb, wbias) = cpu::backward_naive(&g, &a, &b, &dc);
        c.check(
            Pass::Backward,
            format!("{label} dA"),
            &da.unwrap(),
            &wa,
            TOL_MATMUL,
        )?;
        c.check(
            Pass::Backward,
            format!("{label} dB"),
            &db.unwrap(),
            &wb,
            TOL_MATMUL,
        )?;
        if has_bias {
            c.check(
                Pass::Backward,
                format!("{label} dbias"),
                &dbias.unwrap(),
                &wbias,
                TOL_MATMUL,
            )?;
        }
    }
    Ok(())
}

/// Mixed precision's matmul (f16 products, f32 accumulation) against the f64
/// product, on the CPU twin or a GPU with SHADER_F16 (skipped on one without).
pub fn selftest_f16(c: &mut Checker) -> Result<()> {
    c.each_kernel_set(cases_f16)
}

fn cases_f16(c: &mut Checker) -> Result<()> {
    if c.dev().gpu().is_some_and(|g| !g.has_f16()) {
        return Ok(());
    }
    for (batch, m, n, k, ta, tb) in [
        (1, 3, 17, 65, false, false),
        (2, 33, 31, 64, true, true),
        (1, 243, 65, 17, false, true),
        // The tiled kernel's vec4 staging, as in the f32 cases.
        (1, 70, 36, 20, false, false),
        (2, 67, 100, 44, false, true),
    ] {
        let a_shape: Vec<usize> = if batch > 1 { vec![batch] } else { vec![] }
            .into_iter()
            .chain(if ta { [k, m] } else { [m, k] })
            .collect();
        let b_shape: Vec<usize> = if batch > 1 { vec![batch] } else { vec![] }
            .into_iter()
            .chain(if tb { [n, k] } else { [k, n] })
            .collect();
        let a = c.rand(a_shape.iter().product(), -1.0, 1.0);
        let b = c.rand(b_shape.iter().product(), -1.0, 1.0);
        let (g, _) = geometry(&a_shape, &b_shape, ta, tb)?;
        let want = cpu::matmul_naive(&g, &a, &b, None);
        let got = forward_f16(&c.t(&a_shape, &a)?, &c.t(&b_shape, &b)?, None, ta, tb)?;
        // Each of the K products of values in [-1, 1] is off by at most (1 + 2^-11)^3 - 1
        // (both operands and the product rounded to f16), the f32 sum adds K 2^-24, and an
        // underflowing product loses < 2^-25: a bound on the absolute error.
        let kf = k as f64;
        let atol =
            ((1.0 + 2f64.powi(-11)).powi(3) - 1.0 + kf * 2f64.powi(-24)) * kf + kf * 2f64.powi(-25);
        c.check(
            Pass::Forward,
            format!("{a_shape:?}x{b_shape:?} ta={} tb={}", ta as u8, tb as u8),
            &got,
            &want,
            Tolerance { atol, rtol: 0.0 },
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every way [`cpu::matmul`] splits its work (row blocks with either
    /// operand transposed and a short last block, gemm's own threads, a
    /// batch of small products in parallel) against the triple loop, on a
    /// two-thread pool so the parallel paths are taken.
    #[test]
    fn every_work_split_matches_the_triple_loop() {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        // (batch, m, n, k, trans_a, trans_b, b shared)
        let cases = [
            (1, 1000, 64, 64, false, true, false), // row blocks of 128, last one short
            (1, 700, 48, 40, true, false, false),  // row blocks, A transposed
            (1, 300, 512, 256, false, true, false), // B too large for row blocks: gemm's threads
            (2000, 1, 40, 4, false, false, true),  // a batch of small products
        ];
        for (batch, m, n, k, ta, tb, batched) in cases {
            let a_shape: Vec<usize> = if batch > 1 { vec![batch] } else { vec![] }
                .into_iter()
                .chain(if ta { [k, m] } else { [m, k] })
                .collect();
            let b_shape: Vec<usize> = if batched { vec![batch] } else { vec![] }
                .into_iter()
                .chain(if tb { [n, k] } else { [k, n] })
                .collect();
            let val = |i: usize, s: usize| ((i * s) % 97) as f32 / 48.0 - 1.0;
            let a: Vec<f32> = (0..a_shape.iter().product()).map(|i| val(i, 31)).collect();
            let b: Vec<f32> = (0..b_shape.iter().product()).map(|i| val(i, 17)).collect();
            let bias: Vec<f32> = (0..n).map(|i| val(i, 7)).collect();
            let (g, _) = geometry(&a_shape, &b_shape, ta, tb).unwrap();
            let want = cpu::matmul_naive(&g, &a, &b, Some(&bias));
            let mut got = vec![f32::NAN; want.len()];
            pool.install(|| cpu::matmul(&g, &a, &b, Some(&bias), &mut got, false));
            for (i, (&x, &y)) in got.iter().zip(&want).enumerate() {
                // TOL_MATMUL, as the selftest: sums of K <= 256 products of values in [-1, 1].
                assert!(
                    (x - y).abs() <= 1e-5 + 1e-4 * y.abs(),
                    "{a_shape:?} x {b_shape:?}: element {i} is {x}, want {y}"
                );
            }
        }
    }
}
