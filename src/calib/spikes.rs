//! Outlier keypoints in one view's 2D, found from continuity over frames and
//! dropped before the lift and the calibration.
//!
//! A detector's outlier is one joint in one frame far from where that joint is
//! in the frames around it (the rig's detector model draws them at 25% of the
//! subject's height; real detectors jump to the other leg or to background).
//! Motion is continuous: over a few frames a joint moves a few percent of the
//! subject's size even at a run. So a keypoint further than [`SPIKE`] times the
//! subject's size from the median of the same joint in the [`REACH`] frames on
//! either side and from each of them (at least [`MIN_NEIGHBOURS`] seen, on
//! both sides) is dropped
//! (confidence 0, as a keypoint the detector did not find), which the lift and
//! the calibration already handle.
//! Legend: T frames, J = 17 joints.

use super::{median, swaps::subject_size, Keypoints};
use crate::data::skeleton::J;

/// Frames on either side a keypoint is compared with.
pub const REACH: usize = 2;

/// Fewer neighbours than this seen: the keypoint is kept.
pub const MIN_NEIGHBOURS: usize = 2;

/// How far from its neighbours' median, as a fraction of the subject's size,
/// a keypoint is an outlier: 0.1. Well above what motion and noise give
/// (at 30 fps a foot in swing moves about 5% of the height a frame, so the
/// median of two frames on either side is within about 2% of it, and 1-3%
/// noise adds as much again), and well below the rig's outliers (25%).
pub const SPIKE: f64 = 0.1;

/// seq: [T] one view's 2D, changed in place: every outlier keypoint dropped.
/// Returns how many were dropped.
pub fn drop_spikes(seq: &mut [Option<Keypoints>]) -> usize {
    let Some(size) = subject_size(seq) else {
        return 0;
    };
    let n = seq.len();
    let mut dropped = Vec::new();
    for t in 0..n {
        let Some(kp) = seq[t] else {
            continue;
        };
        for j in 0..J {
            if kp[j][2] <= 0.0 {
                continue;
            }
            let seen = |u: usize| seq[u].map(|k| k[j]).filter(|k| k[2] > 0.0);
            let before: Vec<[f32; 3]> = (t.saturating_sub(REACH)..t).filter_map(seen).collect();
            let after: Vec<[f32; 3]> = (t + 1..(t + REACH + 1).min(n)).filter_map(seen).collect();
            // Neighbours on both sides: from one side alone a fast joint's
            // median lags it by more than the bound.
            if before.is_empty() || after.is_empty() || before.len() + after.len() < MIN_NEIGHBOURS
            {
                continue;
            }
            let near: Vec<(f64, f64)> = before
                .iter()
                .chain(&after)
                .map(|k| (k[0] as f64, k[1] as f64))
                .collect();
            let (x, y) = (kp[j][0] as f64, kp[j][1] as f64);
            let mx = median(near.iter().map(|p| p.0).collect());
            let my = median(near.iter().map(|p| p.1).collect());
            // Far from the neighbours' median and from each of them: two
            // outliers among the neighbours can move the median, not the good
            // neighbours nearer.
            let bound = SPIKE * size;
            if (x - mx).hypot(y - my) > bound
                && near.iter().all(|p| (x - p.0).hypot(y - p.1) > bound)
            {
                dropped.push((t, j));
            }
        }
    }
    // Dropped after the search, so that an outlier does not hide its neighbours'.
    for &(t, j) in &dropped {
        if let Some(kp) = seq[t].as_mut() {
            kp[j] = [0.0; 3];
        }
    }
    dropped.len()
}

/// views: [V][T], each view's outliers dropped; [V] how many per view.
pub fn drop_all_spikes(views: &mut [Vec<Option<Keypoints>>]) -> Vec<usize> {
    views.iter_mut().map(|seq| drop_spikes(seq)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_jump_is_dropped_and_fast_motion_is_kept() {
        // Every joint moving right by 1.5% of the subject's size a frame (200 px
        // tall), the feet at 5%, and joint 3 in frame 10 thrown 60 px (30%) away.
        let mut seq: Vec<Option<Keypoints>> = (0..30)
            .map(|t| {
                Some(std::array::from_fn(|j| {
                    let speed = if j == 3 || j == 6 { 10.0 } else { 3.0 };
                    [100.0 + speed * t as f32, 100.0 + 12.0 * j as f32, 1.0]
                }))
            })
            .collect();
        let clean = seq.clone();
        seq[10].as_mut().unwrap()[3][1] += 60.0;
        assert_eq!(drop_spikes(&mut seq), 1);
        assert_eq!(seq[10].unwrap()[3], [0.0; 3]);
        seq[10].as_mut().unwrap()[3] = clean[10].unwrap()[3];
        assert_eq!(seq, clean);
    }
}
