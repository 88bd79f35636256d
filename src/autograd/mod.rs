//! A Wengert-list tape. Each op runs eagerly (recording GPU work into the
//! pending encoder, or computing on the CPU) and pushes a node holding its
//! value and its backward rule; push order is topological, so backward is a
//! reverse walk calling each node's rule.
//!
//! An op is one method here: it runs the forward and records, beside it, the
//! rule that turns the gradient of its output into its inputs' (a closure
//! over the input vars and what the forward saved, as micrograd's
//! `_backward`). A node cannot be recorded without its rule, so an op
//! without a backward does not compile, and forward and backward are read
//! together.
//!
//! Gradients accumulate by addition, so fan-out needs no special case. Nodes
//! that do not depend on a leaf with `requires_grad` are marked and skipped,
//! and no gradient is computed for an input that does not require one, so
//! frozen parameters cost nothing in backward.

use crate::error::{Error, Result};
use crate::ops::attention::Geometry as AttnGeometry;
use crate::ops::binary::BinaryOp;
use crate::ops::unary::UnaryOp;
use crate::ops::{attention, binary, copy, layernorm, loss, matmul, mix2, reduce, unary};
use crate::tensor::Tensor;

/// A value on the tape.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Var(pub u32);

/// A node's backward rule: given the node's own value `y` and the gradient
/// `g` of the loss with respect to it, add its inputs' gradients.
type Rule = Box<dyn Fn(&mut Backprop, &Tensor, &Tensor) -> Result<()> + Send + Sync>;

struct Node {
    value: Tensor,
    /// None for a leaf.
    rule: Option<Rule>,
    /// The op's name, for `Debug`.
    op: &'static str,
    requires_grad: bool,
}

impl std::fmt::Debug for Node {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.debug_struct("Node")
            .field("op", &self.op)
            .field("shape", &self.value.shape())
            .field("requires_grad", &self.requires_grad)
            .finish()
    }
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

/// What a backward rule works with: the tape's values, which vars need a
/// gradient, and the gradients accumulated so far.
struct Backprop<'a> {
    tape: &'a Tape,
    grads: &'a mut [Option<Tensor>],
}

impl Backprop<'_> {
    /// The value of a var.
    fn value(&self, v: Var) -> &Tensor {
        self.tape.value(v)
    }

    /// Whether `v` needs a gradient.
    fn needs(&self, v: Var) -> bool {
        self.tape.rg(v)
    }

    /// Add `d` to `v`'s gradient.
    fn add(&mut self, v: Var, d: Tensor) -> Result<()> {
        accumulate(self.grads, v, d)
    }

    /// Add `d` to `v`'s gradient, where one was computed.
    fn add_opt(&mut self, v: Var, d: Option<Tensor>) -> Result<()> {
        match d {
            Some(d) => self.add(v, d),
            None => Ok(()),
        }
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

    /// Record `value`, computed by `op` from `inputs`, with its backward rule.
    fn record(
        &mut self,
        op: &'static str,
        value: Tensor,
        inputs: &[Var],
        rule: impl Fn(&mut Backprop, &Tensor, &Tensor) -> Result<()> + Send + Sync + 'static,
    ) -> Var {
        let requires_grad = inputs.iter().any(|&v| self.rg(v));
        self.nodes.push(Node {
            value,
            rule: Some(Box::new(rule)),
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
            rule: None,
            op: "leaf",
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
        Ok(self.record("matmul", y, &ins, move |bp, _, g| {
            let need = [bp.needs(a), bp.needs(b), bias.is_some_and(|v| bp.needs(v))];
            let [da, db, dbias] = matmul::backward(
                g,
                bp.value(a),
                bp.value(b),
                bias.is_some(),
                trans_a,
                trans_b,
                need,
            )?;
            bp.add_opt(a, da)?;
            bp.add_opt(b, db)?;
            if let Some(bv) = bias {
                bp.add_opt(bv, dbias)?;
            }
            Ok(())
        }))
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
        Ok(self.record("binary", y, &[a, b], move |bp, _, g| {
            let need = [bp.needs(a), bp.needs(b)];
            let [da, db] = binary::backward(g, bp.value(a), bp.value(b), op, need)?;
            bp.add_opt(a, da)?;
            bp.add_opt(b, db)
        }))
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

    /// `a / b` (b broadcast; the caller keeps it away from 0).
    ///
    /// # Errors
    /// When b does not broadcast to a.
    pub fn div(&mut self, a: Var, b: Var) -> Result<Var> {
        self.binary(a, b, BinaryOp::Div)
    }

    /// An elementwise unary op; its backward reads x or the output, as
    /// [`UnaryOp::saves_output`] says.
    ///
    /// # Errors
    /// Propagates kernel errors.
    pub fn unary(&mut self, x: Var, op: UnaryOp) -> Result<Var> {
        let y = unary::forward(self.value(x), op)?;
        Ok(self.record("unary", y, &[x], move |bp, y, g| {
            let saved = if op.saves_output() { y } else { bp.value(x) };
            let dx = unary::backward(g, saved, op)?;
            bp.add(x, dx)
        }))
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
        Ok(self.record("mix2", y, &[logits, a, b], move |bp, _, g| {
            let [dl, da, db] = mix2::backward(g, bp.value(logits), bp.value(a), bp.value(b))?;
            for (v, d) in [(logits, dl), (a, da), (b, db)] {
                if bp.needs(v) {
                    bp.add(v, d)?;
                }
            }
            Ok(())
        }))
    }

    /// LayerNorm over the last axis (the forward saves mean and rstd).
    ///
    /// # Errors
    /// On shape mismatch.
    pub fn layernorm(&mut self, x: Var, gamma: Var, beta: Var, eps: f32) -> Result<Var> {
        let (y, saved) =
            layernorm::forward(self.value(x), self.value(gamma), self.value(beta), eps)?;
        Ok(
            self.record("layernorm", y, &[x, gamma, beta], move |bp, _, g| {
                let need_affine = bp.needs(gamma) || bp.needs(beta);
                let (dx, affine) = layernorm::backward(
                    g,
                    bp.value(x),
                    bp.value(gamma),
                    &saved,
                    bp.needs(x),
                    need_affine,
                )?;
                bp.add_opt(x, dx)?;
                if let Some((dg, db)) = affine {
                    if bp.needs(gamma) {
                        bp.add(gamma, dg)?;
                    }
                    if bp.needs(beta) {
                        bp.add(beta, db)?;
                    }
                }
                Ok(())
            }),
        )
    }

    /// Masked attention (see [`attention`]); `mask` is data, not
    /// differentiated. The forward saves the log-sum-exp for the backward.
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
        let mask = mask.cloned();
        Ok(self.record("attention", o, &[qkv], move |bp, o, g| {
            let d = attention::backward(g, bp.value(qkv), mask.as_ref(), o, &lse, &geom)?;
            bp.add(qkv, d)
        }))
    }

    /// Permute axes.
    ///
    /// # Errors
    /// When perm is not a permutation.
    pub fn permute(&mut self, x: Var, perm: &[usize]) -> Result<Var> {
        let y = copy::permute(self.value(x), perm)?;
        let inverse = copy::inverse_perm(perm);
        Ok(self.record("permute", y, &[x], move |bp, _, g| {
            bp.add(x, copy::permute(g, &inverse)?)
        }))
    }

    /// Concatenate along an axis.
    ///
    /// # Errors
    /// On mismatched shapes.
    pub fn concat(&mut self, xs: &[Var], axis: usize) -> Result<Var> {
        let ts: Vec<&Tensor> = xs.iter().map(|&v| self.value(v)).collect();
        let y = copy::concat(&ts, axis)?;
        let parts: Vec<(Var, usize)> = xs
            .iter()
            .map(|&v| (v, self.value(v).shape()[axis]))
            .collect();
        Ok(self.record("concat", y, xs, move |bp, _, g| {
            let mut at = 0;
            for &(v, len) in &parts {
                if bp.needs(v) {
                    bp.add(v, copy::slice(g, axis, at, len)?)?;
                }
                at += len;
            }
            Ok(())
        }))
    }

    /// `x[.., start..start+len, ..]` along `axis`.
    ///
    /// # Errors
    /// When the range runs past the axis.
    pub fn slice(&mut self, x: Var, axis: usize, start: usize, len: usize) -> Result<Var> {
        let y = copy::slice(self.value(x), axis, start, len)?;
        Ok(self.record("slice", y, &[x], move |bp, _, g| {
            let dx = copy::unslice(g, bp.value(x).shape(), axis, start)?;
            bp.add(x, dx)
        }))
    }

    /// Same data, new shape.
    ///
    /// # Errors
    /// When the element counts differ.
    pub fn reshape(&mut self, x: Var, shape: &[usize]) -> Result<Var> {
        let y = self.value(x).reshape(shape)?;
        Ok(self.record("reshape", y, &[x], move |bp, _, g| {
            let dx = g.reshape(bp.value(x).shape())?;
            bp.add(x, dx)
        }))
    }

    /// Sum of all elements, as [1].
    ///
    /// # Errors
    /// Propagates kernel errors.
    pub fn sum(&mut self, x: Var) -> Result<Var> {
        let y = reduce::sum(self.value(x))?;
        Ok(self.record("sum", y, &[x], move |bp, _, g| {
            let dx = broadcast_to(g, bp.value(x).shape())?;
            bp.add(x, dx)
        }))
    }

    /// Sum `x` down to `shape` (every dim equal to x's or 1), e.g. row sums
    /// [R, C] -> [R, 1]: the adjoint of broadcasting.
    ///
    /// # Errors
    /// When `shape` does not broadcast to x.
    pub fn sum_to(&mut self, x: Var, shape: &[usize]) -> Result<Var> {
        let y = binary::reduce_broadcast(self.value(x), shape)?;
        Ok(self.record("sum_to", y, &[x], move |bp, _, g| {
            let dx = broadcast_to(g, bp.value(x).shape())?;
            bp.add(x, dx)
        }))
    }

    /// MPJPE with optional frame weights [B*T] (host data).
    ///
    /// # Errors
    /// On shape mismatch.
    pub fn mpjpe(&mut self, pred: Var, target: Var, weights: Option<&[f32]>) -> Result<Var> {
        let (y, saved) = loss::mpjpe(self.value(pred), self.value(target), weights)?;
        Ok(self.record("mpjpe", y, &[pred, target], move |bp, _, g| {
            let d = loss::mpjpe_backward(g, bp.value(pred), bp.value(target), &saved)?;
            loss_grads(bp, pred, target, d)
        }))
    }

    /// MPJVE with optional frame weights [B*T] (host data).
    ///
    /// # Errors
    /// On shape mismatch.
    pub fn mpjve(&mut self, pred: Var, target: Var, weights: Option<&[f32]>) -> Result<Var> {
        let (y, saved) = loss::mpjve(self.value(pred), self.value(target), weights)?;
        Ok(self.record("mpjve", y, &[pred, target], move |bp, _, g| {
            let d = loss::mpjve_backward(g, bp.value(pred), bp.value(target), &saved)?;
            loss_grads(bp, pred, target, d)
        }))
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
            let Some(rule) = node.rule.as_ref().filter(|_| node.requires_grad) else {
                continue;
            };
            let Some(g) = grads[i].take() else { continue };
            let mut bp = Backprop {
                tape: self,
                grads: &mut grads,
            };
            rule(&mut bp, &node.value, &g)?;
        }
        Ok(Grads { grads })
    }
}

/// `g` broadcast to `shape` (the backward of a sum).
fn broadcast_to(g: &Tensor, shape: &[usize]) -> Result<Tensor> {
    let zeros = Tensor::zeros(&g.device(), shape);
    binary::forward(&zeros, g, BinaryOp::Add)
}

/// A loss's gradients: `d` for the prediction and its negation for the
/// target (the losses depend on pred - target), each where needed.
fn loss_grads(bp: &mut Backprop, pred: Var, target: Var, d: Tensor) -> Result<()> {
    if bp.needs(target) {
        bp.add(target, unary::forward(&d, UnaryOp::Scale(-1.0))?)?;
    }
    if bp.needs(pred) {
        bp.add(pred, d)?;
    }
    Ok(())
}

fn accumulate(grads: &mut [Option<Tensor>], v: Var, d: Tensor) -> Result<()> {
    let slot = &mut grads[v.0 as usize];
    *slot = Some(match slot.take() {
        None => d,
        Some(prev) => binary::forward(&prev, &d, BinaryOp::Add)?,
    });
    Ok(())
}
