//! Joint angles per frame from a 3D pose (degrees): knee and elbow flexion,
//! hip and shoulder flexion and abduction, trunk inclination.
//!
//! Conventions (Z up, as the model outputs):
//! - flexion of a hinge (knee, elbow): 180 minus the angle between the two
//!   segments at the joint (0 = straight);
//! - trunk frame: up = thorax - pelvis; lateral = left hip - right hip made
//!   orthogonal to up; forward = lateral x up... pointing to the front of the body;
//! - hip flexion: angle of the thigh (hip -> knee) from the trunk's down axis,
//!   measured in the sagittal plane (up, forward), positive forward; hip
//!   abduction: in the frontal plane (up, lateral), positive away from the body;
//!   the shoulder likewise with the upper arm (shoulder -> elbow);
//! - trunk inclination: angle of thorax - pelvis from the vertical (+Z).

use crate::data::skeleton::{h36m, J};
use glam::Vec3;

/// Number of angles per frame.
pub const COUNT: usize = 13;

/// Angle names, in output order.
pub const NAMES: [&str; COUNT] = [
    "left_knee_flexion",
    "right_knee_flexion",
    "left_elbow_flexion",
    "right_elbow_flexion",
    "left_hip_flexion",
    "right_hip_flexion",
    "left_hip_abduction",
    "right_hip_abduction",
    "left_shoulder_flexion",
    "right_shoulder_flexion",
    "left_shoulder_abduction",
    "right_shoulder_abduction",
    "trunk_inclination",
];

fn v(p: &[[f32; 3]; J], j: usize) -> Vec3 {
    Vec3::from_array(p[j])
}

fn angle(a: Vec3, b: Vec3) -> f32 {
    a.normalize_or_zero()
        .dot(b.normalize_or_zero())
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees()
}

fn flexion(p: &[[f32; 3]; J], a: usize, b: usize, c: usize) -> f32 {
    180.0 - angle(v(p, a) - v(p, b), v(p, c) - v(p, b))
}

/// The angles of one frame, in the order of [`NAMES`].
pub fn angles(p: &[[f32; 3]; J]) -> [f32; COUNT] {
    let up = (v(p, h36m::THORAX) - v(p, h36m::PELVIS)).normalize_or_zero();
    let lat0 = v(p, h36m::L_HIP) - v(p, h36m::R_HIP);
    let lateral = (lat0 - up * lat0.dot(up)).normalize_or_zero(); // towards the left
    let forward = lateral.cross(up); // left x up = forward for a right-handed frame
                                     // Signed angle of a segment from the trunk's down axis within the plane (down, axis).
    let planar = |seg: Vec3, axis: Vec3| -> f32 {
        let down = -up;
        let (a, b) = (seg.dot(down), seg.dot(axis));
        b.atan2(a).to_degrees()
    };
    let thigh = |hip, knee| v(p, knee) - v(p, hip);
    let arm = |sh, el| v(p, el) - v(p, sh);
    [
        flexion(p, h36m::L_HIP, h36m::L_KNEE, h36m::L_ANKLE),
        flexion(p, h36m::R_HIP, h36m::R_KNEE, h36m::R_ANKLE),
        flexion(p, h36m::L_SHOULDER, h36m::L_ELBOW, h36m::L_WRIST),
        flexion(p, h36m::R_SHOULDER, h36m::R_ELBOW, h36m::R_WRIST),
        planar(thigh(h36m::L_HIP, h36m::L_KNEE), forward),
        planar(thigh(h36m::R_HIP, h36m::R_KNEE), forward),
        planar(thigh(h36m::L_HIP, h36m::L_KNEE), lateral),
        planar(thigh(h36m::R_HIP, h36m::R_KNEE), -lateral),
        planar(arm(h36m::L_SHOULDER, h36m::L_ELBOW), forward),
        planar(arm(h36m::R_SHOULDER, h36m::R_ELBOW), forward),
        planar(arm(h36m::L_SHOULDER, h36m::L_ELBOW), lateral),
        planar(arm(h36m::R_SHOULDER, h36m::R_ELBOW), -lateral),
        angle(v(p, h36m::THORAX) - v(p, h36m::PELVIS), Vec3::Z),
    ]
}
