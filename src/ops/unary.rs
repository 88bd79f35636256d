//! Elementwise unary ops: exact GELU (erf form, PyTorch's default), tanh, scale, exp.

use crate::error::Result;
use crate::gpu::{groups_for, Binding};
use crate::ops::check::{r32, Checker, Pass, TOL_ELEMENTWISE, TOL_TRANSCENDENTAL};
use crate::ops::Kernel;
use crate::real::Real;
use crate::tensor::{common_gpu, Tensor};

/// The unary operation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum UnaryOp {
    /// x * Phi(x) with Phi the standard normal CDF.
    Gelu,
    Tanh,
    /// s * x.
    Scale(f32),
    Exp,
}

impl UnaryOp {
    fn code(self) -> (u32, f32) {
        match self {
            UnaryOp::Gelu => (0, 0.0),
            UnaryOp::Tanh => (1, 0.0),
            UnaryOp::Scale(s) => (2, s),
            UnaryOp::Exp => (3, 0.0),
        }
    }

    /// Whether the backward reads the forward's output (tanh, exp: f' is a
    /// function of y) rather than its input (GELU, scale): the `saved` tensor
    /// [`backward`] takes.
    pub fn saves_output(self) -> bool {
        matches!(self, UnaryOp::Tanh | UnaryOp::Exp)
    }
}

#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Params {
    n: u32,
    op: u32,
    s: f32,
    _p: u32,
}

/// `y = f(x)`.
///
/// # Errors
/// Never on the CPU; propagates nothing on the GPU (kept for a uniform API).
pub fn forward(x: &Tensor, op: UnaryOp) -> Result<Tensor> {
    match common_gpu("unary", &[x]) {
        None => Ok(Tensor::from_cpu(
            x.shape(),
            crate::ops::fast::elementwise::unary(x.cpu(), op),
        )),
        Some(gpu) => {
            let n = x.numel();
            let y = gpu.alloc(n);
            let (code, s) = op.code();
            gpu.dispatch(
                Kernel::UnaryForward,
                &[Binding::all(x.buf()), Binding::all(&y)],
                &Params {
                    n: n as u32,
                    op: code,
                    s,
                    _p: 0,
                },
                groups_for(n, 256),
            );
            Ok(Tensor::from_gpu(&gpu, x.shape(), y))
        }
    }
}

/// `dx = dy * f'(.)`; `saved` is x for GELU, y for tanh and exp, ignored for scale.
///
/// # Errors
/// As [`forward`].
pub fn backward(dy: &Tensor, saved: &Tensor, op: UnaryOp) -> Result<Tensor> {
    match common_gpu("unary", &[dy, saved]) {
        None => Ok(Tensor::from_cpu(
            dy.shape(),
            crate::ops::fast::elementwise::unary_backward(dy.cpu(), saved.cpu(), op),
        )),
        Some(gpu) => {
            let n = dy.numel();
            let dx = gpu.alloc(n);
            let (code, s) = op.code();
            gpu.dispatch(
                Kernel::UnaryBackward,
                &[
                    Binding::all(dy.buf()),
                    Binding::all(saved.buf()),
                    Binding::all(&dx),
                ],
                &Params {
                    n: n as u32,
                    op: code,
                    s,
                    _p: 0,
                },
                groups_for(n, 256),
            );
            Ok(Tensor::from_gpu(&gpu, dy.shape(), dx))
        }
    }
}

/// CPU references.
pub mod cpu {
    use super::*;

    /// GELU(x) = 0.5 x (1 + erf(x / sqrt 2)).
    pub fn gelu<R: Real>(x: R) -> R {
        R::from_f64(0.5) * x * (R::ONE + (x * R::from_f64(std::f64::consts::FRAC_1_SQRT_2)).erf())
    }

    /// d GELU / dx = Phi(x) + x phi(x).
    pub fn gelu_grad<R: Real>(x: R) -> R {
        let cdf =
            R::from_f64(0.5) * (R::ONE + (x * R::from_f64(std::f64::consts::FRAC_1_SQRT_2)).erf());
        let pdf = R::from_f64(0.398_942_280_401_432_7) * (R::from_f64(-0.5) * x * x).exp();
        cdf + x * pdf
    }

    /// Twin of unary_forward.wgsl.
    pub fn forward<R: Real>(x: &[R], op: UnaryOp) -> Vec<R> {
        match op {
            UnaryOp::Gelu => x.iter().map(|&v| gelu(v)).collect(),
            UnaryOp::Tanh => x.iter().map(|&v| v.tanh()).collect(),
            UnaryOp::Scale(s) => x.iter().map(|&v| R::from_f64(s as f64) * v).collect(),
            UnaryOp::Exp => x.iter().map(|&v| v.exp()).collect(),
        }
    }

    /// Twin of unary_backward.wgsl.
    pub fn backward<R: Real>(dy: &[R], saved: &[R], op: UnaryOp) -> Vec<R> {
        match op {
            UnaryOp::Gelu => dy
                .iter()
                .zip(saved)
                .map(|(&g, &x)| g * gelu_grad(x))
                .collect(),
            UnaryOp::Tanh => dy
                .iter()
                .zip(saved)
                .map(|(&g, &y)| g * (R::ONE - y * y))
                .collect(),
            UnaryOp::Scale(s) => dy.iter().map(|&g| R::from_f64(s as f64) * g).collect(),
            UnaryOp::Exp => dy.iter().zip(saved).map(|(&g, &y)| g * y).collect(),
        }
    }
}

/// The selftest cases of unary_forward.wgsl and unary_backward.wgsl (kernel
/// registry: `ops/mod.rs`): GELU, tanh and exp both ways, scale forward.
pub fn selftest(c: &mut Checker) -> Result<()> {
    for (name, op) in [
        ("gelu", UnaryOp::Gelu),
        ("tanh", UnaryOp::Tanh),
        ("exp", UnaryOp::Exp),
    ] {
        let mut sizes = vec![1usize, 17, 4099];
        if name == "gelu" {
            sizes.push(65535 * 256 + 3); // more than 65535 workgroups of 256
        }
        for n in sizes {
            let x = c.rand(n, -8.0, 8.0);
            let want = cpu::forward(&x, op);
            let xt = c.t(&[n], &x)?;
            let got = forward(&xt, op)?;
            let label = format!("{name} [{n}]");
            c.check(
                Pass::Forward,
                label.clone(),
                &got,
                &want,
                TOL_TRANSCENDENTAL,
            )?;
            let dy = c.rand(n, -1.0, 1.0);
            let saved_is_y = op.saves_output();
            let saved = if saved_is_y { r32(&want) } else { x.clone() };
            let wd = cpu::backward(&dy, &saved, op);
            let saved_t = if saved_is_y { got.clone() } else { xt.clone() };
            let gd = backward(&c.t(&[n], &dy)?, &saved_t, op)?;
            c.check(Pass::Backward, label, &gd, &wd, TOL_TRANSCENDENTAL)?;
        }
    }
    let x = c.rand(65, -3.0, 3.0);
    let got = forward(&c.t(&[65], &x)?, UnaryOp::Scale(-0.37))?;
    let want = cpu::forward(&x, UnaryOp::Scale(-0.37));
    c.check(
        Pass::Forward,
        "scale [65]".into(),
        &got,
        &want,
        TOL_ELEMENTWISE,
    )
}
