//! Named parameters. Names follow the source models' state_dict keys (built
//! with scoped prefixes, `blocks_st.0.attn.qkv.weight`), so weights files map
//! one to one without a renaming table.

use crate::autograd::{Tape, Var};
use crate::error::{Error, Result};
use crate::tensor::Tensor;
use std::collections::HashMap;

/// Index of a parameter in its store.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct ParamId(pub usize);

/// One named tensor with its trainability.
#[derive(Clone, Debug)]
pub struct Param {
    pub name: String,
    pub value: Tensor,
    pub requires_grad: bool,
}

/// An ordered set of named parameters.
#[derive(Clone, Debug, Default)]
pub struct ParamStore {
    params: Vec<Param>,
    by_name: HashMap<String, ParamId>,
}

impl ParamStore {
    /// An empty store.
    pub fn new() -> Self {
        Self::default()
    }

    /// Add a parameter.
    ///
    /// # Errors
    /// When the name is already taken.
    pub fn add(&mut self, name: &str, value: Tensor, requires_grad: bool) -> Result<ParamId> {
        if self.by_name.contains_key(name) {
            return Err(Error::Invalid(format!("parameter {name} defined twice")));
        }
        let id = ParamId(self.params.len());
        self.params.push(Param { name: name.to_string(), value, requires_grad });
        self.by_name.insert(name.to_string(), id);
        Ok(id)
    }

    /// Look a parameter up by name.
    pub fn id(&self, name: &str) -> Option<ParamId> {
        self.by_name.get(name).copied()
    }

    /// The parameter.
    pub fn get(&self, id: ParamId) -> &Param {
        &self.params[id.0]
    }

    /// Mutable access (the optimizer updates values in place).
    pub fn get_mut(&mut self, id: ParamId) -> &mut Param {
        &mut self.params[id.0]
    }

    /// Freeze or unfreeze every parameter whose name starts with `prefix`.
    pub fn set_requires_grad(&mut self, prefix: &str, on: bool) {
        for p in &mut self.params {
            if p.name.starts_with(prefix) {
                p.requires_grad = on;
            }
        }
    }

    /// All parameters in definition order.
    pub fn iter(&self) -> impl Iterator<Item = (ParamId, &Param)> {
        self.params.iter().enumerate().map(|(i, p)| (ParamId(i), p))
    }

    /// Number of parameters (tensors).
    pub fn len(&self) -> usize {
        self.params.len()
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.params.is_empty()
    }

    /// Total and trainable scalar counts.
    pub fn counts(&self) -> (usize, usize) {
        let total = self.params.iter().map(|p| p.value.numel()).sum();
        let trainable = self.params.iter().filter(|p| p.requires_grad).map(|p| p.value.numel()).sum();
        (total, trainable)
    }

    /// Put every parameter on the tape as a leaf; returns their vars by id.
    pub fn bind(&self, tape: &mut Tape) -> Vec<Var> {
        self.params.iter().map(|p| tape.leaf(p.value.clone(), p.requires_grad)).collect()
    }
}
