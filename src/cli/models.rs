//! Model files: `init`, `inspect`, `forward`.

use super::{DeviceArgs, Report};
use crate::error::Result;
use crate::io::tensors;
use crate::model::{registry, run, LoadedModel};
use crate::tensor::Device;
use clap::Args;
use std::collections::HashMap;
use std::fmt::Write;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct InitArgs {
    /// The model.
    #[arg(long, value_parser = registry::arch_parser())]
    pub arch: String,
    #[arg(long, default_value = "small", value_parser = registry::preset_parser(), help = registry::preset_help())]
    pub preset: String,
    /// Seed of the initialisation.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// The weights file to write (.safetensors).
    #[arg(long)]
    pub out: PathBuf,
}

impl InitArgs {
    /// # Errors
    /// For a preset the arch lacks, or when the file cannot be written.
    pub fn run(self) -> Result<Report> {
        let m = LoadedModel::init(&self.arch, &self.preset, &Device::Cpu, self.seed)?;
        let extra = HashMap::from([
            ("preset".to_string(), self.preset.clone()),
            ("seed".to_string(), self.seed.to_string()),
        ]);
        m.save(&self.out, &extra)?;
        let (total, trainable) = m.store.counts();
        Ok(format!(
            "wrote {} ({}, preset {}, seed {}): {total} parameters, {trainable} trainable\n",
            self.out.display(),
            self.arch,
            self.preset,
            self.seed
        )
        .into())
    }
}

#[derive(Args, Debug)]
pub struct InspectArgs {
    /// The weights file (.safetensors).
    #[arg(long)]
    pub weights: PathBuf,
    /// Leave out the tensor list.
    #[arg(long)]
    pub brief: bool,
}

impl InspectArgs {
    /// # Errors
    /// When the file cannot be read or is not a model.
    pub fn run(self) -> Result<Report> {
        let m = LoadedModel::load(&self.weights, &Device::Cpu)?;
        Ok(run::describe(&m, !self.brief).into())
    }
}

#[derive(Args, Debug)]
pub struct ForwardArgs {
    /// The weights file (.safetensors); its metadata names the model.
    #[arg(long)]
    pub weights: PathBuf,
    /// A safetensors file with a tensor named `input` (and `mask` for multi-view models).
    #[arg(long)]
    pub input: PathBuf,
    /// The safetensors file to write the model's outputs to.
    #[arg(long)]
    pub output: PathBuf,
    #[command(flatten)]
    pub device: DeviceArgs,
}

impl ForwardArgs {
    /// # Errors
    /// When a file cannot be read or written, or the input does not fit the model.
    pub fn run(self) -> Result<Report> {
        let dev = self.device.open()?;
        let m = LoadedModel::load(&self.weights, &dev)?;
        let inputs = tensors::read(&self.input)?;
        let outs = run::forward(&m, &inputs, &self.input)?;
        let refs: Vec<(String, Vec<usize>, &[f32])> = outs
            .iter()
            .map(|(n, s, d)| (n.clone(), s.clone(), d.as_slice()))
            .collect();
        let meta = HashMap::from([
            ("arch".to_string(), m.arch().to_string()),
            ("device".to_string(), dev.name()),
        ]);
        tensors::write(&self.output, &refs, &meta)?;
        let mut text = String::new();
        for (n, s, _) in &outs {
            let _ = writeln!(text, "{n}: {s:?}");
        }
        let _ = writeln!(text, "wrote {} on {}", self.output.display(), dev.name());
        Ok(text.into())
    }
}
