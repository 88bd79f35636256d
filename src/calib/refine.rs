//! The library entry point: the lifted poses and the 2D they came from in,
//! cameras, refined world poses and the root trajectory out.
//!
//! [`calibrate`] runs the whole clip: PnP per view, camera centres, bundle
//! adjustment on up to [`CalibOptions::max_frames`] frames (evenly spaced),
//! the gauge, then every frame triangulated with the cameras fixed: its 17
//! joints and scale solved under the reprojection errors of every view that
//! sees them (Cauchy loss, each view's left/right labelling chosen by the
//! lower cost) and the lifted pose as a prior, which is what holds a joint
//! that fewer than two views see. [`StreamingRefiner`] estimates the cameras
//! on the first frames and then refines frame by frame.
//! Legend: V views, T frames, J = 17 joints.

use super::bundle::{self, Data, FrameState, Weights};
use super::gauge::{self, Gauge};
use super::pnp::{self, ViewPose};
use super::{median, points, Cam, Keypoints};
use crate::data::camera::Camera;
use crate::data::skeleton::J;
use crate::error::{Error, Result};
use glam::{DMat3, DVec3};
use rayon::prelude::*;

/// How to estimate the cameras.
#[derive(Clone, Debug, PartialEq)]
pub struct CalibOptions {
    /// Image (width, height) in pixels, the same for every view; the principal
    /// point is its centre. None: each view's principal point is the centre
    /// of its keypoints' extent over the clip (said in the notes).
    pub image_size: Option<(f64, f64)>,
    /// principal_points: [V] each view's principal point (pixels), where it is
    /// known (from a calibration of the intrinsics); None: the image centre.
    pub principal_points: Option<Vec<(f64, f64)>>,
    /// The subject's height in metres (the world's scale).
    pub height_m: f64,
    /// Frames the bundle adjustment uses at most (evenly spaced; the rest are
    /// triangulated with its cameras).
    pub max_frames: usize,
    /// The lift prior's standard deviation per joint, as a fraction of the
    /// lifted pose's extent (about the subject's height): 0.05 is 85 mm for
    /// 1.7 m, the lift's error against calibrated triangulation on real data.
    pub prior_sigma: f64,
    /// In the bundle adjustment after its first round, how much a frame's bone
    /// lengths may differ from the clip's (their median), as a fraction of
    /// each; 0 (the default): no bone-length term. Off because at 0.05 it
    /// moved the bundled sample's focal lengths 5-8% short and its refined
    /// poses further from calibrated triangulation, for a worst synthetic
    /// camera 0.8 points closer (docs/RESULTS.md).
    pub bone_sigma: f64,
    /// In the bundle adjustment, how far each camera's focal length (over its
    /// image's larger side) may stray from the cameras' common one: a standard
    /// deviation in log units ([`bundle::focal_tie`]). A rig's cameras are mostly
    /// of one model, and the tie holds the focal length / distance valley of a
    /// camera whose view of the subject changes little in depth. 0.03: the
    /// spread of the project's rig (focal lengths drawn +-5%, a standard
    /// deviation of 2.9%); the bundled sample's four cameras are within 0.5% of
    /// each other. 0: no tie (cameras of unrelated models or zoom settings).
    pub focal_sigma: f64,
    /// Rounds of (labelling, noise scale, adjustment).
    pub rounds: usize,
    pub seed: u64,
}

/// The most Levenberg-Marquardt iterations per round of the bundle adjustment.
/// A round stops at a relative decrease below 1e-9: with the Cauchy loss's own
/// curvature in the normal equations (see `bundle`) that takes 20-55 iterations
/// on the synthetic clips and the bundled sample (58 in all three rounds there);
/// without it every round crept along the focal length / distance valley to the cap.
const ADJUST_ITERATIONS: usize = 60;

/// The default height when none is given, metres (as `infer`'s scaling).
pub const DEFAULT_HEIGHT_M: f64 = 1.7;

impl Default for CalibOptions {
    fn default() -> Self {
        CalibOptions {
            image_size: None,
            principal_points: None,
            height_m: DEFAULT_HEIGHT_M,
            max_frames: 300,
            prior_sigma: 0.05,
            bone_sigma: 0.0,
            focal_sigma: 0.03,
            rounds: 3,
            seed: 0,
        }
    }
}

/// Cameras and poses from the subject.
#[derive(Clone, Debug)]
pub struct Calibrated {
    /// The estimated cameras (world: floor z = 0, Z up, metres; see [`gauge`]).
    pub cameras: Vec<Camera>,
    /// poses: [T] world joints (metres), None where no view saw the subject.
    pub poses: Vec<Option<[DVec3; J]>>,
    /// Median reprojection error per camera over every refined frame (pixels).
    pub reprojection_px: Vec<f64>,
    /// View-frames read with left and right exchanged, per camera.
    pub swapped: Vec<usize>,
    /// Frames in the bundle adjustment.
    pub adjusted_frames: usize,
    /// Levenberg-Marquardt iterations of the bundle adjustment, all rounds.
    pub adjust_iterations: usize,
    /// Per view: PnP inlier frames.
    pub pnp_inliers: Vec<usize>,
    pub gauge: Gauge,
    /// What was assumed or decided (principal points, the floor).
    pub notes: Vec<String>,
    /// What frame-by-frame refinement needs (for streaming after a calibration).
    pub refiner: Refiner,
    /// The last frame's labelling per view (where streaming goes on from).
    pub last_swapped: Vec<bool>,
    /// Wall time of the stages, seconds: PnP, bundle adjustment, every frame's refinement.
    pub seconds: [f64; 3],
}

impl Calibrated {
    /// root: [T] the pelvis trajectory (world, metres).
    pub fn root(&self) -> Vec<Option<DVec3>> {
        self.poses.iter().map(|p| p.map(|p| p[0])).collect()
    }
}

/// Frame-by-frame triangulation with fixed cameras under the lift prior.
#[derive(Clone, Debug)]
pub struct Refiner {
    pub cams: Vec<Cam>,
    /// Lift frame to world rotation.
    pub rotation: DMat3,
    /// The lifted pose's scale in the world (median over the adjusted frames).
    pub scale: f64,
    pub weights: Weights,
}

impl Refiner {
    /// Refine one frame: `obs` [V] the 2D, `lift` the lifted pose, `hint` [V]
    /// each view's likely labelling (the PnP's, or the previous frame's, as
    /// swaps come in runs); the world joints and each view's labelling, or
    /// None when no view has enough keypoints.
    pub fn frame(
        &self,
        obs: &[Option<Keypoints>],
        lift: &[[f32; 3]; J],
        hint: &[bool],
    ) -> Option<([DVec3; J], Vec<bool>)> {
        let l = points(lift).map(|p| self.rotation * p);
        let lift_w = [l.map(|p| p.as_vec3().to_array())];
        let obs1: Vec<Vec<Option<Keypoints>>> = obs.iter().map(|o| vec![*o]).collect();
        let data = Data {
            obs: &obs1,
            lift: &lift_w,
        };
        let swapped: Vec<bool> = (0..self.cams.len())
            .map(|v| hint.get(v).copied().unwrap_or(false))
            .collect();
        let root = bundle::init_root(&self.cams, &data, 0, &swapped, self.scale)?;
        let mut st = FrameState {
            t: 0,
            x: l.map(|p| root + p * self.scale),
            log_s: self.scale.ln(),
            swapped,
        };
        // Labels, then joints, twice: a view read the wrong way round is an
        // outlier to the first solve and flips at the second choice.
        for _ in 0..2 {
            bundle::choose_swaps(&self.cams, &data, &mut st, &self.weights);
            bundle::solve_frame(&self.cams, &data, &mut st, &self.weights, 20);
        }
        Some((st.x, st.swapped))
    }
}

/// Principal point and image size of each view.
fn image_geometry(
    views: &[Vec<Option<Keypoints>>],
    opts: &CalibOptions,
    notes: &mut Vec<String>,
) -> Vec<((f64, f64), (f64, f64))> {
    views
        .iter()
        .enumerate()
        .map(|(v, seq)| {
            let given = opts.principal_points.as_ref().and_then(|p| p.get(v).copied());
            if let Some((x, y)) = given {
                notes.push(format!(
                    "view {}: principal point given, ({x:.1}, {y:.1}) px",
                    v + 1
                ));
            }
            if let Some((w, h)) = opts.image_size {
                return (given.unwrap_or((0.5 * w, 0.5 * h)), (w, h));
            }
            if let Some(c) = given {
                return (c, (2.0 * c.0, 2.0 * c.1));
            }
            let (mut lo, mut hi) = (DVec3::splat(f64::MAX), DVec3::splat(f64::MIN));
            for kp in seq.iter().flatten() {
                for k in kp.iter().filter(|k| k[2] > 0.0) {
                    let p = DVec3::new(k[0] as f64, k[1] as f64, 0.0);
                    lo = lo.min(p);
                    hi = hi.max(p);
                }
            }
            let c = if lo.x <= hi.x { 0.5 * (lo + hi) } else { DVec3::ZERO };
            notes.push(format!(
                "view {}: no image size given: principal point assumed at the centre of the keypoints' extent ({:.0}, {:.0}) px (pass the image size for the image centre)",
                v + 1,
                c.x,
                c.y
            ));
            ((c.x, c.y), (2.0 * c.x, 2.0 * c.y))
        })
        .collect()
}

/// Estimate the cameras from the subject and refine every frame.
///
/// `views`: [V][T] 2D keypoints in pixels (None: nobody seen); `lift`: [T] the
/// lifted poses (root-centred, the lift's canonical frame, any scale).
///
/// # Errors
/// With fewer than two views, a lift of another length than the views, or a
/// view whose camera cannot be estimated (too few frames with keypoints, or
/// 2D that no camera fits with the lift).
pub fn calibrate(
    views: &[Vec<Option<Keypoints>>],
    lift: &[[[f32; 3]; J]],
    opts: &CalibOptions,
) -> Result<Calibrated> {
    if views.len() < 2 {
        return Err(Error::Invalid(format!(
            "calibration from the subject needs at least two views; {} given",
            views.len()
        )));
    }
    let n = lift.len();
    if let Some((v, s)) = views.iter().enumerate().find(|(_, s)| s.len() > n) {
        return Err(Error::Invalid(format!(
            "calibration: view {} has {} frames but the lift has {n}",
            v + 1,
            s.len()
        )));
    }
    if !(opts.height_m.is_finite() && opts.height_m > 0.0) {
        return Err(Error::Invalid(format!(
            "calibration: height {} m: expected a positive height",
            opts.height_m
        )));
    }
    if !(opts.focal_sigma.is_finite() && opts.focal_sigma >= 0.0) {
        return Err(Error::Invalid(format!(
            "calibration: focal tie {}: expected a standard deviation of 0 (off) or more",
            opts.focal_sigma
        )));
    }
    if let Some(p) = &opts.principal_points {
        if p.len() != views.len() || p.iter().any(|c| !(c.0.is_finite() && c.1.is_finite())) {
            return Err(Error::Invalid(format!(
                "calibration: {} principal points given for {} views: expected one finite (x, y) per view",
                p.len(),
                views.len()
            )));
        }
    }
    let mut notes = Vec::new();
    let geo = image_geometry(views, opts, &mut notes);
    let data = Data { obs: views, lift };
    let clock = std::time::Instant::now();
    // 1. PnP per view: each view's best camera and its left/right twin.
    let cands: Vec<Vec<ViewPose>> = (0..views.len())
        .into_par_iter()
        .map(|v| {
            let (pp, size) = geo[v];
            pnp::estimate_view(
                v,
                &views[v],
                lift,
                pp,
                size.0.max(size.1).max(1.0),
                opts.seed,
            )
        })
        .collect::<Result<_>>()?;
    let t_pnp = clock.elapsed().as_secs_f64();
    // 2. The views' choice of hypotheses that agrees best on where the cameras
    // are, the centres, and a start for every frame.
    let (vps, fit) = choose_hypotheses(cands);
    let (centres, roots) = (fit.c, fit.frames);
    let mut cams: Vec<Cam> = vps
        .iter()
        .zip(&centres)
        .zip(&geo)
        .map(|((p, c), (pp, size))| Cam {
            r: p.r,
            c: *c,
            f: p.f,
            pp: *pp,
            size: *size,
        })
        .collect();
    let s_med = {
        let s = median(roots.iter().flatten().map(|r| r.1).collect());
        if s.is_finite() {
            s
        } else {
            1.0
        }
    };
    let candidates: Vec<usize> = (0..n).filter(|&t| data.views_at(t) >= 2).collect();
    let step = candidates.len().div_ceil(opts.max_frames.max(1)).max(1);
    let mut frames: Vec<FrameState> = candidates
        .iter()
        .step_by(step)
        .filter_map(|&t| {
            let swapped: Vec<bool> = vps
                .iter()
                .map(|p| p.swapped.get(t).copied().unwrap_or(false))
                .collect();
            let l = points(&lift[t]);
            let (root, s) = match roots.get(t).copied().flatten() {
                Some(rs) => rs,
                None => (bundle::init_root(&cams, &data, t, &swapped, s_med)?, s_med),
            };
            Some(FrameState {
                t,
                x: l.map(|p| root + p * s),
                log_s: s.ln(),
                swapped,
            })
        })
        .collect();
    if frames.is_empty() {
        return Err(Error::Invalid(
            "calibration: no frame is seen by two views with keypoints".into(),
        ));
    }
    // 3. Bundle adjustment rounds.
    // The noise scale: the median error over 1.1774 (the median length of a 2D
    // Gaussian error of unit sigma per coordinate).
    let to_sigma = |median_px: f64| (median_px / 1.1774).max(0.5);
    let mut w = Weights {
        sigma_px: to_sigma(median(vps.iter().map(|p| p.median_px).collect())),
        sigma_prior: opts.prior_sigma,
        cauchy: 3.0,
        bones: None,
        sigma_bone: opts.bone_sigma,
        sigma_focal: opts.focal_sigma,
    };
    let mut iterations = 0;
    for round in 0..opts.rounds.max(1) {
        for st in frames.iter_mut() {
            bundle::choose_swaps(&cams, &data, st, &w);
        }
        if round > 0 {
            w.sigma_px = to_sigma(median(errors_px(&cams, &data, &frames).concat()));
            // The bone lengths of the adjusted frames, held from now on (the first
            // round's start is too rough to take them from).
            if opts.bone_sigma > 0.0 {
                w.bones = Some(bundle::bone_lengths(&frames));
            }
        }
        iterations +=
            bundle::adjust(&mut cams, &data, &mut frames, &w, ADJUST_ITERATIONS).iterations;
    }
    let t_ba = clock.elapsed().as_secs_f64() - t_pnp;
    // 4. The gauge, from the adjusted frames.
    let poses: Vec<[DVec3; J]> = frames.iter().map(|f| f.x).collect();
    let g = gauge::fix(&poses, DVec3::Z, opts.height_m);
    notes.push(match g.up {
        gauge::Up::Floor => "world: up is the normal of the floor of the lower ankles".to_string(),
        gauge::Up::Line => {
            "world: the ankles follow a line, so up is the lift's vertical made perpendicular to it"
                .to_string()
        }
        gauge::Up::Lift => {
            "world: the ankles stay in place, so up is the lift's vertical".to_string()
        }
    });
    let cams: Vec<Cam> = cams.iter().map(|c| g.camera(c)).collect();
    let scale = median(frames.iter().map(|f| f.log_s.exp()).collect()) * g.scale;
    // Every frame's refinement holds its joints to the lift's shape only: held to
    // the clip's bone lengths as well, the bundled sample's refined poses moved
    // from 10.5 to 15.3 mm from calibrated triangulation (docs/RESULTS.md).
    w.bones = None;
    let refiner = Refiner {
        cams,
        rotation: g.rotation,
        scale,
        weights: w,
    };
    // 5. Every frame.
    let refined: Vec<Option<([DVec3; J], Vec<bool>)>> = (0..n)
        .into_par_iter()
        .map(|t| {
            let obs: Vec<Option<Keypoints>> =
                views.iter().map(|v| v.get(t).copied().flatten()).collect();
            if obs.iter().all(|o| o.is_none()) {
                return None;
            }
            let hint: Vec<bool> = vps
                .iter()
                .map(|p| p.swapped.get(t).copied().unwrap_or(false))
                .collect();
            refiner.frame(&obs, &lift[t], &hint)
        })
        .collect();
    let nv = views.len();
    let last_swapped = refined
        .iter()
        .rev()
        .flatten()
        .next()
        .map_or_else(|| vec![false; nv], |r| r.1.clone());
    let mut per_cam: Vec<Vec<f64>> = vec![Vec::new(); nv];
    let mut swapped = vec![0usize; nv];
    for (t, r) in refined.iter().enumerate() {
        let Some((x, sw)) = r else { continue };
        for v in 0..nv {
            swapped[v] += sw[v] as usize;
            let Some(kp) = views[v].get(t).copied().flatten() else {
                continue;
            };
            let kp = if sw[v] { super::swap_sides(&kp) } else { kp };
            for j in 0..J {
                if kp[j][2] <= 0.0 {
                    continue;
                }
                if let Some((u, vv)) = refiner.cams[v].project(x[j]) {
                    per_cam[v].push(
                        ((u - kp[j][0] as f64).powi(2) + (vv - kp[j][1] as f64).powi(2)).sqrt(),
                    );
                }
            }
        }
    }
    Ok(Calibrated {
        cameras: refiner.cams.iter().map(Cam::camera).collect(),
        poses: refined.into_iter().map(|r| r.map(|r| r.0)).collect(),
        reprojection_px: per_cam.into_iter().map(median).collect(),
        swapped,
        adjusted_frames: frames.len(),
        adjust_iterations: iterations,
        pnp_inliers: vps.iter().map(|p| p.inliers).collect(),
        gauge: g,
        notes,
        refiner,
        last_swapped,
        seconds: [t_pnp, t_ba, clock.elapsed().as_secs_f64() - t_pnp - t_ba],
    })
}

/// The combinations tried one by one up to this many; beyond, one view at a time.
const MAX_COMBINATIONS: usize = 64;

/// One hypothesis per view (`cands[v]`: the view's PnP hypotheses, best first):
/// the combination whose camera centres agree best over the frames
/// ([`bundle::centres`]'s disagreement), every combination tried where there are
/// few, else one view changed at a time from the best hypotheses while that helps.
fn choose_hypotheses(mut cands: Vec<Vec<ViewPose>>) -> (Vec<ViewPose>, bundle::Centres) {
    let fit = |pick: &[usize]| {
        let (rots, taus): (Vec<DMat3>, Vec<Vec<Option<DVec3>>>) = cands
            .iter()
            .zip(pick)
            .map(|(c, &k)| (c[k].r, c[k].tau.clone()))
            .unzip();
        bundle::centres(&rots, &taus)
    };
    let total: usize = cands.iter().map(Vec::len).product();
    let mut pick = vec![0usize; cands.len()];
    let mut best = fit(&pick);
    if total <= MAX_COMBINATIONS {
        for code in 1..total {
            let mut k = code;
            let trial: Vec<usize> = cands
                .iter()
                .map(|c| {
                    let i = k % c.len();
                    k /= c.len();
                    i
                })
                .collect();
            let f = fit(&trial);
            if f.disagreement < best.disagreement {
                (pick, best) = (trial, f);
            }
        }
    } else {
        let mut improved = true;
        while improved {
            improved = false;
            for v in 0..cands.len() {
                for k in 0..cands[v].len() {
                    if k == pick[v] {
                        continue;
                    }
                    let mut trial = pick.clone();
                    trial[v] = k;
                    let f = fit(&trial);
                    if f.disagreement < best.disagreement {
                        (pick, best, improved) = (trial, f, true);
                    }
                }
            }
        }
    }
    let chosen = cands
        .iter_mut()
        .zip(&pick)
        .map(|(c, &k)| c.swap_remove(k))
        .collect();
    (chosen, best)
}

/// e: [V] the pixel errors of every joint each view observes in the frames.
fn errors_px(cams: &[Cam], data: &Data, frames: &[FrameState]) -> Vec<Vec<f64>> {
    let mut e = vec![Vec::new(); cams.len()];
    for st in frames {
        for (v, cam) in cams.iter().enumerate() {
            let Some(kp) = data.obs[v].get(st.t).copied().flatten() else {
                continue;
            };
            let kp = if st.swapped[v] {
                super::swap_sides(&kp)
            } else {
                kp
            };
            for j in 0..J {
                if kp[j][2] <= 0.0 {
                    continue;
                }
                if let Some((u, vv)) = cam.project(st.x[j]) {
                    e[v].push(
                        ((u - kp[j][0] as f64).powi(2) + (vv - kp[j][1] as f64).powi(2)).sqrt(),
                    );
                }
            }
        }
    }
    e
}

/// Streaming: the cameras from the first `calib_frames` frames, then each
/// frame refined as it arrives (the gauge's floor and scale come from those
/// first frames).
#[derive(Debug)]
pub struct StreamingRefiner {
    opts: CalibOptions,
    calib_frames: usize,
    /// Frames held until the calibration: [V][T] 2D and [T] lift.
    views: Vec<Vec<Option<Keypoints>>>,
    lift: Vec<[[f32; 3]; J]>,
    next: usize,
    calibrated: Option<Calibrated>,
    /// The last refined frame's labelling per view.
    last_swapped: Vec<bool>,
}

/// A refined frame: its index and world joints (None: no view saw enough).
pub type RefinedFrame = (usize, Option<[DVec3; J]>);

impl StreamingRefiner {
    /// A stream over `views` cameras that calibrates after `calib_frames` frames
    /// (e.g. the first 5 seconds: 5 x fps).
    pub fn new(views: usize, calib_frames: usize, opts: CalibOptions) -> StreamingRefiner {
        StreamingRefiner {
            opts,
            calib_frames: calib_frames.max(1),
            views: vec![Vec::new(); views],
            lift: Vec::new(),
            next: 0,
            calibrated: None,
            last_swapped: vec![false; views],
        }
    }

    /// The calibration, once made.
    pub fn calibration(&self) -> Option<&Calibrated> {
        self.calibrated.as_ref()
    }

    /// Add one frame (its 2D per view and its lifted pose); returns the frames
    /// that became final: none while the first frames are gathered, all of
    /// them at the calibration, then each frame as it comes.
    ///
    /// # Errors
    /// When the frame has the wrong number of views, or as [`calibrate`].
    pub fn push(
        &mut self,
        obs: &[Option<Keypoints>],
        lift: &[[f32; 3]; J],
    ) -> Result<Vec<RefinedFrame>> {
        if obs.len() != self.views.len() {
            return Err(Error::Invalid(format!(
                "streaming refinement: a frame with {} views; the stream has {}",
                obs.len(),
                self.views.len()
            )));
        }
        let t = self.next;
        self.next += 1;
        if let Some(c) = &self.calibrated {
            let mut pose = None;
            if obs.iter().any(|o| o.is_some()) {
                if let Some((x, sw)) = c.refiner.frame(obs, lift, &self.last_swapped) {
                    pose = Some(x);
                    self.last_swapped = sw;
                }
            }
            return Ok(vec![(t, pose)]);
        }
        for (b, o) in self.views.iter_mut().zip(obs) {
            b.push(*o);
        }
        self.lift.push(*lift);
        if self.lift.len() < self.calib_frames {
            return Ok(vec![]);
        }
        self.run_calibration()
    }

    /// End of the stream: a stream shorter than `calib_frames` is calibrated on what came.
    ///
    /// # Errors
    /// As [`calibrate`].
    pub fn finish(&mut self) -> Result<Vec<RefinedFrame>> {
        if self.calibrated.is_some() || self.lift.is_empty() {
            return Ok(vec![]);
        }
        self.run_calibration()
    }

    fn run_calibration(&mut self) -> Result<Vec<RefinedFrame>> {
        let c = calibrate(&self.views, &self.lift, &self.opts)?;
        let out = c.poses.iter().enumerate().map(|(t, p)| (t, *p)).collect();
        self.last_swapped = c.last_swapped.clone();
        self.calibrated = Some(c);
        self.views.iter_mut().for_each(Vec::clear);
        self.lift.clear();
        Ok(out)
    }
}
