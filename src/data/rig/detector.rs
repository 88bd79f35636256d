//! The rig's 2D detector model: what a camera's keypoints look like after a
//! real 2D detector, drawn on the noise-free projections of one view.
//!
//! The paper's terms (always on): per keypoint and coordinate Gaussian noise
//! of standard deviation eps_v h_t (h_t the body height in pixels in frame t,
//! eps_v the view's noise level), confidence uniform in the rig's
//! `confidence` range, `kp_drop` keypoints dropped per view-frame, and, with
//! `lose_outside`, keypoints outside the image lost. The detector-like terms
//! ([`DetectorErrors`], all off by default, so the paper's rig draws exactly
//! what it always drew), in the order they are applied:
//! - `joint_scale[j]`: joint j's noise is eps_v h_t joint_scale[j] (hips worse
//!   than ankles on real footage);
//! - `jitter_corr` rho: the noise of a keypoint is an AR(1) over frames,
//!   n_t = rho n_(t-1) + sqrt(1 - rho^2) z_t, z_t standard normal, so its
//!   variance is unchanged and its lag-1 autocorrelation is rho (at the rig's
//!   frame rate);
//! - `outlier_rate` p, `outlier_scale` s: with probability p a keypoint's error
//!   is instead Gaussian with s h_t per coordinate (a limb found in the wrong place);
//! - `confidence_error` w: confidence = lo + (hi - lo) ((1 - w) u + w (1 - g)),
//!   u uniform in [0, 1], g = 1 - exp(-e^2 / 8) with e the keypoint's error in
//!   units of its own noise (so confidence falls as the error grows: the slope
//!   of confidence on g is -(hi - lo) w);
//! - `miss_rate`, `miss_frames`: per view and joint, a run of misses
//!   (confidence 0) starts with probability `miss_rate` in a frame outside a
//!   run and lasts uniform in `miss_frames` frames;
//! - `swap_rate`, `swap_frames`: per view, a run of left/right label swaps of
//!   the whole view starts with probability `swap_rate` in a frame outside a
//!   run and lasts uniform in `swap_frames` frames.
//!
//! Legend: T frames, J = 17 joints.

use super::{gauss, RigConfig};
use crate::data::camera::Camera;
use crate::data::skeleton::{J, LEFT_RIGHT};
use crate::error::{Error, Result};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Detector-like 2D errors on top of the paper's noise (see the module header).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct DetectorErrors {
    /// Noise multiplier per joint (H36M order); None: 1 for every joint.
    pub joint_scale: Option<[f64; J]>,
    /// AR(1) coefficient of each keypoint's noise from one frame to the next.
    pub jitter_corr: f64,
    /// Probability that a keypoint's error is an outlier's.
    pub outlier_rate: f64,
    /// An outlier's error per coordinate, a fraction of the body height.
    pub outlier_scale: f64,
    /// Weight in [0, 1] of the keypoint's error in its confidence.
    pub confidence_error: f64,
    /// Probability per view, joint and frame that a run of misses starts.
    pub miss_rate: f64,
    /// Frames a run of misses lasts, uniform in [min, max].
    pub miss_frames: (usize, usize),
    /// Probability per view and frame that a run of left/right swaps starts.
    pub swap_rate: f64,
    /// Frames a run of swaps lasts, uniform in [min, max].
    pub swap_frames: (usize, usize),
}

impl Default for DetectorErrors {
    fn default() -> Self {
        DetectorErrors {
            joint_scale: None,
            jitter_corr: 0.0,
            outlier_rate: 0.0,
            outlier_scale: 0.0,
            confidence_error: 0.0,
            miss_rate: 0.0,
            miss_frames: (1, 1),
            swap_rate: 0.0,
            swap_frames: (1, 1),
        }
    }
}

/// The detector presets of `synth --detector`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum DetectorPreset {
    /// Only the paper's terms (Gaussian noise, uniform confidence, dropped keypoints).
    None,
    /// The terms measured on the bundled real sample ([`DetectorErrors::measured`]).
    #[default]
    Measured,
}

impl DetectorPreset {
    /// The preset's terms.
    pub fn errors(self) -> DetectorErrors {
        match self {
            DetectorPreset::None => DetectorErrors::default(),
            DetectorPreset::Measured => DetectorErrors::measured(),
        }
    }
}

/// Per-joint noise of OpenPose on the bundled Pose2Sim sample over its mean
/// (examples/detector_noise.rs; docs/RESULTS.md): hips worst, ankles and the nose best.
pub const POSE2SIM_JOINT_SCALE: [f64; J] = [
    1.23, 1.37, 0.97, 0.77, 1.23, 1.26, 0.99, 0.98, 0.87, 0.46, 0.94, 1.02, 1.09, 1.00, 1.01, 0.92,
    0.90,
];

impl DetectorErrors {
    /// The terms measured on the bundled sample (docs/RESULTS.md), rounded, with
    /// swaps (not in the sample; seen in other real data) for tens of frames.
    pub fn measured() -> DetectorErrors {
        DetectorErrors {
            joint_scale: Some(POSE2SIM_JOINT_SCALE),
            jitter_corr: 0.4,
            outlier_rate: 0.02,
            outlier_scale: 0.25,
            confidence_error: 0.7,
            miss_rate: 0.003,
            miss_frames: (1, 8),
            swap_rate: 0.001,
            swap_frames: (10, 60),
        }
    }

    /// Whether any term is on (the paper's rig draws nothing for them otherwise).
    pub fn active(&self) -> bool {
        *self != DetectorErrors::default()
    }

    /// Check every term against its meaning.
    ///
    /// # Errors
    /// Naming the term, its value and what is allowed.
    pub fn validate(&self) -> Result<()> {
        let bad = |what: &str, v: String, allowed: &str| {
            Err(Error::Invalid(format!(
                "rig detector.{what} = {v}: {allowed}"
            )))
        };
        for (what, v, hi) in [
            ("jitter_corr", self.jitter_corr, 0.999),
            ("outlier_rate", self.outlier_rate, 1.0),
            ("outlier_scale", self.outlier_scale, 10.0),
            ("confidence_error", self.confidence_error, 1.0),
            ("miss_rate", self.miss_rate, 1.0),
            ("swap_rate", self.swap_rate, 1.0),
        ] {
            if !(v.is_finite() && (0.0..=hi).contains(&v)) {
                return bad(what, v.to_string(), &format!("a number in [0, {hi}]"));
            }
        }
        if let Some(s) = &self.joint_scale {
            if let Some(x) = s
                .iter()
                .find(|x| !(x.is_finite() && (0.0..=100.0).contains(*x)))
            {
                return bad("joint_scale", x.to_string(), "17 multipliers in [0, 100]");
            }
        }
        for (what, (lo, hi)) in [
            ("miss_frames", self.miss_frames),
            ("swap_frames", self.swap_frames),
        ] {
            if lo == 0 || lo > hi || hi > crate::data::motion::MAX_FRAMES {
                return bad(
                    what,
                    format!("{lo}-{hi}"),
                    "MIN-MAX frames with 1 <= MIN <= MAX",
                );
            }
        }
        Ok(())
    }
}

/// Left and right exchanged (positions and confidences), as a detector that
/// mistakes the subject's back for its front labels them.
pub fn swap_sides(kp: &[[f32; 3]; J]) -> [[f32; 3]; J] {
    let mut m = *kp;
    for &(l, r) in &LEFT_RIGHT {
        m.swap(l, r);
    }
    m
}

/// A run in progress: frames left (0: none); a new one starts with probability `rate`.
fn run_step(left: &mut usize, rate: f64, frames: (usize, usize), rng: &mut ChaCha8Rng) -> bool {
    if *left == 0 && rate > 0.0 && rng.random_bool(rate) {
        *left = rng.random_range(frames.0..=frames.1);
    }
    if *left > 0 {
        *left -= 1;
        true
    } else {
        false
    }
}

/// What the detector returns for one view: `clean` [T][J] noise-free pixels,
/// `eps` the view's noise level. Draws the paper's terms from `rng` in the
/// paper's order and the detector terms from a stream of their own (seeded
/// from `rng` only when a term is on).
pub fn detect(
    cfg: &RigConfig,
    cam: &Camera,
    clean: &[[[f32; 3]; J]],
    eps: f64,
    rng: &mut ChaCha8Rng,
) -> Vec<[[f32; 3]; J]> {
    let det = &cfg.detector;
    let mut own = det
        .active()
        .then(|| ChaCha8Rng::seed_from_u64(rng.random()));
    let scale = det.joint_scale.unwrap_or([1.0; J]);
    let (rho, w) = (det.jitter_corr, det.confidence_error);
    let fresh = (1.0 - rho * rho).sqrt();
    let (clo, chi) = cfg.confidence;
    let mut unit = [[0.0f64; 2]; J]; // the AR(1) state of every keypoint
    let mut miss_left = [0usize; J];
    let mut swap_left = 0usize;
    let mut out = Vec::with_capacity(clean.len());
    for (t, c) in clean.iter().enumerate() {
        let h = c.iter().map(|p| p[1]).fold(f32::MIN, f32::max)
            - c.iter().map(|p| p[1]).fold(f32::MAX, f32::min);
        let sigma = eps * h as f64;
        let mut kp = *c;
        for (j, p) in kp.iter_mut().enumerate() {
            let z = [gauss(rng), gauss(rng)];
            for k in 0..2 {
                unit[j][k] = if t == 0 {
                    z[k]
                } else {
                    rho * unit[j][k] + fresh * z[k]
                };
            }
            let s = sigma * scale[j];
            let mut e = [s * unit[j][0], s * unit[j][1]];
            let u = rng.random_range(clo..=chi);
            if let Some(r) = own.as_mut() {
                if det.outlier_rate > 0.0 && r.random_bool(det.outlier_rate) {
                    let so = det.outlier_scale * h as f64;
                    e = [so * gauss(r), so * gauss(r)];
                }
            }
            p[0] += e[0] as f32;
            p[1] += e[1] as f32;
            p[2] = if w > 0.0 {
                let q = if chi > clo {
                    (u - clo) / (chi - clo)
                } else {
                    1.0
                };
                let err = (e[0] * e[0] + e[1] * e[1]).sqrt() / s.max(1e-12);
                let g = 1.0 - (-err * err / 8.0).exp();
                (clo + (chi - clo) * ((1.0 - w) * q + w * (1.0 - g))) as f32
            } else {
                u as f32
            };
        }
        let (lo, hi) = cfg.kp_drop;
        let n_drop = if hi > 0 {
            rng.random_range(lo.min(hi)..=hi).min(J)
        } else {
            0
        };
        for _ in 0..n_drop {
            let j = rng.random_range(0..J);
            kp[j] = [0.0; 3];
        }
        if cfg.lose_outside {
            let (w, h) = (cam.size.0 as f32, cam.size.1 as f32);
            for p in kp.iter_mut() {
                if !((0.0..w).contains(&p[0]) && (0.0..h).contains(&p[1])) {
                    *p = [0.0; 3];
                }
            }
        }
        if let Some(r) = own.as_mut() {
            for (j, left) in miss_left.iter_mut().enumerate() {
                if run_step(left, det.miss_rate, det.miss_frames, r) {
                    kp[j] = [0.0; 3];
                }
            }
            if run_step(&mut swap_left, det.swap_rate, det.swap_frames, r) {
                kp = swap_sides(&kp);
            }
        }
        out.push(kp);
    }
    out
}
