//! Model inputs and training targets assembled from dataset windows.
//!
//! Every model predicts from the same window layout ([`Input`]: x [N, V, T, J, 3],
//! mask [N, V, T]), which eval and infer build; a model turns it into its own
//! tensors. A training [`Batch`] is an input plus targets and frame weights,
//! assembled by the model (`PoseModel::batch`), since what a row is differs
//! (a window for the multi-view models, one valid view of a window for a
//! monocular one). Legend: N rows, V views, T frames, J joints.
//!
//! The frame of a multi-view target. A dataset stores its 3D in the rig's world
//! (Z up, the subject turned at random), and nothing in the 2D says where that
//! world's X axis points once the cameras stand anywhere around the subject and
//! arrive in any order. So a multi-view model predicts, and is scored, in the
//! *anchored* frame ([`to_anchored_frame`]): the world turned about Z until the
//! first view that sees the subject in the window (its anchor, [`anchor_view`])
//! has its camera centre on +X. That camera is the only one the model can tell
//! apart from the others (its slot), and its azimuth relative to the subject is
//! visible in its 2D. On the paper's rig, whose first camera stands at azimuth 0,
//! the anchored frame is the world up to that camera's jitter. Inference returns
//! poses in this frame: Z up, the first listed camera with data on +X.
//!
//! A model trained with a yaw-free target ([`TargetYaw::Free`]) is scored against
//! its anchored target turned about Z onto its prediction ([`best_yaw`]), so it
//! learns no yaw and its output's horizontal axes point anywhere (Z up, root-centred).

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

    /// The multi-view batch: every window a row, targets [N, T, J, 3] in each
    /// window's anchored frame (see the module's documentation).
    pub fn windows(ws: &[&Window], views: usize, frames: usize) -> Batch {
        Batch {
            input: Input::from_windows(ws, views, frames),
            target_shape: vec![ws.len(), frames, J, 3],
            target: ws
                .iter()
                .flat_map(|w| to_anchored_frame(&w.target, w))
                .collect(),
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

/// The view whose camera anchors a multi-view window's frame: the first (in the
/// window's view order) with a valid frame; view 0 when none has one.
pub fn anchor_view(w: &Window) -> usize {
    let views = w.cameras.len() / 18;
    let frames = w.mask.len() / views.max(1);
    (0..views)
        .find(|&v| {
            w.mask[v * frames..(v + 1) * frames]
                .iter()
                .any(|&m| m > 0.0)
        })
        .unwrap_or(0)
}

/// Root-centred world points [T, J, 3] of a window (its `target` or `target_m`,
/// or a prediction in the world frame such as triangulation's) turned about Z
/// so the anchor view's camera centre lies on +X: the multi-view target frame.
pub fn to_anchored_frame(points: &[f32], w: &Window) -> Vec<f32> {
    let v = anchor_view(w);
    let c = Camera::from_array(&w.cameras[v * 18..(v + 1) * 18]).centre();
    // Turning by -azimuth; a camera straight above the origin has no azimuth (no turn).
    let az = if c.x.hypot(c.y) > 1e-9 {
        c.y.atan2(c.x)
    } else {
        0.0
    };
    let (s, k) = az.sin_cos();
    points
        .chunks(3)
        .flat_map(|p| {
            let (x, y) = (p[0] as f64, p[1] as f64);
            [(k * x + s * y) as f32, (-s * x + k * y) as f32, p[2]]
        })
        .collect()
}

/// Which yaw (turn about the vertical Z axis) a multi-view model's target has.
/// Recorded in the training config and in the checkpoint's metadata
/// ([`TARGET_YAW_KEY`]), so `eval` and validation score a model as it was trained.
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    Eq,
    serde::Serialize,
    serde::Deserialize,
    clap::ValueEnum,
)]
#[serde(rename_all = "lowercase")]
pub enum TargetYaw {
    /// The anchored frame ([`to_anchored_frame`]): the first view with data has its camera
    /// on +X, so the model must read that camera's azimuth from its 2D.
    #[default]
    Anchored,
    /// Yaw-free: each row's anchored target is first turned about Z by the yaw that best
    /// aligns it with the prediction ([`best_yaw`], a constant of the step), so no yaw is
    /// learned; the output's horizontal axes point anywhere (Z up, root-centred).
    Free,
}

/// Metadata key of a checkpoint's [`TargetYaw`] (absent: `anchored`, as every file before it).
pub const TARGET_YAW_KEY: &str = "target_yaw";

impl TargetYaw {
    /// The name written in configs, metadata and logs.
    pub fn name(self) -> &'static str {
        match self {
            TargetYaw::Anchored => "anchored",
            TargetYaw::Free => "free",
        }
    }

    /// The target yaw a weights file's metadata records (`anchored` when it records none).
    ///
    /// # Errors
    /// When the entry is there but is neither `anchored` nor `free`.
    pub fn from_metadata(
        meta: &std::collections::HashMap<String, String>,
        path: &std::path::Path,
    ) -> crate::error::Result<TargetYaw> {
        match meta.get(TARGET_YAW_KEY).map(String::as_str) {
            None | Some("anchored") => Ok(TargetYaw::Anchored),
            Some("free") => Ok(TargetYaw::Free),
            Some(other) => Err(crate::error::Error::Parse {
                path: path.to_path_buf(),
                position: format!("metadata {TARGET_YAW_KEY}"),
                msg: format!("{other:?}; expected \"anchored\" or \"free\""),
            }),
        }
    }
}

/// The yaw θ (radians, counter-clockwise seen from +Z) that turns `target` onto
/// `pred` best in least squares: the 2-D Procrustes rotation of the horizontal
/// components, θ = atan2(Σ w (t_x p_y - t_y p_x), Σ w (t_x p_x + t_y p_y)), over
/// every joint of every frame, frame f weighted by `weights[f]` (as the loss weighs
/// it; joints equally). Both are root-centred [T, J, 3] with T = weights.len(); the
/// vertical components do not enter (a turn about Z leaves them as they are).
/// No weight, or no horizontal extent: 0 (no turn).
pub fn best_yaw(pred: &[f32], target: &[f32], weights: &[f32]) -> f64 {
    let (mut dot, mut cross) = (0.0f64, 0.0f64);
    for (f, &w) in weights.iter().enumerate() {
        if w == 0.0 {
            continue;
        }
        let span = f * J * 3..(f + 1) * J * 3;
        for (p, t) in pred[span.clone()].chunks(3).zip(target[span].chunks(3)) {
            let (px, py, tx, ty) = (p[0] as f64, p[1] as f64, t[0] as f64, t[1] as f64);
            dot += w as f64 * (tx * px + ty * py);
            cross += w as f64 * (tx * py - ty * px);
        }
    }
    if dot == 0.0 && cross == 0.0 {
        0.0
    } else {
        cross.atan2(dot)
    }
}

/// Points [.., 3] turned about Z by `yaw` radians (counter-clockwise seen from +Z).
pub fn turn_about_z(points: &[f32], yaw: f64) -> Vec<f32> {
    let (s, c) = yaw.sin_cos();
    points
        .chunks(3)
        .flat_map(|p| {
            let (x, y) = (p[0] as f64, p[1] as f64);
            [(c * x - s * y) as f32, (s * x + c * y) as f32, p[2]]
        })
        .collect()
}

/// Targets [N, T, J, 3] with each row (one yaw for all its frames: the cameras of a
/// window are static) turned about Z by its [`best_yaw`] onto the prediction
/// [N, T, J, 3], frame weights [N * T]: the yaw-free target. Values only; the
/// caller treats the result as a constant.
pub fn yaw_aligned_targets(
    pred: &[f32],
    target: &[f32],
    weights: &[f32],
    frames: usize,
) -> Vec<f32> {
    let per = frames * J * 3;
    target
        .chunks(per)
        .zip(pred.chunks(per))
        .zip(weights.chunks(frames))
        .flat_map(|((t, p), w)| turn_about_z(t, best_yaw(p, t, w)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::rig::look_at;
    use glam::DMat3;

    const T: usize = 2;

    /// A window of `azimuths.len()` cameras 3 units away at those azimuths
    /// (degrees) and 1 unit up, every view valid except those in `masked`.
    fn window(azimuths: &[f64], masked: &[usize], target: Vec<f32>) -> Window {
        let v_n = azimuths.len();
        let cams: Vec<f32> = azimuths
            .iter()
            .flat_map(|&a| {
                let a = a.to_radians();
                let c = DVec3::new(3.0 * a.cos(), 3.0 * a.sin(), 1.0);
                let r = look_at(c);
                let cam = Camera {
                    fx: 1000.0,
                    fy: 1000.0,
                    cx: 960.0,
                    cy: 540.0,
                    r,
                    t: -(r * c),
                    size: (1920.0, 1080.0),
                };
                cam.to_array()
            })
            .collect();
        let mask = (0..v_n * T)
            .map(|i| if masked.contains(&(i / T)) { 0.0 } else { 1.0 })
            .collect();
        Window {
            x2d: vec![0.0; v_n * T * J * 3],
            x2d_px: vec![0.0; v_n * T * J * 3],
            mask,
            frame_weight: vec![1.0; T],
            target_m: target.clone(),
            target,
            cameras: cams,
            clip: 0,
            start: 0,
        }
    }

    fn pose() -> Vec<f32> {
        (0..T * J * 3)
            .map(|i| ((i * 7919) % 101) as f32 / 50.0 - 1.0)
            .collect()
    }

    /// The same scene with the whole world (subject and cameras) turned about Z by `deg`.
    fn turned(w: &Window, deg: f64) -> Window {
        let rz = DMat3::from_rotation_z(deg.to_radians());
        let turn = |p: &[f32]| -> Vec<f32> {
            p.chunks(3)
                .flat_map(|q| {
                    let r = rz * DVec3::new(q[0] as f64, q[1] as f64, q[2] as f64);
                    [r.x as f32, r.y as f32, r.z as f32]
                })
                .collect()
        };
        let cameras = w
            .cameras
            .chunks(18)
            .flat_map(|a| {
                let mut c = Camera::from_array(a);
                // x_cam = R x + t for world x; with x = Rzᵀ x', R' = R Rzᵀ and t stays.
                c.r *= rz.transpose();
                c.to_array()
            })
            .collect();
        Window {
            target: turn(&w.target),
            target_m: turn(&w.target_m),
            cameras,
            ..w.clone()
        }
    }

    fn max_diff(a: &[f32], b: &[f32]) -> f32 {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max)
    }

    #[test]
    fn the_anchored_target_does_not_depend_on_where_the_world_x_axis_points() {
        // Irregular cameras, as the wide rig draws them.
        let w = window(&[17.0, 80.0, 200.0, 311.0], &[], pose());
        let a = to_anchored_frame(&w.target, &w);
        for deg in [33.0, 90.0, 181.0, 270.5] {
            let b = to_anchored_frame(&turned(&w, deg).target, &turned(&w, deg));
            // f32 storage of the cameras and points: a few ulps of values below 2.
            assert!(
                max_diff(&a, &b) < 1e-5,
                "turned by {deg} deg: {}",
                max_diff(&a, &b)
            );
        }
        // ... while the world-frame target itself does move.
        assert!(max_diff(&w.target, &turned(&w, 90.0).target) > 0.5);
    }

    #[test]
    fn the_first_view_with_data_anchors_and_lands_on_plus_x() {
        let w = window(&[40.0, 130.0, 250.0], &[0], pose());
        assert_eq!(anchor_view(&w), 1);
        let c = Camera::from_array(&w.cameras[18..36]).centre();
        let p = to_anchored_frame(&[c.x as f32, c.y as f32, c.z as f32], &w);
        assert!(
            (p[0] - 3.0).abs() < 1e-5 && p[1].abs() < 1e-5 && (p[2] - 1.0).abs() < 1e-6,
            "{p:?}"
        );
        // A camera at azimuth 0 (the paper rig's first) leaves the world as it is.
        let w0 = window(&[0.0, 90.0, 180.0, 270.0], &[], pose());
        assert!(max_diff(&to_anchored_frame(&w0.target, &w0), &w0.target) < 1e-5);
        // The batch's targets are in that frame.
        let b = Batch::windows(&[&w], 3, T);
        assert_eq!(b.target, to_anchored_frame(&w.target, &w));
    }

    /// A pose with frames of their own (the test pose is one frame repeated per 2 frames).
    fn frames_pose(frames: usize) -> Vec<f32> {
        (0..frames * J * 3)
            .map(|i| ((i * 7919 + 13) % 101) as f32 / 50.0 - 1.0)
            .collect()
    }

    #[test]
    fn best_yaw_recovers_a_known_turn_and_is_0_on_aligned_data() {
        let t = frames_pose(3);
        let w = [1.0, 0.5, 1.0];
        // Exact data: f32 storage of the turned points (values below 2) leaves the
        // recovered angle within ~1e-6 rad; 1e-5 is the bound.
        for deg in [0.0f64, 7.5, -40.0, 90.0, 179.0, -179.0, 250.0] {
            let p = turn_about_z(&t, deg.to_radians());
            let got = best_yaw(&p, &t, &w);
            let want = (deg.to_radians() + std::f64::consts::PI)
                .rem_euclid(2.0 * std::f64::consts::PI)
                - std::f64::consts::PI;
            assert!(
                (got - want).abs() < 1e-5,
                "{deg} deg: got {got} rad, want {want}"
            );
        }
        // Already aligned: exactly no turn, and the targets are returned unchanged.
        assert_eq!(best_yaw(&t, &t, &w), 0.0);
        assert!(max_diff(&yaw_aligned_targets(&t, &t, &w, 3), &t) < 1e-7);
        // Frames of weight 0 do not count: a wild frame there changes nothing.
        let mut p = turn_about_z(&t, 0.3);
        p[2 * J * 3..].iter_mut().for_each(|x| *x = -*x * 3.0);
        assert!((best_yaw(&p, &t, &[1.0, 1.0, 0.0]) - 0.3).abs() < 1e-5);
        // No weight at all: no turn.
        assert_eq!(best_yaw(&p, &t, &[0.0; 3]), 0.0);
    }

    #[test]
    fn yaw_aligned_targets_turn_each_row_by_its_own_yaw() {
        let (t0, t1) = (frames_pose(2), pose());
        let target: Vec<f32> = t0.iter().chain(&t1).copied().collect();
        let pred: Vec<f32> = turn_about_z(&t0, 1.0)
            .into_iter()
            .chain(turn_about_z(&t1, -2.5))
            .collect();
        let aligned = yaw_aligned_targets(&pred, &target, &[1.0; 4], 2);
        // Turned targets equal the turned predictions to f32 rounding of sin/cos products.
        assert!(
            max_diff(&aligned, &pred) < 1e-5,
            "{}",
            max_diff(&aligned, &pred)
        );
    }

    #[test]
    fn target_yaw_reads_from_metadata_and_defaults_to_anchored() {
        let path = std::path::Path::new("w.safetensors");
        let mut m = std::collections::HashMap::new();
        assert_eq!(
            TargetYaw::from_metadata(&m, path).unwrap(),
            TargetYaw::Anchored
        );
        m.insert(TARGET_YAW_KEY.to_string(), "free".to_string());
        assert_eq!(TargetYaw::from_metadata(&m, path).unwrap(), TargetYaw::Free);
        m.insert(TARGET_YAW_KEY.to_string(), "sideways".to_string());
        let e = TargetYaw::from_metadata(&m, path).unwrap_err().to_string();
        assert!(e.contains("w.safetensors") && e.contains("sideways"), "{e}");
    }
}
