//! Live capture: frames pushed one at a time, each pose handed out once the
//! window over it is complete.
//! Legend: V views, T frames, J = 17 joints (H36M order).

use super::frame::frame_stats;
use super::{Model, PoseFrame};
use crate::data::skeleton::J;
use crate::error::{Error, Result};
use crate::infer::source::Frame2d;
use crate::model::batch::TargetYaw;
use std::collections::VecDeque;

/// Live capture: push one frame (all views) at a time; every `stride` frames,
/// once `window` frames have arrived, the newest `stride` frames' poses come
/// back, as the same [`PoseFrame`]s the whole-sequence forms hand out.
///
/// ```
/// # fn main() -> sta_tfm::Result<()> {
/// use sta_tfm::infer::{Model, Streaming};
/// use sta_tfm::model::LoadedModel;
/// use sta_tfm::Device;
/// let model = Model::from_loaded(LoadedModel::init("sta-tfm", "tiny", &Device::Cpu, 0)?)?;
/// let person = Some(std::array::from_fn(|j| [300.0 + 10.0 * j as f32, 100.0 + 20.0 * j as f32, 0.9]));
/// let mut stream = Streaming::new(&model, 2, 4);
/// let mut got = Vec::new();
/// for _ in 0..40 {
///     // One frame from each of the two cameras, as it is captured.
///     got.extend(stream.push(&[person, person])?);
/// }
/// got.extend(stream.finish()?); // the last frames, once the input ends
/// assert_eq!(got.len(), 40);
/// assert_eq!(got[39].index, 39);
/// # Ok(())
/// # }
/// ```
#[derive(Debug)]
pub struct Streaming<'a> {
    model: &'a Model,
    /// buf: [V][at most `window`] the latest frames of each view.
    buf: Vec<VecDeque<Frame2d>>,
    seen: usize,
    /// Frames 0..returned have been handed out.
    returned: usize,
    /// A yaw-free model: the poses handed out for the frames now in `buf` (at most
    /// `window`, ending at frame `returned`), onto which the next window is turned.
    handed: VecDeque<[[f32; 3]; J]>,
    pub stride: usize,
}

impl<'a> Streaming<'a> {
    /// A stream over `views` cameras, returning poses every `stride` frames
    /// (1 to the model's window).
    pub fn new(model: &'a Model, views: usize, stride: usize) -> Streaming<'a> {
        Streaming {
            model,
            buf: vec![VecDeque::new(); views],
            seen: 0,
            returned: 0,
            handed: VecDeque::new(),
            stride: stride.clamp(1, model.window),
        }
    }

    /// Add one frame (one entry per view); returns each frame that became final.
    ///
    /// # Errors
    /// When the frame has the wrong number of views or the model fails.
    pub fn push(&mut self, frame: &[Frame2d]) -> Result<Vec<PoseFrame>> {
        if frame.len() != self.buf.len() {
            return Err(Error::Invalid(format!(
                "a frame with {} views; the stream has {}",
                frame.len(),
                self.buf.len()
            )));
        }
        for (b, f) in self.buf.iter_mut().zip(frame) {
            b.push_back(*f);
            if b.len() > self.model.window {
                b.pop_front();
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
    pub fn finish(&mut self) -> Result<Vec<PoseFrame>> {
        if self.returned == self.seen {
            return Ok(vec![]);
        }
        self.run_tail()
    }

    /// Run the buffered window and return frames returned..seen.
    fn run_tail(&mut self) -> Result<Vec<PoseFrame>> {
        let buf = &self.buf;
        let out = self
            .model
            .run(&|v, t| buf[v].get(t).copied().flatten(), buf.len(), &[0])?
            .remove(0);
        let mut out = out;
        let first = self.seen - buf[0].len();
        let from = self.returned.max(first);
        if self.model.target_yaw == TargetYaw::Free {
            // The frames of this window already handed out, the latest `handed` ones.
            let overlap = from - first;
            let before: Vec<([[f32; 3]; J], f32)> = (0..self.model.window)
                .map(|t| match t < overlap {
                    true => (self.handed[self.handed.len() - overlap + t], 1.0),
                    false => ([[0.0; 3]; J], 0.0),
                })
                .collect();
            super::chain_yaw(&mut out, &before);
        }
        self.returned = self.seen;
        let frames: Vec<PoseFrame> = (from..self.seen)
            .map(|f| {
                let t = f - first;
                let st = frame_stats(buf.iter().map(|b| b[t]), self.model.views);
                let pose = std::array::from_fn(|j| {
                    let k = (t * J + j) * 3;
                    [out[k], out[k + 1], out[k + 2]]
                });
                PoseFrame::new(f, pose, &st)
            })
            .collect();
        if self.model.target_yaw == TargetYaw::Free {
            self.handed.extend(frames.iter().map(|f| f.pose));
            while self.handed.len() > self.model.window {
                self.handed.pop_front();
            }
        }
        Ok(frames)
    }
}
