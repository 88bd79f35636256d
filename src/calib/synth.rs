//! Synthetic scenes with known cameras, for the tests and the evaluation: a
//! motion clip in metres (its own trajectory kept, unlike the training rig,
//! which root-centres), the rig's cameras ([`crate::data::rig::draw_cameras`]:
//! radial, rotation, focal and principal-point noise; square pixels) moved out by the
//! trajectory's radius, and the rig's detector model on the projections:
//! 2D noise of `noise` times the subject's height in pixels, varying by view;
//! keypoints dropped per view-frame; confidences; view-frames flickering out;
//! keypoints outside the image lost. With the rig's detector-like terms on
//! (`rig.detector`, e.g. [`crate::data::rig::DetectorErrors::measured`]: per-joint
//! noise, jitter correlated over frames, outliers, confidence that falls with
//! the error, runs of misses and of left/right swaps) the 2D is drawn by the
//! rig's own [`crate::data::rig::detector::detect`] instead. On top, errors
//! chosen per scene: left/right swaps over given runs of frames and outlier keypoints.
//!
//! The "lift" is the true pose as the lifter returns it (root-centred at the
//! mid-hips, scaled to extent 1 per frame), turned about Z by `lift_yaw_deg`
//! (the lift's frame is not the world's) with Gaussian noise per joint.
//! Legend: V views, T frames, J = 17 joints.

use super::{swap_sides, Keypoints};
use crate::data::camera::Camera;
use crate::data::motion::Motion3d;
use crate::data::rig::detector::detect;
use crate::data::rig::{draw_cameras, gauss, normalise_3d, sym, RigConfig};
use crate::data::skeleton::{h36m, J};
use crate::error::{Error, Result};
use glam::{DMat3, DVec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// What a scene is made with.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneOptions {
    /// Cameras, intrinsics and the detector model (`noise`, `noise_view_spread`,
    /// `kp_drop`, `confidence`, `flicker`, `seed`).
    pub rig: RigConfig,
    /// Lift error: standard deviation per joint coordinate, in units of the pose's extent.
    pub lift_noise: f64,
    /// The lift's frame turned from the world's about Z, degrees.
    pub lift_yaw_deg: f64,
    /// (view, first frame, frames): runs with left and right exchanged.
    pub swap_runs: Vec<(usize, usize, usize)>,
    /// Fraction of visible keypoints replaced by a random pixel.
    pub outliers: f64,
}

impl Default for SceneOptions {
    fn default() -> Self {
        SceneOptions {
            rig: RigConfig {
                flicker: 0.0,
                ..RigConfig::default()
            },
            lift_noise: 0.0,
            lift_yaw_deg: 30.0,
            swap_runs: vec![],
            outliers: 0.0,
        }
    }
}

/// A scene: true cameras and joints, and what the calibration sees.
#[derive(Clone, Debug)]
pub struct Scene {
    pub cameras: Vec<Camera>,
    /// joints: [T][J] world metres, Z up (pelvis at the mid-hips).
    pub joints: Vec<[DVec3; J]>,
    /// views: [V][T] the 2D.
    pub views: Vec<Vec<Option<Keypoints>>>,
    /// lift: [T] the lifted poses.
    pub lift: Vec<[[f32; 3]; J]>,
}

impl Scene {
    /// Mean of the true pelvis trajectory.
    pub fn subject_centre(&self) -> DVec3 {
        self.joints.iter().map(|p| p[h36m::PELVIS]).sum::<DVec3>() / self.joints.len().max(1) as f64
    }
}

/// Make a scene of clip `m`.
///
/// # Errors
/// For an invalid rig configuration, an empty clip, or a joint behind a camera.
pub fn scene(m: &Motion3d, opts: &SceneOptions) -> Result<Scene> {
    let cfg = &opts.rig;
    cfg.validate()?;
    if m.joints.is_empty() {
        return Err(Error::Invalid(format!("{}: no frames", m.name)));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let (norm, _) = normalise_3d(&m.joints);
    let joints: Vec<[DVec3; J]> = m
        .joints
        .iter()
        .map(|f| {
            let mut p: [DVec3; J] =
                std::array::from_fn(|j| DVec3::new(f[j][0] as f64, f[j][1] as f64, f[j][2] as f64));
            p[h36m::PELVIS] = 0.5 * (p[h36m::L_HIP] + p[h36m::R_HIP]);
            p
        })
        .collect();
    let extent = {
        let mut e: Vec<f64> = joints
            .iter()
            .map(|p| {
                let (lo, hi) = p.iter().fold((DVec3::MAX, DVec3::MIN), |(lo, hi), q| {
                    (lo.min(*q), hi.max(*q))
                });
                (hi - lo).max_element()
            })
            .collect();
        e.sort_by(f64::total_cmp);
        e[e.len() / 2]
    };
    let centre = joints.iter().map(|p| p[0]).sum::<DVec3>() / joints.len() as f64;
    let radius = joints
        .iter()
        .map(|p| ((p[0] - centre) * DVec3::new(1.0, 1.0, 0.0)).length())
        .fold(0.0, f64::max);
    // The rig's cameras are in units of the pose's extent around the origin:
    // scale them to metres and move them out by the trajectory's radius.
    let k = extent + radius / cfg.distance;
    let cameras: Vec<Camera> = draw_cameras(cfg, &mut rng)
        .into_iter()
        .map(|c| {
            let centre_w = centre + c.centre() * k;
            // Square pixels (one focal length), as the calibration assumes.
            Camera {
                fy: c.fx,
                t: -(c.r * centre_w),
                ..c
            }
        })
        .collect();
    let eps: Vec<f64> = (0..cfg.views)
        .map(|_| cfg.noise * (1.0 + sym(&mut rng, cfg.noise_view_spread)))
        .collect();
    let mut views = Vec::with_capacity(cfg.views);
    for (v, cam) in cameras.iter().enumerate() {
        let mut seq = Vec::with_capacity(joints.len());
        if cfg.detector.active() {
            // The rig's detector model, detector-like terms included.
            let clean = project_all(m, cam, &joints)?;
            let det = detect(cfg, cam, &clean, eps[v], &mut rng);
            for (t, mut kp) in det.into_iter().enumerate() {
                for q in kp.iter_mut() {
                    let inside = (0.0..cam.size.0 as f32).contains(&q[0])
                        && (0.0..cam.size.1 as f32).contains(&q[1]);
                    if !inside {
                        *q = [0.0; 3];
                    } else if q[2] > 0.0
                        && opts.outliers > 0.0
                        && rng.random_bool(opts.outliers.clamp(0.0, 1.0))
                    {
                        q[0] = rng.random_range(0.0..cam.size.0) as f32;
                        q[1] = rng.random_range(0.0..cam.size.1) as f32;
                    }
                }
                if in_swap_run(opts, v, t) {
                    kp = swap_sides(&kp);
                }
                let flick = cfg.flicker > 0.0 && rng.random_bool(cfg.flicker.clamp(0.0, 1.0));
                seq.push((!flick).then_some(kp));
            }
            views.push(seq);
            continue;
        }
        for (t, p) in joints.iter().enumerate() {
            let mut kp = [[0.0f32; 3]; J];
            let mut ys = (f64::MAX, f64::MIN);
            for j in 0..J {
                let (u, w, z) = cam.project(p[j]);
                if z <= 1e-3 {
                    return Err(Error::Invalid(format!(
                        "{}: frame {t}, joint {j} is behind camera {v}",
                        m.name
                    )));
                }
                kp[j] = [u as f32, w as f32, 1.0];
                ys = (ys.0.min(w), ys.1.max(w));
            }
            let sigma = eps[v] * (ys.1 - ys.0);
            for q in kp.iter_mut() {
                q[0] += (sigma * gauss(&mut rng)) as f32;
                q[1] += (sigma * gauss(&mut rng)) as f32;
                q[2] = rng.random_range(cfg.confidence.0..=cfg.confidence.1) as f32;
                let inside = (0.0..cam.size.0 as f32).contains(&q[0])
                    && (0.0..cam.size.1 as f32).contains(&q[1]);
                if !inside {
                    *q = [0.0; 3];
                } else if opts.outliers > 0.0 && rng.random_bool(opts.outliers.clamp(0.0, 1.0)) {
                    q[0] = rng.random_range(0.0..cam.size.0) as f32;
                    q[1] = rng.random_range(0.0..cam.size.1) as f32;
                }
            }
            let (lo, hi) = cfg.kp_drop;
            for _ in 0..rng.random_range(lo..=hi) {
                kp[rng.random_range(0..J)] = [0.0; 3];
            }
            if in_swap_run(opts, v, t) {
                kp = swap_sides(&kp);
            }
            let flick = cfg.flicker > 0.0 && rng.random_bool(cfg.flicker.clamp(0.0, 1.0));
            seq.push((!flick).then_some(kp));
        }
        views.push(seq);
    }
    let yaw = DMat3::from_rotation_z(opts.lift_yaw_deg.to_radians());
    let lift = norm
        .iter()
        .map(|p| {
            std::array::from_fn(|j| {
                let mut q = yaw * p[j];
                if j != h36m::PELVIS && opts.lift_noise > 0.0 {
                    q += DVec3::new(gauss(&mut rng), gauss(&mut rng), gauss(&mut rng))
                        * opts.lift_noise;
                }
                q.as_vec3().to_array()
            })
        })
        .collect();
    Ok(Scene {
        cameras,
        joints,
        views,
        lift,
    })
}

/// Whether view v's keypoints at frame t are in one of the scene's swap runs.
fn in_swap_run(opts: &SceneOptions, v: usize, t: usize) -> bool {
    opts.swap_runs
        .iter()
        .any(|&(sv, start, len)| sv == v && (start..start + len).contains(&t))
}

/// clean: [T][J] the noise-free pixels of every joint in camera `cam` (confidence 1).
fn project_all(m: &Motion3d, cam: &Camera, joints: &[[DVec3; J]]) -> Result<Vec<[[f32; 3]; J]>> {
    joints
        .iter()
        .enumerate()
        .map(|(t, p)| {
            let mut kp = [[0.0f32; 3]; J];
            for j in 0..J {
                let (u, w, z) = cam.project(p[j]);
                if z <= 1e-3 {
                    return Err(Error::Invalid(format!(
                        "{}: frame {t}, joint {j} is behind the camera",
                        m.name
                    )));
                }
                kp[j] = [u as f32, w as f32, 1.0];
            }
            Ok(kp)
        })
        .collect()
}
