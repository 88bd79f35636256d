//! Post-processing of lifted poses, frame by frame in bounded memory: filling
//! short gaps (`--fill-gaps`) and zero-phase low-pass filtering (`--filter`).
//!
//! Each stage takes frames in order and hands them on in order, holding back
//! a bounded number: gap filling holds a gap of up to MAX_FRAMES frames until
//! the frame after it arrives; the Butterworth filter holds about twice its
//! settling length plus its padding ([`butterworth::Streamer`]); Savitzky-Golay
//! holds half its window. Filters act on each run of frames with a pose
//! separately: a frame without a pose ends a run, and a run's ends are
//! handled as the whole-signal filter handles a signal's ends.
//! Legend: J = 17 joints, C = J * 3 channels.

pub mod butterworth;
pub mod gaps;
pub mod savgol;

use crate::data::skeleton::J;
use crate::error::{Error, Result};
use crate::infer::lift::PoseFrame;
use std::fmt;
use std::str::FromStr;

/// Butterworth defaults: 6 Hz, order 4 after both passes (2 per pass), as
/// Pose2Sim's defaults (`[filtering.butterworth] order = 4,
/// cut_off_frequency = 6` in its Config.toml), a common choice for walking.
pub const BUTTERWORTH_CUTOFF_HZ: f64 = 6.0;
pub const BUTTERWORTH_ORDER: usize = 4;
/// Savitzky-Golay defaults: a 9-frame window, quadratic fit.
pub const SAVGOL_WINDOW: usize = 9;
pub const SAVGOL_ORDER: usize = 2;

/// A low-pass filter over each joint coordinate along time.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum Filter {
    #[default]
    None,
    /// Zero-phase Butterworth: `order` is the order of the combined forward
    /// and backward response (even; each pass is order / 2), -6 dB at `cutoff_hz`.
    Butterworth { cutoff_hz: f64, order: usize },
    /// Savitzky-Golay: a polynomial of `order` fitted over `window` frames (odd).
    SavGol { window: usize, order: usize },
}

impl FromStr for Filter {
    type Err = Error;

    /// `none`, `butterworth[:CUTOFF_HZ[:ORDER]]` or `savgol[:WINDOW[:ORDER]]`.
    fn from_str(s: &str) -> Result<Filter> {
        let bad = |why: String| {
            Error::Invalid(format!(
                "--filter {s}: {why} (none, butterworth[:CUTOFF_HZ[:ORDER]] or savgol[:WINDOW[:ORDER]])"
            ))
        };
        let mut parts = s.split(':');
        let kind = parts.next().unwrap_or("").trim().to_lowercase();
        let args: Vec<&str> = parts.map(str::trim).collect();
        let f = match kind.as_str() {
            "none" if args.is_empty() => Filter::None,
            "butterworth" | "butter" if args.len() <= 2 => {
                let cutoff_hz = match args.first() {
                    Some(a) => a
                        .parse::<f64>()
                        .map_err(|_| bad(format!("cutoff {a:?} is not a number of Hz")))?,
                    None => BUTTERWORTH_CUTOFF_HZ,
                };
                let order = match args.get(1) {
                    Some(a) => a
                        .parse::<usize>()
                        .map_err(|_| bad(format!("order {a:?} is not a whole number")))?,
                    None => BUTTERWORTH_ORDER,
                };
                if !(cutoff_hz.is_finite() && cutoff_hz > 0.0) {
                    return Err(bad(format!("cutoff {cutoff_hz} Hz must be positive")));
                }
                if order == 0 || order % 2 == 1 || order > 16 {
                    return Err(bad(format!(
                        "order {order}: the zero-phase order must be even, 2 to 16 (each pass has half of it)"
                    )));
                }
                Filter::Butterworth { cutoff_hz, order }
            }
            "savgol" | "savitzky-golay" if args.len() <= 2 => {
                let window = match args.first() {
                    Some(a) => a.parse::<usize>().map_err(|_| {
                        bad(format!("window {a:?} is not a whole number of frames"))
                    })?,
                    None => SAVGOL_WINDOW,
                };
                let order = match args.get(1) {
                    Some(a) => a
                        .parse::<usize>()
                        .map_err(|_| bad(format!("order {a:?} is not a whole number")))?,
                    None => SAVGOL_ORDER,
                };
                if window < 3 || window % 2 == 0 || window > 1001 {
                    return Err(bad(format!(
                        "window {window} must be odd, 3 to 1001 frames"
                    )));
                }
                if order >= window {
                    return Err(bad(format!(
                        "order {order} must be below the window {window}"
                    )));
                }
                Filter::SavGol { window, order }
            }
            _ => return Err(bad("unknown filter or too many parameters".into())),
        };
        Ok(f)
    }
}

impl fmt::Display for Filter {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Filter::None => write!(f, "none"),
            Filter::Butterworth { cutoff_hz, order } => write!(
                f,
                "zero-phase Butterworth low-pass, {cutoff_hz} Hz, order {order} (order {} forward and backward)",
                order / 2
            ),
            Filter::SavGol { window, order } => write!(
                f,
                "Savitzky-Golay, {window}-frame window, order {order}"
            ),
        }
    }
}

impl Filter {
    /// Check the filter against the frame rate (the Butterworth cutoff must be below Nyquist).
    ///
    /// # Errors
    /// When it cannot be built at `fps`.
    pub fn check(&self, fps: f64) -> Result<()> {
        if let Filter::Butterworth { cutoff_hz, order } = *self {
            butterworth::Design::lowpass(order / 2, cutoff_hz, fps)
                .map_err(|e| Error::Invalid(format!("--filter: {e}")))?;
        }
        Ok(())
    }
}

/// One streaming stage: frames in, in order; frames out, in order.
pub trait Stage: fmt::Debug {
    /// Take the next frame; append every frame that became final to `out`.
    ///
    /// # Errors
    /// Stage-specific (none of the built-in stages fail).
    fn push(&mut self, f: PoseFrame, out: &mut Vec<PoseFrame>) -> Result<()>;
    /// The input ended: append the frames still held.
    ///
    /// # Errors
    /// Stage-specific.
    fn finish(&mut self, out: &mut Vec<PoseFrame>) -> Result<()>;
    /// The most frames this stage holds back.
    fn lookahead(&self) -> usize;
}

/// Gap filling, then the filter.
#[derive(Debug, Default)]
pub struct Pipeline {
    stages: Vec<Box<dyn Stage>>,
}

impl Pipeline {
    /// Fill gaps of up to `fill_gaps` frames (0: none), then `filter` at `fps`.
    ///
    /// # Errors
    /// When the filter cannot be built at `fps`.
    pub fn new(fill_gaps: usize, filter: Filter, fps: f64) -> Result<Pipeline> {
        let mut stages: Vec<Box<dyn Stage>> = Vec::new();
        if fill_gaps > 0 {
            stages.push(Box::new(gaps::GapFill::new(fill_gaps)));
        }
        match filter {
            Filter::None => {}
            Filter::Butterworth { cutoff_hz, order } => {
                filter.check(fps)?;
                let d = butterworth::Design::lowpass(order / 2, cutoff_hz, fps)?;
                stages.push(Box::new(RunFilter::new(Smoother::Butterworth(
                    butterworth::Streamer::new(d, J * 3),
                ))));
            }
            Filter::SavGol { window, order } => {
                stages.push(Box::new(RunFilter::new(Smoother::SavGol(
                    savgol::Streamer::new(window, order, J * 3),
                ))));
            }
        }
        Ok(Pipeline { stages })
    }

    /// The most frames held back in all.
    pub fn lookahead(&self) -> usize {
        self.stages.iter().map(|s| s.lookahead()).sum()
    }

    /// Feed one frame; `out` gets every frame that became final, in order.
    ///
    /// # Errors
    /// What `out` returns.
    pub fn push(
        &mut self,
        f: PoseFrame,
        out: &mut dyn FnMut(PoseFrame) -> Result<()>,
    ) -> Result<()> {
        let mut cur = vec![f];
        for s in &mut self.stages {
            let mut next = Vec::new();
            for g in cur {
                s.push(g, &mut next)?;
            }
            cur = next;
        }
        cur.into_iter().try_for_each(out)
    }

    /// End of input: hand out everything still held.
    ///
    /// # Errors
    /// What `out` returns.
    pub fn finish(&mut self, out: &mut dyn FnMut(PoseFrame) -> Result<()>) -> Result<()> {
        let mut cur = Vec::new();
        for s in &mut self.stages {
            let mut next = Vec::new();
            for g in cur {
                s.push(g, &mut next)?;
            }
            s.finish(&mut next)?;
            cur = next;
        }
        cur.into_iter().try_for_each(out)
    }
}

/// A smoother over rows of joint coordinates within one run.
#[derive(Debug)]
enum Smoother {
    Butterworth(butterworth::Streamer),
    SavGol(savgol::Streamer),
}

impl Smoother {
    fn push(&mut self, x: &[f64]) -> Vec<Vec<f64>> {
        match self {
            Smoother::Butterworth(s) => s.push(x),
            Smoother::SavGol(s) => s.push(x),
        }
    }
    fn end(&mut self) -> Vec<Vec<f64>> {
        match self {
            Smoother::Butterworth(s) => s.end(),
            Smoother::SavGol(s) => s.end(),
        }
    }
    fn lookahead(&self) -> usize {
        match self {
            Smoother::Butterworth(s) => s.lookahead(),
            Smoother::SavGol(s) => s.lookahead(),
        }
    }
}

/// Applies a smoother to the poses of each run of frames that have one.
#[derive(Debug)]
struct RunFilter {
    smoother: Smoother,
    /// Frames of the current run not handed out yet.
    held: std::collections::VecDeque<PoseFrame>,
}

impl RunFilter {
    fn new(smoother: Smoother) -> RunFilter {
        RunFilter {
            smoother,
            held: Default::default(),
        }
    }

    fn release(&mut self, rows: Vec<Vec<f64>>, out: &mut Vec<PoseFrame>) {
        for r in rows {
            let mut f = self
                .held
                .pop_front()
                .expect("a smoother returned more rows than it was given");
            for j in 0..J {
                for c in 0..3 {
                    f.pose[j][c] = r[3 * j + c] as f32;
                }
            }
            out.push(f);
        }
    }
}

impl Stage for RunFilter {
    fn push(&mut self, f: PoseFrame, out: &mut Vec<PoseFrame>) -> Result<()> {
        if !f.state.has_pose() {
            let rows = self.smoother.end();
            self.release(rows, out);
            out.push(f);
            return Ok(());
        }
        let row: Vec<f64> = f.pose.iter().flatten().map(|&v| v as f64).collect();
        self.held.push_back(f);
        let rows = self.smoother.push(&row);
        self.release(rows, out);
        Ok(())
    }

    fn finish(&mut self, out: &mut Vec<PoseFrame>) -> Result<()> {
        let rows = self.smoother.end();
        self.release(rows, out);
        Ok(())
    }

    fn lookahead(&self) -> usize {
        self.smoother.lookahead()
    }
}
