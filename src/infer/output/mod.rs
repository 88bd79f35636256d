//! Writing lifted poses, streamed frame by frame: JSON, CSV, safetensors, and
//! for OpenSim and Pose2Sim a TRC marker file (metres, Y up) with, under
//! `--angles`, the joint angles as an OpenSim `.mot` beside it. Every file is
//! written under a temporary name and renamed when complete.
//!
//! Poses are scaled to metres by the subject's height ([`Scaling::Height`]:
//! the median standing height over the first [`HEIGHT_FRAMES`] frames), or
//! arrive in metres already ([`Scaling::World`], refined poses), then
//! go through the post-processing pipeline (gap filling, filter; see
//! [`crate::infer::post`]) before they reach the files. Frames without a pose
//! ([`PoseState::Missing`]) are written as empty fields (TRC, CSV), `null`
//! (JSON), zeros flagged by the `valid` tensor (safetensors), and left out of
//! the `.mot`. No file ever receives a NaN: a non-finite coordinate stops the
//! writer with an error.

mod files;
mod opensim;

use crate::data::skeleton::{H36M_NAMES, J};
use crate::error::{Error, Result};
use crate::infer::angles;
use crate::infer::lift::{Lifted, PoseFrame, PoseState};
use crate::infer::post::{Filter, Pipeline};
pub use crate::infer::scale::{height_proxy, height_scale, DEFAULT_HEIGHT_M, HEIGHT_FRAMES};
use std::path::{Path, PathBuf};

/// Output formats.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum OutFormat {
    /// One JSON document: a header, then one object per frame.
    Json,
    /// One row per frame: frame, time, confidence, views, x/y/z per joint (and angles).
    Csv,
    /// A safetensors file: joints3d [T, 17, 3], confidence [T], valid [T].
    Safetensors,
    /// An OpenSim / Pose2Sim marker file (metres, Y up).
    Trc,
}

impl OutFormat {
    /// From `--out-format` or the extension of the output path.
    ///
    /// # Errors
    /// When neither names a known format.
    pub fn choose(explicit: Option<OutFormat>, path: &Path) -> Result<OutFormat> {
        if let Some(f) = explicit {
            return Ok(f);
        }
        let e = path
            .extension()
            .and_then(|x| x.to_str())
            .map(str::to_lowercase)
            .unwrap_or_default();
        Ok(match e.as_str() {
            "json" => OutFormat::Json,
            "csv" => OutFormat::Csv,
            "safetensors" => OutFormat::Safetensors,
            "trc" => OutFormat::Trc,
            o => return Err(Error::Invalid(format!("{}: output format {o:?} unknown: use .json, .csv, .safetensors or .trc, or set --out-format", path.display()))),
        })
    }
}

/// How the 17 joints are named in the outputs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Markers {
    /// Pose2Sim's marker names (its HALPE_26 and BODY_25B skeletons and
    /// OpenSim setups): Hip, RHip, RKnee, RAnkle, LHip, ..., Neck, Nose, Head,
    /// LShoulder, ...; the one H36M joint Pose2Sim lacks is called Spine.
    Pose2sim,
    /// Human3.6M names: pelvis, right_hip, ..., thorax, nose, head, ...
    H36m,
}

/// Pose2Sim's names for the H36M-17 joints, in H36M order.
pub const POSE2SIM_NAMES: [&str; J] = [
    "Hip",
    "RHip",
    "RKnee",
    "RAnkle",
    "LHip",
    "LKnee",
    "LAnkle",
    "Spine",
    "Neck",
    "Nose",
    "Head",
    "LShoulder",
    "LElbow",
    "LWrist",
    "RShoulder",
    "RElbow",
    "RWrist",
];

impl Markers {
    /// The names, in H36M joint order.
    pub fn names(self) -> [&'static str; J] {
        match self {
            Markers::Pose2sim => POSE2SIM_NAMES,
            Markers::H36m => H36M_NAMES,
        }
    }

    /// The default for a format: Pose2Sim's names for TRC, H36M's otherwise.
    pub fn default_for(fmt: OutFormat) -> Markers {
        match fmt {
            OutFormat::Trc => Markers::Pose2sim,
            _ => Markers::H36m,
        }
    }
}

/// Subject heights accepted, in metres.
pub const HEIGHT_RANGE_M: std::ops::RangeInclusive<f32> = 0.5..=2.6;

/// How output poses are scaled.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Scaling {
    /// The model's normalised units times this factor (not allowed for TRC, which is in metres).
    Fixed(f32),
    /// Metres, for a subject this tall (see [`HEIGHT_FRAMES`]).
    Height(f32),
    /// Metres in a world frame, written as given (`infer --refine`: the world
    /// of the cameras estimated from the subject, see [`crate::calib::gauge`]).
    World,
}

impl Scaling {
    /// The unit name written into headers.
    pub fn units(self) -> &'static str {
        match self {
            Scaling::Height(_) | Scaling::World => "m",
            Scaling::Fixed(_) => "normalised",
        }
    }

    /// The coordinate frame written into headers.
    pub fn coordinates(self) -> &'static str {
        match self {
            Scaling::World => "world of the cameras estimated from the subject: floor (the lower ankles) at z = 0, Z up, origin below the pelvis at the first frame",
            _ => "root-centred (pelvis at the origin), Z up",
        }
    }
}

/// The frame rate used when none is given and the input carries none.
pub const DEFAULT_FPS: f64 = 30.0;

/// The frame rate to use: `--fps` if given, else the input's, else
/// [`DEFAULT_FPS`] with a warning to show the user.
///
/// # Errors
/// When the given rate is not a positive finite number.
pub fn choose_fps(given: Option<f64>, from_input: Option<f64>) -> Result<(f64, Option<String>)> {
    match given {
        Some(f) if f.is_finite() && f > 0.0 => Ok((f, None)),
        Some(f) => Err(Error::Invalid(format!(
            "--fps {f}: the frame rate must be a positive number of frames per second"
        ))),
        None => match from_input.filter(|f| f.is_finite() && *f > 0.0) {
            Some(f) => Ok((f, None)),
            None => Ok((
                DEFAULT_FPS,
                Some(format!("no --fps given and the input carries no frame rate: times assume {DEFAULT_FPS} fps (pass --fps with the cameras' rate)")),
            )),
        },
    }
}

/// What a pose file holds and how it is made.
#[derive(Clone, Debug, PartialEq)]
pub struct OutputOptions {
    pub format: OutFormat,
    /// Joint names (default: [`Markers::default_for`] the format).
    pub markers: Option<Markers>,
    /// Frames per second of the input (the time axis); > 0.
    pub fps: f64,
    pub scaling: Scaling,
    /// Joint angles: columns in JSON and CSV; an OpenSim `.mot` beside a TRC.
    pub angles: bool,
    pub filter: Filter,
    /// Fill gaps of up to this many frames (0: none).
    pub fill_gaps: usize,
    /// The lifting windows (recorded in the headers).
    pub window: usize,
    pub stride: usize,
}

impl OutputOptions {
    /// `format` at `fps`, scaled as `scaling`, no angles, no post-processing.
    pub fn new(format: OutFormat, fps: f64, scaling: Scaling) -> OutputOptions {
        OutputOptions {
            format,
            markers: None,
            fps,
            scaling,
            angles: false,
            filter: Filter::None,
            fill_gaps: 0,
            window: 0,
            stride: 0,
        }
    }

    fn names(&self) -> [&'static str; J] {
        self.markers
            .unwrap_or_else(|| Markers::default_for(self.format))
            .names()
    }
}

/// The `.mot` written beside a TRC with angles: the same name, extension `.mot`.
pub fn mot_path(trc: &Path) -> PathBuf {
    trc.with_extension("mot")
}

/// One output file's writer.
trait Sink: std::fmt::Debug {
    /// `f.pose` is scaled and post-processed; `angles` is given for frames with a pose when asked for.
    fn frame(&mut self, f: &PoseFrame, angles: Option<&[f32; angles::COUNT]>) -> Result<()>;
    /// Write the trailer and rename the file into place.
    fn finish(self: Box<Self>, s: &Summary) -> Result<()>;
}

/// What was written.
#[derive(Clone, Debug, PartialEq)]
pub struct Summary {
    /// The factor the normalised poses were multiplied by.
    pub scale: f32,
    pub frames: usize,
    /// Frames without a pose in the files.
    pub missing: usize,
    /// Frames filled by `fill_gaps`.
    pub interpolated: usize,
    /// The files written, the pose file first.
    pub files: Vec<PathBuf>,
    /// The frames asked for by [`PoseWriter::keep`], as written (scaled, post-processed).
    pub kept: Vec<PoseFrame>,
}

/// Streams poses to the output files frame by frame, in bounded memory (the
/// first [`HEIGHT_FRAMES`] frames with a height, the post-processing
/// look-ahead, and for safetensors 5 bytes a frame), under temporary names
/// renamed by [`PoseWriter::finish`]; a crash or an error leaves no partial output.
#[derive(Debug)]
pub struct PoseWriter {
    sinks: Vec<Box<dyn Sink>>,
    files: Vec<PathBuf>,
    frames: usize,
    angles: bool,
    scaling: Scaling,
    /// Decided scale (None while a height median is still being gathered).
    scale: Option<f32>,
    pending: Vec<PoseFrame>,
    received: usize,
    pipeline: Pipeline,
    written: usize,
    missing: usize,
    interpolated: usize,
    /// Frame indices to keep a copy of (sorted), and the copies.
    keep: Vec<usize>,
    kept: Vec<PoseFrame>,
}

/// Where emitted frames go: the sinks, the counts, the copies kept.
struct Out<'a> {
    sinks: &'a mut [Box<dyn Sink>],
    angles: bool,
    written: &'a mut usize,
    missing: &'a mut usize,
    interpolated: &'a mut usize,
    keep: &'a [usize],
    kept: &'a mut Vec<PoseFrame>,
}

impl PoseWriter {
    /// Open `path` for `frames` frames as `opts` says and write the headers.
    ///
    /// # Errors
    /// When the options do not fit together (TRC without metres, a filter
    /// above Nyquist, a bad frame rate) or a file cannot be created.
    pub fn create(path: &Path, frames: usize, opts: &OutputOptions) -> Result<PoseWriter> {
        if !(opts.fps.is_finite() && opts.fps > 0.0) {
            return Err(Error::Invalid(format!(
                "frame rate {}: must be a positive number of frames per second",
                opts.fps
            )));
        }
        if let Scaling::Height(h) = opts.scaling {
            if !HEIGHT_RANGE_M.contains(&h) {
                return Err(Error::Invalid(format!(
                    "height {h}: expected a subject height in metres ({} to {})",
                    HEIGHT_RANGE_M.start(),
                    HEIGHT_RANGE_M.end()
                )));
            }
        }
        let pipeline = Pipeline::new(opts.fill_gaps, opts.filter, opts.fps)?;
        let names = opts.names();
        let mut sinks: Vec<Box<dyn Sink>> = Vec::new();
        let mut files = vec![path.to_path_buf()];
        match opts.format {
            OutFormat::Json => {
                sinks.push(Box::new(files::Json::create(path, frames, opts, &names)?))
            }
            OutFormat::Csv => sinks.push(Box::new(files::Csv::create(path, opts, &names)?)),
            OutFormat::Safetensors => {
                sinks.push(Box::new(files::Tensors::create(path, frames, opts)?))
            }
            OutFormat::Trc => {
                if matches!(opts.scaling, Scaling::Fixed(_)) {
                    return Err(Error::Invalid(format!(
                        "{}: TRC files are in metres; scale by a subject height (Scaling::Height)",
                        path.display()
                    )));
                }
                sinks.push(Box::new(opensim::Trc::create(
                    path, frames, opts.fps, &names,
                )?));
                if opts.angles {
                    let mot = mot_path(path);
                    sinks.push(Box::new(opensim::Mot::create(&mot, opts.fps)?));
                    files.push(mot);
                }
            }
        }
        Ok(PoseWriter {
            sinks,
            files,
            frames,
            angles: opts.angles,
            scaling: opts.scaling,
            scale: match opts.scaling {
                Scaling::Fixed(s) => Some(s),
                Scaling::World => Some(1.0),
                Scaling::Height(_) => None,
            },
            pending: Vec::new(),
            received: 0,
            pipeline,
            written: 0,
            missing: 0,
            interpolated: 0,
            keep: Vec::new(),
            kept: Vec::new(),
        })
    }

    /// Keep a copy of these frames as written, for [`Summary::kept`] (e.g. a picture's frames).
    pub fn keep(&mut self, mut frames: Vec<usize>) {
        frames.sort_unstable();
        self.keep = frames;
    }

    fn out(&mut self) -> (&mut Pipeline, Out<'_>) {
        let PoseWriter {
            pipeline,
            sinks,
            angles,
            written,
            missing,
            interpolated,
            keep,
            kept,
            ..
        } = self;
        (
            pipeline,
            Out {
                sinks,
                angles: *angles,
                written,
                missing,
                interpolated,
                keep,
                kept,
            },
        )
    }

    /// The scale in use (decided after [`HEIGHT_FRAMES`] frames with a height).
    pub fn scale(&self) -> Option<f32> {
        self.scale
    }

    /// Frames the post-processing holds back at most.
    pub fn lookahead(&self) -> usize {
        self.pipeline.lookahead()
    }

    /// Add the next frame.
    ///
    /// # Errors
    /// When frames come out of order or past the declared count, a
    /// coordinate is not finite, or on a write failure.
    pub fn push(&mut self, f: PoseFrame) -> Result<()> {
        if f.index != self.received || self.received >= self.frames {
            return Err(Error::Invalid(format!(
                "pose writer: frame {} given where frame {} of {} was expected",
                f.index, self.received, self.frames
            )));
        }
        self.received += 1;
        match self.scale {
            Some(s) => self.process(f, s),
            None => {
                self.pending.push(f);
                let lifted = self
                    .pending
                    .iter()
                    .filter(|f| f.state == PoseState::Lifted)
                    .count();
                if lifted >= HEIGHT_FRAMES {
                    self.decide_scale()?;
                }
                Ok(())
            }
        }
    }

    fn decide_scale(&mut self) -> Result<()> {
        let Scaling::Height(h) = self.scaling else {
            return Ok(());
        };
        let poses: Vec<[[f32; 3]; J]> = self
            .pending
            .iter()
            .filter(|f| f.state == PoseState::Lifted)
            .map(|f| f.pose)
            .collect();
        let s = height_scale(&poses, h);
        self.scale = Some(s);
        for f in std::mem::take(&mut self.pending) {
            self.process(f, s)?;
        }
        Ok(())
    }

    fn process(&mut self, mut f: PoseFrame, scale: f32) -> Result<()> {
        f.pose = f.pose.map(|q| q.map(|c| c * scale));
        let (pipeline, mut out) = self.out();
        pipeline.push(f, &mut |g| out.emit(g))
    }

    /// Write the trailers and rename the files into place.
    ///
    /// # Errors
    /// When fewer frames came than declared, or on a write failure.
    pub fn finish(mut self) -> Result<Summary> {
        if self.scale.is_none() {
            self.decide_scale()?;
        }
        {
            let (pipeline, mut out) = self.out();
            pipeline.finish(&mut |g| out.emit(g))?;
        }
        if self.written != self.frames {
            return Err(Error::Invalid(format!(
                "pose writer: {} of {} frames were written",
                self.written, self.frames
            )));
        }
        let summary = Summary {
            scale: self.scale.unwrap_or(1.0),
            frames: self.frames,
            missing: self.missing,
            interpolated: self.interpolated,
            files: self.files.clone(),
            kept: std::mem::take(&mut self.kept),
        };
        for s in std::mem::take(&mut self.sinks) {
            s.finish(&summary)?;
        }
        Ok(summary)
    }
}

impl Out<'_> {
    /// Check one post-processed frame and hand it to every sink.
    fn emit(&mut self, f: PoseFrame) -> Result<()> {
        let a = if f.state.has_pose() {
            if let Some((j, c)) =
                (0..J).find_map(|j| (0..3).find(|&c| !f.pose[j][c].is_finite()).map(|c| (j, c)))
            {
                return Err(Error::Invalid(format!(
                    "frame {}: {} coordinate {} of the lifted pose is {}; refusing to write it (the model or its input produced a non-finite value)",
                    f.index, H36M_NAMES[j], ["x", "y", "z"][c], f.pose[j][c]
                )));
            }
            self.angles.then(|| angles::angles(&f.pose))
        } else {
            None
        };
        *self.missing += (f.state == PoseState::Missing) as usize;
        *self.interpolated += (f.state == PoseState::Interpolated) as usize;
        for s in self.sinks.iter_mut() {
            s.frame(&f, a.as_ref())?;
        }
        if self.keep.binary_search(&f.index).is_ok() {
            self.kept.push(f);
        }
        *self.written += 1;
        Ok(())
    }
}

/// Write a whole lifted sequence `l` to `path`; returns what was written.
///
/// # Errors
/// As [`PoseWriter::create`] and [`PoseWriter::push`].
pub fn write(path: &Path, l: &Lifted, opts: &OutputOptions) -> Result<Summary> {
    let mut opts = opts.clone();
    (opts.window, opts.stride) = (l.window, l.stride);
    let mut w = PoseWriter::create(path, l.poses.len(), &opts)?;
    for t in 0..l.poses.len() {
        w.push(l.frame(t))?;
    }
    w.finish()
}
