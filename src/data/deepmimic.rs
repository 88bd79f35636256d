//! DeepMimic reference motions (Peng et al. 2018; the clips pybullet ships as
//! `data/motions/humanoid3d_*.txt`): JSON `{"Loop": ..., "Frames": [[44
//! numbers], ...]}`, one row per keyframe:
//!
//! `dt` (seconds until the next keyframe), root position (x, y, z metres, Y
//! up), root rotation (w, x, y, z), then the local rotations of chest, neck,
//! right hip (quaternions), right knee (an angle in radians about z), right
//! ankle, right shoulder (quaternions), right elbow (angle), and the same five
//! for the left side.
//!
//! Forward kinematics uses the joint origins of pybullet's
//! `humanoid/humanoid.urdf` (x forward, y up, z right, at 4x scale; DeepMimic
//! loads it with globalScaling 0.25). Points the URDF gives as geometry, not
//! joints, are added so the skeleton reaches H36M's extremities: `head` (the
//! centre of the neck link's head sphere), `head_end` (its top), and
//! `*_toe` (the front-bottom edge of the foot box).

use crate::data::names::Skeleton;
use crate::error::{Error, Result};
use glam::{DQuat, DVec3};
use std::path::Path;

/// Values per keyframe.
pub const VALUES: usize = 44;
/// The URDF's scale (DeepMimic loads the humanoid with globalScaling 0.25).
const SCALE: f64 = 0.25;

/// How a joint turns relative to its parent.
#[derive(Clone, Copy)]
enum Dof {
    /// A quaternion (w, x, y, z) at this offset in the frame.
    Quat(usize),
    /// An angle about the z axis (the URDF's revolute knees and elbows).
    Hinge(usize),
    /// A point fixed on its parent.
    Fixed,
}

/// (name, parent, origin in URDF units, dof), parents first.
const JOINTS: [(&str, Option<usize>, [f64; 3], Dof); 19] = [
    ("root", None, [0.0, 0.0, 0.0], Dof::Quat(4)),
    ("chest", Some(0), [0.0, 0.944604, 0.0], Dof::Quat(8)),
    ("neck", Some(1), [0.0, 0.895576, 0.0], Dof::Quat(12)),
    ("head", Some(2), [0.0, 0.7, 0.0], Dof::Fixed),
    ("head_end", Some(3), [0.0, 0.41, 0.0], Dof::Fixed),
    ("right_hip", Some(0), [0.0, 0.0, 0.339548], Dof::Quat(16)),
    ("right_knee", Some(5), [0.0, -1.686184, 0.0], Dof::Hinge(20)),
    ("right_ankle", Some(6), [0.0, -1.639480, 0.0], Dof::Quat(21)),
    ("right_toe", Some(7), [0.534, -0.2, 0.0], Dof::Fixed),
    (
        "right_shoulder",
        Some(1),
        [-0.0962, 0.974, 0.73244],
        Dof::Quat(25),
    ),
    (
        "right_elbow",
        Some(9),
        [0.0, -1.099152, 0.0],
        Dof::Hinge(29),
    ),
    ("right_wrist", Some(10), [0.0, -1.035788, 0.0], Dof::Fixed),
    ("left_hip", Some(0), [0.0, 0.0, -0.339548], Dof::Quat(30)),
    ("left_knee", Some(12), [0.0, -1.686184, 0.0], Dof::Hinge(34)),
    ("left_ankle", Some(13), [0.0, -1.639480, 0.0], Dof::Quat(35)),
    ("left_toe", Some(14), [0.534, -0.2, 0.0], Dof::Fixed),
    (
        "left_shoulder",
        Some(1),
        [-0.0962, 0.974, -0.73244],
        Dof::Quat(39),
    ),
    (
        "left_elbow",
        Some(16),
        [0.0, -1.099152, 0.0],
        Dof::Hinge(43),
    ),
    ("left_wrist", Some(17), [0.0, -1.035788, 0.0], Dof::Fixed),
];

/// A read clip: the skeleton, joint positions per frame (metres, Y up) at a
/// uniform rate, and what the reader decided.
#[derive(Clone, Debug)]
pub struct Clip {
    pub skeleton: Skeleton,
    pub frames: Vec<Vec<DVec3>>,
    pub fps: f64,
    pub notes: Vec<String>,
}

#[derive(serde::Deserialize)]
struct Raw {
    #[serde(rename = "Frames")]
    frames: Vec<Vec<f64>>,
}

/// The humanoid in its rest pose.
pub fn skeleton() -> Skeleton {
    let mut rest: Vec<DVec3> = Vec::with_capacity(JOINTS.len());
    for (_, parent, o, _) in JOINTS {
        let o = DVec3::from_array(o) * SCALE;
        rest.push(parent.map_or(DVec3::ZERO, |p| rest[p] + o));
    }
    Skeleton {
        names: JOINTS.iter().map(|j| j.0.to_string()).collect(),
        parents: JOINTS.iter().map(|j| j.1).collect(),
        rest,
    }
}

fn quat(path: &Path, f: usize, row: &[f64], at: usize) -> Result<DQuat> {
    let q = DQuat::from_xyzw(row[at + 1], row[at + 2], row[at + 3], row[at]);
    let n = q.length();
    if n.is_nan() || n <= 1e-6 {
        return Err(Error::Parse {
            path: path.to_path_buf(),
            position: format!("frame {f}, values {at}..{}", at + 4),
            msg: format!(
                "quaternion {:?} has no direction",
                [row[at], row[at + 1], row[at + 2], row[at + 3]]
            ),
        });
    }
    Ok(q / n)
}

/// Joint positions of one keyframe.
fn pose(path: &Path, f: usize, row: &[f64]) -> Result<Vec<DVec3>> {
    let mut rot: Vec<DQuat> = Vec::with_capacity(JOINTS.len());
    let mut pos: Vec<DVec3> = Vec::with_capacity(JOINTS.len());
    for (_, parent, o, dof) in JOINTS {
        let local = match dof {
            Dof::Quat(at) => quat(path, f, row, at)?,
            Dof::Hinge(at) => DQuat::from_rotation_z(row[at]),
            Dof::Fixed => DQuat::IDENTITY,
        };
        match parent {
            None => {
                pos.push(DVec3::new(row[1], row[2], row[3]));
                rot.push(local);
            }
            Some(p) => {
                pos.push(pos[p] + rot[p] * (DVec3::from_array(o) * SCALE));
                rot.push(rot[p] * local);
            }
        }
    }
    Ok(pos)
}

/// Parse a DeepMimic motion (`path` names it in errors). Keyframes whose
/// durations differ are resampled linearly to the most common rate.
///
/// # Errors
/// On malformed JSON, rows that are not 44 finite numbers, durations that are
/// negative or sum to nothing, zero quaternions, or more than `max_frames`.
pub fn parse(path: &Path, text: &str, max_frames: usize) -> Result<Clip> {
    let perr = |position: String, msg: String| Error::Parse {
        path: path.to_path_buf(),
        position,
        msg,
    };
    let raw: Raw = serde_json::from_str(text).map_err(|e| {
        perr(
            format!("line {}, column {}", e.line(), e.column()),
            format!(
                "{e} (a DeepMimic motion is {{\"Loop\": ..., \"Frames\": [[44 numbers], ...]}})"
            ),
        )
    })?;
    if raw.frames.is_empty() {
        return Err(perr("Frames".into(), "no keyframes".into()));
    }
    if raw.frames.len() > max_frames {
        return Err(perr(
            "Frames".into(),
            format!("{} keyframes; at most {max_frames}", raw.frames.len()),
        ));
    }
    let mut poses = Vec::with_capacity(raw.frames.len());
    for (f, row) in raw.frames.iter().enumerate() {
        if row.len() != VALUES {
            return Err(perr(
                format!("frame {f}"),
                format!(
                    "{} values; a DeepMimic humanoid keyframe has {VALUES}",
                    row.len()
                ),
            ));
        }
        if let Some(k) = row.iter().position(|v| !v.is_finite()) {
            return Err(perr(
                format!("frame {f}, value {k}"),
                "not a finite number".into(),
            ));
        }
        if row[0] < 0.0 {
            return Err(perr(
                format!("frame {f}, value 0"),
                format!("duration {} is negative", row[0]),
            ));
        }
        poses.push(pose(path, f, row)?);
    }
    let dts: Vec<f64> = raw.frames[..raw.frames.len() - 1]
        .iter()
        .map(|r| r[0])
        .collect();
    let mut notes = Vec::new();
    if dts.is_empty() {
        let dt = raw.frames[0][0];
        if dt <= 0.0 {
            return Err(perr(
                "frame 0".into(),
                "one keyframe of zero duration; no rate".into(),
            ));
        }
        let fps = 1.0 / dt;
        return Ok(Clip {
            skeleton: skeleton(),
            frames: poses,
            fps,
            notes,
        });
    }
    let mut sorted: Vec<f64> = dts.iter().copied().filter(|&d| d > 0.0).collect();
    sorted.sort_by(f64::total_cmp);
    let Some(&dt) = sorted.get(sorted.len() / 2) else {
        return Err(perr(
            "Frames".into(),
            "every keyframe has zero duration".into(),
        ));
    };
    let raw_fps = 1.0 / dt;
    let fps = if (raw_fps - raw_fps.round()).abs() < 1e-3 * raw_fps {
        raw_fps.round()
    } else {
        raw_fps
    };
    if fps != raw_fps {
        notes.push(format!(
            "keyframe duration {dt} s ({raw_fps:.4} Hz) taken as {fps} Hz"
        ));
    }
    let uniform = dts.iter().all(|&d| (d - dt).abs() <= 1e-6 * dt.max(1.0));
    if uniform {
        return Ok(Clip {
            skeleton: skeleton(),
            frames: poses,
            fps,
            notes,
        });
    }
    // Keyframe times, then linear interpolation at 1/fps steps.
    let mut times = Vec::with_capacity(poses.len());
    let mut acc = 0.0;
    for &d in &dts {
        times.push(acc);
        acc += d;
    }
    times.push(acc);
    let n = (acc * fps).floor() + 1.0;
    if n > max_frames as f64 {
        return Err(perr(
            "Frames".into(),
            format!("{acc} s at {fps} Hz is more than {max_frames} frames"),
        ));
    }
    let mut frames = Vec::with_capacity(n as usize);
    let mut k = 0;
    for i in 0..n as usize {
        let t = i as f64 / fps;
        while k + 2 < times.len() && times[k + 1] <= t {
            k += 1;
        }
        let span = times[k + 1] - times[k];
        let w = if span > 0.0 {
            ((t - times[k]) / span).clamp(0.0, 1.0)
        } else {
            0.0
        };
        frames.push(
            poses[k]
                .iter()
                .zip(&poses[k + 1])
                .map(|(a, b)| *a * (1.0 - w) + *b * w)
                .collect(),
        );
    }
    notes.push(format!(
        "keyframe durations vary ({} to {} s): resampled to {fps} Hz",
        sorted[0],
        sorted[sorted.len() - 1]
    ));
    Ok(Clip {
        skeleton: skeleton(),
        frames,
        fps,
        notes,
    })
}

/// Whether text looks like a DeepMimic motion (for folder scans of `.txt` files).
pub fn sniff(head: &[u8]) -> bool {
    let s = String::from_utf8_lossy(head);
    s.trim_start().starts_with('{') && s.contains("\"Frames\"")
}
