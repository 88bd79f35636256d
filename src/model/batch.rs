//! Model inputs and training targets assembled from dataset windows.
//!
//! Every model predicts from the same window layout ([`Input`]: x [N, V, T, J, 3],
//! mask [N, V, T]), which eval and infer build; a model turns it into its own
//! tensors. A training [`Batch`] is an input plus targets and frame weights,
//! assembled by the model (`PoseModel::batch`), since what a row is differs
//! (a window for the multi-view models, one valid view of a window for a
//! monocular one). Legend: N rows, V views, T frames, J joints.

use crate::data::camera::Camera;
use crate::data::rig::Window;
use crate::data::skeleton::J;
use glam::DVec3;

/// Windows of every view: x [N, V, T, J, 3] normalised 2D (x, y, confidence,
/// zeros where masked) and mask [N, V, T] (1 valid, 0 missing or padding).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Input {
    pub n: usize,
    pub views: usize,
    pub frames: usize,
    pub x: Vec<f32>,
    pub mask: Vec<f32>,
}

impl Input {
    /// The windows' 2D and masks, in window order.
    pub fn from_windows(ws: &[&Window], views: usize, frames: usize) -> Input {
        Input {
            n: ws.len(),
            views,
            frames,
            x: ws.iter().flat_map(|w| w.x2d.iter().copied()).collect(),
            mask: ws.iter().flat_map(|w| w.mask.iter().copied()).collect(),
        }
    }

    /// x's shape [N, V, T, J, 3].
    pub fn shape(&self) -> [usize; 5] {
        [self.n, self.views, self.frames, J, 3]
    }

    /// View `v` alone: [N, 1, T, J, 3] and [N, 1, T].
    pub fn view(&self, v: usize) -> Input {
        let (t, per) = (self.frames, self.frames * J * 3);
        let (mut x, mut mask) = (Vec::with_capacity(self.n * per), Vec::new());
        for i in 0..self.n {
            let r = i * self.views + v;
            x.extend_from_slice(&self.x[r * per..(r + 1) * per]);
            mask.extend_from_slice(&self.mask[r * t..(r + 1) * t]);
        }
        Input {
            n: self.n,
            views: 1,
            frames: t,
            x,
            mask,
        }
    }

    /// Frame by frame: x [N*T, V, J, 3] and mask [N*T, V] (the single-frame models' layout).
    pub fn by_frame(&self) -> (Vec<f32>, Vec<f32>) {
        let (v_n, t_n) = (self.views, self.frames);
        let mut x = Vec::with_capacity(self.x.len());
        let mut mask = Vec::with_capacity(self.mask.len());
        for i in 0..self.n {
            for t in 0..t_n {
                for v in 0..v_n {
                    let base = ((i * v_n + v) * t_n + t) * J * 3;
                    x.extend_from_slice(&self.x[base..base + J * 3]);
                    mask.push(self.mask[(i * v_n + v) * t_n + t]);
                }
            }
        }
        (x, mask)
    }
}

/// Inputs and targets for one training step.
#[derive(Clone, Debug)]
pub struct Batch {
    pub input: Input,
    /// Target shape [B', T', J, 3] and data (normalised); the prediction is
    /// reshaped to it. A single-frame model's target has T' = 1, so the loss
    /// has no velocity term for it.
    pub target_shape: Vec<usize>,
    pub target: Vec<f32>,
    /// Frame weights [B' * T'] (0 on padding and, for a monocular model, on frames its view missed).
    pub weights: Vec<f32>,
}

impl Batch {
    /// Rows of the batch (0: nothing to train on).
    pub fn rows(&self) -> usize {
        self.input.n
    }

    /// The multi-view batch: every window a row, targets [N, T, J, 3] in the world frame.
    pub fn windows(ws: &[&Window], views: usize, frames: usize) -> Batch {
        Batch {
            input: Input::from_windows(ws, views, frames),
            target_shape: vec![ws.len(), frames, J, 3],
            target: ws.iter().flat_map(|w| w.target.iter().copied()).collect(),
            weights: ws
                .iter()
                .flat_map(|w| w.frame_weight.iter().copied())
                .collect(),
        }
    }

    /// The monocular batch: every view of every window with at least one
    /// valid frame becomes a row, x [N', 1, T, J, 3], target in that camera's
    /// frame, weights = padding weight x view mask.
    pub fn views_as_rows(ws: &[&Window], views: usize, frames: usize) -> Batch {
        let (mut x, mut mask, mut target, mut weights) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let mut n = 0;
        for w in ws {
            for v in 0..views {
                let m = &w.mask[v * frames..(v + 1) * frames];
                if m.iter().all(|&a| a == 0.0) {
                    continue;
                }
                x.extend_from_slice(&w.x2d[v * frames * J * 3..(v + 1) * frames * J * 3]);
                mask.extend_from_slice(m);
                target.extend(to_camera_frame(&w.target, w, v, frames));
                weights.extend(m.iter().zip(&w.frame_weight).map(|(a, b)| a * b));
                n += 1;
            }
        }
        Batch {
            input: Input {
                n,
                views: 1,
                frames,
                x,
                mask,
            },
            target_shape: vec![n, frames, J, 3],
            target,
            weights,
        }
    }
}

/// Root-centred world points [T, J, 3] of a window (its `target` or `target_m`)
/// rotated into camera `v`'s frame (only the rotation matters): the monocular target.
pub fn to_camera_frame(points: &[f32], w: &Window, v: usize, frames: usize) -> Vec<f32> {
    let cam = Camera::from_array(&w.cameras[v * 18..(v + 1) * 18]);
    points
        .chunks(3)
        .take(frames * J)
        .flat_map(|p| {
            let q = cam.r * DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            [q.x as f32, q.y as f32, q.z as f32]
        })
        .collect()
}
