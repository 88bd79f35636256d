//! From the model's normalised units to metres: a pose's standing height,
//! and the scale that makes a subject as tall as given. Used by the output
//! writer (streamed) and by [`crate::infer::Lifted`] (whole sequences) alike.

use crate::data::skeleton::J;

pub use crate::data::skeleton::height_proxy;

/// Scale factor that makes the median height proxy equal `height_m` (1 for no usable pose).
pub fn height_scale(poses: &[[[f32; 3]; J]], height_m: f32) -> f32 {
    let mut h: Vec<f32> = poses
        .iter()
        .map(height_proxy)
        .filter(|v| v.is_finite() && *v > 0.0)
        .collect();
    if h.is_empty() {
        return 1.0;
    }
    h.sort_by(f32::total_cmp);
    height_m / h[h.len() / 2]
}

/// With a height, the scale is the median height proxy over this many
/// leading frames with a pose (all of a shorter clip), so output can stream after them.
pub const HEIGHT_FRAMES: usize = 3000;

/// The subject height assumed when none is given, in metres (Pose2Sim's
/// `default_height` too): the outputs are in metres either way, and the
/// report says the height was assumed.
pub const DEFAULT_HEIGHT_M: f32 = 1.7;

/// The scale for a subject `height_m` tall over a sequence, by the writer's
/// rule: the median height proxy of its first [`HEIGHT_FRAMES`] poses.
pub fn sequence_scale<'a>(poses: impl Iterator<Item = &'a [[f32; 3]; J]>, height_m: f32) -> f32 {
    let first: Vec<[[f32; 3]; J]> = poses.take(HEIGHT_FRAMES).copied().collect();
    height_scale(&first, height_m)
}
