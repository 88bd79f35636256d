//! Layers built on the tape, with PyTorch layouts (`weight: [out, in]`) and
//! the source models' attribute names, registered through scoped prefixes so
//! parameter names equal the original state_dict keys.
//! Legend: B batch, T frames, J joints, V views, C channels, H heads.

use crate::autograd::{Tape, Var};
use crate::error::Result;
use crate::nn::params::{ParamId, ParamStore};
use crate::ops::attention::Geometry;
use crate::tensor::{Device, Tensor};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// How a new parameter is filled.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Init {
    /// Normal(0, std) truncated to [-2, 2] (timm's trunc_normal_, as MotionBERT uses).
    TruncNormal(f32),
    Zeros,
    Ones,
    Constant(f32),
}

/// The parameters a model defines, (name, shape) in definition order.
pub type Plan = Vec<(String, Vec<usize>)>;

/// Builds parameters under a name prefix.
pub struct Builder<'a> {
    pub store: &'a mut ParamStore,
    pub device: Device,
    rng: ChaCha8Rng,
    /// When false, every parameter is zero-filled (the values come from a file next).
    random: bool,
    /// When set, parameters are only recorded, (name, shape) in definition
    /// order, with empty placeholders in the store: nothing is allocated.
    plan: Option<Plan>,
}

impl<'a> Builder<'a> {
    /// A builder drawing initial values from `seed`.
    pub fn new(store: &'a mut ParamStore, device: &Device, seed: u64) -> Self {
        Builder {
            store,
            device: device.clone(),
            rng: ChaCha8Rng::seed_from_u64(seed),
            random: true,
            plan: None,
        }
    }
    /// A builder that zero-fills (for models whose weights are loaded right after).
    pub fn for_loading(store: &'a mut ParamStore, device: &Device) -> Self {
        Builder {
            store,
            device: device.clone(),
            rng: ChaCha8Rng::seed_from_u64(0),
            random: false,
            plan: None,
        }
    }

    /// A builder that records each parameter's name and shape without
    /// allocating it (the store gets empty CPU placeholders), so a config read
    /// from a file can be sized and checked against the file's tensors first.
    pub fn for_planning(store: &'a mut ParamStore) -> Self {
        Builder {
            store,
            device: Device::Cpu,
            rng: ChaCha8Rng::seed_from_u64(0),
            random: false,
            plan: Some(Vec::new()),
        }
    }

    /// The parameters recorded by a planning builder, (name, shape) in
    /// definition order (empty for other builders).
    pub fn take_plan(&mut self) -> Plan {
        self.plan.take().unwrap_or_default()
    }

    /// Add parameter `name` of `shape`.
    ///
    /// # Errors
    /// When the name is taken.
    pub fn param(&mut self, name: &str, shape: &[usize], init: Init) -> Result<ParamId> {
        if let Some(plan) = &mut self.plan {
            plan.push((name.to_string(), shape.to_vec()));
            let empty = Tensor::from_vec(&Device::Cpu, &[0], Vec::new())?;
            return self.store.add(name, empty, true);
        }
        let n: usize = shape.iter().product();
        let data: Vec<f32> = if !self.random {
            vec![0.0; n]
        } else {
            match init {
                Init::Zeros => vec![0.0; n],
                Init::Ones => vec![1.0; n],
                Init::Constant(c) => vec![c; n],
                Init::TruncNormal(std) => {
                    (0..n).map(|_| trunc_normal(&mut self.rng, std)).collect()
                }
            }
        };
        let t = Tensor::from_vec(&self.device, shape, data)?;
        self.store.add(name, t, true)
    }
}

fn trunc_normal(rng: &mut ChaCha8Rng, std: f32) -> f32 {
    loop {
        // Box-Muller.
        let u1: f64 = rng.random_range(f64::MIN_POSITIVE..1.0);
        let u2: f64 = rng.random();
        let z = (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos() * std as f64;
        if (-2.0..=2.0).contains(&z) {
            return z as f32;
        }
    }
}

/// Joins name parts with dots.
pub fn join(prefix: &str, name: &str) -> String {
    if prefix.is_empty() {
        name.to_string()
    } else {
        format!("{prefix}.{name}")
    }
}

/// A forward pass in progress: the tape plus the vars of the bound parameters.
pub struct Fwd<'a> {
    pub tape: &'a mut Tape,
    vars: Vec<Var>,
}

impl<'a> Fwd<'a> {
    /// Bind every parameter of `store` to `tape`.
    pub fn new(tape: &'a mut Tape, store: &ParamStore) -> Self {
        let vars = store.bind(tape);
        Fwd { tape, vars }
    }
    /// The var of a parameter.
    pub fn p(&self, id: ParamId) -> Var {
        self.vars[id.0]
    }
    /// The vars of all parameters, by id.
    pub fn param_vars(&self) -> &[Var] {
        &self.vars
    }
    /// The same parameters bound to another tape (their values shared, not
    /// copied; requires_grad as here): for work recorded apart from this
    /// tape and dropped with it, such as a frozen stage run in pieces.
    pub fn rebind<'b>(&self, tape: &'b mut Tape) -> Fwd<'b> {
        let vars = self
            .vars
            .iter()
            .map(|&v| {
                let rg = self.tape.requires_grad(v);
                tape.leaf(self.tape.value(v).clone(), rg)
            })
            .collect();
        Fwd { tape, vars }
    }
}

/// `y = x W^T + b` (PyTorch's nn.Linear).
#[derive(Clone, Copy, Debug)]
pub struct Linear {
    pub weight: ParamId,
    pub bias: Option<ParamId>,
}

impl Linear {
    /// weight [out, in] trunc-normal(0.02), bias zeros (timm/MotionBERT init).
    ///
    /// # Errors
    /// When a name is taken.
    pub fn new(
        b: &mut Builder,
        prefix: &str,
        d_in: usize,
        d_out: usize,
        bias: bool,
    ) -> Result<Linear> {
        let weight = b.param(
            &join(prefix, "weight"),
            &[d_out, d_in],
            Init::TruncNormal(0.02),
        )?;
        let bias = if bias {
            Some(b.param(&join(prefix, "bias"), &[d_out], Init::Zeros)?)
        } else {
            None
        };
        Ok(Linear { weight, bias })
    }
    /// x: [.., in] -> [.., out].
    ///
    /// # Errors
    /// On shape mismatch.
    pub fn forward(&self, f: &mut Fwd, x: Var) -> Result<Var> {
        let (w, b) = (f.p(self.weight), self.bias.map(|b| f.p(b)));
        f.tape.linear(x, w, b)
    }
}

/// LayerNorm over the last axis.
#[derive(Clone, Copy, Debug)]
pub struct LayerNorm {
    pub weight: ParamId,
    pub bias: ParamId,
    pub eps: f32,
}

impl LayerNorm {
    /// weight ones, bias zeros.
    ///
    /// # Errors
    /// When a name is taken.
    pub fn new(b: &mut Builder, prefix: &str, dim: usize, eps: f32) -> Result<LayerNorm> {
        Ok(LayerNorm {
            weight: b.param(&join(prefix, "weight"), &[dim], Init::Ones)?,
            bias: b.param(&join(prefix, "bias"), &[dim], Init::Zeros)?,
            eps,
        })
    }
    /// x: [.., C] -> [.., C].
    ///
    /// # Errors
    /// On shape mismatch.
    pub fn forward(&self, f: &mut Fwd, x: Var) -> Result<Var> {
        let (g, b) = (f.p(self.weight), f.p(self.bias));
        f.tape.layernorm(x, g, b, self.eps)
    }
}

/// fc1 -> exact GELU -> fc2.
#[derive(Clone, Copy, Debug)]
pub struct Mlp {
    pub fc1: Linear,
    pub fc2: Linear,
}

impl Mlp {
    /// `prefix.fc1`, `prefix.fc2`.
    ///
    /// # Errors
    /// When a name is taken.
    pub fn new(b: &mut Builder, prefix: &str, dim: usize, hidden: usize) -> Result<Mlp> {
        Ok(Mlp {
            fc1: Linear::new(b, &join(prefix, "fc1"), dim, hidden, true)?,
            fc2: Linear::new(b, &join(prefix, "fc2"), hidden, dim, true)?,
        })
    }
    /// x: [.., C] -> [.., C].
    ///
    /// # Errors
    /// On shape mismatch.
    pub fn forward(&self, f: &mut Fwd, x: Var) -> Result<Var> {
        let h = self.fc1.forward(f, x)?;
        let h = f.tape.gelu(h)?;
        self.fc2.forward(f, h)
    }
}

/// The axis attention runs over.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AttnAxis {
    /// Over the J joints of each frame of x: [B, T, J, C].
    Joint,
    /// Over the T frames of each joint of x: [B, T, J, C].
    Time,
    /// Over the V views of each frame of tokens: [B, T, V, D].
    View,
}

impl AttnAxis {
    /// The token grid of a 4-d activation [d0, d1, d2, C] for this axis.
    pub fn grid(self, shape: &[usize]) -> (usize, usize, usize) {
        let (d0, d1, d2) = (shape[0], shape[1], shape[2]);
        match self {
            AttnAxis::Joint | AttnAxis::View => (d0 * d1, d2, 1),
            AttnAxis::Time => (d0, d1, d2),
        }
    }
}

/// Multi-head self-attention with a fused qkv Linear and an output projection.
#[derive(Clone, Copy, Debug)]
pub struct Attention {
    pub qkv: Linear,
    pub proj: Linear,
    pub heads: usize,
    pub axis: AttnAxis,
}

impl Attention {
    /// `prefix.qkv` (C -> 3C, with bias when `qkv_bias`), `prefix.proj` (C -> C).
    ///
    /// # Errors
    /// When a name is taken.
    pub fn new(
        b: &mut Builder,
        prefix: &str,
        dim: usize,
        heads: usize,
        qkv_bias: bool,
        axis: AttnAxis,
    ) -> Result<Attention> {
        Ok(Attention {
            qkv: Linear::new(b, &join(prefix, "qkv"), dim, 3 * dim, qkv_bias)?,
            proj: Linear::new(b, &join(prefix, "proj"), dim, dim, true)?,
            heads,
            axis,
        })
    }
    /// x: [d0, d1, d2, C] -> same; `mask` (one value per token, 1 valid) masks keys.
    ///
    /// # Errors
    /// On shape mismatch.
    pub fn forward(&self, f: &mut Fwd, x: Var, mask: Option<&Tensor>) -> Result<Var> {
        let shape = f.tape.value(x).shape().to_vec();
        let c = shape[3];
        let (outer, len, inner) = self.axis.grid(&shape);
        let qkv = self.qkv.forward(f, x)?;
        let o = f.tape.attention(
            qkv,
            mask,
            Geometry::fused(outer, len, inner, self.heads, c)?,
        )?;
        self.proj.forward(f, o)
    }
}

/// A pre-norm transformer block with timm's names:
/// `x + attn(norm1(x))`, then `x + mlp(norm2(x))`.
#[derive(Clone, Copy, Debug)]
pub struct TransformerBlock {
    pub norm1: LayerNorm,
    pub attn: Attention,
    pub norm2: LayerNorm,
    pub mlp: Mlp,
}

impl TransformerBlock {
    /// `prefix.{norm1, attn.qkv, attn.proj, norm2, mlp.fc1, mlp.fc2}`.
    ///
    /// # Errors
    /// When a name is taken.
    pub fn new(
        b: &mut Builder,
        prefix: &str,
        dim: usize,
        heads: usize,
        mlp_hidden: usize,
        eps: f32,
        axis: AttnAxis,
    ) -> Result<Self> {
        Ok(TransformerBlock {
            norm1: LayerNorm::new(b, &join(prefix, "norm1"), dim, eps)?,
            attn: Attention::new(b, &join(prefix, "attn"), dim, heads, true, axis)?,
            norm2: LayerNorm::new(b, &join(prefix, "norm2"), dim, eps)?,
            mlp: Mlp::new(b, &join(prefix, "mlp"), dim, mlp_hidden)?,
        })
    }
    /// x: [d0, d1, d2, C] -> same; `mask` masks attention keys (one value per token).
    ///
    /// # Errors
    /// On shape mismatch.
    pub fn forward(&self, f: &mut Fwd, x: Var, mask: Option<&Tensor>) -> Result<Var> {
        let h = self.norm1.forward(f, x)?;
        let h = self.attn.forward(f, h, mask)?;
        let x = f.tape.add(x, h)?;
        let h = self.norm2.forward(f, x)?;
        let h = self.mlp.forward(f, h)?;
        f.tape.add(x, h)
    }
}
