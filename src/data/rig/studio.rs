//! A rig made of a real studio's cameras (`synth --rig calib:FILE`): the
//! cameras of a Qualisys `.qca.txt` or Pose2Sim `Calib.toml` calibration, read
//! by the readers `compare-triangulation` uses, exactly as the file gives them
//! (intrinsics, image sizes, rotations, centres; lens distortion ignored, as
//! those readers and this project's projection ignore it).
//!
//! Placing the motion in the studio:
//! - **Up.** The world axis (±X, ±Y or ±Z) closest to the mean of the cameras'
//!   image-up directions (each camera's -y axis in the world) is taken as
//!   vertical; the floor is the plane through the world's origin normal to it
//!   (a Qualisys or Pose2Sim calibration's origin lies on the floor). The
//!   bundled sample's Qualisys world is Z up.
//! - **Subject point.** The least-squares closest point to all cameras'
//!   optical axes, projected onto the floor ([`StudioRig::subject_point`]).
//! - **The subject.** In every frame the clip's root (mid-hips) stands on the
//!   vertical through the subject point, at the clip's own root height above
//!   its floor in that frame (the floor of the clip: the median over frames of
//!   its lowest joint, less an ankle's height). The clip's horizontal path is
//!   not kept, as the other rigs keep none (they centre every frame on the
//!   root): a mocap walk of several metres would leave a studio's capture
//!   volume. The subject is turned about the vertical by the rig's random
//!   rotation, in metres at its own size.
//!
//! The pixels are the file's cameras' projections of those points. The
//! cameras stored with each window (`Window::cameras`) are the same cameras
//! expressed in the rig's world: Z up, origin at the subject's mean root,
//! units of the clip's median extent (as the wide rig's), so triangulation and
//! the anchored frame see the geometry the pixels came from.
//! Legend: V views, T frames, J joints.

use crate::data::camera::Camera;
use crate::data::skeleton::{h36m, J};
use crate::error::{Error, Result};
use glam::{DMat3, DVec3};
use std::path::Path;

/// The cameras of a calibration file and where the subject stands among them.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StudioRig {
    /// The calibration file, as given.
    pub source: String,
    /// Each camera as [fx, fy, cx, cy, R row-major (9), t (3), width, height]
    /// in the file's world (metres), f64 so the file's projection is kept exactly.
    pub cameras: Vec<[f64; 18]>,
    /// The world's up direction (a signed unit axis).
    pub up: [f64; 3],
    /// The subject point on the floor (world, metres).
    pub subject: [f64; 3],
}

fn to_f64_array(c: &Camera) -> [f64; 18] {
    let mut a = [0.0; 18];
    a[..4].copy_from_slice(&[c.fx, c.fy, c.cx, c.cy]);
    for i in 0..3 {
        for j in 0..3 {
            a[4 + 3 * i + j] = c.r.col(j)[i];
        }
    }
    a[13..16].copy_from_slice(&c.t.to_array());
    a[16] = c.size.0;
    a[17] = c.size.1;
    a
}

fn from_f64_array(a: &[f64; 18]) -> Camera {
    Camera {
        fx: a[0],
        fy: a[1],
        cx: a[2],
        cy: a[3],
        r: DMat3::from_cols(
            DVec3::new(a[4], a[7], a[10]),
            DVec3::new(a[5], a[8], a[11]),
            DVec3::new(a[6], a[9], a[12]),
        ),
        t: DVec3::new(a[13], a[14], a[15]),
        size: (a[16], a[17]),
    }
}

/// Height of the ankle joints above the floor, metres (as the wide rig's subject).
const ANKLE_HEIGHT_M: f64 = 0.08;

impl StudioRig {
    /// A studio from a calibration file's cameras, read by `read` (the caller's
    /// calibration reader: `infer::compare::read_calibration` reads Qualisys
    /// `.qca.txt` and Pose2Sim `Calib.toml`; this module sits below it).
    ///
    /// # Errors
    /// When `read` fails, or as [`StudioRig::from_cameras`]; every error names the file.
    pub fn read(path: &Path, read: &dyn Fn(&Path) -> Result<Vec<Camera>>) -> Result<StudioRig> {
        StudioRig::from_cameras(&read(path)?, &path.display().to_string())
    }

    /// A studio from cameras already read (`source` names them in errors).
    ///
    /// # Errors
    /// No camera; a camera without a positive image size or focal length, or
    /// with a rotation that is not one; cameras whose image-up directions do
    /// not agree on a world axis; optical axes that do not meet (one camera,
    /// or all axes parallel).
    pub fn from_cameras(cams: &[Camera], source: &str) -> Result<StudioRig> {
        let bad = |msg: String| Error::Invalid(format!("{source}: {msg}"));
        if cams.is_empty() {
            return Err(bad("no cameras in the calibration".into()));
        }
        if cams.len() > super::MAX_VIEWS {
            return Err(bad(format!(
                "{} cameras; a rig has at most {}",
                cams.len(),
                super::MAX_VIEWS
            )));
        }
        for (k, c) in cams.iter().enumerate() {
            let ok = |x: f64| x.is_finite() && x > 0.0;
            if !(ok(c.size.0) && ok(c.size.1)) {
                return Err(bad(format!(
                    "camera {} has no image size ({}x{}); the rig needs each camera's width and height",
                    k + 1,
                    c.size.0,
                    c.size.1
                )));
            }
            if !(ok(c.fx) && ok(c.fy) && c.cx.is_finite() && c.cy.is_finite()) {
                return Err(bad(format!(
                    "camera {} has focal lengths {}, {} and principal point {}, {}: expected positive focal lengths",
                    k + 1,
                    c.fx,
                    c.fy,
                    c.cx,
                    c.cy
                )));
            }
            let orth = (c.r * c.r.transpose() - DMat3::IDENTITY)
                .to_cols_array()
                .iter()
                .fold(0.0f64, |m, x| m.max(x.abs()));
            if !(orth < 1e-6 && c.r.determinant() > 0.0 && c.t.is_finite()) {
                return Err(bad(format!(
                    "camera {}'s rotation is not a rotation (|R Rt - I| = {orth:.2e}, det {:.3})",
                    k + 1,
                    c.r.determinant()
                )));
            }
        }
        let up = up_axis(cams).ok_or_else(|| {
            bad("the cameras' image-up directions agree on no world axis (which way is up?)".into())
        })?;
        let meet = axes_meet(cams).ok_or_else(|| {
            bad(format!(
                "the optical axes of its {} camera(s) do not meet (one camera, or parallel axes): no subject point",
                cams.len()
            ))
        })?;
        let subject = meet - up * meet.dot(up);
        Ok(StudioRig {
            source: source.to_string(),
            cameras: cams.iter().map(to_f64_array).collect(),
            up: up.to_array(),
            subject: subject.to_array(),
        })
    }

    /// The file's cameras, in its world.
    pub fn world_cameras(&self) -> Vec<Camera> {
        self.cameras.iter().map(from_f64_array).collect()
    }

    /// The subject point on the floor (world, metres).
    pub fn subject_point(&self) -> DVec3 {
        DVec3::from_array(self.subject)
    }

    /// The rotation from the rig's world (Z up) into the file's world: its
    /// third column is the file's up axis.
    pub fn to_world(&self) -> DMat3 {
        let up = DVec3::from_array(self.up);
        let side = [DVec3::X, DVec3::Y, DVec3::Z]
            .into_iter()
            .find(|a| a.dot(up).abs() < 0.5)
            .unwrap_or(DVec3::X);
        DMat3::from_cols(side, up.cross(side), up)
    }

    /// Place one frame: `pose` root-centred metres in the rig's world (Z up,
    /// already turned), its root `root_height` metres above the floor on the
    /// subject point's vertical. Returns the joints in the file's world.
    pub fn place(&self, pose: &[DVec3; J], root_height: f64) -> [DVec3; J] {
        let a = self.to_world();
        let root = self.subject_point() + DVec3::from_array(self.up) * root_height;
        pose.map(|p| root + a * p)
    }

    /// The cameras in the rig's world for a subject whose root stands
    /// `root_height` metres above the floor: Z up, origin at that root, units
    /// of `metres_per_unit` metres (see the module header).
    pub fn rig_cameras(&self, root_height: f64, metres_per_unit: f64) -> Vec<Camera> {
        let a = self.to_world();
        let origin = self.subject_point() + DVec3::from_array(self.up) * root_height;
        self.world_cameras()
            .into_iter()
            .map(|c| Camera {
                r: c.r * a,
                t: (c.r * origin + c.t) / metres_per_unit,
                ..c
            })
            .collect()
    }
}

impl StudioRig {
    /// A summary: the up axis, the subject point and each camera's horizontal
    /// distance, height above the floor and azimuth about the subject point
    /// (degrees, counter-clockwise seen from above, from the rig's X axis).
    pub fn describe(&self) -> String {
        let a = self.to_world();
        let s = self.subject_point();
        let axis = |v: DVec3| {
            let k = (0..3)
                .max_by(|&i, &j| v[i].abs().total_cmp(&v[j].abs()))
                .unwrap_or(2);
            format!(
                "{}{}",
                if v[k] < 0.0 { "-" } else { "+" },
                ["X", "Y", "Z"][k]
            )
        };
        let mut out = format!(
            "studio {}: up {}, subject point ({:.2}, {:.2}, {:.2}) m\n",
            self.source,
            axis(DVec3::from_array(self.up)),
            s.x,
            s.y,
            s.z
        );
        for (k, c) in self.world_cameras().iter().enumerate() {
            let p = a.transpose() * (c.centre() - s);
            out.push_str(&format!(
                "  camera {}: {:.0}x{:.0}, f {:.0} px, {:.2} m away, {:.2} m high, azimuth {:.0} deg\n",
                k + 1,
                c.size.0,
                c.size.1,
                c.fx,
                p.x.hypot(p.y),
                p.z,
                p.y.atan2(p.x).to_degrees()
            ));
        }
        out
    }
}

/// The signed world axis closest to the mean image-up direction of the cameras
/// (None when that mean is short or no axis dominates it: 0.5 of its length).
fn up_axis(cams: &[Camera]) -> Option<DVec3> {
    let mean = cams
        .iter()
        .map(|c| -(c.r.transpose() * DVec3::Y))
        .sum::<DVec3>()
        / cams.len() as f64;
    let (k, v) = mean
        .to_array()
        .into_iter()
        .enumerate()
        .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))?;
    if v.abs() < 0.5 {
        return None;
    }
    let mut axis = DVec3::ZERO;
    axis[k] = v.signum();
    Some(axis)
}

/// The least-squares closest point to the cameras' optical axes: minimises
/// sum_k |(I - d_k d_kᵀ)(x - c_k)|² (d_k the unit axis, c_k the centre).
/// None when the normal matrix is near singular (the axes do not pin a point).
fn axes_meet(cams: &[Camera]) -> Option<DVec3> {
    let mut m = DMat3::ZERO;
    let mut b = DVec3::ZERO;
    for c in cams {
        let d = (c.r.transpose() * DVec3::Z).normalize();
        let p = DMat3::IDENTITY - DMat3::from_cols(d * d.x, d * d.y, d * d.z);
        m += p;
        b += p * c.centre();
    }
    // The smallest eigenvalue of m is below n sin²(angle between the axes); the
    // determinant of a sum of n projectors is at most n³: ask for 1e-6 of it.
    let n = cams.len() as f64;
    if m.determinant().abs() < 1e-6 * n * n * n {
        return None;
    }
    let x = m.inverse() * b;
    x.is_finite().then_some(x)
}

/// Per-frame root heights above the clip's floor (metres) of a clip's raw
/// joints ([T][J], Z up): the root is the mid-hips, the floor the median over
/// frames of the lowest joint less an ankle's height.
pub fn root_heights(joints: &[[[f32; 3]; J]]) -> Vec<f64> {
    let mut lowest: Vec<f64> = joints
        .iter()
        .map(|f| f.iter().map(|p| p[2] as f64).fold(f64::MAX, f64::min))
        .collect();
    lowest.sort_by(f64::total_cmp);
    let floor = lowest.get(lowest.len() / 2).copied().unwrap_or(0.0) - ANKLE_HEIGHT_M;
    joints
        .iter()
        .map(|f| (f[h36m::L_HIP][2] as f64 + f[h36m::R_HIP][2] as f64) / 2.0 - floor)
        .collect()
}
