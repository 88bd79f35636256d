//! The `sta-tfm` command line: parse, call one library function, report.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use sta_tfm::io::tensors;
use sta_tfm::model::{run, LoadedModel};
use sta_tfm::selftest::{self, CaseResult};
use sta_tfm::Device;
use std::collections::HashMap;
use std::path::PathBuf;

// The CPU backend allocates a fresh buffer per op; glibc returns large blocks to
// the OS and every reuse then page-faults (38% of a forward pass in `perf`).
// mimalloc keeps them.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[derive(Parser)]
#[command(
    name = "sta-tfm",
    version,
    about = "Calibration-free multi-view 3D human pose lifting (STA-TFM) on WGSL compute kernels"
)]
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
    /// What motion files were found: clips, frames, fps, duration, joint mapping.
    Motions {
        /// Files or folders (searched recursively for .bvh and .amc).
        paths: Vec<PathBuf>,
        #[command(flatten)]
        load: LoadArgs,
    },
    /// Make a multi-view training dataset from 3D motion with the synthetic camera rig.
    Synth {
        /// Files or folders (searched recursively for .bvh and .amc).
        paths: Vec<PathBuf>,
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        load: LoadArgs,
        #[arg(long, default_value_t = 4)]
        views: usize,
        #[arg(long, default_value_t = 36)]
        window: usize,
        #[arg(long, default_value_t = 12)]
        stride: usize,
        /// Frame rate clips are resampled to.
        #[arg(long, default_value_t = 30.0)]
        rate: f64,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// 2D noise, a fraction of the body height in pixels (0.01 = 1%).
        #[arg(long, default_value_t = 0.01)]
        noise: f64,
        /// Keypoints dropped per view and frame, MIN-MAX.
        #[arg(long, default_value = "0-1")]
        kp_drop: String,
        #[arg(long, default_value_t = 0.25)]
        view_drop: f64,
        #[arg(long, default_value_t = 0.01)]
        flicker: f64,
        /// Split by subject (clip name before `_`) instead of by clip.
        #[arg(long)]
        split_by_subject: bool,
    },
    /// Train a model on a dataset made by `synth` (the paper's recipe as defaults).
    Train {
        /// dstformer (monocular backbone pretraining), sta-tfm or mpl.
        #[arg(long, default_value = "sta-tfm")]
        arch: String,
        #[arg(long, default_value = "small")]
        preset: String,
        #[arg(long)]
        data: PathBuf,
        /// Output folder: best.safetensors, latest.safetensors, log.jsonl, steps.csv, loss_curve.png.
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value_t = 5)]
        epochs: usize,
        #[arg(long, default_value_t = 16)]
        batch: usize,
        #[arg(long, default_value_t = 1e-4)]
        lr: f32,
        /// Weight of MPJVE in the loss; 0 gives the MPJPE-only ablation.
        #[arg(long = "lambda", default_value_t = 1.0)]
        lambda: f32,
        #[arg(long, default_value_t = 0.01)]
        weight_decay: f32,
        /// Gradient-norm clipping (0 disables).
        #[arg(long, default_value_t = 1.0)]
        clip: f32,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// DSTformer weights for STA-TFM's backbone (from `train --arch dstformer` or tools/convert_motionbert.py).
        #[arg(long)]
        backbone: Option<PathBuf>,
        /// Fine-tune the backbone instead of freezing it.
        #[arg(long)]
        finetune_backbone: bool,
        /// Start from a trained model of the same arch (its config and weights, a fresh optimizer).
        #[arg(long)]
        init: Option<PathBuf>,
        /// Continue from a checkpoint (its configuration is used).
        #[arg(long)]
        resume: Option<PathBuf>,
        /// Use at most this many training windows.
        #[arg(long)]
        max_train: Option<usize>,
        #[arg(long)]
        max_val: Option<usize>,
        /// STA-TFM with a frozen backbone: cache the backbone's output for every
        /// window once when it fits in this many GiB (0: run the backbone every step).
        #[arg(long, default_value_t = 8.0)]
        cache_gib: f64,
        /// f32, or mixed (f16 products in every matmul, f32 accumulation and
        /// master weights, dynamic loss scaling; a GPU with SHADER_F16 only).
        #[arg(long, default_value = "f32")]
        precision: String,
        /// Mixed precision: the initial loss scale.
        #[arg(long, default_value_t = 4096.0)]
        loss_scale: f32,
        #[arg(long)]
        device: Option<String>,
    },
    /// Evaluate a model and baselines on a dataset's held-out clips, as the paper's tables.
    Eval {
        /// A trained model (default, without --baselines: the shipped STA-TFM).
        #[arg(long)]
        weights: Option<PathBuf>,
        #[arg(long)]
        data: PathBuf,
        /// Cameras kept (of the rig's).
        #[arg(long, default_value_t = 4)]
        views: usize,
        /// ordered or random camera dropout.
        #[arg(long, default_value = "ordered")]
        drop: String,
        /// 2D noise as a fraction of body height (default: the dataset's).
        #[arg(long)]
        noise: Option<f64>,
        /// Keypoints dropped per view and frame, MIN-MAX (default: the dataset's).
        #[arg(long)]
        kp_drop: Option<String>,
        /// Window length (default: the dataset's).
        #[arg(long)]
        window: Option<usize>,
        /// Comma-separated: triangulation, mpl, mpl-sg.
        #[arg(long, default_value = "")]
        baselines: String,
        #[arg(long)]
        mpl_weights: Option<PathBuf>,
        /// Evaluate at most this many windows, evenly spaced (default: all).
        #[arg(long)]
        max_windows: Option<usize>,
        /// test or val.
        #[arg(long, default_value = "test")]
        split: String,
        #[arg(long)]
        json: bool,
        /// A PNG of a few test windows: ground truth and each method's aligned prediction.
        #[arg(long)]
        render: Option<PathBuf>,
        #[arg(long)]
        device: Option<String>,
    },
    /// Lift multi-view 2D keypoint files to 3D poses (no calibration needed).
    Infer {
        /// One per camera, in their order around the subject: a folder of OpenPose-layout or MMPose
        /// frame files, or an MMPose / COCO / AlphaPose / MediaPipe JSON or CSV file.
        #[arg(long = "view", required = true)]
        views: Vec<PathBuf>,
        #[arg(long, value_enum, ignore_case = true, default_value = "auto")]
        format: sta_tfm::infer::source::FileFormat,
        /// The keypoint set, where sizes collide (25: BODY_25 or BODY_25B) or a guess is wrong.
        #[arg(long, value_enum, ignore_case = true)]
        keypoints: Option<sta_tfm::infer::source::KeypointSet>,
        /// WIDTHxHEIGHT in pixels, for normalised coordinates without a stated size (MediaPipe),
        /// and with --refine for the principal point (the image centre).
        #[arg(long)]
        image_size: Option<sta_tfm::infer::source::ImageSize>,
        /// STA-TFM weights (default: the shipped model).
        #[arg(long)]
        weights: Option<PathBuf>,
        #[arg(long)]
        device: Option<String>,
        /// Output file: .json, .csv, .safetensors or .trc (OpenSim / Pose2Sim), or set --out-format.
        #[arg(long)]
        out: PathBuf,
        /// The output format, when the extension of --out does not say it.
        #[arg(long, value_enum)]
        out_format: Option<sta_tfm::infer::output::OutFormat>,
        /// Subject height in metres; poses are scaled so it is this tall
        /// (default: 1.7 m, and the report says it was assumed).
        #[arg(long)]
        height: Option<f32>,
        /// Add joint angles in degrees: columns in JSON and CSV; with a TRC,
        /// an OpenSim .mot file beside it (same name, .mot).
        #[arg(long)]
        angles: bool,
        /// Joint names in the output (default: pose2sim for TRC, h36m otherwise).
        #[arg(long, value_enum)]
        markers: Option<sta_tfm::infer::output::Markers>,
        /// Low-pass filter on the 3D, zero-phase: none, butterworth[:CUTOFF_HZ[:ORDER]]
        /// (default 6 Hz, order 4) or savgol[:WINDOW[:ORDER]] (default 9 frames, order 2).
        #[arg(long, default_value = "none")]
        filter: sta_tfm::infer::post::Filter,
        /// Fill gaps of up to this many frames without a pose by linear interpolation (0: none).
        #[arg(long, default_value_t = 0)]
        fill_gaps: usize,
        /// Also draw the result: OUT.gif (animated) or OUT.png (a strip of frames).
        #[arg(long)]
        render: Option<PathBuf>,
        /// Frame rate of the input videos, for the time axis (default: 30, with a warning).
        #[arg(long)]
        fps: Option<f64>,
        /// Estimate the cameras from the subject (at least two views) and write the 3D
        /// triangulated with them in their world (floor at z = 0, Z up, metres from --height),
        /// with the root trajectory; the report gives each camera's reprojection error.
        /// Pass --image-size for the principal point (else the keypoints' centre is assumed).
        #[arg(long)]
        refine: bool,
        /// With --refine: write the estimated cameras as a Pose2Sim Calib.toml.
        #[arg(long)]
        calib_out: Option<PathBuf>,
    },
    /// Run `infer` on the bundled real 4-camera sample with the shipped weights.
    Demo {
        /// Output folder.
        #[arg(long, default_value = "demo-out")]
        out: PathBuf,
        #[arg(long)]
        device: Option<String>,
    },
    /// Triangulate the bundled real sample with its calibration and compare with STA-TFM.
    CompareTriangulation {
        /// Views (default: the bundled sample's four cameras).
        #[arg(long = "view")]
        views: Vec<PathBuf>,
        /// Qualisys .qca.txt or Pose2Sim Calib.toml calibration (default: the bundled sample's).
        #[arg(long)]
        calib: Option<PathBuf>,
        #[arg(long)]
        weights: Option<PathBuf>,
        #[arg(long)]
        json: bool,
        #[arg(long)]
        device: Option<String>,
    },
    /// Rerun the paper's experiment grid on our data: markdown tables and plots.
    Experiments {
        /// JSON: {"data": DIR, "sta_tfm": W, "sta_tfm_mpjpe_only": W, "mpl": W, "dstformer": W, "windows": {"54": W}}.
        #[arg(long)]
        config: PathBuf,
        #[arg(long)]
        out: PathBuf,
        #[arg(long)]
        device: Option<String>,
    },
    /// Draw one sample of a dataset: each view's 2D input and the 3D target.
    RenderSample {
        dataset: PathBuf,
        #[arg(long, default_value_t = 0)]
        index: usize,
        /// train, val or test.
        #[arg(long, default_value = "train")]
        split: String,
        /// Frame of the window (default: the middle).
        #[arg(long)]
        frame: Option<usize>,
        #[arg(long)]
        out: PathBuf,
    },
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

/// How motion files are read.
#[derive(clap::Args, Clone, Debug)]
struct LoadArgs {
    /// Frame rate of files that store none (AMC) or to override a header; AMC defaults to CMU's 120 Hz.
    #[arg(long)]
    fps: Option<f64>,
    /// The .asf skeleton of .amc files (default: the .asf beside them with the longest matching name).
    #[arg(long)]
    asf: Option<PathBuf>,
    /// A JSON joint map from the 17 H36M names to the file's joint names.
    #[arg(long)]
    mapping: Option<PathBuf>,
    /// auto, m, cm, mm, inch, cmu, or metres per file unit.
    #[arg(long, default_value = "auto")]
    units: String,
}

impl LoadArgs {
    fn options(&self) -> Result<sta_tfm::data::motion::LoadOptions> {
        use sta_tfm::data::motion::{JointMap, LoadOptions, Units};
        Ok(LoadOptions {
            fps: self.fps,
            asf: self.asf.clone(),
            mapping: self.mapping.as_deref().map(JointMap::read).transpose()?,
            units: Units::parse(&self.units)?,
            ..Default::default()
        })
    }
}

fn parse_range(s: &str) -> Result<(usize, usize)> {
    let (a, b) = s.split_once('-').unwrap_or((s, s));
    let (a, b): (usize, usize) = (
        a.trim()
            .parse()
            .with_context(|| format!("range {s:?}: expected MIN-MAX"))?,
        b.trim()
            .parse()
            .with_context(|| format!("range {s:?}: expected MIN-MAX"))?,
    );
    anyhow::ensure!(a <= b, "range {s:?}: MIN is larger than MAX");
    Ok((a, b))
}

fn open_device(choice: Option<&str>) -> Result<Device> {
    open_device_for(choice, false)
}

/// `check_kernels`: prefer any GPU adapter (selftest); otherwise prefer real GPUs over the CPU backend.
fn open_device_for(choice: Option<&str>, check_kernels: bool) -> Result<Device> {
    match choice {
        Some(c) => Device::from_choice(c).with_context(|| format!("--device {c}")),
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

fn main() {
    // Ctrl-C / SIGTERM: remove the unfinished output files before exiting.
    if let Err(e) = sta_tfm::io::atomic::cleanup_on_signal() {
        eprintln!("note: {e}");
    }
    if let Err(e) = run(Cli::parse()) {
        eprintln!("error: {e:#}");
        std::process::exit(2);
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.cmd {
        Cmd::Selftest {
            device,
            kernel,
            json,
        } => {
            let dev = open_device_for(device.as_deref(), true)?;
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
        Cmd::Inspect {
            weights: path,
            brief,
        } => {
            let m = LoadedModel::load(&path, &Device::Cpu)?;
            print!("{}", run::describe(&m, !brief));
            Ok(())
        }
        Cmd::Forward {
            weights: wpath,
            input,
            output,
            device,
        } => {
            let dev = open_device(device.as_deref())?;
            let m = LoadedModel::load(&wpath, &dev)?;
            let inputs = tensors::read(&input)?;
            let outs = run::forward(&m, &inputs, &input)?;
            let refs: Vec<(String, Vec<usize>, &[f32])> = outs
                .iter()
                .map(|(n, s, d)| (n.clone(), s.clone(), d.as_slice()))
                .collect();
            let meta = HashMap::from([
                ("arch".to_string(), m.arch().to_string()),
                ("device".to_string(), dev.name()),
            ]);
            tensors::write(&output, &refs, &meta)?;
            for (n, s, _) in &outs {
                println!("{n}: {s:?}");
            }
            println!("wrote {} on {}", output.display(), dev.name());
            Ok(())
        }
        Cmd::Init {
            arch,
            preset,
            seed,
            out,
        } => {
            let m = LoadedModel::init(&arch, &preset, &Device::Cpu, seed)?;
            let extra = HashMap::from([
                ("preset".to_string(), preset.clone()),
                ("seed".to_string(), seed.to_string()),
            ]);
            m.save(&out, &extra)?;
            let (total, trainable) = m.store.counts();
            println!("wrote {} ({arch}, preset {preset}, seed {seed}): {total} parameters, {trainable} trainable", out.display());
            Ok(())
        }
        Cmd::Motions { paths, load } => {
            anyhow::ensure!(!paths.is_empty(), "name at least one motion file or folder");
            let clips = sta_tfm::data::motion::load_paths(&paths, &load.options()?)?;
            print!("{}", sta_tfm::data::tools::summary(&clips));
            Ok(())
        }
        Cmd::Synth {
            paths,
            out,
            load,
            views,
            window,
            stride,
            rate,
            seed,
            noise,
            kp_drop,
            view_drop,
            flicker,
            split_by_subject,
        } => {
            anyhow::ensure!(!paths.is_empty(), "name at least one motion file or folder");
            anyhow::ensure!(
                views >= 1 && window >= 2 && stride >= 1,
                "need --views >= 1, --window >= 2, --stride >= 1"
            );
            anyhow::ensure!(
                (0.0..=1.0).contains(&view_drop) && (0.0..=1.0).contains(&flicker),
                "--view-drop and --flicker are probabilities"
            );
            let rig = sta_tfm::data::rig::RigConfig {
                views,
                window,
                stride,
                fps: rate,
                seed,
                noise,
                kp_drop: parse_range(&kp_drop)?,
                view_drop,
                flicker,
                ..Default::default()
            };
            rig.validate()?;
            let split = sta_tfm::data::dataset::SplitConfig {
                by_subject: split_by_subject,
                seed,
                ..Default::default()
            };
            let m = sta_tfm::data::tools::synth(&paths, &load.options()?, &rig, &split, &out)?;
            for (s, n) in &m.windows {
                println!(
                    "{:>5}: {n} windows of {window} frames x {views} views",
                    s.name()
                );
            }
            println!("wrote {} ({} clips)", out.display(), m.clips.len());
            Ok(())
        }
        Cmd::Train {
            arch,
            preset,
            data,
            out,
            epochs,
            batch,
            lr,
            lambda,
            weight_decay,
            clip,
            seed,
            backbone,
            finetune_backbone,
            init,
            resume,
            max_train,
            max_val,
            cache_gib,
            precision,
            loss_scale,
            device,
        } => {
            use sta_tfm::train::run::{train, TrainConfig};
            let dev = open_device(device.as_deref())?;
            let ds = sta_tfm::data::dataset::Dataset::open(&data)?;
            anyhow::ensure!(
                epochs >= 1 && batch >= 1,
                "--epochs and --batch must be at least 1"
            );
            let cfg = TrainConfig {
                arch,
                preset,
                epochs,
                batch,
                lr,
                lambda,
                weight_decay,
                clip: (clip > 0.0).then_some(clip),
                seed,
                backbone,
                finetune_backbone,
                max_train,
                max_val,
                cache_backbone_gib: cache_gib,
                precision: sta_tfm::train::run::Precision::parse(&precision)?,
                loss_scale,
                init,
                ..Default::default()
            };
            eprintln!(
                "training {} ({}) on {} with {}",
                cfg.arch,
                cfg.preset,
                data.display(),
                dev.name()
            );
            let r = train(&cfg, &ds, &out, &dev, resume.as_deref(), None)?;
            if let Some(l) = r.log.last() {
                println!(
                    "final: train loss {:.4}, val P-MPJPE {:.1} mm",
                    l.train_loss, l.val_p_mpjpe_mm
                );
            }
            println!(
                "best: {}\nlatest: {}\nlog: {}",
                r.best.display(),
                r.latest.display(),
                out.join("log.jsonl").display()
            );
            Ok(())
        }
        Cmd::Eval {
            weights,
            data,
            views,
            drop,
            noise,
            kp_drop,
            window,
            baselines,
            mpl_weights,
            split,
            json,
            render,
            device,
            max_windows,
        } => {
            use sta_tfm::eval::run::{self as ev, Condition, Drop, EvalRequest};
            if let Some(n) = noise {
                anyhow::ensure!(
                    n.is_finite() && (0.0..=1.0).contains(&n),
                    "--noise {n}: a fraction of the body height in [0, 1]"
                );
            }
            let dev = open_device(device.as_deref())?;
            let ds = sta_tfm::data::dataset::Dataset::open(&data)?;
            let baselines: Vec<String> = baselines
                .split(',')
                .map(|s| s.trim().to_string())
                .filter(|s| !s.is_empty())
                .collect();
            let weights = match (weights, baselines.is_empty()) {
                (Some(w), _) => Some(w),
                (None, true) => Some(sta_tfm::model::registry::require_default_weights()?),
                (None, false) => None,
            };
            let drop = match drop.as_str() {
                "ordered" => Drop::Ordered,
                "random" => Drop::Random,
                o => anyhow::bail!("--drop {o}: ordered or random"),
            };
            let split = match split.as_str() {
                "test" => sta_tfm::data::dataset::Split::Test,
                "val" => sta_tfm::data::dataset::Split::Val,
                o => anyhow::bail!("--split {o}: test or val"),
            };
            let condition = Condition {
                views,
                drop,
                noise,
                kp_drop: kp_drop.as_deref().map(parse_range).transpose()?,
                window,
                max_windows,
                ..Default::default()
            };
            let rows = ev::evaluate_with(
                &ds,
                &EvalRequest {
                    weights,
                    mpl_weights,
                    baselines,
                    condition,
                    split,
                },
                &dev,
                render.as_deref(),
            )?;
            if json {
                println!("{}", serde_json::to_string_pretty(&ev::to_json(&rows))?);
            } else {
                print!("{}", ev::table(&rows));
            }
            if let Some(r) = render {
                eprintln!("wrote {}", r.display());
            }
            Ok(())
        }
        Cmd::Infer {
            views,
            format,
            keypoints,
            image_size,
            weights,
            device,
            out,
            out_format,
            height,
            angles,
            markers,
            filter,
            fill_gaps,
            render,
            fps,
            refine,
            calib_out,
        } => {
            let dev = open_device(device.as_deref())?;
            let req = sta_tfm::infer::InferRequest {
                views,
                source: sta_tfm::infer::source::Options {
                    format,
                    keypoints,
                    image_size,
                },
                weights,
                out,
                out_format,
                height,
                angles,
                render,
                fps,
                markers,
                filter,
                fill_gaps,
                refine,
                calib_out,
            };
            let report = sta_tfm::infer::run(&req, &dev)?;
            print!("{report}");
            Ok(())
        }
        Cmd::Demo { out, device } => {
            let dev = open_device(device.as_deref())?;
            let report = sta_tfm::infer::demo(&out, &dev)?;
            print!("{report}");
            Ok(())
        }
        Cmd::CompareTriangulation {
            views,
            calib,
            weights,
            json,
            device,
        } => {
            let dev = open_device(device.as_deref())?;
            let data = sta_tfm::infer::demo_data();
            let views = if views.is_empty() {
                let d = data
                    .clone()
                    .context("no bundled sample (examples/data/pose2sim)")?;
                (1..=4).map(|i| d.join(format!("cam0{i}_json"))).collect()
            } else {
                views
            };
            let calib = match calib {
                Some(c) => c,
                None => data.context("no bundled sample")?.join("Calib.qca.txt"),
            };
            let (c, r) =
                sta_tfm::infer::compare_triangulation(&views, &calib, weights.as_deref(), &dev)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&c)?);
            } else {
                print!("{r}");
            }
            Ok(())
        }
        Cmd::Experiments {
            config,
            out,
            device,
        } => {
            let dev = open_device(device.as_deref())?;
            let md = sta_tfm::eval::experiments::run_grid(&config, &out, &dev)?;
            print!("{md}");
            println!("wrote {}", out.join("RESULTS.md").display());
            Ok(())
        }
        Cmd::RenderSample {
            dataset,
            index,
            split,
            frame,
            out,
        } => {
            use sta_tfm::data::dataset::{Dataset, Split};
            let split = match split.as_str() {
                "train" => Split::Train,
                "val" => Split::Val,
                "test" => Split::Test,
                o => anyhow::bail!("--split {o}: train, val or test"),
            };
            let ds = Dataset::open(&dataset)?;
            sta_tfm::data::tools::render_sample(&ds, split, index, frame, &out)?;
            println!("wrote {}", out.display());
            Ok(())
        }
        Cmd::Devices => {
            let list = sta_tfm::gpu::list_adapters();
            if list.is_empty() {
                println!(
                    "no GPU adapters found (the CPU backend is always available: --device cpu)"
                );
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
    println!(
        "{:<16} {:<9} {:<52} {:>11} {:>11}  result",
        "kernel", "pass", "shape", "max abs err", "max rel err"
    );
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
