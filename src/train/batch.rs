//! Batches of dataset windows as model inputs and targets, per architecture.
//! Legend: B batch, V views, T frames, J joints.

use crate::data::camera::Camera;
use crate::data::rig::Window;
use crate::data::skeleton::J;
use glam::DVec3;

/// Inputs and targets for one step.
#[derive(Clone, Debug)]
pub struct Batch {
    /// Model input shape and data.
    pub x_shape: Vec<usize>,
    pub x: Vec<f32>,
    /// STA-TFM: [B, V, T] view mask; MPL: [B*T, V] view mask; DSTformer: empty.
    pub mask: Vec<f32>,
    /// Target shape [B', T', J, 3] and data (normalised).
    pub target_shape: Vec<usize>,
    pub target: Vec<f32>,
    /// Frame weights [B' * T'] (0 on padding and, for the backbone, on frames its view missed).
    pub weights: Vec<f32>,
}

/// STA-TFM: x [B, V, T, J, 3], mask [B, V, T], target [B, T, J, 3].
pub fn sta_tfm(ws: &[&Window], views: usize, frames: usize) -> Batch {
    let b = ws.len();
    Batch {
        x_shape: vec![b, views, frames, J, 3],
        x: ws.iter().flat_map(|w| w.x2d.iter().copied()).collect(),
        mask: ws.iter().flat_map(|w| w.mask.iter().copied()).collect(),
        target_shape: vec![b, frames, J, 3],
        target: ws.iter().flat_map(|w| w.target.iter().copied()).collect(),
        weights: ws
            .iter()
            .flat_map(|w| w.frame_weight.iter().copied())
            .collect(),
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

/// Monocular DSTformer pretraining: every view of every window with at least
/// one valid frame becomes a sequence; x [N, T, J, 3], target in that camera's
/// frame, weights = padding weight x view mask.
pub fn dstformer(ws: &[&Window], views: usize, frames: usize) -> Batch {
    let (mut x, mut target, mut weights) = (Vec::new(), Vec::new(), Vec::new());
    let mut n = 0;
    for w in ws {
        for v in 0..views {
            let m = &w.mask[v * frames..(v + 1) * frames];
            if m.iter().all(|&a| a == 0.0) {
                continue;
            }
            x.extend_from_slice(&w.x2d[v * frames * J * 3..(v + 1) * frames * J * 3]);
            target.extend(to_camera_frame(&w.target, w, v, frames));
            weights.extend(m.iter().zip(&w.frame_weight).map(|(a, b)| a * b));
            n += 1;
        }
    }
    Batch {
        x_shape: vec![n, frames, J, 3],
        x,
        mask: vec![],
        target_shape: vec![n, frames, J, 3],
        target,
        weights,
    }
}

/// MPL, frame by frame: x [B*T, V, J, 3], mask [B*T, V], target [B*T, 1, J, 3].
pub fn mpl(ws: &[&Window], views: usize, frames: usize) -> Batch {
    let b = ws.len();
    let mut x = Vec::with_capacity(b * frames * views * J * 3);
    let mut mask = Vec::with_capacity(b * frames * views);
    for w in ws {
        for t in 0..frames {
            for v in 0..views {
                let base = (v * frames + t) * J * 3;
                x.extend_from_slice(&w.x2d[base..base + J * 3]);
                mask.push(w.mask[v * frames + t]);
            }
        }
    }
    Batch {
        x_shape: vec![b * frames, views, J, 3],
        x,
        mask,
        target_shape: vec![b * frames, 1, J, 3],
        target: ws.iter().flat_map(|w| w.target.iter().copied()).collect(),
        weights: ws
            .iter()
            .flat_map(|w| w.frame_weight.iter().copied())
            .collect(),
    }
}
