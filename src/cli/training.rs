//! Data, training and evaluation: `motions`, `synth`, `render-sample`,
//! `train`, `eval`, `experiments`.

use super::{at_least, count_range, non_negative, positive, probability, DeviceArgs, Report};
use crate::data::augment::{self, AugmentConfig, Rotation};
use crate::data::dataset::{Dataset, Split, SplitBy, SplitChoice, SplitConfig};
use crate::data::motion::{self, JointMap, LoadOptions, Units};
use crate::data::rig::{self, detector, DetectorErrors, DetectorPreset, RigChoice, RigConfig};
use crate::error::Result;
use crate::eval::run::{self as ev, Baseline, Condition, EvalRequest, ViewDrop};
use crate::infer::validation::{self, RealSample, SampleSpec};
use crate::model::registry;
use crate::model::test_time::TestTime;
use crate::train::cache::CachePrecision;
use crate::train::run::{
    train_with_checks, InputConfidence, MidEpoch, Precision, RunBudget, Skip2d, TargetYaw,
    TrainConfig, ViewOrder, ViewSlots,
};
use crate::train::select::{EpochCheck, SelectBy};
use clap::Args;
use std::fmt::Write;
use std::path::PathBuf;

/// A frame rate: finite, in (0, [`motion::MAX_FPS`]].
fn frame_rate(s: &str) -> std::result::Result<f64, String> {
    let f: f64 = s.parse().map_err(|_| format!("{s:?} is not a number"))?;
    motion::check_fps("frame rate", f).map_err(|e| e.to_string())
}

fn positive_f32(s: &str) -> std::result::Result<f32, String> {
    positive(s).map(|v| v as f32)
}

fn non_negative_f32(s: &str) -> std::result::Result<f32, String> {
    non_negative(s).map(|v| v as f32)
}

fn positive_minutes(s: &str) -> std::result::Result<f64, String> {
    match non_negative(s)? {
        m if m > 0.0 => Ok(m),
        _ => Err(format!("{s}: expected minutes above 0")),
    }
}

/// How motion files are read.
#[derive(Args, Clone, Debug)]
pub struct LoadArgs {
    /// Frame rate of files that store none (AMC) or to override a header; AMC defaults to CMU's 120 Hz.
    #[arg(long, value_name = "HZ", value_parser = frame_rate)]
    pub fps: Option<f64>,
    /// The .asf skeleton of .amc files (default: the .asf beside them with the longest matching name).
    #[arg(long)]
    pub asf: Option<PathBuf>,
    /// A JSON joint map from the 17 H36M names to the file's joint names.
    #[arg(long)]
    pub mapping: Option<PathBuf>,
    /// Units of the file's positions: auto (guessed from the standing height), m, cm, mm, inch,
    /// cmu (CMU/Acclaim: 1/0.45 inch), or a number of metres per file unit.
    #[arg(long, default_value = "auto", value_name = "UNITS")]
    pub units: Units,
}

impl LoadArgs {
    fn options(&self) -> Result<LoadOptions> {
        Ok(LoadOptions {
            fps: self.fps,
            asf: self.asf.clone(),
            mapping: self.mapping.as_deref().map(JointMap::read).transpose()?,
            units: self.units,
            ..Default::default()
        })
    }
}

#[derive(Args, Debug)]
pub struct MotionsArgs {
    /// Motion files (.bvh, .amc, DeepMimic .txt, .csv, .safetensors) or folders (searched recursively for .bvh, .amc, .txt).
    #[arg(required = true)]
    pub paths: Vec<PathBuf>,
    #[command(flatten)]
    pub load: LoadArgs,
}

impl MotionsArgs {
    /// # Errors
    /// When a file cannot be read or mapped.
    pub fn run(self) -> Result<Report> {
        let clips = motion::load_paths(&self.paths, &self.load.options()?)?;
        Ok(super::data_tools::summary(&clips).into())
    }
}

/// `synth`'s detector model: a preset and one flag per term.
#[derive(Args, Debug)]
pub struct DetectorArgs {
    /// Detector-like 2D errors on top of the noise: measured (the bundled real sample's, see
    /// docs/RESULTS.md) or none (the paper's). The flags below change one term each.
    #[arg(long, value_enum, default_value_t = DetectorPreset::Measured)]
    pub detector: DetectorPreset,
    /// Noise multiplier per joint: uniform, measured (OpenPose on the bundled sample) or 17
    /// comma-separated numbers in H36M order.
    #[arg(long, value_name = "SCALES", value_parser = joint_scale)]
    pub joint_scale: Option<JointScale>,
    /// AR(1) coefficient of each keypoint's noise from frame to frame (temporally correlated jitter).
    #[arg(long, value_name = "RHO", value_parser = probability)]
    pub jitter_corr: Option<f64>,
    /// Probability that a keypoint is an outlier (heavy tails).
    #[arg(long, value_name = "P", value_parser = probability)]
    pub outlier_rate: Option<f64>,
    /// An outlier's error per coordinate, a fraction of the body height.
    #[arg(long, value_name = "FRACTION", value_parser = non_negative)]
    pub outlier_scale: Option<f64>,
    /// Weight in [0, 1] of a keypoint's error in its confidence (confidence falls as the error grows).
    #[arg(long, value_name = "W", value_parser = probability)]
    pub confidence_error: Option<f64>,
    /// Probability per view, joint and frame that a run of missed keypoints (confidence 0) starts.
    #[arg(long, value_name = "P", value_parser = probability)]
    pub miss_rate: Option<f64>,
    /// Frames a run of misses lasts, MIN-MAX.
    #[arg(long, value_name = "MIN-MAX", value_parser = count_range)]
    pub miss_frames: Option<(usize, usize)>,
    /// Probability per view and frame that a run of left/right label swaps of the whole view starts.
    #[arg(long, value_name = "P", value_parser = probability)]
    pub swap_rate: Option<f64>,
    /// Frames a run of swaps lasts, MIN-MAX.
    #[arg(long, value_name = "MIN-MAX", value_parser = count_range)]
    pub swap_frames: Option<(usize, usize)>,
}

#[derive(Args, Debug)]
pub struct SynthArgs {
    /// Motion files (.bvh, .amc, DeepMimic .txt, .csv, .safetensors) or folders (searched recursively for .bvh, .amc, .txt).
    #[arg(required = true)]
    pub paths: Vec<PathBuf>,
    /// The dataset folder to write (manifest and shards).
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub load: LoadArgs,
    /// The camera rig: wide (real studios: per camera distance 2-8 m, height 0.1-2.5 m aimed at
    /// the subject, irregular azimuths at least 30 degrees apart or subsets of a ring, webcam,
    /// phone and machine-vision lenses, portrait and landscape, mixed resolutions), paper (cameras
    /// evenly around the subject, one distance, height and lens) or calib:FILE (the cameras of a
    /// Qualisys .qca.txt or Pose2Sim Calib.toml, exactly, distortion ignored; the world axis
    /// nearest the cameras' mean image-up is vertical, the floor passes through the origin; the
    /// subject's root stands on the vertical through the least-squares closest point to all
    /// optical axes, at the clip's own root height in each frame, turned by --rotation).
    #[arg(long, default_value = "wide", value_name = "wide|paper|calib:FILE", value_parser = RigChoice::parse)]
    pub rig: RigChoice,
    /// Cameras of the rig, placed around the subject [default: 4; with calib:FILE the file's
    /// count, the only value allowed].
    #[arg(long, value_parser = at_least(1).range(1..=rig::MAX_VIEWS as u64))]
    pub views: Option<usize>,
    /// Frames per training window.
    #[arg(long, default_value_t = 36, value_parser = at_least(2).range(2..=rig::MAX_WINDOW as u64))]
    pub window: usize,
    /// Frames between the starts of consecutive windows.
    #[arg(long, default_value_t = 12, value_parser = at_least(1))]
    pub stride: usize,
    /// Frame rate clips are resampled to.
    #[arg(long, default_value_t = 30.0, value_name = "HZ", value_parser = frame_rate)]
    pub rate: f64,
    /// Seed of the cameras, noise and dropout, and of the split.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// 2D noise, a fraction of the body height in pixels (0.01 = 1%) [default: the preset's, 0.01].
    #[arg(long, value_parser = probability)]
    pub noise: Option<f64>,
    /// Keypoints dropped per view and frame, MIN-MAX [default: the preset's, 0-1].
    #[arg(long, value_name = "MIN-MAX", value_parser = count_range)]
    pub kp_drop: Option<(usize, usize)>,
    /// Probability that a view is dropped from a window [default: the preset's, 0.25].
    #[arg(long, value_parser = probability)]
    pub view_drop: Option<f64>,
    /// Probability that a view is missing in a single frame (detector flicker) [default: the preset's, 0.01].
    #[arg(long, value_parser = probability)]
    pub flicker: Option<f64>,
    /// Confidence range of visible keypoints, MIN-MAX [default: the preset's, wide 0.3-1, paper 0.6-1].
    #[arg(long, value_name = "MIN-MAX", value_parser = unit_range)]
    pub confidence: Option<(f64, f64)>,
    #[command(flatten)]
    pub detector: Box<DetectorArgs>,
    /// What the train / val / test split keeps apart: subject (the default: no person in two
    /// splits, so validation and test are on people never trained on; CMU's subject is the number
    /// before `_` in `02_01`, every DeepMimic clip is one retargeted subject, other names the
    /// text before their first `_`) or clip (the paper's split).
    #[arg(long, value_enum, default_value_t = SplitBy::Subject)]
    pub split_by: SplitBy,
    /// The same as `--split-by subject` (the default).
    #[arg(long, conflicts_with = "split_by")]
    pub split_by_subject: bool,
    /// Augmented copies of each training clip beside the clip itself, each mirrored with
    /// probability --mirror, played at a speed from --speed, and seen by cameras and from a
    /// heading of its own (validation and test clips are never augmented). The default
    /// model was trained with 5 (datasets before the evening of 2026-12-23 had 1).
    #[arg(long, default_value_t = 5, value_parser = at_least(0).range(0..=augment::MAX_COPIES as u64))]
    pub copies: usize,
    /// Probability that a copy is mirrored left/right (the world reflected, left and right joints exchanged).
    #[arg(long, default_value_t = 0.5, value_parser = probability)]
    pub mirror: f64,
    /// A copy's speed factor, log-uniform in MIN-MAX (time resampling: 1.25 = a quarter faster).
    #[arg(long, default_value = "0.8-1.25", value_name = "MIN-MAX", value_parser = speed_range)]
    pub speed: (f64, f64),
    /// Proportions of each copy: every bone group (hip width, thigh, shin, lower and upper torso,
    /// neck, head, shoulder width, upper arm, forearm) scaled by a factor log-uniform in
    /// [1/(1+A), 1+A], the same left and right, the floor kept (0: as recorded; datasets
    /// before 2026-12-23 had 0). Teaches the model to read a subject's proportions from the 2D
    /// instead of assuming the training subjects'; the default model was trained with 0.15.
    #[arg(long, default_value_t = 0.15, value_name = "A", value_parser = bone_spread)]
    pub bones: f64,
    /// Limb swings of each copy: every leg and arm, with probability 1/2, turned about its hip
    /// or shoulder by an angle rising from 0 to an amplitude uniform in [0, DEG] degrees and
    /// back (period 1-4 s of the recorded motion, before --speed), about a random axis in the body's frame that carries the hanging
    /// limb away from the body (abduction, flexion, twist); bone lengths kept. Raised and
    /// spread legs and arms are rare in recorded motion. The default model was trained with 75
    /// (0: none, as the datasets before the evening of 2026-12-23).
    #[arg(long, default_value_t = 75.0, value_name = "DEG", value_parser = limb_swing)]
    pub limbs: f64,
    /// Limb holds: the probability P that a swung limb holds its amplitude for the whole copy
    /// (a constant turn: arms held out or raised, a leg lifted or bent) instead of swinging.
    /// Held poses (a static calibration trial's arms out, a balance) are rare in recorded motion,
    /// and a swing passes through them for a moment only (0: none, as every dataset before).
    #[arg(long, default_value_t = 0.0, value_name = "P", value_parser = super::probability)]
    pub holds: f64,
    /// Joint sites of each copy, as a fraction F of the full ranges: the nose moved forward by
    /// up to 1.2 head lengths, the head top by up to 0.6, the thorax up the trunk by up to 0.25
    /// trunk lengths, the pelvis and hips by up to 0.15, the spine up to all the way onto the
    /// pelvis-thorax midpoint, each uniform in [0, F x range] per copy, the targets moved with
    /// them. Motion capture and 2D detectors put these joints in different places (a mocap
    /// "nose" is the head's pivot, a detector's the nose tip); the model learns to lift the
    /// points it is given. The default model was trained with 1 (0: none, as the datasets
    /// before 2026-12-24).
    #[arg(long, default_value_t = 1.0, value_name = "F", value_parser = site_fraction)]
    pub sites: f64,
    /// The subject's heading relative to the cameras: random (drawn per clip and copy) or off (as recorded).
    #[arg(long, value_enum, default_value_t = Rotation::Random)]
    pub rotation: Rotation,
}

/// A number within [0, `max`]; `what` says what the range means when it is not.
fn number_up_to(s: &str, max: f64, what: &str) -> std::result::Result<f64, String> {
    let a: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("{s:?} is not a number"))?;
    if !(a.is_finite() && (0.0..=max).contains(&a)) {
        return Err(format!("{s}: {what}"));
    }
    Ok(a)
}

/// A limb swing amplitude within [0, [`augment::MAX_LIMB_SWING`]] degrees.
fn limb_swing(s: &str) -> std::result::Result<f64, String> {
    let max = augment::MAX_LIMB_SWING;
    number_up_to(s, max, &format!("an amplitude in [0, {max}] degrees"))
}

/// A fraction of the joint-site ranges within [0, 1].
fn site_fraction(s: &str) -> std::result::Result<f64, String> {
    number_up_to(s, 1.0, "a fraction of the joint-site ranges in [0, 1]")
}

/// A proportion spread within [0, [`augment::MAX_BONES`]].
fn bone_spread(s: &str) -> std::result::Result<f64, String> {
    let max = augment::MAX_BONES;
    number_up_to(
        s,
        max,
        &format!("a spread in [0, {max}] (0.15: factors 0.87-1.15)"),
    )
}

/// MIN-MAX speed factors within [`augment::SPEED_RANGE`].
fn speed_range(s: &str) -> std::result::Result<(f64, f64), String> {
    let (a, b) = s
        .split_once('-')
        .ok_or_else(|| format!("{s:?}: MIN-MAX, e.g. 0.8-1.25"))?;
    let num = |x: &str| {
        x.trim()
            .parse::<f64>()
            .map_err(|_| format!("{x:?} is not a number"))
    };
    let (lo, hi) = (num(a)?, num(b)?);
    let (min, max) = augment::SPEED_RANGE;
    if !(min <= lo && lo <= hi && hi <= max) {
        return Err(format!("{s}: MIN <= MAX, both in [{min}, {max}]"));
    }
    Ok((lo, hi))
}

/// `--joint-scale`: a named set or 17 numbers.
#[derive(Clone, Debug)]
pub enum JointScale {
    Uniform,
    Measured,
    Each([f64; crate::data::skeleton::J]),
}

fn joint_scale(s: &str) -> std::result::Result<JointScale, String> {
    use crate::data::skeleton::J;
    match s {
        "uniform" => return Ok(JointScale::Uniform),
        "measured" => return Ok(JointScale::Measured),
        _ => {}
    }
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<std::result::Result<_, _>>()
        .map_err(|_| format!("{s:?}: expected uniform, measured or {J} comma-separated numbers"))?;
    let a: [f64; J] = v.clone().try_into().map_err(|_| {
        format!(
            "{s:?}: {} numbers, expected {J} (one per H36M joint)",
            v.len()
        )
    })?;
    if let Some(x) = a.iter().find(|x| !(x.is_finite() && **x >= 0.0)) {
        return Err(format!("{s:?}: {x} is not a multiplier of at least 0"));
    }
    Ok(JointScale::Each(a))
}

/// `MIN-MAX` of two numbers in [0, 1], MIN <= MAX.
fn unit_range(s: &str) -> std::result::Result<(f64, f64), String> {
    let (a, b) = s
        .split_once('-')
        .ok_or_else(|| format!("{s:?}: expected MIN-MAX, two numbers in [0, 1]"))?;
    let (a, b) = (probability(a.trim())?, probability(b.trim())?);
    if a > b {
        return Err(format!("{s:?}: MIN is larger than MAX"));
    }
    Ok((a, b))
}

impl DetectorArgs {
    /// The detector preset with the flags' terms on top.
    fn errors(&self) -> DetectorErrors {
        let p = self.detector.errors();
        DetectorErrors {
            joint_scale: match &self.joint_scale {
                None => p.joint_scale,
                Some(JointScale::Uniform) => None,
                Some(JointScale::Measured) => Some(detector::POSE2SIM_JOINT_SCALE),
                Some(JointScale::Each(a)) => Some(*a),
            },
            jitter_corr: self.jitter_corr.unwrap_or(p.jitter_corr),
            outlier_rate: self.outlier_rate.unwrap_or(p.outlier_rate),
            outlier_scale: self.outlier_scale.unwrap_or(p.outlier_scale),
            confidence_error: self.confidence_error.unwrap_or(p.confidence_error),
            miss_rate: self.miss_rate.unwrap_or(p.miss_rate),
            miss_frames: self.miss_frames.unwrap_or(p.miss_frames),
            swap_rate: self.swap_rate.unwrap_or(p.swap_rate),
            swap_frames: self.swap_frames.unwrap_or(p.swap_frames),
        }
    }
}

impl SynthArgs {
    /// # Errors
    /// When a clip cannot be read, the rig's limits are exceeded or the dataset cannot be written.
    pub fn run(self) -> Result<Report> {
        let preset = self.rig.config(&crate::infer::compare::read_calibration)?;
        let views = self.views.unwrap_or(match &preset.studio {
            Some(s) => s.cameras.len(),
            None => 4,
        });
        let rig = RigConfig {
            views,
            window: self.window,
            stride: self.stride,
            fps: self.rate,
            seed: self.seed,
            noise: self.noise.unwrap_or(preset.noise),
            kp_drop: self.kp_drop.unwrap_or(preset.kp_drop),
            view_drop: self.view_drop.unwrap_or(preset.view_drop),
            flicker: self.flicker.unwrap_or(preset.flicker),
            confidence: self.confidence.unwrap_or(preset.confidence),
            detector: self.detector.errors(),
            random_rotation: self.rotation == Rotation::Random,
            ..preset
        };
        rig.validate()?;
        let aug = AugmentConfig {
            copies: self.copies,
            mirror: self.mirror,
            speed: self.speed,
            seed: self.seed,
            bones: self.bones,
            limbs: self.limbs,
            sites: self.sites,
            holds: self.holds,
        };
        aug.validate()?;
        let split = SplitConfig {
            by_subject: self.split_by_subject || self.split_by == SplitBy::Subject,
            seed: self.seed,
            ..Default::default()
        };
        let (m, dropped) = super::data_tools::synth(
            &self.paths,
            &self.load.options()?,
            &rig,
            &split,
            &aug,
            &self.out,
        )?;
        let mut text = String::new();
        for d in &dropped {
            let _ = writeln!(text, "dropped {d}");
        }
        let _ = writeln!(
            text,
            "windows of {} frames x {} views, split by {}:",
            self.window,
            views,
            if split.by_subject { "subject" } else { "clip" }
        );
        text.push_str(&super::data_tools::split_summary(&m));
        if let Some(s) = &rig.studio {
            text.push_str(&s.describe());
        }
        let _ = writeln!(
            text,
            "wrote {} ({} clips)",
            self.out.display(),
            m.clips.len()
        );
        Ok(text.into())
    }
}

#[derive(Args, Debug)]
pub struct RenderSampleArgs {
    /// A dataset folder made by `synth`.
    pub dataset: PathBuf,
    /// Sample number within the split.
    #[arg(long, default_value_t = 0)]
    pub index: usize,
    /// The part of the dataset.
    #[arg(long, value_enum, default_value_t = Split::Train)]
    pub split: Split,
    /// Frame of the window (default: the middle).
    #[arg(long)]
    pub frame: Option<usize>,
    /// The PNG to write.
    #[arg(long)]
    pub out: PathBuf,
}

impl RenderSampleArgs {
    /// # Errors
    /// When the dataset cannot be read, the index is out of range or the picture cannot be written.
    pub fn run(self) -> Result<Report> {
        let ds = Dataset::open(&self.dataset)?;
        super::data_tools::render_sample(&ds, self.split, self.index, self.frame, &self.out)?;
        Ok(format!("wrote {}\n", self.out.display()).into())
    }
}

#[derive(Args, Debug)]
pub struct TrainArgs {
    /// The model: dstformer (monocular backbone pretraining), sta-tfm or mpl.
    #[arg(long, default_value = "sta-tfm", value_parser = registry::arch_parser())]
    pub arch: String,
    #[arg(long, default_value = "small", value_parser = registry::preset_parser(), help = registry::preset_help())]
    pub preset: String,
    /// A dataset folder made by `synth`.
    #[arg(long)]
    pub data: PathBuf,
    /// Output folder: best.safetensors, latest.safetensors, log.jsonl, steps.csv, epochs.csv,
    /// loss_curve.png, val_curve.png.
    #[arg(long)]
    pub out: PathBuf,
    /// Passes over the training windows [default: 5]. With --resume: the run's new
    /// length, when it should differ from the checkpoint's (the cosine schedule is then
    /// taken over the new total from the checkpoint's step on); not given, the checkpoint's.
    #[arg(long, value_parser = at_least(1))]
    pub epochs: Option<usize>,
    /// Windows per optimizer step.
    #[arg(long, default_value_t = 16, value_parser = at_least(1))]
    pub batch: usize,
    /// Peak learning rate (AdamW; cosine decay after warm-up).
    #[arg(long, default_value_t = 1e-4, value_parser = positive_f32)]
    pub lr: f32,
    /// Weight of MPJVE in the loss; 0 gives the MPJPE-only ablation.
    #[arg(long = "lambda", default_value_t = 1.0, value_parser = non_negative_f32)]
    pub lambda: f32,
    /// AdamW's decoupled weight decay.
    #[arg(long, default_value_t = 0.01, value_parser = non_negative_f32)]
    pub weight_decay: f32,
    /// Gradient-norm clipping (0 disables).
    #[arg(long, default_value_t = 1.0, value_parser = non_negative_f32)]
    pub clip: f32,
    /// Seed of the initialisation and of the window order.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// DSTformer weights for STA-TFM's backbone (from `train --arch dstformer` or tools/convert_motionbert.py), or an STA-TFM model, whose backbone is taken.
    #[arg(long)]
    pub backbone: Option<PathBuf>,
    /// Fine-tune the backbone instead of freezing it.
    #[arg(long)]
    pub finetune_backbone: bool,
    /// Start from a trained model of the same arch (its config and weights, a fresh optimizer).
    #[arg(long)]
    pub init: Option<PathBuf>,
    /// Continue from a checkpoint (its configuration is used).
    #[arg(long)]
    pub resume: Option<PathBuf>,
    /// Use at most this many training windows.
    #[arg(long)]
    pub max_train: Option<usize>,
    /// Use at most this many validation windows.
    #[arg(long)]
    pub max_val: Option<usize>,
    /// STA-TFM with a frozen backbone: cache the backbone's output for every
    /// window once when it fits in this many GiB (0: run the backbone every step).
    #[arg(long, default_value_t = 8.0, value_name = "GIB", value_parser = non_negative)]
    pub cache_gib: f64,
    /// How the backbone cache holds its values: f16 (half the memory of f32, so twice the
    /// windows fit; each value, a tanh output in [-1, 1], rounded by at most 2^-12) or f32
    /// (exact, as every run before the option).
    #[arg(long, value_enum, default_value_t = CachePrecision::F16)]
    pub cache_precision: CachePrecision,
    /// The arithmetic of training.
    #[arg(long, value_enum, default_value_t = Precision::F32)]
    pub precision: Precision,
    /// The order each training window's views are given to the model in: shuffle (any
    /// permutation, so the model does not depend on the order cameras are listed in), ring
    /// (around the rig from a random start and direction) or given (the dataset's order, the
    /// paper's). Recorded in the checkpoint's config.
    #[arg(long, value_enum, default_value_t = ViewOrder::Shuffle)]
    pub view_order: ViewOrder,
    /// The yaw of a multi-view model's target: anchored (the first view with data has its
    /// camera on +X, so the model must read that camera's azimuth from its 2D) or free (each
    /// window's target is turned about Z onto the prediction before the loss, so the model
    /// learns no yaw and its output's horizontal axes point anywhere; docs/OUTPUTS.md).
    /// Recorded in the checkpoint; eval and validation score a free model after each window's
    /// best yaw (the P- metrics are the same either way). Default: with --init, the init
    /// model's own (from its weights); otherwise anchored.
    #[arg(long, value_enum)]
    pub target_yaw: Option<TargetYaw>,
    /// STA-TFM's fusion: per-slot (a learned embedding and mean weight per view slot, the
    /// preset's) or shared (no per-slot parameters: the model is the same for the views in
    /// any order; needs --target-yaw free, since it cannot tell which view is first).
    /// Recorded in the weights (view_slots). Only for a model created fresh: with --init
    /// or --resume the file's config rules, and a different value is refused.
    #[arg(long, value_enum)]
    pub view_slots: Option<ViewSlots>,
    /// STA-TFM's input confidence: as-given (the detector's or the rig's confidences, the
    /// preset's) or visible (a keypoint with a confidence above 0 enters with 1: the model
    /// reads only seen or missing, as detectors' confidence scales differ). Applied inside
    /// the model, so eval, infer and the backbone cache see the same. Recorded in the weights
    /// (input_confidence); only for a model created fresh, as --view-slots.
    #[arg(long, value_enum)]
    pub input_confidence: Option<InputConfidence>,
    /// STA-TFM's fusion input: off (the backbone's representation only, the preset's) or
    /// linear (a learned linear map of each view's 2D keypoint per joint added to the fusion
    /// tokens, so a frozen backbone's losses of geometry can be made up). Recorded in the
    /// weights (skip_2d); only for a model created fresh, as --view-slots.
    #[arg(long, value_enum)]
    pub skip_2d: Option<Skip2d>,
    /// Mixed precision: the initial loss scale.
    #[arg(long, default_value_t = 4096.0, value_parser = positive_f32)]
    pub loss_scale: f32,
    /// Also write latest.safetensors inside an epoch, after the first step that ends this
    /// many minutes after the previous checkpoint, so a crash or a kill loses at most that
    /// much work (--resume continues from that step, bit for bit). 0: only after every epoch.
    #[arg(long, default_value_t = 10.0, value_name = "MINUTES", value_parser = non_negative)]
    pub checkpoint_minutes: f64,
    /// End this run early, with a checkpoint to --resume from, once this many minutes have
    /// passed since it started (loading included; checked after every step: an epoch under
    /// way is checkpointed where it is, one that ends on time gets its validation first):
    /// a run time-boxed to a session or a machine lease.
    #[arg(long, value_name = "MINUTES", value_parser = positive_minutes)]
    pub stop_after: Option<f64>,
    /// A real calibrated multi-view sample to measure the model on after every epoch, beside
    /// the synthetic validation: the median error (mm, Procrustes-aligned, as
    /// compare-triangulation) of its lift against calibrated triangulation of the same 2D. DIR
    /// holds one 2D keypoint folder or file per camera, in camera order by name, and the
    /// calibration (Calib.toml, or the one .toml / .qca.txt), or name it as DIR:CALIB.
    /// Repeatable; the bundled sample (examples/data/pose2sim) is always measured too.
    /// Multi-view sequence models only (sta-tfm).
    #[arg(long = "real-val", value_name = "DIR[:CALIB]")]
    pub real_val: Vec<SampleSpec>,
    /// No real-data validation, not even the bundled sample.
    #[arg(long, conflicts_with = "real_val")]
    pub no_real_val: bool,
    /// Frames of each real sample lifted per epoch (the first ones; the bundled sample has 100).
    #[arg(long, default_value_t = validation::DEFAULT_MAX_FRAMES, value_parser = at_least(1))]
    pub real_val_frames: usize,
    /// What best.safetensors is chosen by: synthetic (validation P-MPJPE), real (the mean over
    /// real samples of their median error against triangulation) or both (the mean of the two,
    /// mm); without real samples (--no-real-val, or a model they do not apply to) all three
    /// are the synthetic validation.
    #[arg(long, value_enum, default_value_t = SelectBy::Both)]
    pub select_by: SelectBy,
    #[command(flatten)]
    pub device: DeviceArgs,
}

impl TrainArgs {
    /// # Errors
    /// When the dataset or a model file cannot be read, or training fails.
    pub fn run(self) -> Result<Report> {
        let dev = self.device.open()?;
        let ds = Dataset::open(&self.data)?;
        let cfg = TrainConfig {
            arch: self.arch,
            preset: self.preset,
            epochs: self.epochs.unwrap_or(5),
            batch: self.batch,
            lr: self.lr,
            lambda: self.lambda,
            weight_decay: self.weight_decay,
            clip: (self.clip > 0.0).then_some(self.clip),
            seed: self.seed,
            backbone: self.backbone,
            finetune_backbone: self.finetune_backbone,
            max_train: self.max_train,
            max_val: self.max_val,
            cache_backbone_gib: self.cache_gib,
            cache_precision: self.cache_precision,
            precision: self.precision,
            loss_scale: self.loss_scale,
            init: self.init,
            view_order: self.view_order,
            select_by: self.select_by,
            target_yaw: self.target_yaw,
            view_slots: self.view_slots,
            input_confidence: self.input_confidence,
            skip_2d: self.skip_2d,
            mid_epoch: if self.checkpoint_minutes > 0.0 {
                MidEpoch::Minutes(self.checkpoint_minutes)
            } else {
                MidEpoch::Never
            },
            stop_after: self.stop_after.map(RunBudget::Minutes),
            resume_epochs: self.epochs.filter(|_| self.resume.is_some()),
            ..Default::default()
        };
        let mut samples = Vec::new();
        if !self.no_real_val {
            if let Some(s) = RealSample::bundled(self.real_val_frames) {
                samples.push(s?);
            }
            for spec in &self.real_val {
                samples.push(RealSample::open(spec, self.real_val_frames)?);
            }
        }
        // Each sample's column needs a name of its own: pose2sim, pose2sim-2, ...
        let mut checks: Vec<Box<dyn EpochCheck>> = Vec::new();
        let mut names: Vec<String> = Vec::new();
        for mut s in samples {
            let base = s.name.clone();
            let mut k = 1;
            while names.contains(&s.name) {
                k += 1;
                s.name = format!("{base}-{k}");
            }
            names.push(s.name.clone());
            checks.push(Box::new(s));
        }
        eprintln!(
            "training {} ({}) on {} with {}",
            cfg.arch,
            cfg.preset,
            self.data.display(),
            dev.name()
        );
        let r = train_with_checks(
            &cfg,
            &ds,
            &self.out,
            &dev,
            self.resume.as_deref(),
            None,
            &mut checks,
        )?;
        let mut text = String::new();
        if let Some(l) = r.log.last() {
            let _ = write!(
                text,
                "final: train loss {:.4}, val P-MPJPE {:.1} mm",
                l.train_loss, l.val_p_mpjpe_mm
            );
            for c in &l.checks {
                let _ = write!(text, ", {} {:.1} mm vs triangulation", c.name, c.mm);
            }
            text.push('\n');
        }
        let best = if r.best.exists() {
            r.best.display().to_string()
        } else {
            "none yet (no epoch has finished)".into()
        };
        let _ = writeln!(
            text,
            "best: {best}\nlatest: {}\nlog: {}",
            r.latest.display(),
            self.out.join("log.jsonl").display()
        );
        if let Some(c) = r.cpu_seconds {
            let _ = writeln!(
                text,
                "CPU time: {c:.0} CPU-seconds (user + system, every invocation of this run; in latest's metadata as cpu_seconds)"
            );
        }
        Ok(text.into())
    }
}

#[derive(Args, Debug)]
pub struct EvalArgs {
    /// A trained model (default, without --baselines: the shipped STA-TFM).
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// A dataset folder made by `synth`.
    #[arg(long)]
    pub data: PathBuf,
    /// Cameras kept (of the rig's).
    #[arg(long, default_value_t = 4, value_parser = at_least(1))]
    pub views: usize,
    /// Which cameras are removed when fewer than the rig's are kept.
    #[arg(long, value_enum, default_value_t = ViewDrop::Ordered)]
    pub drop: ViewDrop,
    /// 2D noise as a fraction of body height (default: the dataset's).
    #[arg(long, value_parser = probability)]
    pub noise: Option<f64>,
    /// Keypoints dropped per view and frame, MIN-MAX (default: the dataset's).
    #[arg(long, value_name = "MIN-MAX", value_parser = count_range)]
    pub kp_drop: Option<(usize, usize)>,
    /// Window length (default: the dataset's).
    #[arg(long, value_parser = at_least(2))]
    pub window: Option<usize>,
    /// Methods to compare with, comma-separated.
    #[arg(long, value_enum, value_delimiter = ',')]
    pub baselines: Vec<Baseline>,
    /// Weights of the MPL baseline (`train --arch mpl`).
    #[arg(long)]
    pub mpl_weights: Option<PathBuf>,
    /// Evaluate at most this many windows, evenly spaced (default: all).
    #[arg(long, value_parser = at_least(1))]
    pub max_windows: Option<usize>,
    /// The order each window's views are given to the models in: given (the dataset's: around
    /// the subject from the rig's first camera, what a model trained with `--view-order given`
    /// expects), ring (a random start and direction per window) or shuffle (any permutation per
    /// window): how much a model depends on the order cameras are listed in.
    #[arg(long, value_enum, default_value_t = ViewOrder::Given)]
    pub view_order: ViewOrder,
    /// The part of the dataset to evaluate on; `all`: every clip, for a held-out collection
    /// written by `synth` only to be evaluated.
    #[arg(long, value_enum, default_value_t = SplitChoice::Test)]
    pub split: SplitChoice,
    /// Print the table as JSON (mean and std of every metric per method).
    #[arg(long)]
    pub json: bool,
    /// A PNG of a few test windows: ground truth and each method's aligned prediction.
    #[arg(long)]
    pub render: Option<PathBuf>,
    /// plain: one pass per window; flip: also the mirror image of every view, averaged
    /// back in (as `lift` runs by default); STA-TFM and MPL alike.
    #[arg(long, value_enum, default_value = "flip")]
    pub test_time: TestTime,
    #[command(flatten)]
    pub device: DeviceArgs,
}

impl EvalArgs {
    /// # Errors
    /// When the dataset or a model cannot be read, or the picture cannot be written.
    pub fn run(self) -> Result<Report> {
        let dev = self.device.open()?;
        let ds = Dataset::open(&self.data)?;
        let weights = match (self.weights, self.baselines.is_empty()) {
            (Some(w), _) => Some(w),
            (None, true) => Some(registry::require_default_weights()?),
            (None, false) => None,
        };
        let condition = Condition {
            views: self.views,
            drop: self.drop,
            noise: self.noise,
            kp_drop: self.kp_drop,
            window: self.window,
            max_windows: self.max_windows,
            view_order: self.view_order,
            ..Default::default()
        };
        let req = EvalRequest {
            weights,
            mpl_weights: self.mpl_weights,
            baselines: self.baselines,
            condition,
            split: self.split,
            test_time: self.test_time,
        };
        let rows = ev::evaluate_with(&ds, &req, &dev, self.render.as_deref())?;
        let text = if self.json {
            serde_json::to_string_pretty(&ev::to_json(&rows)).unwrap_or_default() + "\n"
        } else {
            ev::table(&rows)
        };
        if let Some(r) = &self.render {
            eprintln!("wrote {}", r.display());
        }
        Ok(text.into())
    }
}

#[derive(Args, Debug)]
pub struct ExperimentsArgs {
    /// JSON: {"data": DIR, "sta_tfm": W, "sta_tfm_mpjpe_only": W, "mpl": W, "dstformer": W, "windows": {"54": W}}.
    #[arg(long, required_unless_present = "replot")]
    pub config: Option<PathBuf>,
    /// Output folder: RESULTS.md, results.json and the plots.
    #[arg(long)]
    pub out: PathBuf,
    /// Only redraw the plots of a finished grid in --out from its results.json (nothing is
    /// evaluated again).
    #[arg(long, conflicts_with = "config")]
    pub replot: bool,
    #[command(flatten)]
    pub device: DeviceArgs,
}

impl ExperimentsArgs {
    /// # Errors
    /// When the configuration, the data or a model cannot be read.
    pub fn run(self) -> Result<Report> {
        let Some(config) = self.config.filter(|_| !self.replot) else {
            let files = crate::eval::experiments::replot(&self.out)?;
            let list: Vec<String> = files.iter().map(|f| f.display().to_string()).collect();
            return Ok(format!("wrote {}\n", list.join(", ")).into());
        };
        let dev = self.device.open()?;
        let md = crate::eval::experiments::run_grid(&config, &self.out, &dev)?;
        Ok(format!("{md}wrote {}\n", self.out.join("RESULTS.md").display()).into())
    }
}
