//! Robust PnP of one view over a whole clip: the lifted pose of every frame
//! (root-centred, in the lift's canonical frame) against the view's 2D.
//!
//! While the camera is static and the subject moves, the lift's frame is a
//! fixed rotation away from the camera, so one rotation R and one focal
//! length f hold for the clip, and each frame t has only its own translation
//! tau_t (where the pelvis is in the camera frame, in units of that frame's
//! lifted pose: the lift is scale-normalised per frame, and that scale cancels
//! in the projection). Principal point: given (the image centre).
//!
//! Steps:
//! 1. A linear start: the DLT of M = diag(f, f, 1) R over several frames at
//!    once, each frame's tau eliminated (a 9 x 9 eigenproblem per sample).
//! 2. RANSAC over frames: samples of three frames, all read as given or all
//!    with left and right exchanged (a detector's whole-body swap); each
//!    hypothesis (R, f) scored on the frames by a truncated quadratic (MSAC)
//!    of the pixel error with every frame read its sample's way, the best of
//!    each way kept; refits on the consensus, read the same way.
//! 3. A nonlinear refine of R, f and every inlier frame's tau: Levenberg-
//!    Marquardt with the 4 x 4 camera/translation Schur complement, Cauchy
//!    loss, confidence weights, a weak focal prior and a bound on the focal
//!    length from the image size ([`FOCAL_RANGE_OF_SIDE`]).
//! 4. Both results, the camera and its twin (a camera on the mirrored side
//!    fits the swapped reading almost as well), are returned, each frame's
//!    labelling then chosen by the lower error, for the views together to choose.
//!
//! Coordinates inside are normalised: x = (u - cx) / s with s the larger image
//! side, so f / s is near 1 and the DLT is well conditioned.
//! Legend: T frames, J = 17 joints.

use super::{geom, median, points, swap_sides, Keypoints};
use crate::data::skeleton::J;
use crate::error::{Error, Result};
use glam::{DMat3, DVec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Fewer visible joints than this in a view-frame: it takes no part in the PnP.
pub const MIN_JOINTS: usize = 8;
/// RANSAC samples drawn.
const SAMPLES: usize = 256;
/// Frames per sample.
const SAMPLE_FRAMES: usize = 3;
/// Frames a hypothesis is scored on (evenly spaced), so long clips stay cheap.
const SCORE_FRAMES: usize = 240;
/// Inlier threshold as a fraction of the subject's height in the image: the
/// lift alone is off by about 5% of the height (86 mm for 1.7 m on the bundled sample).
pub const THRESHOLD_OF_HEIGHT: f64 = 0.1;
/// The focal length assumed where one view cannot tell it from the distance,
/// as a fraction of the larger image side (a 26-28 mm-equivalent lens: 0.73
/// for the rig's phone, 0.88 for the bundled sample's cameras); in the per-view
/// refine it is a weak prior (a factor of 2 is one standard deviation), and
/// the bundle adjustment, where the views together fix the focal lengths, has none.
pub const FOCAL_GUESS_OF_SIDE: f64 = 0.8;
/// Standard deviation of that prior on log f.
const FOCAL_PRIOR_LOG_SIGMA: f64 = std::f64::consts::LN_2;
/// The focal lengths a camera may have, as fractions of the larger image
/// side: 0.25 is a 9 mm-equivalent fisheye-like lens, 4 a 145 mm-equivalent
/// telephoto, beyond the range real capture cameras use (the rig draws 0.5-2.5:
/// webcams and action cameras to machine-vision lenses). Outside it a focal
/// length is the one-view ambiguity running off (to the weak-perspective
/// limit, or towards the subject), not a camera; the PnP and the bundle
/// adjustment are held inside by a steep penalty.
pub const FOCAL_RANGE_OF_SIDE: (f64, f64) = (0.25, 4.0);
/// Scale of that penalty on log f beyond the range (0.05: 5% past the bound costs as a residual of 1).
pub const FOCAL_BOUND_LOG_SIGMA: f64 = 0.05;

/// The focal bound's penalty at log(f / side) = `lf`: (cost, derivative, second derivative).
pub fn focal_bound(lf: f64) -> (f64, f64, f64) {
    let (lo, hi) = (FOCAL_RANGE_OF_SIDE.0.ln(), FOCAL_RANGE_OF_SIDE.1.ln());
    let out = (lf - hi).max(0.0) + (lf - lo).min(0.0);
    if out == 0.0 {
        return (0.0, 0.0, 0.0);
    }
    let ip = 1.0 / (FOCAL_BOUND_LOG_SIGMA * FOCAL_BOUND_LOG_SIGMA);
    (0.5 * out * out * ip, out * ip, ip)
}

/// One view's PnP over the clip.
#[derive(Clone, Debug)]
pub struct ViewPose {
    /// Lift frame to camera rotation.
    pub r: DMat3,
    /// Focal length, pixels.
    pub f: f64,
    /// tau: [T] the pelvis in the camera frame, in units of the frame's lifted
    /// pose; Some on inlier frames.
    pub tau: Vec<Option<DVec3>>,
    /// swapped: [T] whether the frame's 2D fits better with left and right exchanged.
    pub swapped: Vec<bool>,
    pub inliers: usize,
    /// Median pixel error over the inlier frames' joints.
    pub median_px: f64,
    /// The inlier threshold used (median error of a frame, pixels).
    pub threshold_px: f64,
    /// The truncated cost over every frame (squared pixels, each frame at most
    /// the threshold squared).
    pub cost: f64,
}

/// One observed joint: normalised image coordinates, weight (confidence), lifted point.
#[derive(Clone, Copy, Debug)]
struct Ob {
    x: f64,
    y: f64,
    w: f64,
    l: DVec3,
}

/// A frame's observations under both labellings ([0]: as given, [1]: swapped).
#[derive(Clone, Debug)]
struct FrameObs {
    t: usize,
    obs: [Vec<Ob>; 2],
    /// The eliminated DLT matrix per labelling (9 x 9 row-major).
    dlt: [Vec<f64>; 2],
}

/// Per-frame result of scoring a hypothesis.
#[derive(Clone, Copy, Debug)]
struct FrameFit {
    label: usize,
    tau: DVec3,
    cost: f64,
    median_px: f64,
}

fn observations(kp: &Keypoints, lift: &[DVec3; J], pp: (f64, f64), s: f64) -> Vec<Ob> {
    (0..J)
        .filter(|&j| kp[j][2] > 0.0 && kp[j][0].is_finite() && kp[j][1].is_finite())
        .map(|j| Ob {
            x: (kp[j][0] as f64 - pp.0) / s,
            y: (kp[j][1] as f64 - pp.1) / s,
            w: kp[j][2] as f64,
            l: lift[j],
        })
        .collect()
}

/// The DLT of one frame with its translation eliminated: S = AtA - AtB (BtB)^-1 BtA
/// for the rows u (m3 . L + tz) - (m1 . L + tx) = 0 (and v with m2, ty).
fn eliminated_dlt(obs: &[Ob]) -> Vec<f64> {
    let mut ata = [[0.0f64; 9]; 9];
    let mut atb = [[0.0f64; 3]; 9];
    let mut btb = [[0.0f64; 3]; 3];
    for o in obs {
        for (row, img) in [(0usize, o.x), (1usize, o.y)] {
            let mut a = [0.0f64; 9];
            let mut b = [0.0f64; 3];
            for k in 0..3 {
                a[3 * row + k] = -o.l[k];
                a[6 + k] = img * o.l[k];
            }
            b[row] = -1.0;
            b[2] = img;
            for i in 0..9 {
                for j in 0..9 {
                    ata[i][j] += o.w * a[i] * a[j];
                }
                for j in 0..3 {
                    atb[i][j] += o.w * a[i] * b[j];
                }
            }
            for i in 0..3 {
                for j in 0..3 {
                    btb[i][j] += o.w * b[i] * b[j];
                }
            }
        }
    }
    let binv = DMat3::from_cols_array_2d(&btb).inverse();
    let mut s = vec![0.0; 81];
    for i in 0..9 {
        let ai = DVec3::from_array(atb[i]);
        for j in 0..9 {
            let aj = DVec3::from_array(atb[j]);
            s[i * 9 + j] = ata[i][j] - ai.dot(binv * aj);
        }
    }
    s
}

/// Camera hypotheses (R, f / s) from the DLT's M = k diag(f, f, 1) R.
///
/// The first two rows, k f r1 and k f r2, are what the image fixes well; the
/// third, k r3, carries the perspective and so the focal length, and is weak
/// for a subject far away near the image centre, where one view cannot tell
/// focal length from distance. So R comes from the first two rows (the
/// nearest rotation, r3 = r1 x r2), for both signs of the DLT's arbitrary
/// scale, and f from the third row where it agrees with r3, else
/// [`FOCAL_GUESS_OF_SIDE`]; the scoring picks the sign, the refine the focal length.
fn hypotheses(m: &[f64]) -> Vec<(DMat3, f64)> {
    let row = |i: usize| DVec3::new(m[3 * i], m[3 * i + 1], m[3 * i + 2]);
    let (m1, m2, m3) = (row(0), row(1), row(2));
    let n = 0.5 * (m1.length() + m2.length());
    if !(n.is_finite() && n > 1e-12) {
        return vec![];
    }
    [1.0, -1.0]
        .into_iter()
        .map(|sign| {
            let a = DMat3::from_cols(m1 * (sign / n), m2 * (sign / n), DVec3::ZERO).transpose();
            let r = geom::nearest_rotation(a);
            let along = sign * m3.dot(r.row(2));
            let f = n / along;
            let perspective = along > 0.9 * m3.length()
                && (FOCAL_RANGE_OF_SIDE.0..=FOCAL_RANGE_OF_SIDE.1).contains(&f);
            (r, if perspective { f } else { FOCAL_GUESS_OF_SIDE })
        })
        .collect()
}

/// The eliminated DLT over the frames (smallest eigenvector of the summed matrices), as hypotheses.
fn dlt_hypotheses(frames: &[&FrameObs], labels: &[usize]) -> Vec<(DMat3, f64)> {
    let mut s = vec![0.0; 81];
    for (fr, &l) in frames.iter().zip(labels) {
        for (a, b) in s.iter_mut().zip(&fr.dlt[l]) {
            *a += b;
        }
    }
    let (_, vecs) = geom::sym_eig(&s, 9);
    let m: Vec<f64> = (0..9).map(|r| vecs[r * 9]).collect();
    hypotheses(&m)
}

/// The translation minimising the algebraic error for a known (R, f):
/// f tx - x tz = x (r3 . L) - f (r1 . L), and the same for y.
fn fit_tau(r: DMat3, f: f64, obs: &[Ob]) -> Option<DVec3> {
    let mut a = DMat3::ZERO;
    let mut b = DVec3::ZERO;
    let rt = r.transpose();
    let (r1, r2, r3) = (rt.x_axis, rt.y_axis, rt.z_axis);
    for o in obs {
        for (img, ri, axis) in [(o.x, r1, 0usize), (o.y, r2, 1usize)] {
            let mut row = DVec3::ZERO;
            row[axis] = f;
            row.z = -img;
            let rhs = img * r3.dot(o.l) - f * ri.dot(o.l);
            a += DMat3::from_cols(row * row.x, row * row.y, row * row.z) * o.w;
            b += row * (rhs * o.w);
        }
    }
    (a.determinant().abs() > 1e-18).then(|| a.inverse() * b)
}

/// Pixel errors of the observations for (R, f, tau); infinite behind the camera.
fn errors_px(r: DMat3, f: f64, tau: DVec3, obs: &[Ob], s: f64) -> Vec<f64> {
    obs.iter()
        .map(|o| {
            let p = r * o.l + tau;
            if p.z <= 1e-6 {
                return f64::INFINITY;
            }
            s * ((f * p.x / p.z - o.x).powi(2) + (f * p.y / p.z - o.y).powi(2)).sqrt()
        })
        .collect()
}

/// Score (R, f) on one frame under the labelling `family` (0: as given, 1:
/// swapped), or under both where None; the better one.
fn fit_frame(
    r: DMat3,
    f: f64,
    fr: &FrameObs,
    s: f64,
    thr: f64,
    family: Option<usize>,
) -> Option<FrameFit> {
    let mut best: Option<FrameFit> = None;
    let labels = match family {
        Some(l) => l..l + 1,
        None => 0..2,
    };
    for label in labels {
        let obs = &fr.obs[label];
        let Some(tau) = fit_tau(r, f, obs) else {
            continue;
        };
        let e = errors_px(r, f, tau, obs, s);
        let cost: f64 = e
            .iter()
            .zip(obs)
            .map(|(e, o)| o.w * e.min(thr).powi(2))
            .sum::<f64>()
            / obs.iter().map(|o| o.w).sum::<f64>().max(1e-12);
        let fit = FrameFit {
            label,
            tau,
            cost,
            median_px: median(e),
        };
        if best.is_none_or(|b| fit.cost < b.cost) {
            best = Some(fit);
        }
    }
    best
}

/// Total truncated cost of (R, f) over `frames` (a frame without a fit costs
/// thr^2), every frame under the labelling `family`, or each under the better one where None.
fn score(
    r: DMat3,
    f: f64,
    frames: &[&FrameObs],
    s: f64,
    thr: f64,
    family: Option<usize>,
) -> (f64, Vec<Option<FrameFit>>) {
    let fits: Vec<Option<FrameFit>> = frames
        .iter()
        .map(|fr| fit_frame(r, f, fr, s, thr, family))
        .collect();
    let total = fits.iter().map(|x| x.map_or(thr * thr, |x| x.cost)).sum();
    (total, fits)
}

/// The subject's median height in the view's image (pixels), over frames with enough joints.
fn subject_height_px(obs: &[Option<Keypoints>]) -> f64 {
    let h: Vec<f64> = obs
        .iter()
        .flatten()
        .filter_map(|kp| {
            let ys: Vec<f64> = kp
                .iter()
                .filter(|k| k[2] > 0.0)
                .map(|k| k[1] as f64)
                .collect();
            (ys.len() >= MIN_JOINTS).then(|| {
                ys.iter().copied().fold(f64::MIN, f64::max)
                    - ys.iter().copied().fold(f64::MAX, f64::min)
            })
        })
        .collect();
    median(h)
}

/// Estimate one view's rotation and focal length over the clip: the best
/// hypothesis and, where one is found, its left/right twin (the camera on the
/// mirrored side with the labels exchanged), lower cost first.
///
/// `obs`: [T] the view's 2D (pixels); `lift`: [T] lifted poses; `pp`: principal
/// point; `image_side`: the larger image side (pixels), for normalisation.
///
/// # Errors
/// When fewer than [`SAMPLE_FRAMES`] frames have [`MIN_JOINTS`] joints, or no
/// hypothesis fits (the 2D and the lift do not agree on any camera).
pub fn estimate_view(
    view: usize,
    obs: &[Option<Keypoints>],
    lift: &[[[f32; 3]; J]],
    pp: (f64, f64),
    image_side: f64,
    seed: u64,
) -> Result<Vec<ViewPose>> {
    let s = image_side;
    let n = obs.len().min(lift.len());
    let frames: Vec<FrameObs> = (0..n)
        .filter_map(|t| {
            let kp = obs[t]?;
            let l = points(&lift[t]);
            let o0 = observations(&kp, &l, pp, s);
            if o0.len() < MIN_JOINTS || !l.iter().all(|p| p.is_finite()) {
                return None;
            }
            let o1 = observations(&swap_sides(&kp), &l, pp, s);
            let dlt = [eliminated_dlt(&o0), eliminated_dlt(&o1)];
            Some(FrameObs {
                t,
                obs: [o0, o1],
                dlt,
            })
        })
        .collect();
    if frames.len() < SAMPLE_FRAMES {
        return Err(Error::Invalid(format!(
            "calibration: view {}: only {} frames with at least {MIN_JOINTS} keypoints; at least {SAMPLE_FRAMES} are needed to estimate its camera",
            view + 1,
            frames.len()
        )));
    }
    let thr = (THRESHOLD_OF_HEIGHT * subject_height_px(obs)).max(4.0);
    let step = frames.len().div_ceil(SCORE_FRAMES).max(1);
    let scored: Vec<&FrameObs> = frames.iter().step_by(step).collect();
    let all: Vec<&FrameObs> = frames.iter().collect();
    let mut rng =
        ChaCha8Rng::seed_from_u64(seed ^ (view as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    // The best hypothesis of each labelling family, scored with every frame read
    // that way: [0] as given, [1] swapped.
    let mut best: [Option<(f64, DMat3, f64)>; 2] = [None, None];
    for k in 0..SAMPLES {
        let mut pick: Vec<&FrameObs> = Vec::with_capacity(SAMPLE_FRAMES);
        while pick.len() < SAMPLE_FRAMES {
            let c = &frames[rng.random_range(0..frames.len())];
            if !pick.iter().any(|p| p.t == c.t) {
                pick.push(c);
            }
        }
        // Swaps come in runs, so a sample's frames are labelled alike: as given, or all swapped.
        let family = k % 2;
        let labels = vec![family; SAMPLE_FRAMES];
        for (r, f) in dlt_hypotheses(&pick, &labels) {
            let (cost, _) = score(r, f, &scored, s, thr, Some(family));
            if best[family].is_none_or(|b| cost < b.0) {
                best[family] = Some((cost, r, f));
            }
        }
    }
    // Each family is also tried from the other's best turned half round, about
    // the lift's vertical and about the camera's own: the twin sees the subject
    // from about the opposite side, so where one family's samples never come
    // near its camera (at 3% noise a view's camera was never sampled and only
    // its twin was found, and the views' choice then settled on a world turned
    // half round, docs/RESULTS.md) the other's best turned round starts the
    // consensus near it. Kept only where it scores better than the family's own.
    let seeds: Vec<(usize, DMat3, f64)> = (0..2)
        .filter_map(|fam| best[1 - fam].map(|(_, r, f)| (fam, r, f)))
        .flat_map(|(fam, r, f)| {
            [
                (fam, r * DMat3::from_rotation_z(std::f64::consts::PI), f),
                (fam, DMat3::from_rotation_y(std::f64::consts::PI) * r, f),
            ]
        })
        .collect();
    for (fam, r, f) in seeds {
        let (cost, _) = score(r, f, &scored, s, thr, Some(fam));
        if best[fam].is_none_or(|b| cost < b.0) {
            best[fam] = Some((cost, r, f));
        }
    }
    if best.iter().all(Option::is_none) {
        return Err(Error::Invalid(format!(
            "calibration: view {}: no camera fits the lifted poses (every DLT sample was degenerate)",
            view + 1
        )));
    }
    let ctx = Context {
        view,
        n,
        frames: &all,
        s,
        thr,
    };
    // The twin: for a roughly symmetric body, the 2D read with left and right
    // exchanged fits a camera turned to the mirrored side almost as well (exactly
    // so without perspective), so one view cannot tell the two apart; the views
    // together can (see `calibrate`). Where each frame may pick its labelling, the
    // better of the two takes every frame its way and the other is never found; so
    // each family of labellings is searched, fitted and refined with its frames
    // read its way (a detector's swap runs are its outliers), and only the final
    // scoring lets each frame pick (which sets the swapped frames and the inliers).
    let mut out: Vec<ViewPose> = Vec::with_capacity(2);
    let mut last_err = None;
    for (family, b) in best.iter().enumerate() {
        let Some((_, r, f)) = *b else { continue };
        match consensus(&ctx, r, f, family) {
            // A twin that is the same camera again is no alternative.
            Ok(vp) => {
                if out.iter().all(|o| {
                    geom::rotation_angle(vp.r * o.r.transpose()) > TWIN_MIN_DEG.to_radians()
                }) {
                    out.push(vp);
                } else if out[0].cost > vp.cost {
                    out[0] = vp;
                }
            }
            Err(e) => last_err = Some(e),
        }
    }
    // A hypothesis that fits far fewer frames than the other is no twin (the twin
    // fits the swapped reading of the same frames almost as well); kept, it would
    // win the views' choice on the few frames it fits (its centres agree on fewer).
    let most = out.iter().map(|o| o.inliers).max().unwrap_or(0);
    out.retain(|o| 3 * o.inliers >= 2 * most);
    if out.is_empty() {
        return Err(last_err.unwrap_or_else(|| {
            Error::Invalid(format!(
                "calibration: view {}: no camera fits the lifted poses",
                view + 1
            ))
        }));
    }
    out.sort_by(|a, b| a.cost.total_cmp(&b.cost));
    Ok(out)
}

/// A twin closer than this to the first hypothesis (degrees) is the same camera.
const TWIN_MIN_DEG: f64 = 20.0;

/// What the consensus step of one view needs.
struct Context<'a> {
    view: usize,
    /// Frames in the clip.
    n: usize,
    frames: &'a [&'a FrameObs],
    /// The larger image side (pixels).
    s: f64,
    /// Inlier threshold (pixels).
    thr: f64,
}

/// From a hypothesis (R, f) of a labelling family: refit on the consensus
/// until it stops improving and refine on the inliers, every frame read the
/// family's way; then read off the view's pose with each frame read the better way.
fn consensus(ctx: &Context, mut r: DMat3, mut f: f64, family: usize) -> Result<ViewPose> {
    let (all, s, thr) = (ctx.frames, ctx.s, ctx.thr);
    let fam = Some(family);
    let (mut cost, mut fits) = score(r, f, all, s, thr, fam);
    for _ in 0..3 {
        let (sel, labels): (Vec<&FrameObs>, Vec<usize>) = all
            .iter()
            .zip(&fits)
            .filter_map(|(fr, fit)| fit.filter(|x| x.median_px < thr).map(|x| (*fr, x.label)))
            .unzip();
        if sel.len() < SAMPLE_FRAMES {
            break;
        }
        let Some((c2, r2, f2, fits2)) = dlt_hypotheses(&sel, &labels)
            .into_iter()
            .map(|(r2, f2)| {
                let (c2, fits2) = score(r2, f2, all, s, thr, fam);
                (c2, r2, f2, fits2)
            })
            .min_by(|a, b| a.0.total_cmp(&b.0))
        else {
            break;
        };
        if c2 >= cost {
            break;
        }
        (r, f, cost, fits) = (r2, f2, c2, fits2);
    }
    // Nonlinear refine on the inliers.
    let mut inl: Vec<(usize, usize, DVec3)> = fits
        .iter()
        .enumerate()
        .filter_map(|(i, fit)| {
            fit.filter(|x| x.median_px < thr)
                .map(|x| (i, x.label, x.tau))
        })
        .collect();
    if inl.len() >= SAMPLE_FRAMES {
        refine(&mut r, &mut f, &mut inl, all, 0.5 * thr / s);
    }
    (cost, fits) = score(r, f, all, s, thr, None);
    let mut tau = vec![None; ctx.n];
    let mut swapped = vec![false; ctx.n];
    let mut errs = Vec::new();
    let mut inliers = 0;
    for (fr, fit) in all.iter().zip(&fits) {
        let Some(fit) = fit else { continue };
        swapped[fr.t] = fit.label == 1;
        if fit.median_px < thr {
            tau[fr.t] = Some(fit.tau);
            inliers += 1;
            errs.extend(errors_px(r, f, fit.tau, &fr.obs[fit.label], s));
        }
    }
    if inliers < SAMPLE_FRAMES {
        return Err(Error::Invalid(format!(
            "calibration: view {}: the best camera fits only {inliers} of {} frames within {thr:.1} px (median); the 2D and the lifted poses do not agree",
            ctx.view + 1,
            all.len()
        )));
    }
    Ok(ViewPose {
        r,
        f: f * s,
        tau,
        swapped,
        inliers,
        median_px: median(errs),
        threshold_px: thr,
        cost,
    })
}

/// Levenberg-Marquardt on (R, log f, tau_i) over the inlier frames `inl`
/// (index into `frames`, labelling, tau), Cauchy loss of scale `c` (normalised
/// units; residuals are counted in units of c), the weak focal prior.
fn refine(
    r: &mut DMat3,
    f: &mut f64,
    inl: &mut [(usize, usize, DVec3)],
    frames: &[&FrameObs],
    c: f64,
) {
    let c2 = c * c;
    // cost, gradient and Gauss-Newton blocks at a point.
    let lf0 = FOCAL_GUESS_OF_SIDE.ln();
    let ip = 1.0 / (FOCAL_PRIOR_LOG_SIGMA * FOCAL_PRIOR_LOG_SIGMA);
    let eval = |r: DMat3, f: f64, inl: &[(usize, usize, DVec3)], full: bool| {
        let d = f.ln() - lf0;
        let (bc, bg, bh) = focal_bound(f.ln());
        let mut cost = 0.5 * d * d * ip + bc;
        let mut u = [[0.0f64; 4]; 4];
        let mut gg = [0.0f64; 4];
        u[3][3] = ip + bh;
        gg[3] = d * ip + bg;
        let mut blocks = Vec::with_capacity(if full { inl.len() } else { 0 });
        for &(i, label, tau) in inl {
            let mut w3 = DMat3::ZERO;
            let mut g3 = DVec3::ZERO;
            let mut y = [DVec3::ZERO; 4];
            for o in &frames[i].obs[label] {
                let rl = r * o.l;
                let p = rl + tau;
                if p.z <= 1e-6 {
                    cost += o.w * 0.5 * (1.0f64 + 1e4).ln();
                    continue;
                }
                let (pu, pv) = (f * p.x / p.z, f * p.y / p.z);
                let (ru, rv) = (pu - o.x, pv - o.y);
                let e2 = ru * ru + rv * rv;
                cost += o.w * 0.5 * (1.0 + e2 / c2).ln();
                if !full {
                    continue;
                }
                let psi = o.w / (1.0 + e2 / c2) / c2;
                let ju = DVec3::new(f / p.z, 0.0, -f * p.x / (p.z * p.z));
                let jv = DVec3::new(0.0, f / p.z, -f * p.y / (p.z * p.z));
                // dp/d(delta) = -[R L]x for R <- exp([delta]x) R.
                let sk = geom::skew(rl);
                for (jp, res, img) in [(ju, ru, pu), (jv, rv, pv)] {
                    let jd = -(sk.transpose() * jp);
                    let jg = [jd.x, jd.y, jd.z, img];
                    for a in 0..4 {
                        gg[a] += psi * jg[a] * res;
                        for b in 0..4 {
                            u[a][b] += psi * jg[a] * jg[b];
                        }
                        y[a] += jp * (psi * jg[a]);
                    }
                    w3 += DMat3::from_cols(jp * jp.x, jp * jp.y, jp * jp.z) * psi;
                    g3 += jp * (psi * res);
                }
            }
            if full {
                blocks.push((w3, g3, y));
            }
        }
        (cost, u, gg, blocks)
    };
    let mut lambda = 1e-3;
    let (mut cost, mut u, mut gg, mut blocks) = eval(*r, *f, inl, true);
    for _ in 0..30 {
        let mut s = [0.0f64; 16];
        let mut b = [0.0f64; 4];
        for a in 0..4 {
            b[a] = -gg[a];
            for k in 0..4 {
                s[a * 4 + k] = u[a][k];
            }
            s[a * 4 + a] += lambda * u[a][a] + 1e-12;
        }
        let damp = |w: DMat3| {
            let d = DVec3::new(w.x_axis.x, w.y_axis.y, w.z_axis.z) * lambda + DVec3::splat(1e-12);
            (w + DMat3::from_diagonal(d)).inverse()
        };
        let winv: Vec<DMat3> = blocks.iter().map(|(w, _, _)| damp(*w)).collect();
        for ((_, g3, y), wi) in blocks.iter().zip(&winv) {
            for a in 0..4 {
                let wy = *wi * y[a];
                for k in 0..4 {
                    s[a * 4 + k] -= y[k].dot(wy);
                }
                b[a] += wy.dot(*g3);
            }
        }
        let Some(dg) = geom::solve_spd(s.to_vec(), 4, &b) else {
            lambda *= 10.0;
            continue;
        };
        let r2 = geom::rotation_from_vector(DVec3::new(dg[0], dg[1], dg[2])) * *r;
        let f2 = *f * dg[3].exp();
        let trial: Vec<(usize, usize, DVec3)> = inl
            .iter()
            .zip(blocks.iter().zip(&winv))
            .map(|(&(i, l, tau), ((_, g3, y), wi))| {
                let yd = y[0] * dg[0] + y[1] * dg[1] + y[2] * dg[2] + y[3] * dg[3];
                (i, l, tau + *wi * (-*g3 - yd))
            })
            .collect();
        let (c_new, ..) = eval(r2, f2, &trial, false);
        if c_new < cost {
            let done = cost - c_new < 1e-9 * cost;
            (*r, *f) = (r2, f2);
            inl.copy_from_slice(&trial);
            lambda = (lambda / 3.0).max(1e-9);
            (cost, u, gg, blocks) = eval(*r, *f, inl, true);
            if done {
                break;
            }
        } else {
            lambda *= 4.0;
            if lambda > 1e8 {
                break;
            }
        }
    }
}
