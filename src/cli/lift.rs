//! Lifting: `demo`, `infer`, `batch`, `compare-triangulation`.

use super::{DeviceArgs, Report};
use crate::error::{Error, Result};
use crate::infer::batch::{self, Batch};
use crate::infer::output::{self, Markers, OutFormat};
use crate::infer::post::Filter;
use crate::infer::source::{self, FileFormat, ImageSize, KeypointSet};
use crate::infer::{self, InferRequest, Model, TestTime};
use clap::Args;
use std::path::PathBuf;

/// `--height`: metres, within [`output::HEIGHT_RANGE_M`].
fn height(s: &str) -> std::result::Result<f32, String> {
    let h: f32 = s.parse().map_err(|_| format!("{s:?} is not a number"))?;
    if output::HEIGHT_RANGE_M.contains(&h) {
        Ok(h)
    } else {
        Err(format!(
            "{s}: expected a subject height in metres ({} to {})",
            output::HEIGHT_RANGE_M.start(),
            output::HEIGHT_RANGE_M.end()
        ))
    }
}

#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Output folder (poses.json, poses.gif).
    #[arg(long, default_value = "demo-out")]
    pub out: PathBuf,
    #[command(flatten)]
    pub device: DeviceArgs,
}

impl DemoArgs {
    /// # Errors
    /// As `infer`, or when the bundled sample or the shipped weights are missing.
    pub fn run(self) -> Result<Report> {
        let dev = self.device.open()?;
        Ok(infer::demo(&self.out, &dev)?.into())
    }
}

#[derive(Args, Debug)]
pub struct InferArgs {
    /// One per camera: a folder of OpenPose-layout or MMPose frame files, or an MMPose / COCO /
    /// AlphaPose / MediaPipe JSON or CSV file. Any order for a model with shared view slots (the
    /// default); a per-slot model (the paper-rig one) wants them in their order around the subject.
    #[arg(long = "view", required = true, value_name = "PATH")]
    pub views: Vec<PathBuf>,
    /// The views' file format.
    #[arg(long, value_enum, ignore_case = true, default_value = "auto")]
    pub format: FileFormat,
    /// The keypoint set, where sizes collide (25: BODY_25 or BODY_25B) or a guess is wrong.
    #[arg(long, value_enum, ignore_case = true)]
    pub keypoints: Option<KeypointSet>,
    /// WIDTHxHEIGHT in pixels, for normalised coordinates without a stated size (MediaPipe),
    /// and with --refine for the principal point (the image centre).
    #[arg(long)]
    pub image_size: Option<ImageSize>,
    /// STA-TFM weights (default: $STA_TFM_WEIGHTS, else the shipped model).
    #[arg(long)]
    pub weights: Option<PathBuf>,
    #[command(flatten)]
    pub device: DeviceArgs,
    /// Output file: .json, .csv, .safetensors or .trc (OpenSim / Pose2Sim), or set --out-format.
    #[arg(long)]
    pub out: PathBuf,
    /// The output format, when the extension of --out does not say it.
    #[arg(long, value_enum)]
    pub out_format: Option<OutFormat>,
    /// Subject height in metres; poses are scaled so it is this tall
    /// (default: 1.7 m, and the report says it was assumed).
    #[arg(long, value_name = "METRES", value_parser = height)]
    pub height: Option<f32>,
    /// Add joint angles in degrees: columns in JSON and CSV; with a TRC,
    /// an OpenSim .mot file beside it (same name, .mot).
    #[arg(long)]
    pub angles: bool,
    /// Joint names in the output (default: pose2sim for TRC, h36m otherwise).
    #[arg(long, value_enum)]
    pub markers: Option<Markers>,
    /// Low-pass filter on the 3D, zero-phase: none, butterworth[:CUTOFF_HZ[:ORDER]]
    /// (default 6 Hz, order 4) or savgol[:WINDOW[:ORDER]] (default 9 frames, order 2).
    #[arg(long, default_value = "none")]
    pub filter: Filter,
    /// Fill gaps of up to this many frames without a pose by linear interpolation (0: none).
    #[arg(long, default_value_t = 0, value_name = "FRAMES")]
    pub fill_gaps: usize,
    /// Also draw the result: OUT.gif (animated) or OUT.png (a strip of frames).
    #[arg(long)]
    pub render: Option<PathBuf>,
    /// Frame rate of the input videos, for the time axis (default: 30, with a warning).
    #[arg(long, value_parser = super::positive)]
    pub fps: Option<f64>,
    /// Estimate the cameras from the subject (at least two views) and write the 3D
    /// triangulated with them in their world (floor at z = 0, Z up; in TRC y = 0, Y up;
    /// metres from --height), with the root trajectory; the report gives each camera's
    /// reprojection error.
    /// Pass --image-size for the principal point (else the keypoints' centre is assumed),
    /// or --principal-point where it is known.
    #[arg(long)]
    pub refine: bool,
    /// With --refine: write the estimated cameras as a Pose2Sim Calib.toml.
    #[arg(long, value_name = "FILE")]
    pub calib_out: Option<PathBuf>,
    /// With --refine: a view's principal point in pixels, e.g. 962.5,538 (from a calibration
    /// of the intrinsics: a camera matrix's cx, cy); repeat it once per view in --view
    /// order, or give it once for every view (default: the centre of --image-size).
    #[arg(
        long = "principal-point",
        value_name = "CX,CY",
        allow_hyphen_values = true
    )]
    pub principal_points: Vec<String>,
    /// With --refine: how far each camera's focal length may stray from the others', a
    /// relative standard deviation (default 0.03, for cameras of one model); 0 for cameras
    /// of different models or zoom settings.
    #[arg(
        long,
        value_name = "SIGMA",
        value_parser = super::non_negative,
        allow_hyphen_values = true
    )]
    pub focal_tie: Option<f64>,
    /// plain: one pass on the 2D as given; flip: also lift the mirror image (every view
    /// flipped, left and right swapped) and average it back in (twice the model time).
    #[arg(long, value_enum, default_value = "flip")]
    pub test_time: TestTime,
}

/// `--principal-point` values as (x, y) pixels.
///
/// # Errors
/// Naming the flag, which of the values and what was expected.
fn parse_principal_points(given: &[String]) -> Result<Vec<(f64, f64)>> {
    given
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let number = |v: &str| v.trim().parse::<f64>().ok().filter(|x| x.is_finite());
            s.split_once(',')
                .and_then(|(x, y)| Some((number(x)?, number(y)?)))
                .ok_or_else(|| {
                    Error::Invalid(format!(
                        "--principal-point {} of {} ({s:?}): expected CX,CY in pixels, two numbers and a comma, e.g. 962.5,538",
                        i + 1,
                        given.len()
                    ))
                })
        })
        .collect()
}

impl InferArgs {
    /// The library request these options describe.
    ///
    /// # Errors
    /// For a malformed `--principal-point`.
    pub fn request(&self) -> Result<InferRequest> {
        Ok(InferRequest {
            views: self.views.clone(),
            source: source::Options {
                format: self.format,
                keypoints: self.keypoints,
                image_size: self.image_size,
            },
            weights: self.weights.clone(),
            out: self.out.clone(),
            out_format: self.out_format,
            height: self.height,
            angles: self.angles,
            render: self.render.clone(),
            fps: self.fps,
            markers: self.markers,
            filter: self.filter,
            fill_gaps: self.fill_gaps,
            refine: self.refine,
            calib_out: self.calib_out.clone(),
            principal_points: parse_principal_points(&self.principal_points)?,
            focal_tie: self.focal_tie,
            test_time: self.test_time,
        })
    }

    /// # Errors
    /// On unreadable input, a missing model, or write failures.
    pub fn run(self) -> Result<Report> {
        let req = self.request()?;
        let dev = self.device.open()?;
        Ok(infer::run(&req, &dev)?.into())
    }
}

#[derive(Args, Debug)]
pub struct BatchArgs {
    /// The trials: a TOML file with [defaults] and one [[trial]] table per trial (examples/batch.toml).
    pub config: PathBuf,
    /// The folder of the trial folders (default: the file's `out`, else NAME-out beside it).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// plain: one pass on the 2D as given; flip: also lift the mirror image (every view
    /// flipped, left and right swapped) and average it back in (twice the model time).
    #[arg(long, value_enum, default_value = "flip")]
    pub test_time: TestTime,
    #[command(flatten)]
    pub device: DeviceArgs,
}

impl BatchArgs {
    /// Run every trial; the report fails when any trial did.
    ///
    /// # Errors
    /// When the file is unreadable or invalid, or the model cannot be loaded.
    pub fn run(self) -> Result<Report> {
        let mut b = Batch::read(&self.config)?;
        if let Some(out) = &self.out {
            for (name, req) in &mut b.trials {
                let file = req.out.file_name().map(PathBuf::from).unwrap_or_default();
                req.out = out.join(name.as_str()).join(file);
                if let Some(r) = &mut req.render {
                    let file = r.file_name().map(PathBuf::from).unwrap_or_default();
                    *r = out.join(name.as_str()).join(file);
                }
            }
            b.out = out.clone();
        }
        let dev = self.device.open()?;
        let model = match &b.weights {
            Some(w) => Model::load(w, &dev)?,
            None => Model::load_default(&dev)?,
        }
        .with_test_time(self.test_time);
        let n = b.trials.len();
        let mut warnings = Vec::new();
        let results = b.run(&model, &mut |i, r| {
            // One line per trial as it ends, so a long batch shows where it is.
            match &r.outcome {
                Ok(rep) => {
                    eprintln!(
                        "[{}/{n}] {}: {} frames, {:.1} s",
                        i + 1,
                        r.name,
                        rep.frames,
                        r.seconds
                    );
                    warnings.extend(rep.warnings.iter().map(|w| format!("{}: {w}", r.name)));
                }
                Err(e) => eprintln!("[{}/{n}] {}: failed: {e}", i + 1, r.name),
            }
        })?;
        let table = batch::summary(&results);
        let summary_file = b.out.join("summary.txt");
        crate::io::atomic::write_atomic(&summary_file, table.as_bytes())?;
        Ok(Report {
            text: format!("{table}wrote {}\n", summary_file.display()),
            warnings,
            failed: results.iter().any(|r| !r.ok()),
        })
    }
}

#[derive(Args, Debug)]
pub struct CompareArgs {
    /// Views (default: the bundled sample's four cameras).
    #[arg(long = "view", value_name = "PATH")]
    pub views: Vec<PathBuf>,
    /// Qualisys .qca.txt or Pose2Sim Calib.toml calibration (default: the bundled sample's).
    #[arg(long)]
    pub calib: Option<PathBuf>,
    /// STA-TFM weights (default: $STA_TFM_WEIGHTS, else the shipped model).
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// Print the comparison as JSON.
    #[arg(long)]
    pub json: bool,
    /// plain: one pass on the 2D as given; flip: also lift the mirror image (every view
    /// flipped, left and right swapped) and average it back in (twice the model time).
    #[arg(long, value_enum, default_value = "flip")]
    pub test_time: TestTime,

    #[command(flatten)]
    pub device: DeviceArgs,
}

impl CompareArgs {
    /// # Errors
    /// On unreadable input or a missing model.
    pub fn run(self) -> Result<Report> {
        let dev = self.device.open()?;
        let data = infer::demo_data();
        let no_sample = || {
            Error::Invalid(
                "no bundled sample (examples/data/pose2sim): pass --view and --calib".into(),
            )
        };
        let views = if self.views.is_empty() {
            let d = data.clone().ok_or_else(no_sample)?;
            (1..=4).map(|i| d.join(format!("cam0{i}_json"))).collect()
        } else {
            self.views
        };
        let calib = match self.calib {
            Some(c) => c,
            None => data.ok_or_else(no_sample)?.join("Calib.qca.txt"),
        };
        let (c, r) = infer::compare_triangulation(
            &views,
            &calib,
            self.weights.as_deref(),
            self.test_time,
            &dev,
        )?;
        let text = if self.json {
            serde_json::to_string_pretty(&c).unwrap_or_default() + "\n"
        } else {
            r
        };
        Ok(text.into())
    }
}
