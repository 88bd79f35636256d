//! The embedding API: load a trained STA-TFM once, feed per-view 2D keypoint
//! sequences with masks, get root-centred, normalised 3D poses back; long
//! sequences run as overlapping windows of the model's length, blended with
//! triangular weights so window seams do not show. Three forms: `lift` (whole
//! sequences in memory), `lift_sources` (views read in order from files of any
//! length, each frame handed out once final, memory bounded), and `Streaming`
//! (live capture: push frames, get each pose once its window is complete).
//! Legend: V views, T frames, J = 17 joints (H36M order).

use crate::autograd::Tape;
use crate::data::rig::normalise_2d;
use crate::data::skeleton::J;
use crate::error::{Error, Result};
use crate::infer::source::{FrameSource, SliceSource};
use crate::model::{Input, Kind, LoadedModel};
use crate::nn::Fwd;
use crate::tensor::Device;
use std::collections::VecDeque;
use std::path::Path;

pub use crate::infer::source::Frame2d;

/// Fewer visible keypoints than this in a view-frame: the view is masked there.
pub const MIN_VISIBLE: usize = 6;

/// A loaded STA-TFM ready to lift.
#[derive(Debug)]
pub struct Model {
    pub inner: LoadedModel,
    /// View slots and window length of the model.
    pub views: usize,
    pub window: usize,
}

/// Lifted poses for a whole sequence.
#[derive(Clone, Debug)]
pub struct Lifted {
    /// poses: [T][J] (x, y, z), root-centred, normalised (largest extent about 1), Z up.
    pub poses: Vec<[[f32; 3]; J]>,
    /// Per frame: mean over view slots of (valid ? mean keypoint confidence : 0).
    pub confidence: Vec<f32>,
    /// Per frame and joint: mean over view slots of (valid ? that keypoint's confidence : 0).
    pub joint_confidence: Vec<[f32; J]>,
    /// Views with data, per frame.
    pub valid_views: Vec<usize>,
    pub window: usize,
    pub stride: usize,
    pub warnings: Vec<String>,
}

impl Model {
    /// Load from a weights file.
    ///
    /// # Errors
    /// When the file is unreadable or not an STA-TFM.
    pub fn load(path: &Path, device: &Device) -> Result<Model> {
        Self::wrap(
            LoadedModel::load(path, device)?,
            &path.display().to_string(),
        )
    }

    /// Load from bytes (e.g. `include_bytes!`).
    ///
    /// # Errors
    /// As [`Model::load`].
    pub fn from_bytes(bytes: &[u8], device: &Device) -> Result<Model> {
        Self::wrap(
            LoadedModel::from_bytes(bytes, "<bytes>", device)?,
            "<bytes>",
        )
    }

    /// The shipped model (see `model::default_weights`).
    ///
    /// # Errors
    /// When there is none, or as [`Model::load`].
    pub fn load_default(device: &Device) -> Result<Model> {
        Self::load(&crate::model::registry::require_default_weights()?, device)
    }

    fn wrap(m: LoadedModel, name: &str) -> Result<Model> {
        let Kind::MultiViewWindow {
            views,
            frames: window,
        } = m.kind()
        else {
            return Err(Error::Invalid(format!(
                "{name}: a {} model; lifting needs a multi-view sequence model such as sta-tfm",
                m.arch()
            )));
        };
        Ok(Model {
            inner: m,
            views,
            window,
        })
    }

    /// Model input for one window starting at `start` (frames past the end are padding).
    /// `frame(v, t)` gives view v's frame t (None where missing or past the end).
    fn window_input(
        &self,
        frame: &dyn Fn(usize, usize) -> Frame2d,
        n_views: usize,
        start: usize,
    ) -> (Vec<f32>, Vec<f32>) {
        let (v_n, t_n) = (self.views, self.window);
        let mut x = vec![0.0f32; v_n * t_n * J * 3];
        let mut mask = vec![0.0f32; v_n * t_n];
        for v in 0..n_views {
            for t in 0..t_n {
                let Some(kp) = frame(v, start + t) else {
                    continue;
                };
                if kp.iter().filter(|k| k[2] > 0.0).count() < MIN_VISIBLE {
                    continue;
                }
                let mut k = kp;
                normalise_2d(&mut k);
                let b = (v * t_n + t) * J * 3;
                for j in 0..J {
                    x[b + 3 * j..b + 3 * j + 3].copy_from_slice(&k[j]);
                }
                mask[v * t_n + t] = 1.0;
            }
        }
        (x, mask)
    }

    /// Run windows starting at `starts` (batched); returns [n][T*J*3].
    fn run(
        &self,
        frame: &dyn Fn(usize, usize) -> Frame2d,
        n_views: usize,
        starts: &[usize],
    ) -> Result<Vec<Vec<f32>>> {
        let dev = self.inner.device();
        let mut input = Input {
            n: starts.len(),
            views: self.views,
            frames: self.window,
            ..Default::default()
        };
        for &st in starts {
            let (x, m) = self.window_input(frame, n_views, st);
            input.x.extend(x);
            input.mask.extend(m);
        }
        let mut tape = Tape::new();
        let mut f = Fwd::new(&mut tape, &self.inner.store);
        let y = self.inner.model.predict(&mut f, &input, &dev)?;
        Ok(f.tape
            .value(y)
            .to_vec()?
            .chunks(self.window * J * 3)
            .map(|c| c.to_vec())
            .collect())
    }

    /// Lift a whole sequence: `views[v][t]` per camera, in their order around the subject.
    /// `progress(done, total)` is called per batch of windows.
    ///
    /// # Errors
    /// With no views, more views than the model has slots, or no frames.
    pub fn lift(
        &self,
        views: &[Vec<Frame2d>],
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<Lifted> {
        let (mut poses, mut confidence, mut valid_views) = (Vec::new(), Vec::new(), Vec::new());
        let mut joint_confidence = Vec::new();
        let plan = self.lift_each(views, progress, &mut |f| {
            poses.push(f.pose);
            confidence.push(f.confidence);
            joint_confidence.push(f.joint_confidence);
            valid_views.push(f.views);
            Ok(())
        })?;
        Ok(Lifted {
            poses,
            confidence,
            joint_confidence,
            valid_views,
            window: plan.window,
            stride: plan.stride,
            warnings: plan.warnings,
        })
    }

    /// How a sequence will be lifted, and what is wrong with it, before any model work.
    ///
    /// # Errors
    /// With no views, more views than the model has slots, or no frames.
    pub fn plan(&self, views: &[Vec<Frame2d>]) -> Result<LiftPlan> {
        let counts: Vec<usize> = views.iter().map(Vec::len).collect();
        let mut plan = self.plan_counts(&counts)?;
        let poor = (0..plan.frames)
            .filter(|&t| {
                frame_stats(
                    views.iter().map(|s| s.get(t).copied().flatten()),
                    self.views,
                )
                .valid
                    < 2
            })
            .count();
        plan.warnings = warnings(poor, &counts);
        Ok(plan)
    }

    /// The windows for views of these frame counts (warnings come after lifting).
    ///
    /// # Errors
    /// With no views, more views than the model has slots, or no frames.
    pub fn plan_counts(&self, counts: &[usize]) -> Result<LiftPlan> {
        if counts.is_empty() {
            return Err(Error::Invalid(
                "no views given; STA-TFM lifts 2 to 4 calibration-free camera views".into(),
            ));
        }
        if counts.len() > self.views {
            return Err(Error::Invalid(format!(
                "{} views given; this model has {} view slots",
                counts.len(),
                self.views
            )));
        }
        let n = counts.iter().copied().max().unwrap_or(0);
        if n == 0 {
            return Err(Error::Invalid("every view is empty (no frames)".into()));
        }
        let t_n = self.window;
        let stride = (t_n / 2).max(1);
        let mut starts: Vec<usize> = if n <= t_n {
            vec![0]
        } else {
            (0..=n - t_n).step_by(stride).collect()
        };
        if n > t_n && *starts.last().unwrap() != n - t_n {
            starts.push(n - t_n);
        }
        Ok(LiftPlan {
            frames: n,
            window: t_n,
            stride,
            starts,
            warnings: vec![],
        })
    }

    /// Lift in-memory views, handing each frame to `emit` in order (see [`Model::lift_sources`]).
    ///
    /// # Errors
    /// As [`Model::lift_sources`].
    pub fn lift_each(
        &self,
        views: &[Vec<Frame2d>],
        progress: &mut dyn FnMut(usize, usize),
        emit: &mut dyn FnMut(PoseFrame) -> Result<()>,
    ) -> Result<LiftPlan> {
        let mut srcs: Vec<SliceSource> = views.iter().map(|v| SliceSource::new(v)).collect();
        let mut refs: Vec<&mut dyn FrameSource> =
            srcs.iter_mut().map(|s| s as &mut dyn FrameSource).collect();
        self.lift_sources(&mut refs, progress, &mut |_, _| {}, emit)
    }

    /// Lift views read in order from `sources` (one per camera, in their
    /// order around the subject): frames are read as the windows need them
    /// (`on_input(t, frames)` sees each frame's 2D once), and each lifted frame
    /// goes to `emit`, in order, as soon as no later window overlaps it. Input
    /// and blend state span about five windows, so memory is bounded however
    /// long the sequence is. The returned plan carries the warnings.
    ///
    /// # Errors
    /// As [`Model::plan_counts`], on read or model errors, or what `emit` returns.
    pub fn lift_sources(
        &self,
        sources: &mut [&mut dyn FrameSource],
        progress: &mut dyn FnMut(usize, usize),
        on_input: &mut dyn FnMut(usize, &[Frame2d]),
        emit: &mut dyn FnMut(PoseFrame) -> Result<()>,
    ) -> Result<LiftPlan> {
        let counts: Vec<usize> = sources.iter().map(|s| s.frames()).collect();
        let mut plan = self.plan_counts(&counts)?;
        let (n, t_n, n_views) = (plan.frames, plan.window, sources.len());
        // Input frames in_base.. per view, and blend accumulators for frames base.. .
        let mut input: VecDeque<Vec<Frame2d>> = VecDeque::new();
        let (mut in_base, mut base, mut poor) = (0usize, 0usize, 0usize);
        let mut sum: VecDeque<([[f32; 3]; J], f32)> = VecDeque::new();
        let batch = 8;
        let chunks: Vec<&[usize]> = plan.starts.chunks(batch).collect();
        for (k, chunk) in chunks.iter().enumerate() {
            let end = (chunk[chunk.len() - 1] + t_n).min(n);
            while in_base + input.len() < end {
                let t = in_base + input.len();
                let mut fr = Vec::with_capacity(n_views);
                for s in sources.iter_mut() {
                    fr.push(s.next_frame()?.flatten());
                }
                on_input(t, &fr);
                input.push_back(fr);
            }
            let frame = |v: usize, t: usize| {
                if t >= in_base {
                    input.get(t - in_base).and_then(|f| f[v])
                } else {
                    None
                }
            };
            let outs = self.run(&frame, n_views, chunk)?;
            for (&st, out) in chunk.iter().zip(outs) {
                for t in 0..t_n.min(n - st) {
                    let idx = st + t - base;
                    while sum.len() <= idx {
                        sum.push_back(([[0.0; 3]; J], 0.0));
                    }
                    // Triangular weights: a window's edges count least, so seams blend.
                    let w = (t + 1).min(t_n - t) as f32;
                    let slot = &mut sum[idx];
                    for j in 0..J {
                        for c in 0..3 {
                            slot.0[j][c] += w * out[(t * J + j) * 3 + c];
                        }
                    }
                    slot.1 += w;
                }
            }
            // Frames before the next batch's first window are final.
            let upto = chunks.get(k + 1).map_or(n, |c| c[0]);
            while base < upto {
                let (p, w) = sum.pop_front().unwrap_or(([[0.0; 3]; J], 0.0));
                let fr = input.pop_front().unwrap_or_default();
                in_base += 1;
                let st = frame_stats(fr.iter().copied(), self.views);
                poor += (st.valid < 2) as usize;
                emit(PoseFrame {
                    index: base,
                    pose: p.map(|q| q.map(|c| c / w.max(1e-12))),
                    confidence: st.confidence,
                    joint_confidence: st.joints,
                    views: st.valid,
                    state: if st.valid > 0 {
                        PoseState::Lifted
                    } else {
                        PoseState::Missing
                    },
                })?;
                base += 1;
            }
            progress(((k + 1) * batch).min(plan.starts.len()), plan.starts.len());
        }
        plan.warnings = warnings(poor, &counts);
        Ok(plan)
    }
}

fn warnings(poor: usize, counts: &[usize]) -> Vec<String> {
    let n = counts.iter().copied().max().unwrap_or(0);
    let mut w = Vec::new();
    if poor * 2 > n {
        w.push(format!("fewer than two views have data in {poor} of {n} frames; STA-TFM needs at least two views, so accuracy will be poor"));
    }
    if counts.iter().any(|&l| l * 2 < n) {
        w.push(format!("views have very different frame counts ({counts:?}); frames are aligned by index and missing frames are masked"));
    }
    w
}

/// One finished output frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseFrame {
    pub index: usize,
    /// (x, y, z) per H36M joint, root-centred, normalised, Z up; meaningless
    /// where `state` is [`PoseState::Missing`].
    pub pose: [[f32; 3]; J],
    /// Mean over view slots of (valid ? mean keypoint confidence : 0).
    pub confidence: f32,
    /// Per joint: mean over view slots of (valid ? that keypoint's confidence : 0).
    /// 0 for a joint no view saw: the model inferred it from the rest of the body.
    pub joint_confidence: [f32; J],
    /// Views with data in this frame.
    pub views: usize,
    pub state: PoseState,
}

/// Where a frame's pose comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PoseState {
    /// Lifted from at least one view with data.
    Lifted,
    /// No view had data in this frame: there is no pose (outputs leave it empty).
    Missing,
    /// Missing, then filled by interpolation between the lifted frames around
    /// a short gap (`--fill-gaps`).
    Interpolated,
}

impl PoseState {
    /// Whether the frame has a pose to write.
    pub fn has_pose(self) -> bool {
        self != PoseState::Missing
    }
}

impl Lifted {
    /// Frame `t` as the streaming API hands it out.
    ///
    /// # Panics
    /// When `t` is out of range.
    pub fn frame(&self, t: usize) -> PoseFrame {
        PoseFrame {
            index: t,
            pose: self.poses[t],
            confidence: self.confidence[t],
            joint_confidence: self.joint_confidence[t],
            views: self.valid_views[t],
            state: if self.valid_views[t] > 0 {
                PoseState::Lifted
            } else {
                PoseState::Missing
            },
        }
    }
}

/// The windows a sequence is lifted with.
#[derive(Clone, Debug)]
pub struct LiftPlan {
    pub frames: usize,
    pub window: usize,
    pub stride: usize,
    /// First frame of each window.
    pub starts: Vec<usize>,
    pub warnings: Vec<String>,
}

/// What one frame's 2D says about its pose.
struct FrameStats {
    /// Mean over the view slots of the valid views' mean keypoint confidence.
    confidence: f32,
    /// Per joint: mean over the view slots of the valid views' keypoint confidence.
    joints: [f32; J],
    /// Views with at least MIN_VISIBLE keypoints (the model's mask).
    valid: usize,
}

fn frame_stats(frames: impl Iterator<Item = Frame2d>, slots: usize) -> FrameStats {
    let mut st = FrameStats {
        confidence: 0.0,
        joints: [0.0; J],
        valid: 0,
    };
    for kp in frames.flatten() {
        let (s, k) = kp
            .iter()
            .filter(|k| k[2] > 0.0)
            .fold((0.0f32, 0usize), |(s, k), q| (s + q[2], k + 1));
        if k >= MIN_VISIBLE {
            st.valid += 1;
            st.confidence += s / k as f32 / slots as f32;
            for (j, q) in kp.iter().enumerate() {
                st.joints[j] += q[2].max(0.0) / slots as f32;
            }
        }
    }
    st
}

/// Live capture: push one frame (all views) at a time; every `stride` frames,
/// once `window` frames have arrived, the newest `stride` frames' poses come back.
#[derive(Debug)]
pub struct Streaming<'a> {
    model: &'a Model,
    buf: Vec<Vec<Frame2d>>,
    seen: usize,
    /// Frames 0..returned have been handed out.
    returned: usize,
    pub stride: usize,
}

impl<'a> Streaming<'a> {
    /// A stream over `views` cameras.
    pub fn new(model: &'a Model, views: usize, stride: usize) -> Streaming<'a> {
        Streaming {
            model,
            buf: vec![Vec::new(); views],
            seen: 0,
            returned: 0,
            stride: stride.clamp(1, model.window),
        }
    }

    /// Add one frame; returns (frame index, pose) for each frame that became final.
    ///
    /// # Errors
    /// When the frame has the wrong number of views or the model fails.
    pub fn push(&mut self, frame: &[Frame2d]) -> Result<Vec<(usize, [[f32; 3]; J])>> {
        if frame.len() != self.buf.len() {
            return Err(Error::Invalid(format!(
                "a frame with {} views; the stream has {}",
                frame.len(),
                self.buf.len()
            )));
        }
        for (b, f) in self.buf.iter_mut().zip(frame) {
            b.push(*f);
            if b.len() > self.model.window {
                b.remove(0);
            }
        }
        self.seen += 1;
        let full = self.buf[0].len() == self.model.window;
        if !full || (self.seen - self.model.window) % self.stride != 0 {
            return Ok(vec![]);
        }
        self.run_tail()
    }

    /// End of the stream: the poses of the frames not returned yet (the last
    /// window's tail, or every frame of a stream shorter than a window, which
    /// is padded and masked).
    ///
    /// # Errors
    /// When the model fails.
    pub fn finish(&mut self) -> Result<Vec<(usize, [[f32; 3]; J])>> {
        if self.returned == self.seen {
            return Ok(vec![]);
        }
        self.run_tail()
    }

    /// Run the buffered window and return frames returned..seen.
    fn run_tail(&mut self) -> Result<Vec<(usize, [[f32; 3]; J])>> {
        let buf = &self.buf;
        let out = self
            .model
            .run(&|v, t| buf[v].get(t).copied().flatten(), buf.len(), &[0])?
            .remove(0);
        let first = self.seen - buf[0].len();
        let from = self.returned.max(first);
        self.returned = self.seen;
        Ok((from..self.seen)
            .map(|f| {
                let t = f - first;
                (
                    f,
                    std::array::from_fn(|j| {
                        [
                            out[(t * J + j) * 3],
                            out[(t * J + j) * 3 + 1],
                            out[(t * J + j) * 3 + 2],
                        ]
                    }),
                )
            })
            .collect())
    }
}
