//! The `sta-tfm` commands: their options (clap, parsed once, choices as value
//! enums defined where the choice is made) and one function per command that
//! calls the library and returns what to print. `main.rs` only parses, runs
//! and maps the outcome to an exit status ([`exit`]).
//!
//! Commands are listed in the order people use them: lifting first (demo,
//! infer, batch, compare-triangulation), then data, training and evaluation,
//! then model files, then the device checks.

pub mod bench;
mod check;
mod data_tools;
mod lift;
mod models;
mod training;

pub use lift::{BatchArgs, CompareArgs, DemoArgs, InferArgs};

use crate::error::{Error, ErrorClass, Result};
use crate::tensor::Device;
use clap::{Args, Subcommand};

/// Exit statuses of `sta-tfm` (listed in the README).
pub mod exit {
    /// Everything ran and passed.
    pub const OK: u8 = 0;
    /// The command ran to its end, but some of what it checked or ran failed:
    /// selftest cases, batch trials.
    pub const FAILED: u8 = 1;
    /// Usage: an unknown command or option, a missing or malformed value, a
    /// value outside its choices or range (clap's status).
    pub const USAGE: u8 = 2;
    /// Input or data: a file missing, unreadable or malformed, or a value
    /// that the data does not fit.
    pub const INPUT: u8 = 3;
    /// Internal: a bug in the engine (a shape mismatch, a panic) or a GPU failure.
    pub const INTERNAL: u8 = 70;
}

/// The exit status for a library error.
pub fn exit_code(e: &Error) -> u8 {
    match e.class() {
        ErrorClass::Input => exit::INPUT,
        ErrorClass::Internal => exit::INTERNAL,
    }
}

/// What a command prints, and whether it counts as failed ([`exit::FAILED`]).
#[derive(Debug, Default)]
pub struct Report {
    /// For stdout.
    pub text: String,
    /// For stderr, each once, as `warning: ...`.
    pub warnings: Vec<String>,
    pub failed: bool,
}

impl From<String> for Report {
    fn from(text: String) -> Report {
        Report {
            text,
            ..Default::default()
        }
    }
}

impl From<crate::infer::InferReport> for Report {
    fn from(r: crate::infer::InferReport) -> Report {
        Report {
            text: r.text,
            warnings: r.warnings,
            failed: false,
        }
    }
}

/// Every command.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run `infer` on the bundled real 4-camera sample with the shipped weights.
    Demo(DemoArgs),
    /// Lift multi-view 2D keypoint files to 3D poses (no calibration needed).
    Infer(InferArgs),
    /// Lift many trials listed in a TOML file with one model load: one output folder each and a summary table.
    Batch(BatchArgs),
    /// Triangulate a sample with its calibration and compare with STA-TFM (default: the bundled sample).
    CompareTriangulation(CompareArgs),
    /// What motion files were found: clips, frames, fps, duration, joint mapping.
    Motions(training::MotionsArgs),
    /// Make a multi-view training dataset from 3D motion with the synthetic camera rig.
    Synth(training::SynthArgs),
    /// Draw one sample of a dataset: each view's 2D input and the 3D target.
    RenderSample(training::RenderSampleArgs),
    /// Train a model on a dataset made by `synth` (the paper's recipe as defaults).
    Train(training::TrainArgs),
    /// Evaluate a model and baselines on a dataset's held-out clips, as the paper's tables.
    Eval(training::EvalArgs),
    /// Rerun the paper's experiment grid on our data: markdown tables and plots.
    Experiments(training::ExperimentsArgs),
    /// Write a freshly initialised model.
    Init(models::InitArgs),
    /// Describe a weights file: arch, config, parameter counts, tensors.
    Inspect(models::InspectArgs),
    /// Write a training checkpoint's model as a weights file: optimizer state left out, notes added.
    Export(models::ExportArgs),
    /// Run the model named in a weights file on the tensor `input` of a safetensors file.
    Forward(models::ForwardArgs),
    /// Check every kernel, forward and backward, on a device against the CPU reference (f64).
    Selftest(check::SelftestArgs),
    /// List the GPU adapters wgpu can see.
    Devices,
    /// Time the kernels and models on a device: matmul GFLOP/s, attention per axis, forward and training step.
    Bench(bench::BenchArgs),
}

impl Command {
    /// Run the command.
    ///
    /// # Errors
    /// What the command's library function returns.
    pub fn run(self) -> Result<Report> {
        match self {
            Command::Demo(a) => a.run(),
            Command::Infer(a) => a.run(),
            Command::Batch(a) => a.run(),
            Command::CompareTriangulation(a) => a.run(),
            Command::Motions(a) => a.run(),
            Command::Synth(a) => a.run(),
            Command::RenderSample(a) => a.run(),
            Command::Train(a) => a.run(),
            Command::Eval(a) => a.run(),
            Command::Experiments(a) => a.run(),
            Command::Init(a) => a.run(),
            Command::Inspect(a) => a.run(),
            Command::Export(a) => a.run(),
            Command::Forward(a) => a.run(),
            Command::Selftest(a) => a.run(),
            Command::Devices => Ok(check::devices()),
            Command::Bench(a) => a.run(),
        }
    }
}

/// `--device`, shared by every command that computes.
#[derive(Args, Clone, Debug, Default)]
pub struct DeviceArgs {
    /// `cpu` (the CPU backend), `gpu` (the best GPU adapter) or part of an adapter's
    /// name (`sta-tfm devices` lists them). Default: $STA_TFM_DEVICE, else a real GPU,
    /// else the CPU backend (a CPU Vulkan driver such as lavapipe only when asked for).
    #[arg(long, value_name = "cpu|gpu|NAME")]
    pub device: Option<String>,
}

impl DeviceArgs {
    /// Open the device for real work (real GPUs over the CPU backend over CPU adapters).
    ///
    /// # Errors
    /// When the named device cannot be opened.
    pub fn open(&self) -> Result<Device> {
        self.open_for(false)
    }

    /// `check_kernels`: prefer any GPU adapter, CPU drivers included (selftest).
    fn open_for(&self, check_kernels: bool) -> Result<Device> {
        match &self.device {
            Some(c) => {
                Device::from_choice(c).map_err(|e| Error::Invalid(format!("--device {c}: {e}")))
            }
            None => {
                let (d, notice) = if check_kernels {
                    Device::default_device()
                } else {
                    Device::default_compute_device()
                };
                if let Some(n) = notice {
                    eprintln!("note: {n}");
                }
                Ok(d)
            }
        }
    }
}

/// A clap parser for numbers of at least `min` (counts: views, frames, epochs).
pub(crate) fn at_least(min: u64) -> clap::builder::RangedU64ValueParser<usize> {
    clap::builder::RangedU64ValueParser::<usize>::new().range(min..)
}

/// `--x` as a probability: a finite number in [0, 1].
pub(crate) fn probability(s: &str) -> std::result::Result<f64, String> {
    let p: f64 = s.parse().map_err(|_| format!("{s:?} is not a number"))?;
    if (0.0..=1.0).contains(&p) {
        Ok(p)
    } else {
        Err(format!("{s}: expected a probability in [0, 1]"))
    }
}

/// A positive finite number (rates, learning rates, sizes).
pub(crate) fn positive(s: &str) -> std::result::Result<f64, String> {
    let p: f64 = s.parse().map_err(|_| format!("{s:?} is not a number"))?;
    if p.is_finite() && p > 0.0 {
        Ok(p)
    } else {
        Err(format!("{s}: expected a positive finite number"))
    }
}

/// A finite number of at least 0.
pub(crate) fn non_negative(s: &str) -> std::result::Result<f64, String> {
    let p: f64 = s.parse().map_err(|_| format!("{s:?} is not a number"))?;
    if p.is_finite() && p >= 0.0 {
        Ok(p)
    } else {
        Err(format!("{s}: expected a finite number of at least 0"))
    }
}

/// `MIN-MAX` (or one number `N` for `N-N`), with MIN <= MAX.
pub(crate) fn count_range(s: &str) -> std::result::Result<(usize, usize), String> {
    let (a, b) = s.split_once('-').unwrap_or((s, s));
    let num = |x: &str| {
        x.trim()
            .parse::<usize>()
            .map_err(|_| format!("{s:?}: expected MIN-MAX, two whole numbers"))
    };
    let (a, b) = (num(a)?, num(b)?);
    if a > b {
        return Err(format!("{s:?}: MIN is larger than MAX"));
    }
    Ok((a, b))
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[derive(clap::Parser)]
    struct Cli {
        #[command(subcommand)]
        cmd: Command,
    }

    /// Every option and positional argument of every command says what it is.
    #[test]
    fn every_option_has_help() {
        let cmd = Cli::command();
        cmd.clone().debug_assert();
        let mut missing = Vec::new();
        for sub in cmd.get_subcommands() {
            assert!(sub.get_about().is_some(), "{} has no about", sub.get_name());
            for a in sub.get_arguments() {
                if a.get_help().is_none() && a.get_long_help().is_none() {
                    missing.push(format!("{} --{}", sub.get_name(), a.get_id()));
                }
            }
        }
        assert!(missing.is_empty(), "options without help: {missing:?}");
    }

    #[test]
    fn ranges_and_numbers_are_checked_at_parse_time() {
        assert_eq!(count_range("0-2"), Ok((0, 2)));
        assert_eq!(count_range("3"), Ok((3, 3)));
        assert!(count_range("3-1").unwrap_err().contains("MIN is larger"));
        assert!(count_range("a-1").is_err());
        assert!(probability("1.5").is_err() && probability("nan").is_err());
        assert_eq!(probability("0.25"), Ok(0.25));
        assert!(positive("0").is_err() && positive("inf").is_err() && positive("-1").is_err());
        assert!(non_negative("-0.1").is_err() && non_negative("0").is_ok());
    }
}
