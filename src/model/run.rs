//! Whole-model entry points used by the CLI: inspect a weights file, run a
//! forward pass on tensors from a file.

use crate::autograd::Tape;
use crate::error::{Error, Result};
use crate::io::TensorFile;
use crate::model::file::LoadedModel;
use crate::nn::Fwd;
use crate::tensor::{Device, Tensor};
use std::fmt::Write;

/// A human-readable description: arch, config, parameter counts, tensor list.
pub fn describe(m: &LoadedModel, with_tensors: bool) -> String {
    let (total, trainable) = m.store.counts();
    let mut s = String::new();
    let _ = writeln!(s, "arch: {}", m.arch());
    let mut meta: Vec<_> = m
        .metadata()
        .into_iter()
        .filter(|(k, _)| k != "arch")
        .collect();
    meta.sort();
    let _ = writeln!(s, "config:");
    for (k, v) in meta {
        let _ = writeln!(s, "  {k}: {v}");
    }
    let _ = writeln!(
        s,
        "parameters: {total} total, {trainable} trainable, {} frozen ({} tensors)",
        total - trainable,
        m.store.len()
    );
    if with_tensors {
        let _ = writeln!(s, "tensors:");
        for (_, p) in m.store.iter() {
            let _ = writeln!(
                s,
                "  {:<56} {:?}{}",
                p.name,
                p.value.shape(),
                if p.requires_grad { "" } else { "  (frozen)" }
            );
        }
    }
    s
}

fn input(file: &TensorFile, name: &str, dev: &Device) -> Result<Option<Tensor>> {
    file.tensors
        .get(name)
        .map(|t| Tensor::from_vec(dev, &t.shape, t.data.clone()))
        .transpose()
}

/// Run the model on the tensor `input` of `inputs` with the optional `mask`
/// (the layouts are the model's `raw_layout`: dstformer [B,T,17,3] -> `rep`,
/// `out`; sta-tfm [B,V,T,17,3] with mask [B,V,T] -> `pose3d`; mpl [B,V,17,3]
/// with mask [B,V] -> `pose3d`) and return the named outputs.
///
/// # Errors
/// When `input` is missing or has the wrong shape.
pub fn forward(
    m: &LoadedModel,
    inputs: &TensorFile,
    source: &std::path::Path,
) -> Result<Vec<crate::io::tensors::NamedTensor>> {
    let dev = m.device();
    let x = input(inputs, "input", &dev)?.ok_or_else(|| Error::Parse {
        path: source.to_path_buf(),
        position: "tensors".into(),
        msg: format!(
            "no tensor named `input` ({}); found [{}]",
            m.model.raw_layout(),
            inputs
                .tensors
                .keys()
                .cloned()
                .collect::<Vec<_>>()
                .join(", ")
        ),
    })?;
    let mask = inputs.tensors.get("mask").map(|t| t.data.clone());
    let mut tape = Tape::new();
    let mut f = Fwd::new(&mut tape, &m.store);
    let xv = f.tape.leaf(x, false);
    let outs = m.model.forward_outputs(&mut f, xv, mask.as_deref())?;
    outs.into_iter()
        .map(|(n, v)| {
            Ok((
                n.to_string(),
                f.tape.value(v).shape().to_vec(),
                f.tape.value(v).to_vec()?,
            ))
        })
        .collect()
}
