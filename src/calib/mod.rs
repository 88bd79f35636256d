//! Calibration: camera files (Pose2Sim's `Calib.toml`) and, from the subject
//! itself, cameras estimated from the lifted poses and the 2D they came from.
//! Layer: above `data` (cameras) and `eval` (Procrustes), below `infer`.
//!
//! Cameras from the subject (the path through the modules):
//! 1. [`pnp`]: per view, a robust PnP over all frames: the lifted pose (root-centred,
//!    in the lift's canonical frame, which is fixed while the cameras are static)
//!    against that view's 2D, one rotation and focal length for the whole clip and a
//!    translation per frame; RANSAC over frames, a left/right swap hypothesis per frame.
//! 2. [`bundle`]: the camera centres from those translations, then bundle adjustment
//!    of cameras and per-frame joints under a Cauchy loss, the lift as a shape prior.
//! 3. [`gauge`]: floor at z = 0 (the lowest ankles), Z up, metres from the height,
//!    origin under the pelvis at the first frame.
//! 4. [`refine`]: every frame triangulated with the cameras (the prior where fewer than
//!    two views see a joint); the library entry point and the streaming form.
//!
//! Before the lift (with `infer --refine`), [`swaps`] finds each view's runs of
//! left/right swapped frames from the 2D's continuity and exchanges them back:
//! the lifter, given a view read the wrong way round, returns a worse pose;
//! then [`spikes`] drops the keypoints far from the same joint in the frames
//! around them (a detector's outliers).
//!
//! [`metrics`] compares cameras with a reference calibration; [`synth`] makes
//! scenes with known cameras from the project's rig.
//! Legend: V views, T frames, J = 17 joints (H36M order).

pub mod bundle;
pub mod gauge;
pub mod geom;
pub mod metrics;
pub mod pnp;
pub mod pose2sim;
pub mod refine;
pub mod spikes;
pub mod swaps;
pub mod synth;

pub use refine::{calibrate, CalibOptions, Calibrated, StreamingRefiner};

use crate::data::camera::Camera;
use crate::data::skeleton::J;
use glam::{DMat3, DVec3};

/// One view-frame of 2D keypoints: (x, y, confidence) per joint in pixels
/// (the same type as `infer::source::Frame2d`, which sits above this layer).
pub type Keypoints = [[f32; 3]; J];

/// A camera while it is estimated: world-to-camera rotation, centre, one focal
/// length (square pixels), the principal point, and the image size.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cam {
    pub r: DMat3,
    pub c: DVec3,
    pub f: f64,
    /// Principal point (pixels).
    pub pp: (f64, f64),
    /// Image (width, height) in pixels.
    pub size: (f64, f64),
}

impl Cam {
    /// As the project's camera type (t = -R c).
    pub fn camera(&self) -> Camera {
        Camera {
            fx: self.f,
            fy: self.f,
            cx: self.pp.0,
            cy: self.pp.1,
            r: self.r,
            t: -(self.r * self.c),
            size: self.size,
        }
    }

    /// From the project's camera type (the focal length is the mean of fx and fy).
    pub fn from_camera(c: &Camera) -> Cam {
        Cam {
            r: c.r,
            c: c.centre(),
            f: 0.5 * (c.fx + c.fy),
            pp: (c.cx, c.cy),
            size: c.size,
        }
    }

    /// Pixel of a world point, or None behind (or at) the camera.
    pub fn project(&self, x: DVec3) -> Option<(f64, f64)> {
        let p = self.r * (x - self.c);
        (p.z > 1e-9).then(|| {
            (
                self.f * p.x / p.z + self.pp.0,
                self.f * p.y / p.z + self.pp.1,
            )
        })
    }
}

pub use crate::data::skeleton::mirror_joint;

/// Keypoints with left and right exchanged (a detector's whole-body swap).
pub fn swap_sides(kp: &Keypoints) -> Keypoints {
    std::array::from_fn(|j| kp[mirror_joint(j)])
}

/// A lifted pose as f64 points.
pub(crate) fn points(p: &[[f32; 3]; J]) -> [DVec3; J] {
    std::array::from_fn(|j| DVec3::new(p[j][0] as f64, p[j][1] as f64, p[j][2] as f64))
}

/// Median of a list (NaN when empty).
pub fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}
