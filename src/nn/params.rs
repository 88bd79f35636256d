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
        self.params.push(Param {
            name: name.to_string(),
            value,
            requires_grad,
        });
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
        let trainable = self
            .params
            .iter()
            .filter(|p| p.requires_grad)
            .map(|p| p.value.numel())
            .sum();
        (total, trainable)
    }

    /// Put every parameter on the tape as a leaf; returns their vars by id.
    pub fn bind(&self, tape: &mut Tape) -> Vec<Var> {
        self.params
            .iter()
            .map(|p| tape.leaf(p.value.clone(), p.requires_grad))
            .collect()
    }
}

impl ParamStore {
    /// Replace every parameter's value with the tensor of the same name in
    /// `file` (a leading `module.` is stripped), on this store's device.
    /// Missing, unexpected and mis-shaped tensors are all reported in one error.
    ///
    /// # Errors
    /// When any name or shape does not match.
    pub fn load(&mut self, file: &crate::io::TensorFile, source: &std::path::Path) -> Result<()> {
        let expected: Vec<(&str, &[usize])> = self
            .params
            .iter()
            .map(|p| (p.name.as_str(), p.value.shape()))
            .collect();
        check_shapes(&expected, file, source)?;
        let given = by_stripped_name(file);
        for p in &mut self.params {
            let t = given[&p.name];
            p.value = Tensor::from_vec(&p.value.device(), &t.shape, t.data.clone())?;
        }
        Ok(())
    }

    /// Host copies of all parameters as (name, shape, data), in definition order.
    ///
    /// # Errors
    /// When a GPU readback fails.
    pub fn export(&self) -> Result<Vec<crate::io::tensors::NamedTensor>> {
        self.params
            .iter()
            .map(|p| Ok((p.name.clone(), p.value.shape().to_vec(), p.value.to_vec()?)))
            .collect()
    }
}

/// A file's tensors by name, a leading `module.` stripped.
fn by_stripped_name(file: &crate::io::TensorFile) -> HashMap<String, &crate::io::RawTensor> {
    let strip = |n: &str| n.strip_prefix("module.").unwrap_or(n).to_string();
    file.tensors.iter().map(|(n, t)| (strip(n), t)).collect()
}

/// Check that `file` holds exactly the `expected` (name, shape) tensors (a
/// leading `module.` stripped): missing, unexpected and mis-shaped tensors
/// are all reported in one error naming `source`.
///
/// # Errors
/// When any name or shape does not match.
pub fn check_shapes(
    expected: &[(&str, &[usize])],
    file: &crate::io::TensorFile,
    source: &std::path::Path,
) -> Result<()> {
    let given = by_stripped_name(file);
    let names: std::collections::HashSet<&str> = expected.iter().map(|e| e.0).collect();
    let (mut missing, mut shapes) = (Vec::new(), Vec::new());
    for &(name, shape) in expected {
        match given.get(name) {
            None => missing.push(format!("{name} {shape:?}")),
            Some(t) if t.shape != shape => {
                shapes.push(format!("{name}: expected {shape:?}, found {:?}", t.shape))
            }
            Some(_) => {}
        }
    }
    let mut unexpected: Vec<String> = given
        .iter()
        .filter(|(n, _)| !names.contains(n.as_str()))
        .map(|(n, t)| format!("{n} {:?}", t.shape))
        .collect();
    unexpected.sort();
    if !(missing.is_empty() && shapes.is_empty() && unexpected.is_empty()) {
        let mut msg = Vec::new();
        if !missing.is_empty() {
            msg.push(format!(
                "{} missing tensor(s): {}",
                missing.len(),
                missing.join(", ")
            ));
        }
        if !unexpected.is_empty() {
            msg.push(format!(
                "{} unexpected tensor(s): {}",
                unexpected.len(),
                unexpected.join(", ")
            ));
        }
        if !shapes.is_empty() {
            msg.push(format!(
                "{} tensor(s) with the wrong shape: {}",
                shapes.len(),
                shapes.join("; ")
            ));
        }
        return Err(Error::Parse {
            path: source.to_path_buf(),
            position: "tensors".into(),
            msg: msg.join(". "),
        });
    }
    Ok(())
}
