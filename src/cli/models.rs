//! Model files: `init`, `inspect`, `export`, `forward`.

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
pub struct ExportArgs {
    /// A checkpoint written by `train` (its `latest.safetensors` or `best.safetensors`).
    #[arg(long)]
    pub checkpoint: PathBuf,
    /// The weights file to write: the model's tensors and metadata, without the optimizer state (about a third of the size).
    #[arg(long)]
    pub out: PathBuf,
    /// A metadata entry to add, KEY=VALUE (repeatable): e.g. where the data came from and how the model was trained.
    #[arg(long = "note", value_name = "KEY=VALUE", value_parser = parse_note)]
    pub notes: Vec<(String, String)>,
}

fn parse_note(s: &str) -> std::result::Result<(String, String), String> {
    match s.split_once('=') {
        Some((k, v)) if !k.is_empty() => Ok((k.to_string(), v.to_string())),
        _ => Err(format!("{s:?}: expected KEY=VALUE with a non-empty KEY")),
    }
}

impl ExportArgs {
    /// # Errors
    /// As [`crate::train::checkpoint::export_model`].
    pub fn run(self) -> Result<Report> {
        let e = crate::train::checkpoint::export_model(&self.checkpoint, &self.out, &self.notes)?;
        let mut text = format!(
            "wrote {} ({}): {} model tensors; {} optimizer tensors left out",
            self.out.display(),
            e.arch,
            e.tensors,
            e.dropped
        );
        if let (Some(epoch), Some(step)) = (e.epoch, e.step) {
            let _ = write!(text, "; {epoch} epochs done, step {step}");
        }
        if let Some(c) = e.cpu_seconds {
            let _ = write!(text, "; trained for {c:.0} CPU-seconds");
        }
        text.push('\n');
        let mut report: Report = text.into();
        if let (Some(w), Some(epoch)) = (e.within, e.epoch) {
            report.warnings.push(format!(
                "{} was written inside epoch {} ({} batches into it): these are the weights of an unfinished epoch",
                self.checkpoint.display(),
                epoch + 1,
                w.batches
            ));
        }
        Ok(report)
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
