//! A Wengert-list tape. Each op runs eagerly (recording GPU work into the
//! pending encoder, or computing on the CPU) and pushes a node; push order is
//! topological, so backward is a reverse walk with one exhaustive `match` over
//! [`Op`]: an op without a backward rule does not compile.
//!
//! Gradients accumulate by addition, so fan-out needs no special case. Nodes
//! that do not depend on a leaf with `requires_grad` are marked and skipped,
//! and no gradient is computed for an input that does not require one, so
//! frozen parameters cost nothing in backward.
//!
//! One file though past 600 lines: an op joins the tape with its `Op` variant,
//! its recording method and its backward arm, written together; kept in one
//! file, a new differentiable kernel touches one file here.

use crate::error::{Error, Result};
use crate::ops::attention::Geometry as AttnGeometry;
use crate::ops::binary::BinaryOp;
use crate::ops::unary::UnaryOp;
use crate::ops::{attention, binary, copy, layernorm, loss, matmul, mix2, reduce, unary};
use crate::tensor::Tensor;

/// A value on the tape.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Var(pub u32);

/// How a node was computed, with what its backward needs.
#[derive(Clone, Debug)]
pub enum Op {
    /// An input or a parameter.
    Leaf,
    MatMul {
        a: Var,
        b: Var,
        bias: Option<Var>,
        trans_a: bool,
        trans_b: bool,
    },
    Binary {
        a: Var,
        b: Var,
        op: BinaryOp,
    },
    /// The backward reads x or the node's value, as [`UnaryOp::saves_output`] says.
    Unary {
        x: Var,
        op: UnaryOp,
    },
    Mix2 {
        logits: Var,
        a: Var,
        b: Var,
    },
    LayerNorm {
        x: Var,
        gamma: Var,
        beta: Var,
        saved: layernorm::Saved,
    },
    Attention {
        qkv: Var,
        mask: Option<Tensor>,
        geom: AttnGeometry,
        lse: Tensor,
    },
    Permute {
        x: Var,
        perm: Vec<usize>,
    },
    Concat {
        xs: Vec<Var>,
        axis: usize,
    },
    Slice {
        x: Var,
        axis: usize,
        start: usize,
    },
    Reshape {
        x: Var,
    },
    Sum {
        x: Var,
    },
    /// Sum down to a broadcastable shape (the adjoint of broadcasting).
    SumTo {
        x: Var,
    },
    Mpjpe {
        pred: Var,
        target: Var,
        saved: loss::Saved,
    },
    Mpjve {
        pred: Var,
        target: Var,
        saved: loss::Saved,
    },
}

#[derive(Clone, Debug)]
struct Node {
    value: Tensor,
    op: Op,
    requires_grad: bool,
}

/// The tape.
#[derive(Debug, Default)]
pub struct Tape {
    nodes: Vec<Node>,
}

/// Gradients from one backward pass, by `Var` (leaves only; intermediate
/// gradients are freed as soon as they have been propagated).
#[derive(Debug)]
pub struct Grads {
    grads: Vec<Option<Tensor>>,
}

impl Grads {
    /// The gradient of a leaf, or None when it does not require one (or the
    /// loss does not depend on it).
    pub fn get(&self, v: Var) -> Option<&Tensor> {
        self.grads.get(v.0 as usize).and_then(|g| g.as_ref())
    }
    /// Take the gradient out.
    pub fn take(&mut self, v: Var) -> Option<Tensor> {
        self.grads.get_mut(v.0 as usize).and_then(|g| g.take())
    }
}

impl Tape {
    /// An empty tape.
    pub fn new() -> Tape {
        Tape::default()
    }

    /// Number of nodes.
    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    /// True when nothing was recorded.
    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }

    fn push(&mut self, value: Tensor, op: Op, inputs: &[Var]) -> Var {
        let requires_grad = inputs
            .iter()
            .any(|v| self.nodes[v.0 as usize].requires_grad);
        self.nodes.push(Node {
            value,
            op,
            requires_grad,
        });
        Var(self.nodes.len() as u32 - 1)
    }

    fn rg(&self, v: Var) -> bool {
        self.nodes[v.0 as usize].requires_grad
    }

    /// A leaf: an input (requires_grad false) or a trainable value.
    pub fn leaf(&mut self, value: Tensor, requires_grad: bool) -> Var {
        self.nodes.push(Node {
            value,
            op: Op::Leaf,
            requires_grad,
        });
        Var(self.nodes.len() as u32 - 1)
    }

    /// The value of a var.
    pub fn value(&self, v: Var) -> &Tensor {
        &self.nodes[v.0 as usize].value
    }

    /// Whether gradients flow to this var.
    pub fn requires_grad(&self, v: Var) -> bool {
        self.rg(v)
    }

    /// `op(a) @ op(b) + bias` (see [`matmul::forward`]).
    ///
    /// # Errors
    /// On shape mismatch.
    pub fn matmul(
        &mut self,
        a: Var,
        b: Var,
        bias: Option<Var>,
        trans_a: bool,
        trans_b: bool,
    ) -> Result<Var> {
        let y = matmul::forward(
            self.value(a),
            self.value(b),
            bias.map(|v| self.value(v)),
            trans_a,
            trans_b,
        )?;
        let mut ins = vec![a, b];
        ins.extend(bias);
        Ok(self.push(
            y,
            Op::MatMul {
                a,
                b,
                bias,
                trans_a,
                trans_b,
            },
            &ins,
        ))
    }

    /// PyTorch's Linear: x: [.., in], weight: [out, in], bias: [out].
    ///
    /// # Errors
    /// On shape mismatch.
    pub fn linear(&mut self, x: Var, weight: Var, bias: Option<Var>) -> Result<Var> {
        self.matmul(x, weight, bias, false, true)
    }

    /// `a (op) b` with b broadcast to a.
    ///
    /// # Errors
    /// When b does not broadcast to a.
    pub fn binary(&mut self, a: Var, b: Var, op: BinaryOp) -> Result<Var> {
        let y = binary::forward(self.value(a), self.value(b), op)?;
        Ok(self.push(y, Op::Binary { a, b, op }, &[a, b]))
    }

    /// `a + b` (b broadcast).
    ///
    /// # Errors
    /// When b does not broadcast to a.
    pub fn add(&mut self, a: Var, b: Var) -> Result<Var> {
        self.binary(a, b, BinaryOp::Add)
    }

    /// `a * b` (b broadcast).
    ///
    /// # Errors
    /// When b does not broadcast to a.
    pub fn mul(&mut self, a: Var, b: Var) -> Result<Var> {
        self.binary(a, b, BinaryOp::Mul)
    }

    /// An elementwise unary op.
    ///
    /// # Errors
    /// Propagates kernel errors.
    pub fn unary(&mut self, x: Var, op: UnaryOp) -> Result<Var> {
        let y = unary::forward(self.value(x), op)?;
        Ok(self.push(y, Op::Unary { x, op }, &[x]))
    }

    /// Exact GELU.
    ///
    /// # Errors
    /// Propagates kernel errors.
    pub fn gelu(&mut self, x: Var) -> Result<Var> {
        self.unary(x, UnaryOp::Gelu)
    }

    /// tanh.
    ///
    /// # Errors
    /// Propagates kernel errors.
    pub fn tanh(&mut self, x: Var) -> Result<Var> {
        self.unary(x, UnaryOp::Tanh)
    }

    /// `s * x`.
    ///
    /// # Errors
    /// Propagates kernel errors.
    pub fn scale(&mut self, x: Var, s: f32) -> Result<Var> {
        self.unary(x, UnaryOp::Scale(s))
    }

    /// softmax(logits) over 2 mixing a and b (see [`mix2`]).
    ///
    /// # Errors
    /// On shape mismatch.
    pub fn mix2(&mut self, logits: Var, a: Var, b: Var) -> Result<Var> {
        let y = mix2::forward(self.value(logits), self.value(a), self.value(b))?;
        Ok(self.push(y, Op::Mix2 { logits, a, b }, &[logits, a, b]))
    }

    /// LayerNorm over the last axis.
    ///
    /// # Errors
    /// On shape mismatch.
    pub fn layernorm(&mut self, x: Var, gamma: Var, beta: Var, eps: f32) -> Result<Var> {
        let (y, saved) =
            layernorm::forward(self.value(x), self.value(gamma), self.value(beta), eps)?;
        Ok(self.push(
            y,
            Op::LayerNorm {
                x,
                gamma,
                beta,
                saved,
            },
            &[x, gamma, beta],
        ))
    }

    /// Masked attention (see [`attention`]); `mask` is data, not differentiated.
    ///
    /// # Errors
    /// On shape mismatch.
    pub fn attention(
        &mut self,
        qkv: Var,
        mask: Option<&Tensor>,
        geom: AttnGeometry,
    ) -> Result<Var> {
        let (o, lse) = attention::forward(self.value(qkv), mask, &geom)?;
        Ok(self.push(
            o,
            Op::Attention {
                qkv,
                mask: mask.cloned(),
                geom,
                lse,
            },
            &[qkv],
        ))
    }

    /// Permute axes.
    ///
    /// # Errors
    /// When perm is not a permutation.
    pub fn permute(&mut self, x: Var, perm: &[usize]) -> Result<Var> {
        let y = copy::permute(self.value(x), perm)?;
        Ok(self.push(
            y,
            Op::Permute {
                x,
                perm: perm.to_vec(),
            },
            &[x],
        ))
    }

    /// Concatenate along an axis.
    ///
    /// # Errors
    /// On mismatched shapes.
    pub fn concat(&mut self, xs: &[Var], axis: usize) -> Result<Var> {
        let ts: Vec<&Tensor> = xs.iter().map(|&v| self.value(v)).collect();
        let y = copy::concat(&ts, axis)?;
        Ok(self.push(
            y,
            Op::Concat {
                xs: xs.to_vec(),
                axis,
            },
            xs,
        ))
    }

    /// `x[.., start..start+len, ..]` along `axis`.
    ///
    /// # Errors
    /// When the range runs past the axis.
    pub fn slice(&mut self, x: Var, axis: usize, start: usize, len: usize) -> Result<Var> {
        let y = copy::slice(self.value(x), axis, start, len)?;
        Ok(self.push(y, Op::Slice { x, axis, start }, &[x]))
    }

    /// Same data, new shape.
    ///
    /// # Errors
    /// When the element counts differ.
    pub fn reshape(&mut self, x: Var, shape: &[usize]) -> Result<Var> {
        let y = self.value(x).reshape(shape)?;
        Ok(self.push(y, Op::Reshape { x }, &[x]))
    }

    /// Sum of all elements, as [1].
    ///
    /// # Errors
    /// Propagates kernel errors.
    pub fn sum(&mut self, x: Var) -> Result<Var> {
        let y = reduce::sum(self.value(x))?;
        Ok(self.push(y, Op::Sum { x }, &[x]))
    }

    /// Sum `x` down to `shape` (every dim equal to x's or 1), e.g. row sums [R, C] -> [R, 1].
    ///
    /// # Errors
    /// When `shape` does not broadcast to x.
    pub fn sum_to(&mut self, x: Var, shape: &[usize]) -> Result<Var> {
        let y = binary::reduce_broadcast(self.value(x), shape)?;
        Ok(self.push(y, Op::SumTo { x }, &[x]))
    }

    /// `a / b` (b broadcast; the caller keeps it away from 0).
    ///
    /// # Errors
    /// When b does not broadcast to a.
    pub fn div(&mut self, a: Var, b: Var) -> Result<Var> {
        self.binary(a, b, BinaryOp::Div)
    }

    /// MPJPE with optional frame weights [B*T] (host data).
    ///
    /// # Errors
    /// On shape mismatch.
    pub fn mpjpe(&mut self, pred: Var, target: Var, weights: Option<&[f32]>) -> Result<Var> {
        let (y, saved) = loss::mpjpe(self.value(pred), self.value(target), weights)?;
        Ok(self.push(
            y,
            Op::Mpjpe {
                pred,
                target,
                saved,
            },
            &[pred, target],
        ))
    }

    /// MPJVE with optional frame weights [B*T] (host data).
    ///
    /// # Errors
    /// On shape mismatch.
    pub fn mpjve(&mut self, pred: Var, target: Var, weights: Option<&[f32]>) -> Result<Var> {
        let (y, saved) = loss::mpjve(self.value(pred), self.value(target), weights)?;
        Ok(self.push(
            y,
            Op::Mpjve {
                pred,
                target,
                saved,
            },
            &[pred, target],
        ))
    }

    /// Backward from a scalar ([1]) loss with seed 1.
    ///
    /// # Errors
    /// When `loss` is not a scalar, or a kernel fails.
    pub fn backward(&self, loss: Var) -> Result<Grads> {
        let v = self.value(loss);
        if v.numel() != 1 {
            return Err(Error::shape(
                "backward",
                format!("loss must hold one value, got {:?}", v.shape()),
            ));
        }
        let seed = Tensor::full(&v.device(), v.shape(), 1.0);
        self.backward_with(&[(loss, seed)])
    }

    /// Backward from several outputs with given upstream gradients
    /// (dL/d(out) for L = sum_k <out_k, seed_k>).
    ///
    /// # Errors
    /// On a seed whose shape differs from its var, or a kernel failure.
    pub fn backward_with(&self, seeds: &[(Var, Tensor)]) -> Result<Grads> {
        let mut grads: Vec<Option<Tensor>> = vec![None; self.nodes.len()];
        for (v, s) in seeds {
            if s.shape() != self.value(*v).shape() {
                return Err(Error::shape(
                    "backward",
                    format!(
                        "seed {:?} for a value of shape {:?}",
                        s.shape(),
                        self.value(*v).shape()
                    ),
                ));
            }
            accumulate(&mut grads, *v, s.clone())?;
        }
        for i in (0..self.nodes.len()).rev() {
            let node = &self.nodes[i];
            if !node.requires_grad || matches!(node.op, Op::Leaf) {
                continue;
            }
            let Some(g) = grads[i].take() else { continue };
            self.backward_node(node, &g, &mut grads)?;
        }
        Ok(Grads { grads })
    }

    /// The backward rules: one arm per op.
    fn backward_node(&self, node: &Node, g: &Tensor, grads: &mut [Option<Tensor>]) -> Result<()> {
        let val = |v: Var| self.value(v);
        match &node.op {
            Op::Leaf => {}
            Op::MatMul {
                a,
                b,
                bias,
                trans_a,
                trans_b,
            } => {
                let need = [self.rg(*a), self.rg(*b), bias.is_some_and(|v| self.rg(v))];
                let [da, db, dbias] = matmul::backward(
                    g,
                    val(*a),
                    val(*b),
                    bias.is_some(),
                    *trans_a,
                    *trans_b,
                    need,
                )?;
                acc_opt(grads, *a, da)?;
                acc_opt(grads, *b, db)?;
                if let Some(bv) = bias {
                    acc_opt(grads, *bv, dbias)?;
                }
            }
            Op::Binary { a, b, op } => {
                let [da, db] =
                    binary::backward(g, val(*a), val(*b), *op, [self.rg(*a), self.rg(*b)])?;
                acc_opt(grads, *a, da)?;
                acc_opt(grads, *b, db)?;
            }
            Op::Unary { x, op } => {
                let saved = if op.saves_output() {
                    &node.value
                } else {
                    val(*x)
                };
                accumulate(grads, *x, unary::backward(g, saved, *op)?)?;
            }
            Op::Mix2 { logits, a, b } => {
                let [dl, da, db] = mix2::backward(g, val(*logits), val(*a), val(*b))?;
                for (v, d) in [(*logits, dl), (*a, da), (*b, db)] {
                    if self.rg(v) {
                        accumulate(grads, v, d)?;
                    }
                }
            }
            Op::LayerNorm {
                x,
                gamma,
                beta,
                saved,
            } => {
                let need_affine = self.rg(*gamma) || self.rg(*beta);
                let (dx, affine) =
                    layernorm::backward(g, val(*x), val(*gamma), saved, self.rg(*x), need_affine)?;
                acc_opt(grads, *x, dx)?;
                if let Some((dg, db)) = affine {
                    if self.rg(*gamma) {
                        accumulate(grads, *gamma, dg)?;
                    }
                    if self.rg(*beta) {
                        accumulate(grads, *beta, db)?;
                    }
                }
            }
            Op::Attention {
                qkv,
                mask,
                geom,
                lse,
            } => {
                let d = attention::backward(g, val(*qkv), mask.as_ref(), &node.value, lse, geom)?;
                accumulate(grads, *qkv, d)?;
            }
            Op::Permute { x, perm } => {
                accumulate(grads, *x, copy::permute(g, &copy::inverse_perm(perm))?)?;
            }
            Op::Concat { xs, axis } => {
                let mut at = 0;
                for v in xs {
                    let len = val(*v).shape()[*axis];
                    if self.rg(*v) {
                        accumulate(grads, *v, copy::slice(g, *axis, at, len)?)?;
                    }
                    at += len;
                }
            }
            Op::Slice { x, axis, start } => {
                accumulate(grads, *x, copy::unslice(g, val(*x).shape(), *axis, *start)?)?;
            }
            Op::Reshape { x } => {
                accumulate(grads, *x, g.reshape(val(*x).shape())?)?;
            }
            Op::SumTo { x } => {
                let zeros = Tensor::zeros(&g.device(), val(*x).shape());
                accumulate(grads, *x, binary::forward(&zeros, g, BinaryOp::Add)?)?;
            }
            Op::Sum { x } => {
                let zeros = Tensor::zeros(&g.device(), val(*x).shape());
                accumulate(grads, *x, binary::forward(&zeros, g, BinaryOp::Add)?)?;
            }
            Op::Mpjpe {
                pred,
                target,
                saved,
            } => {
                if self.rg(*pred) {
                    accumulate(
                        grads,
                        *pred,
                        loss::mpjpe_backward(g, val(*pred), val(*target), saved)?,
                    )?;
                }
                if self.rg(*target) {
                    // d/dtarget = -d/dpred.
                    let d = loss::mpjpe_backward(g, val(*pred), val(*target), saved)?;
                    accumulate(grads, *target, unary::forward(&d, UnaryOp::Scale(-1.0))?)?;
                }
            }
            Op::Mpjve {
                pred,
                target,
                saved,
            } => {
                if self.rg(*pred) {
                    accumulate(
                        grads,
                        *pred,
                        loss::mpjve_backward(g, val(*pred), val(*target), saved)?,
                    )?;
                }
                if self.rg(*target) {
                    let d = loss::mpjve_backward(g, val(*pred), val(*target), saved)?;
                    accumulate(grads, *target, unary::forward(&d, UnaryOp::Scale(-1.0))?)?;
                }
            }
        }
        Ok(())
    }
}

fn accumulate(grads: &mut [Option<Tensor>], v: Var, d: Tensor) -> Result<()> {
    let slot = &mut grads[v.0 as usize];
    *slot = Some(match slot.take() {
        None => d,
        Some(prev) => binary::forward(&prev, &d, BinaryOp::Add)?,
    });
    Ok(())
}

fn acc_opt(grads: &mut [Option<Tensor>], v: Var, d: Option<Tensor>) -> Result<()> {
    match d {
        Some(d) => accumulate(grads, v, d),
        None => Ok(()),
    }
}
