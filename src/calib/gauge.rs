//! The gauge: which world the cameras and poses are given in. Images alone
//! fix cameras and points only up to a similarity; it is chosen here as
//! - Z up: the normal of the floor, the least-squares plane through the lower
//!   ankle of every frame (the stance foot). Where those points do not span a
//!   plane (a subject walking a straight line, or standing), the lift's
//!   vertical is used across the directions they do not span: along a line,
//!   the lift's up made perpendicular to it; for a subject in place, the
//!   lift's up as it is (the lift is trained with Z up).
//! - z = 0 at the floor: the median height of those lower ankles (so the
//!   ankle joint centres of the stance foot, not the soles, are at z = 0).
//! - metres: the median standing height of the poses (the same height proxy
//!   as `infer`'s scaling, [`crate::data::skeleton::height_proxy`]) equals the
//!   subject's height (`--height`, else 1.7 m).
//! - origin: below the pelvis of the first frame; x and y keep the lift's
//!   directions, rotated only as much as the floor's tilt needs.

use super::{geom, median, Cam};
use crate::data::skeleton::{h36m, height_proxy, J};
use glam::{DMat3, DQuat, DVec3};

/// In-plane spread (standard deviation) of the floor points, as a fraction of
/// the subject's height, below which a direction counts as not spanned.
pub const MIN_SPREAD_OF_HEIGHT: f64 = 0.15;

/// The most a fitted floor may tilt from the lift's up, degrees.
pub const MAX_TILT_DEG: f64 = 30.0;

/// How the floor's normal was found.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Up {
    /// The ankles span a plane: its normal.
    Floor,
    /// The ankles lie along a line: the lift's up, perpendicular to it.
    Line,
    /// The ankles stay in place: the lift's up.
    Lift,
}

/// x_new = scale (rotation x_old - offset).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Gauge {
    pub rotation: DMat3,
    pub offset: DVec3,
    pub scale: f64,
    pub up: Up,
}

impl Gauge {
    pub fn point(&self, x: DVec3) -> DVec3 {
        self.scale * (self.rotation * x - self.offset)
    }

    /// A camera in the new world (the same images: R' = R Q^T, centre mapped).
    pub fn camera(&self, c: &Cam) -> Cam {
        Cam {
            r: c.r * self.rotation.transpose(),
            c: self.point(c.c),
            ..*c
        }
    }
}

/// The gauge of poses `poses` (any number of frames, world = the lift's frame
/// with its up `up`) for a subject `height_m` tall.
pub fn fix(poses: &[[DVec3; J]], up: DVec3, height_m: f64) -> Gauge {
    let up = up.normalize();
    let heights: Vec<f64> = poses
        .iter()
        .map(|p| height_proxy(&p.map(|q| q.as_vec3().to_array())) as f64)
        .filter(|h| h.is_finite() && *h > 0.0)
        .collect();
    let h = median(heights);
    let h = if h.is_finite() && h > 0.0 { h } else { 1.0 };
    let lows: Vec<DVec3> = poses
        .iter()
        .map(|p| {
            let (l, r) = (p[h36m::L_ANKLE], p[h36m::R_ANKLE]);
            if l.dot(up) < r.dot(up) {
                l
            } else {
                r
            }
        })
        .collect();
    let (normal, how) = floor_normal(&lows, up, MIN_SPREAD_OF_HEIGHT * h);
    let q = DMat3::from_quat(DQuat::from_rotation_arc(normal, DVec3::Z));
    let z0 = median(lows.iter().map(|p| (q * *p).z).collect());
    let first = poses.first().map_or(DVec3::ZERO, |p| q * p[h36m::PELVIS]);
    Gauge {
        rotation: q,
        offset: DVec3::new(first.x, first.y, if z0.is_finite() { z0 } else { 0.0 }),
        scale: height_m / h,
        up: how,
    }
}

/// The floor's unit normal (on the side of `up`) from the points, and how it was found.
fn floor_normal(pts: &[DVec3], up: DVec3, min_spread: f64) -> (DVec3, Up) {
    if pts.len() < 3 {
        return (up, Up::Lift);
    }
    let n = pts.len() as f64;
    let m = pts.iter().sum::<DVec3>() / n;
    let mut cov = vec![0.0; 9];
    for p in pts {
        let d = *p - m;
        for i in 0..3 {
            for j in 0..3 {
                cov[i * 3 + j] += d[i] * d[j] / n;
            }
        }
    }
    let (vals, vecs) = geom::sym_eig(&cov, 3);
    let dir = |k: usize| DVec3::new(vecs[k], vecs[3 + k], vecs[6 + k]).normalize();
    let spread = |k: usize| vals[k].max(0.0).sqrt();
    let orient = |v: DVec3| if v.dot(up) < 0.0 { -v } else { v };
    // Eigenvalues ascending: 2 is the longest direction, 1 the second, 0 the normal.
    if spread(2) < min_spread {
        (up, Up::Lift)
    } else if spread(1) < min_spread {
        let d = dir(2);
        (orient((up - d * up.dot(d)).normalize()), Up::Line)
    } else if orient(dir(0)).dot(up) < MAX_TILT_DEG.to_radians().cos() {
        // A "floor" steeper than this is the ankles' noise, not the ground.
        (up, Up::Lift)
    } else {
        (orient(dir(0)), Up::Floor)
    }
}
