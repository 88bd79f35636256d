//! Elementwise binary ops with broadcasting of the second operand:
//! `y = sa*a (op) sb*b`, op in {add, sub, mul, div}. `b` broadcasts numpy-style
//! (right-aligned, each dim equal or 1): bias [C] over [N, C], pos_embed
//! [J, C] over [B, T, J, C], temp_embed [T, 1, C] over [B, T, J, C].
//! The backward of a broadcast operand is `reduce_broadcast`.

use crate::error::{Error, Result};
use crate::gpu::{groups_for, Binding, KernelSet};
use crate::ops::check::{Checker, Pass, TOL_ELEMENTWISE, TOL_REDUCE};
use crate::ops::Kernel;
use crate::real::Real;
use crate::tensor::{common_gpu, Tensor};

/// The binary operation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BinaryOp {
    Add,
    Sub,
    Mul,
    /// a / b (the caller keeps b away from 0).
    Div,
}

impl BinaryOp {
    fn code(self) -> u32 {
        match self {
            BinaryOp::Add => 0,
            BinaryOp::Sub => 1,
            BinaryOp::Mul => 2,
            BinaryOp::Div => 3,
        }
    }
}

/// Broadcast plan: a's shape merged to 4 dims `d`, and b's strides `bs` over them
/// (0 on broadcast dims).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Plan {
    pub d: [usize; 4],
    pub bs: [usize; 4],
}

impl Plan {
    /// b's dims in the merged 4-d space (d_k where kept, 1 where broadcast).
    pub fn e(&self) -> [usize; 4] {
        let mut e = [1; 4];
        for k in 0..4 {
            if self.bs[k] != 0 {
                e[k] = self.d[k];
            }
        }
        e
    }
}

/// Plan broadcasting `b` over `a`.
///
/// # Errors
/// When b does not broadcast to a, or the pattern needs more than 4 merged dims.
pub fn plan(a: &[usize], b: &[usize]) -> Result<Plan> {
    let err = || Error::shape("broadcast", format!("{b:?} does not broadcast to {a:?}"));
    if b.len() > a.len() {
        return Err(err());
    }
    let pad = a.len() - b.len();
    // (size, kept) for every dim of a with size > 1.
    let mut groups: Vec<(usize, bool)> = Vec::new();
    for (i, &da) in a.iter().enumerate() {
        let db = if i < pad { 1 } else { b[i - pad] };
        if db != da && db != 1 {
            return Err(err());
        }
        if da == 1 {
            continue;
        }
        let kept = db == da;
        match groups.last_mut() {
            Some((s, k)) if *k == kept => *s *= da,
            _ => groups.push((da, kept)),
        }
    }
    if groups.len() > 4 {
        return Err(Error::shape(
            "broadcast",
            format!("{b:?} over {a:?} alternates broadcast and kept dims more than 4 times"),
        ));
    }
    let mut d = [1usize; 4];
    let mut kept = [false; 4];
    let off = 4 - groups.len();
    for (i, (s, k)) in groups.iter().enumerate() {
        d[off + i] = *s;
        kept[off + i] = *k;
    }
    let mut bs = [0usize; 4];
    let mut stride = 1;
    for k in (0..4).rev() {
        if kept[k] {
            bs[k] = stride;
            stride *= d[k];
        }
    }
    Ok(Plan { d, bs })
}

/// `a (op) b` with b broadcast to a's shape.
///
/// # Errors
/// When b does not broadcast to a.
pub fn forward(a: &Tensor, b: &Tensor, op: BinaryOp) -> Result<Tensor> {
    forward_scaled(a, b, op, 1.0, 1.0)
}

/// `(sa * a) (op) (sb * b)` with b broadcast to a's shape.
///
/// # Errors
/// When b does not broadcast to a.
pub fn forward_scaled(a: &Tensor, b: &Tensor, op: BinaryOp, sa: f32, sb: f32) -> Result<Tensor> {
    let pl = plan(a.shape(), b.shape())?;
    match common_gpu("binary", &[a, b]) {
        None => Ok(Tensor::from_cpu(
            a.shape(),
            crate::ops::fast::elementwise::binary(a.cpu(), b.cpu(), &pl, op, sa, sb),
        )),
        Some(gpu) => {
            let n = a.numel();
            let y = gpu.alloc(n);
            let params = BinaryParams {
                d: pl.d.map(|v| v as u32),
                bs: pl.bs.map(|v| v as u32),
                n: n as u32,
                op: op.code(),
                a_scale: sa,
                b_scale: sb,
            };
            gpu.dispatch(
                Kernel::Binary,
                &[
                    Binding::all(a.buf()),
                    Binding::all(b.buf()),
                    Binding::all(&y),
                ],
                &params,
                groups_for(n, 256),
            );
            Ok(Tensor::from_gpu(&gpu, a.shape(), y))
        }
    }
}

/// Gradients of `y = a (op) b`: (da, db), each only if needed.
///
/// # Errors
/// Propagates shape errors.
pub fn backward(
    dy: &Tensor,
    a: &Tensor,
    b: &Tensor,
    op: BinaryOp,
    need: [bool; 2],
) -> Result<[Option<Tensor>; 2]> {
    let da = if !need[0] {
        None
    } else {
        Some(match op {
            BinaryOp::Add | BinaryOp::Sub => dy.clone(),
            BinaryOp::Mul => forward(dy, b, BinaryOp::Mul)?,
            BinaryOp::Div => forward(dy, b, BinaryOp::Div)?,
        })
    };
    let db = if !need[1] {
        None
    } else {
        Some(match op {
            BinaryOp::Add => reduce_broadcast(dy, b.shape())?,
            BinaryOp::Sub => scale(&reduce_broadcast(dy, b.shape())?, -1.0)?,
            BinaryOp::Mul => reduce_broadcast(&forward(dy, a, BinaryOp::Mul)?, b.shape())?,
            // d(a/b)/db = -a / b^2 = -(a/b) / b
            BinaryOp::Div => {
                let q = forward(&forward(dy, a, BinaryOp::Mul)?, b, BinaryOp::Div)?;
                scale(
                    &reduce_broadcast(&forward(&q, b, BinaryOp::Div)?, b.shape())?,
                    -1.0,
                )?
            }
        })
    };
    Ok([da, db])
}

fn scale(x: &Tensor, s: f32) -> Result<Tensor> {
    crate::ops::unary::forward(x, crate::ops::unary::UnaryOp::Scale(s))
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct BinaryParams {
    d: [u32; 4],
    bs: [u32; 4],
    n: u32,
    op: u32,
    a_scale: f32,
    b_scale: f32,
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct ReduceParams {
    d: [u32; 4],
    e: [u32; 4],
    n_out: u32,
    _p: [u32; 3],
}

/// Sum `x` down to `shape` (which must broadcast to x's shape): the adjoint of
/// broadcasting. Bias gradients are `reduce_broadcast(dy, [C])`.
///
/// # Errors
/// When `shape` does not broadcast to x.
pub fn reduce_broadcast(x: &Tensor, shape: &[usize]) -> Result<Tensor> {
    if x.shape() == shape {
        return Ok(x.clone());
    }
    let pl = plan(x.shape(), shape)?;
    let n_out: usize = shape.iter().product();
    match common_gpu("reduce_broadcast", &[x]) {
        None => Ok(Tensor::from_cpu(
            shape,
            crate::ops::fast::elementwise::reduce_broadcast(x.cpu(), &pl),
        )),
        Some(gpu) => {
            let y = gpu.alloc(n_out);
            let params = ReduceParams {
                d: pl.d.map(|v| v as u32),
                e: pl.e().map(|v| v as u32),
                n_out: n_out as u32,
                _p: [0; 3],
            };
            // Portable: one invocation per output; tiled: a workgroup per 16 outputs.
            let (kernel, groups) = match gpu.kernel_set() {
                KernelSet::Portable => (Kernel::ReduceBroadcast, groups_for(n_out, 64)),
                KernelSet::Tiled => (Kernel::ReduceBroadcastTiled, groups_for(n_out, 16)),
            };
            gpu.dispatch(
                kernel,
                &[Binding::all(x.buf()), Binding::all(&y)],
                &params,
                groups,
            );
            Ok(Tensor::from_gpu(&gpu, shape, y))
        }
    }
}

/// CPU references.
pub mod cpu {
    use super::*;

    fn b_index(i: usize, pl: &Plan) -> usize {
        let d = pl.d;
        let i3 = i % d[3];
        let r2 = i / d[3];
        let i2 = r2 % d[2];
        let r1 = r2 / d[2];
        let i1 = r1 % d[1];
        let i0 = r1 / d[1];
        i0 * pl.bs[0] + i1 * pl.bs[1] + i2 * pl.bs[2] + i3 * pl.bs[3]
    }

    /// `sa*a (op) sb*b[bidx(i)]` (twin of binary.wgsl).
    pub fn binary<R: Real>(a: &[R], b: &[R], pl: &Plan, op: BinaryOp, sa: f32, sb: f32) -> Vec<R> {
        let (sa, sb) = (R::from_f64(sa as f64), R::from_f64(sb as f64));
        a.iter()
            .enumerate()
            .map(|(i, &av)| {
                let (x, y) = (sa * av, sb * b[b_index(i, pl)]);
                match op {
                    BinaryOp::Add => x + y,
                    BinaryOp::Sub => x - y,
                    BinaryOp::Mul => x * y,
                    BinaryOp::Div => x / y,
                }
            })
            .collect()
    }

    /// Sum over broadcast dims (twin of reduce_broadcast.wgsl; same order of
    /// summation; reduce_broadcast_tiled.wgsl adds the same terms in a tree).
    pub fn reduce_broadcast<R: Real>(x: &[R], pl: &Plan) -> Vec<R> {
        let e = pl.e();
        let n_out: usize = e.iter().product();
        let mut out = vec![R::ZERO; n_out];
        for (i, &v) in x.iter().enumerate() {
            out[b_index(i, pl)] += v;
        }
        out
    }

    /// Gradients of `a (op) b` with b broadcast, by direct summation.
    pub fn backward(
        a: &[f64],
        b: &[f64],
        dy: &[f64],
        pl: &Plan,
        op: BinaryOp,
    ) -> (Vec<f64>, Vec<f64>) {
        let idx: Vec<f64> = (0..b.len()).map(|i| i as f64).collect();
        let bi = binary(&vec![0.0; a.len()], &idx, pl, BinaryOp::Add, 1.0, 1.0);
        let mut da = vec![0.0; a.len()];
        let mut db = vec![0.0; b.len()];
        for i in 0..a.len() {
            let j = bi[i] as usize;
            match op {
                BinaryOp::Add => {
                    da[i] = dy[i];
                    db[j] += dy[i];
                }
                BinaryOp::Sub => {
                    da[i] = dy[i];
                    db[j] -= dy[i];
                }
                BinaryOp::Mul => {
                    da[i] = dy[i] * b[j];
                    db[j] += dy[i] * a[i];
                }
                BinaryOp::Div => {
                    da[i] = dy[i] / b[j];
                    db[j] -= dy[i] * a[i] / (b[j] * b[j]);
                }
            }
        }
        (da, db)
    }
}

/// The selftest cases of binary.wgsl (kernel registry: `ops/mod.rs`).
/// A case: the two operand shapes, the op, and the scales of a and b.
type BinaryCase = (&'static [usize], &'static [usize], BinaryOp, f32, f32);

pub fn selftest(c: &mut Checker) -> Result<()> {
    let cases: [BinaryCase; 7] = [
        (&[17, 65], &[65], BinaryOp::Add, 1.0, 1.0),
        (&[2, 3, 17, 5], &[3, 1, 5], BinaryOp::Mul, 1.0, 1.0),
        (&[3, 243], &[3, 243], BinaryOp::Sub, 1.0, 1.0),
        (&[5, 7], &[1], BinaryOp::Add, 0.5, 2.0), // scaled residual add with a scalar
        (&[2, 27, 17, 8], &[27, 1, 8], BinaryOp::Add, 1.0, 1.0), // temp_embed style
        (&[1], &[1], BinaryOp::Mul, 1.0, 1.0),
        (&[6, 4], &[6, 1], BinaryOp::Div, 1.0, 1.0), // row normalisation (b kept away from 0 below)
    ];
    for (ash, bsh, op, sa, sb) in cases {
        let (na, nb) = (ash.iter().product(), bsh.iter().product());
        let a = c.rand(na, -2.0, 2.0);
        let mut b = c.rand(nb, -2.0, 2.0);
        if op == BinaryOp::Div {
            b.iter_mut()
                .for_each(|v| *v = (v.abs() + 0.5) as f32 as f64);
        }
        let pl = plan(ash, bsh)?;
        let want = cpu::binary(&a, &b, &pl, op, sa, sb);
        let (at, bt) = (c.t(ash, &a)?, c.t(bsh, &b)?);
        let got = forward_scaled(&at, &bt, op, sa, sb)?;
        let label = format!("{op:?} {ash:?},{bsh:?}");
        c.check(Pass::Forward, label.clone(), &got, &want, TOL_ELEMENTWISE)?;
        if sa != 1.0 || sb != 1.0 {
            continue;
        }
        let dy = c.rand(na, -1.0, 1.0);
        let dyt = c.t(ash, &dy)?;
        let [da, db] = backward(&dyt, &at, &bt, op, [true, true])?;
        let (wa, wb) = cpu::backward(&a, &b, &dy, &pl, op);
        c.check(
            Pass::Backward,
            format!("{label} da"),
            &da.unwrap(),
            &wa,
            TOL_ELEMENTWISE,
        )?;
        c.check(
            Pass::Backward,
            format!("{label} db"),
            &db.unwrap(),
            &wb,
            TOL_REDUCE,
        )?;
    }
    Ok(())
}

/// The selftest cases of reduce_broadcast.wgsl: row sums, the backward of broadcasting (kernel registry: `ops/mod.rs`).
pub fn selftest_reduce_broadcast(c: &mut Checker) -> Result<()> {
    c.each_kernel_set(reduce_broadcast_cases)
}

fn reduce_broadcast_cases(c: &mut Checker) -> Result<()> {
    // Row sums (bias gradients) are the backward of broadcasting; 17 and 33
    // channels leave the tiled kernel's last workgroup of 16 outputs partly
    // empty, 2448 rows are a MotionBERT-Lite batch's tokens.
    for (rows, ch) in [(65usize, 17usize), (1, 3), (243, 1), (2448, 33)] {
        let x = c.rand(rows * ch, -1.0, 1.0);
        let want: Vec<f64> = (0..ch)
            .map(|k| (0..rows).map(|r| x[r * ch + k]).sum())
            .collect();
        let got = reduce_broadcast(&c.t(&[rows, ch], &x)?, &[ch])?;
        c.check(
            Pass::Forward,
            format!("sum_rows [{rows},{ch}]"),
            &got,
            &want,
            TOL_REDUCE,
        )?;
    }
    // A kept last dim with a broadcast middle one (temp_embed [T, 1, C]'s
    // gradient), and sums along the last dim (terms strided across lanes).
    for (shape, to) in [([5usize, 19, 7], [5usize, 1, 7]), ([40, 3, 65], [1, 3, 1])] {
        let x = c.rand(shape.iter().product(), -1.0, 1.0);
        let mut want = vec![0.0f64; to.iter().product()];
        for i0 in 0..shape[0] {
            for i1 in 0..shape[1] {
                for i2 in 0..shape[2] {
                    let j = |i: usize, k: usize| if to[k] == 1 { 0 } else { i };
                    let o = (j(i0, 0) * to[1] + j(i1, 1)) * to[2] + j(i2, 2);
                    want[o] += x[(i0 * shape[1] + i1) * shape[2] + i2];
                }
            }
        }
        let got = reduce_broadcast(&c.t(&shape, &x)?, &to)?;
        c.check(
            Pass::Forward,
            format!("reduce {shape:?} -> {to:?}"),
            &got,
            &want,
            TOL_REDUCE,
        )?;
    }
    Ok(())
}
