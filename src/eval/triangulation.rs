//! The calibrated baseline: confidence-weighted linear (DLT) triangulation of
//! each joint from the views that see it, with the true cameras.

use crate::data::camera::{triangulate, Camera};
use crate::data::rig::Window;
use crate::data::skeleton::J;

/// Triangulate a window: x2d_px [V, T, J, 3] pixels with confidence, mask [V, T],
/// cameras [V, 18] -> [T, J, 3] in the rig's world. A joint seen by fewer than
/// two views keeps its last triangulated position in the window (the root,
/// 0, before any), so the output is always defined.
pub fn triangulate_window(w: &Window, views: usize, frames: usize) -> Vec<f32> {
    let cams: Vec<Camera> = (0..views)
        .map(|v| Camera::from_array(&w.cameras[v * 18..(v + 1) * 18]))
        .collect();
    let mut out = vec![0.0f32; frames * J * 3];
    let mut last = [[0.0f32; 3]; J];
    for t in 0..frames {
        for j in 0..J {
            let obs: Vec<(Camera, f64, f64, f64)> = (0..views)
                .filter(|&v| w.mask[v * frames + t] > 0.0)
                .map(|v| {
                    let b = ((v * frames + t) * J + j) * 3;
                    (
                        cams[v],
                        w.x2d_px[b] as f64,
                        w.x2d_px[b + 1] as f64,
                        w.x2d_px[b + 2] as f64,
                    )
                })
                .collect();
            if let Some(x) = triangulate(&obs) {
                last[j] = [x.x as f32, x.y as f32, x.z as f32];
            }
            out[(t * J + j) * 3..(t * J + j) * 3 + 3].copy_from_slice(&last[j]);
        }
    }
    out
}
