//! What a lift hands out: one [`PoseFrame`] per input frame (its pose, how
//! confident the 2D behind it was, whether it was lifted at all), or, for a
//! whole sequence, [`Lifted`] with the scale to metres.
//! Legend: J = 17 joints (H36M order).

use crate::data::skeleton::J;
use crate::infer::scale;
use crate::infer::source::Frame2d;

/// Fewer visible keypoints than this in a view-frame: the view is masked there.
pub const MIN_VISIBLE: usize = 6;

/// One pose: (x, y, z) per H36M joint, indexed by [`Joint`] or 0..J.
pub type Pose = [[f32; 3]; J];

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

impl PoseFrame {
    /// Frame `index` with its pose and what its 2D said (the one place a
    /// frame's state is decided: lifted where any view had data).
    pub(super) fn new(index: usize, pose: Pose, st: &FrameStats) -> PoseFrame {
        PoseFrame {
            index,
            pose,
            confidence: st.confidence,
            joint_confidence: st.joints,
            views: st.valid,
            state: if st.valid > 0 {
                PoseState::Lifted
            } else {
                PoseState::Missing
            },
        }
    }
}

/// Lifted poses for a whole sequence, with the scale to metres.
#[derive(Clone, Debug)]
pub struct Lifted {
    /// poses: [T][J] (x, y, z), root-centred, normalised (largest extent about 1), Z up;
    /// meaningless in frames where no view had data (`valid_views[t] == 0`).
    pub poses: Vec<Pose>,
    /// Metres per normalised unit, for a subject [`Lifted::height_m`] tall (the
    /// median standing height of the first `scale::HEIGHT_FRAMES` frames with a pose).
    pub scale: f32,
    /// The subject height the scale is for (default [`scale::DEFAULT_HEIGHT_M`]; [`Lifted::set_height`]).
    pub height_m: f32,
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

impl Lifted {
    /// Scale for a subject `height_m` tall (by the writer's rule: the median
    /// standing height of the first `scale::HEIGHT_FRAMES` frames with a pose).
    pub fn set_height(&mut self, height_m: f32) {
        let with_pose = (0..self.poses.len())
            .filter(|&t| self.valid_views[t] > 0)
            .map(|t| &self.poses[t]);
        self.scale = scale::sequence_scale(with_pose, height_m);
        self.height_m = height_m;
    }

    /// Frame `t`'s pose in metres (root-centred, Z up).
    ///
    /// # Panics
    /// When `t` is out of range.
    pub fn pose_m(&self, t: usize) -> Pose {
        self.poses[t].map(|q| q.map(|c| c * self.scale))
    }

    /// Every pose in metres.
    pub fn poses_m(&self) -> Vec<Pose> {
        (0..self.poses.len()).map(|t| self.pose_m(t)).collect()
    }

    /// Frame `t` as the streaming API hands it out.
    ///
    /// # Panics
    /// When `t` is out of range.
    pub fn frame(&self, t: usize) -> PoseFrame {
        let st = FrameStats {
            confidence: self.confidence[t],
            joints: self.joint_confidence[t],
            valid: self.valid_views[t],
        };
        PoseFrame::new(t, self.poses[t], &st)
    }
}

/// What one frame's 2D says about its pose.
pub(super) struct FrameStats {
    /// Mean over the view slots of the valid views' mean keypoint confidence.
    pub confidence: f32,
    /// Per joint: mean over the view slots of the valid views' keypoint confidence.
    pub joints: [f32; J],
    /// Views with at least MIN_VISIBLE keypoints (the model's mask).
    pub valid: usize,
}

pub(super) fn frame_stats(frames: impl Iterator<Item = Frame2d>, slots: usize) -> FrameStats {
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
