//! Left/right swap runs in one view's 2D, found from continuity over frames
//! and undone before the lift.
//!
//! A detector that exchanges left and right does it for the whole body at
//! once, from one frame to the next, and holds it for a run of frames: at the
//! run's first and last frame every left/right keypoint jumps to where its
//! mirror joint was. A subject who turns round also makes left and right cross
//! in the image, but continuously: at no frame does the exchanged reading
//! continue the previous frames better than the one as given. So per view the
//! labelling of every frame (as given, or exchanged) is chosen by dynamic
//! programming (Viterbi over the two states) under
//! - a motion cost per pair of consecutive frames with keypoints (at most
//!   [`MAX_GAP`] frames apart; a longer gap starts a new chain): the mean
//!   distance of the left/right keypoints from their prediction (each capped
//!   at [`CAP`], so an outlier keypoint counts at most that), in units of the
//!   view's subject size (the median over frames of its keypoints' extent).
//!   The prediction is the previous frame, or with [`SwapOptions::velocity`]
//!   the previous two frames' constant-velocity continuation;
//! - a cost per change of state ([`SwapOptions::switch_cost`]), the prior that
//!   swaps are rare, so that noise alone never turns a chain;
//! - a cost per frame read exchanged ([`SwapOptions::swapped_cost`]) and a
//!   larger one for a chain's first frame read exchanged
//!   ([`SwapOptions::first_swapped_cost`]), which pick, of a chain's two
//!   readings that move alike (every frame exchanged or not), the one that
//!   starts as the detector labels it, unless the other reads hundreds of
//!   frames fewer exchanged (a chain that starts inside a swap run).
//!
//! Legend: T frames, J = 17 joints.

use super::{mirror_joint, swap_sides, Keypoints};
use crate::data::skeleton::J;

/// The most frames between two frames with keypoints for their motion to be
/// compared; past it a chain ends and the next one is labelled on its own.
pub const MAX_GAP: usize = 5;

/// A keypoint's distance from its prediction counts at most this fraction of
/// the subject's size (a quarter: an outlier keypoint, drawn at 25% of the
/// height in the rig's detector model, costs no more than a swapped joint).
pub const CAP: f64 = 0.25;

/// Fewer left/right keypoints than this seen in both frames of a pair: the
/// pair says nothing about the labelling.
const MIN_JOINTS: usize = 4;

/// The costs of [`find_swaps`], in units of the mean keypoint displacement as
/// a fraction of the subject's size.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SwapOptions {
    /// Cost of one change of labelling between consecutive frames.
    pub switch_cost: f64,
    /// Cost of each frame read exchanged.
    pub swapped_cost: f64,
    /// Cost of a chain's first frame read exchanged, on top.
    pub first_swapped_cost: f64,
    /// Predict each frame by the previous two's constant velocity (else by the previous frame).
    pub velocity: bool,
}

/// The defaults, measured on the synthetic scenes of docs/RESULTS.md (24 scenes
/// with the rig's detector-like errors at 1% and 3% noise): a swap's first and
/// last frame cost 0.05-0.1 more read as given than exchanged, frame-to-frame
/// motion and noise 0.02-0.05 either way, so a change of labelling costs 0.02
/// (at 0.03 some swaps at 3% noise went unseen); a frame read exchanged costs
/// 1e-4 (at 1e-3 the 55 frames of a run cost more than its two ends' evidence
/// and the run was left in), and a chain's first frame read exchanged 0.05
/// more, 500 frames' worth: without it a run over 55 of a clip's 86 frames was
/// read as the clip's right labelling and the rest exchanged. Velocity off:
/// at 1% noise it finds the same frames, at 3% its prediction is noisier.
impl Default for SwapOptions {
    fn default() -> Self {
        SwapOptions {
            switch_cost: 0.02,
            swapped_cost: 1e-4,
            first_swapped_cost: 0.05,
            velocity: false,
        }
    }
}

/// The view's subject size: the median over frames of its keypoints' extent
/// (the larger of width and height, pixels); None without keypoints.
pub(crate) fn subject_size(seq: &[Option<Keypoints>]) -> Option<f64> {
    let sizes: Vec<f64> = seq
        .iter()
        .flatten()
        .filter_map(|kp| {
            let seen: Vec<&[f32; 3]> = kp.iter().filter(|k| k[2] > 0.0).collect();
            if seen.len() < 2 {
                return None;
            }
            let ext = |i: usize| {
                let lo = seen.iter().map(|k| k[i]).fold(f32::MAX, f32::min);
                let hi = seen.iter().map(|k| k[i]).fold(f32::MIN, f32::max);
                (hi - lo) as f64
            };
            Some(ext(0).max(ext(1)))
        })
        .filter(|s| *s > 0.0)
        .collect();
    let s = super::median(sizes);
    s.is_finite().then_some(s)
}

/// The left/right joints (those with a mirror joint).
fn sided() -> impl Iterator<Item = usize> {
    (0..J).filter(|&j| mirror_joint(j) != j)
}

/// Mean capped distance (fraction of `size`) of `b`'s sided keypoints from
/// `pred`, or None where fewer than [`MIN_JOINTS`] are seen in both.
fn motion_cost(pred: &[Option<(f64, f64)>; J], b: &Keypoints, size: f64) -> Option<f64> {
    let (mut sum, mut n) = (0.0, 0usize);
    for j in sided() {
        let (Some(p), true) = (pred[j], b[j][2] > 0.0) else {
            continue;
        };
        let d = (b[j][0] as f64 - p.0).hypot(b[j][1] as f64 - p.1) / size;
        sum += d.min(CAP);
        n += 1;
    }
    (n >= MIN_JOINTS).then(|| sum / n as f64)
}

/// Each keypoint's position (None where not seen).
fn positions(kp: &Keypoints) -> [Option<(f64, f64)>; J] {
    std::array::from_fn(|j| (kp[j][2] > 0.0).then(|| (kp[j][0] as f64, kp[j][1] as f64)))
}

/// `kp` read as given (false) or exchanged (true).
fn read(kp: &Keypoints, swapped: bool) -> Keypoints {
    if swapped {
        swap_sides(kp)
    } else {
        *kp
    }
}

/// seq: [T] one view's 2D. Per frame, whether it reads better with left and
/// right exchanged (false where the view has no keypoints).
pub fn find_swaps(seq: &[Option<Keypoints>], opts: &SwapOptions) -> Vec<bool> {
    let mut out = vec![false; seq.len()];
    let Some(size) = subject_size(seq) else {
        return out;
    };
    let frames: Vec<usize> = (0..seq.len()).filter(|&t| seq[t].is_some()).collect();
    // Chains of frames with keypoints at most MAX_GAP apart.
    let mut start = 0;
    for k in 1..=frames.len() {
        if k == frames.len() || frames[k] - frames[k - 1] > MAX_GAP {
            let chain = &frames[start..k];
            for (t, s) in chain.iter().zip(label_chain(seq, chain, size, opts)) {
                out[*t] = s;
            }
            start = k;
        }
    }
    out
}

/// Viterbi over one chain. The state is the labelling of the last frame, and
/// with `velocity` also of the one before it (index prev * 2 + cur).
fn label_chain(
    seq: &[Option<Keypoints>],
    chain: &[usize],
    size: f64,
    opts: &SwapOptions,
) -> Vec<bool> {
    let kp = |i: usize| seq[chain[i]].expect("a chain holds frames with keypoints");
    let n = chain.len();
    let states = if opts.velocity { 4 } else { 2 };
    let cur = |s: usize| s % 2 == 1;
    let prev = |s: usize| s / 2 == 1;
    let unary = |s: bool| if s { opts.swapped_cost } else { 0.0 };
    // cost[i][s]: the best cost of frames ..=i ending in state s; back[i][s] the state before.
    let mut cost = vec![vec![f64::INFINITY; states]; n];
    let mut back = vec![vec![0usize; states]; n];
    for (s, c) in cost[0].iter_mut().enumerate() {
        // With velocity the first frame's state has no frame before: prev = cur.
        if !opts.velocity || prev(s) == cur(s) {
            *c = unary(cur(s)) + if cur(s) { opts.first_swapped_cost } else { 0.0 };
        }
    }
    for i in 1..n {
        for s in 0..states {
            let here = cur(s);
            let mut best = (f64::INFINITY, 0);
            for (p, &cp) in cost[i - 1].iter().enumerate() {
                if !cp.is_finite() {
                    continue;
                }
                // With velocity, state s = (label of i-1, label of i) continues p = (label of i-2, label of i-1).
                if opts.velocity && prev(s) != cur(p) {
                    continue;
                }
                let before = cur(p);
                let a = positions(&read(&kp(i - 1), before));
                let pred = if opts.velocity && i >= 2 {
                    // Constant velocity in frames: a + (a - a') (t - t_a) / (t_a - t_a').
                    let a2 = positions(&read(&kp(i - 2), prev(p)));
                    let k = (chain[i] - chain[i - 1]) as f64 / (chain[i - 1] - chain[i - 2]) as f64;
                    std::array::from_fn(|j| match (a[j], a2[j]) {
                        (Some(x), Some(y)) => Some((x.0 + k * (x.0 - y.0), x.1 + k * (x.1 - y.1))),
                        (x, _) => x,
                    })
                } else {
                    a
                };
                let motion = motion_cost(&pred, &read(&kp(i), here), size).unwrap_or(0.0);
                let switch = if here != before {
                    opts.switch_cost
                } else {
                    0.0
                };
                let c = cp + motion + switch + unary(here);
                if c < best.0 {
                    best = (c, p);
                }
            }
            cost[i][s] = best.0;
            back[i][s] = best.1;
        }
    }
    let mut s = (0..states)
        .min_by(|&a, &b| cost[n - 1][a].total_cmp(&cost[n - 1][b]))
        .unwrap_or(0);
    let mut labels = vec![false; n];
    for i in (0..n).rev() {
        labels[i] = cur(s);
        s = back[i][s];
    }
    labels
}

/// views: [V][T] the 2D, changed in place: every frame [`find_swaps`] reads
/// exchanged is exchanged back. Returns [V] the frames exchanged per view.
pub fn undo_swaps(views: &mut [Vec<Option<Keypoints>>], opts: &SwapOptions) -> Vec<usize> {
    views
        .iter_mut()
        .map(|seq| {
            let found = find_swaps(seq, opts);
            for (kp, s) in seq.iter_mut().zip(&found) {
                if let (Some(kp), true) = (kp.as_mut(), *s) {
                    *kp = swap_sides(kp);
                }
            }
            found.iter().filter(|s| **s).count()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A figure whose left and right keypoints sit at ±w(t) about a centre
    /// moving right, each joint at its own height: w(t) > 0 faces one way, w
    /// through 0 is a turn.
    fn figure(t: usize, w: f64) -> Keypoints {
        std::array::from_fn(|j| {
            let side = if mirror_joint(j) == j {
                0.0
            } else if [4, 5, 6, 11, 12, 13].contains(&j) {
                -1.0
            } else {
                1.0
            };
            let height = [0, 1, 2, 3, 1, 2, 3, 4, 5, 6, 7, 5, 6, 7, 5, 6, 7][j] as f64 * 30.0;
            [
                (500.0 + 2.0 * t as f64 + side * w) as f32,
                (300.0 + height) as f32,
                1.0,
            ]
        })
    }

    #[test]
    fn a_swap_run_is_found_and_a_turn_is_not() {
        for velocity in [false, true] {
            let opts = SwapOptions {
                velocity,
                ..SwapOptions::default()
            };
            // Facing the camera, a run of frames 20..45 exchanged.
            let mut seq: Vec<Option<Keypoints>> = (0..80).map(|t| Some(figure(t, 40.0))).collect();
            for kp in seq[20..45].iter_mut().flatten() {
                *kp = swap_sides(kp);
            }
            let found = find_swaps(&seq, &opts);
            assert_eq!(
                found,
                (0..80).map(|t| (20..45).contains(&t)).collect::<Vec<_>>(),
                "velocity {velocity}"
            );
            // A run over most of the chain (frames 10..70 of 80): still the run.
            let mut long: Vec<Option<Keypoints>> = (0..80).map(|t| Some(figure(t, 40.0))).collect();
            for kp in long[10..70].iter_mut().flatten() {
                *kp = swap_sides(kp);
            }
            assert_eq!(
                find_swaps(&long, &opts),
                (0..80).map(|t| (10..70).contains(&t)).collect::<Vec<_>>(),
                "velocity {velocity}"
            );
            // Turning round: the sides cross at frame 40, continuously.
            let turn: Vec<Option<Keypoints>> = (0..80)
                .map(|t| Some(figure(t, 40.0 * (1.0 - t as f64 / 40.0))))
                .collect();
            assert!(
                find_swaps(&turn, &opts).iter().all(|s| !s),
                "velocity {velocity}"
            );
        }
    }
}
