//! The `sta-tfm` command line: parse, call one library function, report.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use sta_tfm::selftest::{self, CaseResult};
use sta_tfm::model::{run, LoadedModel};
use sta_tfm::nn::weights;
use sta_tfm::Device;
use std::collections::HashMap;
use std::path::PathBuf;

// The CPU backend allocates a fresh buffer per op; glibc returns large blocks to
// the OS and every reuse then page-faults (38% of a forward pass in `perf`).
// mimalloc keeps them.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[derive(Parser)]
#[command(name = "sta-tfm", version, about = "Calibration-free multi-view 3D human pose lifting (STA-TFM) on WGSL compute kernels")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Check every kernel, forward and backward, on a device against the CPU reference (f64).
    Selftest {
        /// `gpu` (best adapter), `cpu` (the CPU backend), or part of an adapter name.
        /// Defaults to $STA_TFM_DEVICE, else the best GPU, else the CPU.
        #[arg(long)]
        device: Option<String>,
        /// Only kernels whose name contains this text.
        #[arg(long)]
        kernel: Option<String>,
        /// Print one JSON object instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// List the GPU adapters wgpu can see.
    Devices,
    /// Describe a weights file: arch, config, parameter counts, tensors.
    Inspect {
        #[arg(long)]
        weights: PathBuf,
        /// Leave out the tensor list.
        #[arg(long)]
        brief: bool,
    },
    /// Run the model named in a weights file on the tensor `input` of a safetensors file.
    Forward {
        #[arg(long)]
        weights: PathBuf,
        #[arg(long)]
        input: PathBuf,
        #[arg(long)]
        output: PathBuf,
        /// gpu, cpu, or part of an adapter name.
        #[arg(long)]
        device: Option<String>,
    },
    /// Write a freshly initialised model.
    Init {
        /// dstformer, sta-tfm or mpl.
        #[arg(long)]
        arch: String,
        /// dstformer: mb, mb-lite, small, tiny; sta-tfm: paper, small, tiny; mpl: openmpl, tiny.
        #[arg(long, default_value = "small")]
        preset: String,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(long)]
        out: PathBuf,
    },
}

fn open_device(choice: Option<&str>) -> Result<Device> {
    match choice {
        Some(c) => Device::from_choice(c).with_context(|| format!("--device {c}")),
        None => {
            let (d, notice) = Device::default_device();
            if let Some(n) = notice {
                eprintln!("note: {n}");
            }
            Ok(d)
        }
    }
}

fn main() {
    if let Err(e) = run(Cli::parse()) {
        eprintln!("error: {e:#}");
        std::process::exit(2);
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.cmd {
        Cmd::Selftest { device, kernel, json } => {
            let dev = open_device(device.as_deref())?;
            let filter = |k: &str| kernel.as_deref().is_none_or(|f| k.contains(f));
            let results = selftest::run(&dev, &filter)?;
            let failed = results.iter().filter(|r| !r.ok).count();
            if json {
                let obj = serde_json::json!({
                    "device": dev.name(),
                    "results": results,
                    "passed": results.len() - failed,
                    "failed": failed,
                });
                println!("{}", serde_json::to_string_pretty(&obj)?);
            } else {
                print_table(&dev, &results);
            }
            if failed > 0 {
                std::process::exit(1);
            }
            Ok(())
        }
        Cmd::Inspect { weights: path, brief } => {
            let m = LoadedModel::load(&path, &Device::Cpu)?;
            print!("{}", run::describe(&m, !brief));
            Ok(())
        }
        Cmd::Forward { weights: wpath, input, output, device } => {
            let dev = open_device(device.as_deref())?;
            let m = LoadedModel::load(&wpath, &dev)?;
            let inputs = weights::read(&input)?;
            let outs = run::forward(&m, &inputs, &input)?;
            let refs: Vec<(String, Vec<usize>, &[f32])> = outs.iter().map(|(n, s, d)| (n.clone(), s.clone(), d.as_slice())).collect();
            let meta = HashMap::from([("arch".to_string(), m.arch().to_string()), ("device".to_string(), dev.name())]);
            weights::write(&output, &refs, &meta)?;
            for (n, s, _) in &outs {
                println!("{n}: {s:?}");
            }
            println!("wrote {} on {}", output.display(), dev.name());
            Ok(())
        }
        Cmd::Init { arch, preset, seed, out } => {
            let m = LoadedModel::init(&arch, &preset, &Device::Cpu, seed)?;
            let extra = HashMap::from([("preset".to_string(), preset.clone()), ("seed".to_string(), seed.to_string())]);
            m.save(&out, &extra)?;
            let (total, trainable) = m.store.counts();
            println!("wrote {} ({arch}, preset {preset}, seed {seed}): {total} parameters, {trainable} trainable", out.display());
            Ok(())
        }
        Cmd::Devices => {
            let list = sta_tfm::gpu::list_adapters();
            if list.is_empty() {
                println!("no GPU adapters found (the CPU backend is always available: --device cpu)");
            }
            for a in list {
                println!("{a}");
            }
            Ok(())
        }
    }
}

fn print_table(dev: &Device, results: &[CaseResult]) {
    println!("device: {}", dev.name());
    println!("{:<16} {:<9} {:<52} {:>11} {:>11}  result", "kernel", "pass", "shape", "max abs err", "max rel err");
    for r in results {
        let pass = match r.pass {
            selftest::Pass::Forward => "forward",
            selftest::Pass::Backward => "backward",
        };
        println!(
            "{:<16} {:<9} {:<52} {:>11.3e} {:>11.3e}  {}",
            r.kernel,
            pass,
            r.shape,
            r.max_abs_err,
            r.max_rel_err,
            if r.ok { "PASS" } else { "FAIL" }
        );
        for m in &r.mismatches {
            println!("    {m}");
        }
    }
    let failed = results.iter().filter(|r| !r.ok).count();
    println!("{} passed, {} failed", results.len() - failed, failed);
}
