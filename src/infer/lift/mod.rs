//! The embedding API: load a trained STA-TFM once, feed per-view 2D keypoint
//! sequences with masks, get root-centred 3D poses back (normalised, and in
//! metres for a given subject height); long sequences run as overlapping
//! windows of the model's length, blended with triangular weights so window
//! seams do not show. Three forms, all handing out [`PoseFrame`]s: `lift`
//! (whole sequences in memory), `lift_sources` (views read in order from files
//! of any length, each frame handed out once final, memory bounded), and
//! `Streaming` (live capture: push frames, get each pose once its window is
//! complete). Joints are indexed by [`Joint`] (`pose[Joint::Head]`).
//!
//! This file: the model, its windows and the whole-sequence forms;
//! `frame.rs`: what comes out ([`PoseFrame`], [`Lifted`]); `streaming.rs`:
//! [`Streaming`].
//! Legend: V views, T frames, J = 17 joints (H36M order).

mod frame;
mod streaming;

pub use frame::{Lifted, Pose, PoseFrame, PoseState, MIN_VISIBLE};
pub use streaming::Streaming;

use crate::data::rig::normalise_2d;
pub use crate::data::skeleton::Joint;
use crate::data::skeleton::J;
use crate::error::{Error, Result};
use crate::infer::scale;
use crate::infer::source::{FrameSource, SliceSource};
use crate::model::batch::{best_yaw, turn_about_z, TargetYaw};
use crate::model::test_time::{self, TestTime};
use crate::model::{Input, Kind, LoadedModel};
use crate::tensor::Device;
use frame::frame_stats;
use std::collections::VecDeque;
use std::path::Path;

pub use crate::infer::source::Frame2d;

/// A loaded STA-TFM ready to lift.
#[derive(Debug)]
pub struct Model {
    pub inner: LoadedModel,
    /// View slots and window length of the model.
    pub views: usize,
    pub window: usize,
    /// The yaw its output has (from the weights' metadata; `anchored` for a model
    /// given in memory). A yaw-free model's windows are each turned about Z onto
    /// the poses before them where they overlap ([`chain_yaw`]), so a sequence
    /// keeps the yaw of its first window.
    pub target_yaw: TargetYaw,
    /// The input as given, or averaged with its mirror image ([`TestTime`]; the default: flip).
    pub test_time: TestTime,
}

/// Sees `(t, frames)`: frame t's 2D in every view.
pub type InputHook<'a> = &'a mut dyn FnMut(usize, &[Frame2d]);
/// Sees `(done, total)`.
pub type ProgressHook<'a> = &'a mut dyn FnMut(usize, usize);

/// Optional observers of a lift (all `None` by default).
#[derive(Default)]
pub struct LiftHooks<'a> {
    /// `(windows done, windows in all)`, after each batch of windows.
    pub progress: Option<ProgressHook<'a>>,
    /// `(t, frames)`: frame t's 2D in every view, once, as it is read.
    pub input: Option<InputHook<'a>>,
}

impl std::fmt::Debug for LiftHooks<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.debug_struct("LiftHooks")
            .field("progress", &self.progress.is_some())
            .field("input", &self.input.is_some())
            .finish()
    }
}

impl Model {
    /// The shipped model's weights file: `$STA_TFM_WEIGHTS` if set, else
    /// `weights/sta-tfm-small.safetensors` beside the sources or the executable.
    pub fn default_weights() -> Option<std::path::PathBuf> {
        crate::model::registry::default_weights()
    }

    /// Load from a weights file.
    ///
    /// ```
    /// # fn main() -> sta_tfm::Result<()> {
    /// use sta_tfm::infer::Model;
    /// use sta_tfm::model::LoadedModel;
    /// use sta_tfm::Device;
    /// let path = std::env::temp_dir().join(format!("doc-load-{}.safetensors", std::process::id()));
    /// LoadedModel::init("sta-tfm", "tiny", &Device::Cpu, 0)?.save(&path, &Default::default())?;
    /// let model = Model::load(&path, &Device::Cpu)?;
    /// assert_eq!(model.views, 4);
    /// # std::fs::remove_file(&path).ok();
    /// # Ok(())
    /// # }
    /// ```
    ///
    /// # Errors
    /// When the file is unreadable or not an STA-TFM.
    pub fn load(path: &Path, device: &Device) -> Result<Model> {
        let file = crate::io::tensors::read(path)?;
        Ok(Model {
            target_yaw: TargetYaw::from_metadata(&file.metadata, path)?,
            ..Self::wrap(
                LoadedModel::from_file(&file, path, device)?,
                &path.display().to_string(),
            )?
        })
    }

    /// Load from bytes (e.g. `include_bytes!`).
    ///
    /// # Errors
    /// As [`Model::load`].
    pub fn from_bytes(bytes: &[u8], device: &Device) -> Result<Model> {
        let path = Path::new("<bytes>");
        let file = crate::io::tensors::parse(path, bytes)?;
        Ok(Model {
            target_yaw: TargetYaw::from_metadata(&file.metadata, path)?,
            ..Self::wrap(LoadedModel::from_file(&file, path, device)?, "<bytes>")?
        })
    }

    /// The shipped model ([`Model::default_weights`]).
    ///
    /// ```
    /// # fn main() -> sta_tfm::Result<()> {
    /// use sta_tfm::infer::Model;
    /// use sta_tfm::Device;
    /// if Model::default_weights().is_some() {
    ///     let model = Model::load_default(&Device::Cpu)?;
    ///     assert!(model.window >= 2);
    /// }
    /// # Ok(())
    /// # }
    /// ```
    ///
    /// # Errors
    /// When there is none, or as [`Model::load`].
    pub fn load_default(device: &Device) -> Result<Model> {
        Self::load(&crate::model::registry::require_default_weights()?, device)
    }

    /// A model already in memory (e.g. freshly initialised, for tests).
    ///
    /// # Errors
    /// When it is not a multi-view sequence model.
    pub fn from_loaded(m: LoadedModel) -> Result<Model> {
        let name = m.arch().to_string();
        Self::wrap(m, &name)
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
            target_yaw: TargetYaw::Anchored,
            test_time: TestTime::default(),
        })
    }

    /// The model run as `test_time` says from now on.
    pub fn with_test_time(self, test_time: TestTime) -> Model {
        Model { test_time, ..self }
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
    pub(super) fn run(
        &self,
        frame: &dyn Fn(usize, usize) -> Frame2d,
        n_views: usize,
        starts: &[usize],
    ) -> Result<Vec<Vec<f32>>> {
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
        Ok(
            test_time::predict(&self.inner, &input, self.target_yaw, self.test_time)?
                .chunks(self.window * J * 3)
                .map(|c| c.to_vec())
                .collect(),
        )
    }

    /// Lift a whole sequence: `views[v][t]` per camera, in their order around
    /// the subject (pixels and confidence per H36M joint; `None` where nobody was seen).
    ///
    /// ```
    /// # fn main() -> sta_tfm::Result<()> {
    /// use sta_tfm::infer::{Joint, Model};
    /// use sta_tfm::model::LoadedModel;
    /// use sta_tfm::Device;
    /// let model = Model::from_loaded(LoadedModel::init("sta-tfm", "tiny", &Device::Cpu, 0)?)?;
    /// // Two cameras, 30 frames of one person: x, y in pixels and a confidence per joint.
    /// let person = |v: usize| Some(std::array::from_fn(|j| [300.0 + 10.0 * j as f32 + v as f32, 100.0 + 20.0 * j as f32, 0.9]));
    /// let views = vec![vec![person(0); 30], vec![person(1); 30]];
    /// let lifted = model.lift(&views)?;
    /// let head_m = lifted.pose_m(0)[Joint::Head]; // metres, for a 1.7 m subject
    /// assert_eq!(lifted.poses.len(), 30);
    /// assert!(head_m.iter().all(|c| c.is_finite()));
    /// # Ok(())
    /// # }
    /// ```
    ///
    /// # Errors
    /// With no views, more views than the model has slots, or no frames.
    pub fn lift(&self, views: &[Vec<Frame2d>]) -> Result<Lifted> {
        self.lift_with(views, LiftHooks::default())
    }

    /// [`Model::lift`] with observers.
    ///
    /// # Errors
    /// As [`Model::lift`].
    pub fn lift_with(&self, views: &[Vec<Frame2d>], hooks: LiftHooks) -> Result<Lifted> {
        let (mut poses, mut confidence, mut valid_views) = (Vec::new(), Vec::new(), Vec::new());
        let mut joint_confidence = Vec::new();
        let plan = self.lift_each(views, hooks, &mut |f| {
            poses.push(f.pose);
            confidence.push(f.confidence);
            joint_confidence.push(f.joint_confidence);
            valid_views.push(f.views);
            Ok(())
        })?;
        let mut l = Lifted {
            poses,
            scale: 1.0,
            height_m: scale::DEFAULT_HEIGHT_M,
            confidence,
            joint_confidence,
            valid_views,
            window: plan.window,
            stride: plan.stride,
            warnings: plan.warnings,
        };
        l.set_height(scale::DEFAULT_HEIGHT_M);
        Ok(l)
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
        hooks: LiftHooks,
        emit: &mut dyn FnMut(PoseFrame) -> Result<()>,
    ) -> Result<LiftPlan> {
        let mut srcs: Vec<SliceSource> = views.iter().map(|v| SliceSource::new(v)).collect();
        let mut refs: Vec<&mut dyn FrameSource> =
            srcs.iter_mut().map(|s| s as &mut dyn FrameSource).collect();
        self.lift_sources_with(&mut refs, hooks, emit)
    }

    /// Lift views read in order from `sources` (one per camera, in their
    /// order around the subject): frames are read as the windows need them,
    /// and each lifted frame goes to `emit`, in order, as soon as no later
    /// window overlaps it. Input and blend state span about five windows, so
    /// memory is bounded however long the sequence is. The returned plan
    /// carries the warnings.
    ///
    /// ```
    /// # fn main() -> sta_tfm::Result<()> {
    /// use sta_tfm::infer::source::{FrameSource, SliceSource};
    /// use sta_tfm::infer::Model;
    /// use sta_tfm::model::LoadedModel;
    /// use sta_tfm::Device;
    /// let model = Model::from_loaded(LoadedModel::init("sta-tfm", "tiny", &Device::Cpu, 0)?)?;
    /// let person = Some(std::array::from_fn(|j| [300.0 + 10.0 * j as f32, 100.0 + 20.0 * j as f32, 0.9]));
    /// let (a, b) = (vec![person; 50], vec![person; 50]);
    /// // Any FrameSource: files opened with source::open_view, or frames in memory.
    /// let (mut a, mut b) = (SliceSource::new(&a), SliceSource::new(&b));
    /// let mut sources: Vec<&mut dyn FrameSource> = vec![&mut a, &mut b];
    /// let mut n = 0;
    /// model.lift_sources(&mut sources, &mut |frame| {
    ///     assert_eq!(frame.index, n);
    ///     n += 1;
    ///     Ok(())
    /// })?;
    /// assert_eq!(n, 50);
    /// # Ok(())
    /// # }
    /// ```
    ///
    /// # Errors
    /// As [`Model::plan_counts`], on read or model errors, or what `emit` returns.
    pub fn lift_sources(
        &self,
        sources: &mut [&mut dyn FrameSource],
        emit: &mut dyn FnMut(PoseFrame) -> Result<()>,
    ) -> Result<LiftPlan> {
        self.lift_sources_with(sources, LiftHooks::default(), emit)
    }

    /// [`Model::lift_sources`] with observers: `hooks.input` sees each
    /// frame's 2D once as it is read, `hooks.progress` the windows done.
    ///
    /// # Errors
    /// As [`Model::lift_sources`].
    pub fn lift_sources_with(
        &self,
        sources: &mut [&mut dyn FrameSource],
        mut hooks: LiftHooks,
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
                if let Some(h) = hooks.input.as_mut() {
                    h(t, &fr);
                }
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
            for (&st, mut out) in chunk.iter().zip(outs) {
                if self.target_yaw == TargetYaw::Free {
                    // The blend so far over this window's frames (weight 0 where none yet).
                    let done: Vec<([[f32; 3]; J], f32)> = (0..t_n.min(n - st))
                        .map(|t| {
                            sum.get(st + t - base)
                                .map_or(([[0.0; 3]; J], 0.0), |(p, w)| {
                                    (p.map(|q| q.map(|c| c / w.max(1e-12))), *w)
                                })
                        })
                        .collect();
                    chain_yaw(&mut out, &done);
                }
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
                emit(PoseFrame::new(
                    base,
                    p.map(|q| q.map(|c| c / w.max(1e-12))),
                    &st,
                ))?;
                base += 1;
            }
            if let Some(p) = hooks.progress.as_mut() {
                p(((k + 1) * batch).min(plan.starts.len()), plan.starts.len());
            }
        }
        plan.warnings = warnings(poor, &counts);
        Ok(plan)
    }
}

/// Turn a yaw-free model's window output `out` [T, J, 3] about Z onto `before`: per
/// frame of the window, the pose already made for it and its weight (0: none), so the
/// window joins the sequence in the yaw of the windows before it (the best yaw over
/// the overlap, `model::batch::best_yaw`). No overlap: left as it is.
pub(super) fn chain_yaw(out: &mut [f32], before: &[([[f32; 3]; J], f32)]) {
    let t_n = before.len();
    let prev: Vec<f32> = before
        .iter()
        .flat_map(|(p, _)| p.iter().flatten().copied())
        .collect();
    let w: Vec<f32> = before.iter().map(|b| b.1).collect();
    if w.iter().all(|&x| x == 0.0) {
        return;
    }
    let yaw = best_yaw(&prev, &out[..t_n * J * 3], &w);
    let turned = turn_about_z(out, yaw);
    out.copy_from_slice(&turned);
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

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(t: usize) -> [[f32; 3]; J] {
        std::array::from_fn(|j| {
            let k = (t * J + j) as f32;
            [(k * 0.37).sin(), (k * 0.53).cos(), (k * 0.11).sin() * 0.5]
        })
    }

    #[test]
    fn a_window_is_turned_onto_the_poses_before_it_where_they_overlap() {
        // Frames 0-3 are done; the window (frames 0-5) is the same motion turned by 0.7 rad.
        let t_n = 6;
        let truth: Vec<f32> = (0..t_n).flat_map(|t| pose(t).concat()).collect();
        let mut out = turn_about_z(&truth, 0.7);
        let before: Vec<([[f32; 3]; J], f32)> = (0..t_n)
            .map(|t| {
                if t < 4 {
                    (pose(t), 1.0)
                } else {
                    ([[0.0; 3]; J], 0.0)
                }
            })
            .collect();
        chain_yaw(&mut out, &before);
        // Every frame, the new ones too, back in the sequence's yaw: f32 rounding of
        // two turns of values below 1.5 (1e-5).
        let err = out
            .iter()
            .zip(&truth)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f32::max);
        assert!(err < 1e-5, "{err}");
        // Nothing before it (the first window): left as it is.
        let mut first = turn_about_z(&truth, 0.7);
        chain_yaw(&mut first, &vec![([[0.0; 3]; J], 0.0); t_n]);
        assert_eq!(first, turn_about_z(&truth, 0.7));
    }

    #[test]
    fn the_target_yaw_comes_from_the_weights() {
        let dir = std::env::temp_dir().join(format!("sta-lift-yaw-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let m = LoadedModel::init("sta-tfm", "tiny", &Device::Cpu, 0).unwrap();
        let (plain, free) = (dir.join("plain.safetensors"), dir.join("free.safetensors"));
        m.save(&plain, &Default::default()).unwrap();
        let extra = [("target_yaw".to_string(), "free".to_string())].into();
        m.save(&free, &extra).unwrap();
        assert_eq!(
            Model::load(&plain, &Device::Cpu).unwrap().target_yaw,
            TargetYaw::Anchored
        );
        assert_eq!(
            Model::load(&free, &Device::Cpu).unwrap().target_yaw,
            TargetYaw::Free
        );
        let bytes = std::fs::read(&free).unwrap();
        assert_eq!(
            Model::from_bytes(&bytes, &Device::Cpu).unwrap().target_yaw,
            TargetYaw::Free
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
