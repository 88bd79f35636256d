//! Elementwise unary ops: exact GELU (erf form, PyTorch's default), tanh, scale, exp.

use crate::error::Result;
use crate::gpu::{groups_for, Binding, Kernel};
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
