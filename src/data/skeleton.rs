//! The canonical skeleton (Human3.6M's 17 joints) and the mappings from the
//! 2D keypoint formats people have (COCO-17, Halpe-26, OpenPose BODY_25 and
//! BODY_25B, MediaPipe BlazePose-33).
//!
//! Joints a format lacks are derived as means of others (pelvis = mid-hips,
//! thorax = mid-shoulders, spine = midpoint of pelvis and thorax, head from the
//! face points); a derived joint's confidence is that of its weakest source,
//! and any joint whose confidence is 0 gets position (0, 0) as well, which is
//! how MotionBERT marks a missing joint. Nothing is fabricated with confidence.
//!
//! 3D: [`JointMap`], from H36M-17 to the joints of a motion file's skeleton
//! (built-in maps for the exporters whose layouts are pinned, user maps read
//! from JSON; `names.rs` guesses one for any other skeleton).

use crate::error::{Error, Result};
use std::path::Path;

/// Number of joints of the canonical skeleton.
pub const J: usize = 17;

/// H36M-17 joint names, in order.
pub const H36M_NAMES: [&str; J] = [
    "pelvis",
    "right_hip",
    "right_knee",
    "right_ankle",
    "left_hip",
    "left_knee",
    "left_ankle",
    "spine",
    "thorax",
    "nose",
    "head",
    "left_shoulder",
    "left_elbow",
    "left_wrist",
    "right_shoulder",
    "right_elbow",
    "right_wrist",
];

/// Joint indices.
pub mod h36m {
    pub const PELVIS: usize = 0;
    pub const R_HIP: usize = 1;
    pub const R_KNEE: usize = 2;
    pub const R_ANKLE: usize = 3;
    pub const L_HIP: usize = 4;
    pub const L_KNEE: usize = 5;
    pub const L_ANKLE: usize = 6;
    pub const SPINE: usize = 7;
    pub const THORAX: usize = 8;
    pub const NOSE: usize = 9;
    pub const HEAD: usize = 10;
    pub const L_SHOULDER: usize = 11;
    pub const L_ELBOW: usize = 12;
    pub const L_WRIST: usize = 13;
    pub const R_SHOULDER: usize = 14;
    pub const R_ELBOW: usize = 15;
    pub const R_WRIST: usize = 16;
}

/// A joint of the H36M-17 skeleton, in its order: a pose `[[f32; 3]; J]` can be
/// indexed by it.
///
/// ```
/// use sta_tfm::data::skeleton::{Joint, J};
/// let mut pose = [[0.0f32; 3]; J];
/// pose[Joint::Head] = [0.0, 0.1, 0.9];
/// assert_eq!(pose[10], pose[Joint::Head]);
/// assert_eq!(Joint::Head.name(), "head");
/// assert_eq!(Joint::ALL.len(), J);
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(usize)]
pub enum Joint {
    Pelvis = h36m::PELVIS,
    RHip = h36m::R_HIP,
    RKnee = h36m::R_KNEE,
    RAnkle = h36m::R_ANKLE,
    LHip = h36m::L_HIP,
    LKnee = h36m::L_KNEE,
    LAnkle = h36m::L_ANKLE,
    Spine = h36m::SPINE,
    Thorax = h36m::THORAX,
    Nose = h36m::NOSE,
    Head = h36m::HEAD,
    LShoulder = h36m::L_SHOULDER,
    LElbow = h36m::L_ELBOW,
    LWrist = h36m::L_WRIST,
    RShoulder = h36m::R_SHOULDER,
    RElbow = h36m::R_ELBOW,
    RWrist = h36m::R_WRIST,
}

impl Joint {
    /// Every joint, in H36M order (`Joint::ALL[j].index() == j`).
    pub const ALL: [Joint; J] = [
        Joint::Pelvis,
        Joint::RHip,
        Joint::RKnee,
        Joint::RAnkle,
        Joint::LHip,
        Joint::LKnee,
        Joint::LAnkle,
        Joint::Spine,
        Joint::Thorax,
        Joint::Nose,
        Joint::Head,
        Joint::LShoulder,
        Joint::LElbow,
        Joint::LWrist,
        Joint::RShoulder,
        Joint::RElbow,
        Joint::RWrist,
    ];

    /// Its index in a pose.
    pub const fn index(self) -> usize {
        self as usize
    }

    /// Its H36M name (`right_knee`), as in the outputs' headers.
    pub fn name(self) -> &'static str {
        H36M_NAMES[self.index()]
    }
}

impl<T> std::ops::Index<Joint> for [T; J] {
    type Output = T;
    fn index(&self, j: Joint) -> &T {
        &self[j.index()]
    }
}

impl<T> std::ops::IndexMut<Joint> for [T; J] {
    fn index_mut(&mut self, j: Joint) -> &mut T {
        &mut self[j.index()]
    }
}

/// (parent, child) bones of the H36M-17 tree.
pub const BONES: [(usize, usize); 16] = [
    (0, 1),
    (1, 2),
    (2, 3),
    (0, 4),
    (4, 5),
    (5, 6),
    (0, 7),
    (7, 8),
    (8, 9),
    (9, 10),
    (8, 11),
    (11, 12),
    (12, 13),
    (8, 14),
    (14, 15),
    (15, 16),
];

/// (left, right) joint pairs, for mirroring.
pub const LEFT_RIGHT: [(usize, usize); 6] = [(4, 1), (5, 2), (6, 3), (11, 14), (12, 15), (13, 16)];

/// The joint that takes joint j's place when left and right are swapped.
pub fn mirror_joint(j: usize) -> usize {
    for &(l, r) in &LEFT_RIGHT {
        if j == l {
            return r;
        }
        if j == r {
            return l;
        }
    }
    j
}

/// A 2D keypoint layout.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Format2d {
    /// COCO-17 (RTMPose, MMPose, ViTPose, YOLO-pose).
    Coco17,
    /// Halpe-26 (AlphaPose, RTMPose body8-halpe26): COCO-17 + head, neck, hip, feet.
    Halpe26,
    /// OpenPose BODY_25.
    Body25,
    /// OpenPose BODY_25B: COCO-17 order, then neck, head top, feet.
    Body25B,
    /// MediaPipe BlazePose, 33 landmarks.
    BlazePose33,
}

/// Where one H36M joint comes from.
#[derive(Clone, Copy, Debug)]
enum Src {
    One(usize),
    /// Mean of two source keypoints.
    Mid(usize, usize),
    /// Mean of the already mapped pelvis and thorax (the spine).
    Spine,
}

impl Format2d {
    /// Every format.
    pub const ALL: [Format2d; 5] = [
        Format2d::Coco17,
        Format2d::Halpe26,
        Format2d::Body25,
        Format2d::Body25B,
        Format2d::BlazePose33,
    ];

    /// Keypoints per person.
    pub fn num_keypoints(self) -> usize {
        match self {
            Format2d::Coco17 => 17,
            Format2d::Halpe26 => 26,
            Format2d::Body25 | Format2d::Body25B => 25,
            Format2d::BlazePose33 => 33,
        }
    }

    /// Parse a name (coco17, halpe26, body25, body25b, blazepose33 and common aliases).
    ///
    /// # Errors
    /// For an unknown name.
    pub fn parse(s: &str) -> Result<Self> {
        Ok(match s.to_lowercase().replace(['-', '_'], "").as_str() {
            "coco" | "coco17" => Format2d::Coco17,
            "halpe" | "halpe26" => Format2d::Halpe26,
            "body25" => Format2d::Body25,
            "body25b" => Format2d::Body25B,
            "blazepose" | "blazepose33" | "mediapipe" => Format2d::BlazePose33,
            _ => {
                return Err(Error::Invalid(format!(
                    "unknown keypoint format {s:?} (coco17, halpe26, body25, body25b, blazepose33)"
                )))
            }
        })
    }

    /// The source of each H36M joint. The conventions for the face follow
    /// MotionBERT's COCO conversion (nose = nose, head = mid-eyes) where a
    /// format has no head-top point.
    fn table(self) -> [Src; J] {
        use Src::*;
        match self {
            // 0 nose 1 leye 2 reye 3 lear 4 rear 5 lsho 6 rsho 7 lelb 8 relb 9 lwri 10 rwri 11 lhip 12 rhip 13 lknee 14 rknee 15 lank 16 rank
            Format2d::Coco17 => [
                Mid(11, 12),
                One(12),
                One(14),
                One(16),
                One(11),
                One(13),
                One(15),
                Spine,
                Mid(5, 6),
                One(0),
                Mid(1, 2),
                One(5),
                One(7),
                One(9),
                One(6),
                One(8),
                One(10),
            ],
            // COCO-17 + 17 head, 18 neck, 19 hip, 20..25 feet
            Format2d::Halpe26 => [
                One(19),
                One(12),
                One(14),
                One(16),
                One(11),
                One(13),
                One(15),
                Spine,
                One(18),
                One(0),
                One(17),
                One(5),
                One(7),
                One(9),
                One(6),
                One(8),
                One(10),
            ],
            // 0 nose 1 neck 2 rsho 3 relb 4 rwri 5 lsho 6 lelb 7 lwri 8 midhip 9 rhip 10 rknee 11 rank 12 lhip 13 lknee 14 lank 15 reye 16 leye 17 rear 18 lear ...
            Format2d::Body25 => [
                One(8),
                One(9),
                One(10),
                One(11),
                One(12),
                One(13),
                One(14),
                Spine,
                One(1),
                One(0),
                Mid(15, 16),
                One(5),
                One(6),
                One(7),
                One(2),
                One(3),
                One(4),
            ],
            // COCO-17 + 17 upper neck, 18 head top, 19..24 feet. The thorax is the
            // shoulders' midpoint, as for COCO-17: the upper neck sits well above
            // H36M's thorax (on the bundled static trial 15% of the trunk above the
            // shoulders' midpoint in every camera).
            Format2d::Body25B => [
                Mid(11, 12),
                One(12),
                One(14),
                One(16),
                One(11),
                One(13),
                One(15),
                Spine,
                Mid(5, 6),
                One(0),
                One(18),
                One(5),
                One(7),
                One(9),
                One(6),
                One(8),
                One(10),
            ],
            // 0 nose 2 leye 5 reye 11 lsho 12 rsho 13 lelb 14 relb 15 lwri 16 rwri 23 lhip 24 rhip 25 lknee 26 rknee 27 lank 28 rank
            Format2d::BlazePose33 => [
                Mid(23, 24),
                One(24),
                One(26),
                One(28),
                One(23),
                One(25),
                One(27),
                Spine,
                Mid(11, 12),
                One(0),
                Mid(2, 5),
                One(11),
                One(13),
                One(15),
                One(12),
                One(14),
                One(16),
            ],
        }
    }

    /// Map one person's keypoints (x, y, confidence) to H36M-17.
    ///
    /// # Errors
    /// When the keypoint count does not match the format.
    pub fn to_h36m(self, kp: &[[f32; 3]]) -> Result<[[f32; 3]; J]> {
        if kp.len() != self.num_keypoints() {
            return Err(Error::Invalid(format!(
                "{self:?} has {} keypoints, got {}",
                self.num_keypoints(),
                kp.len()
            )));
        }
        let clean = |p: [f32; 3]| {
            if p[2] > 0.0 && p[0].is_finite() && p[1].is_finite() && p[2].is_finite() {
                p
            } else {
                [0.0, 0.0, 0.0]
            }
        };
        let mid = |a: [f32; 3], b: [f32; 3]| {
            let c = a[2].min(b[2]);
            if c > 0.0 {
                [(a[0] + b[0]) * 0.5, (a[1] + b[1]) * 0.5, c]
            } else {
                [0.0; 3]
            }
        };
        let mut out = [[0.0f32; 3]; J];
        let table = self.table();
        for (j, s) in table.iter().enumerate() {
            out[j] = match *s {
                Src::One(i) => clean(kp[i]),
                Src::Mid(a, b) => mid(clean(kp[a]), clean(kp[b])),
                Src::Spine => [0.0; 3], // filled below, after pelvis and thorax
            };
        }
        out[h36m::SPINE] = mid(out[h36m::PELVIS], out[h36m::THORAX]);
        Ok(out)
    }
}

/// H36M joint -> source joint names whose mean gives it.
#[derive(Clone, Debug, PartialEq)]
pub struct JointMap {
    pub name: String,
    pub sources: Vec<Vec<String>>,
}

impl JointMap {
    fn builtin(name: &str, entries: [&[&str]; J]) -> JointMap {
        JointMap {
            name: name.into(),
            sources: entries
                .iter()
                .map(|e| e.iter().map(|s| s.to_string()).collect())
                .collect(),
        }
    }

    /// The built-in maps with, for each, joints that only its exporter's
    /// layout has: a built-in map is used for a file that has all of them
    /// (other exporters reuse some of the same names for other joints).
    pub fn builtins_with_signatures() -> Vec<(JointMap, &'static [&'static str])> {
        let sig: [&'static [&'static str]; 3] = [
            &["LHipJoint", "RHipJoint", "LowerBack", "Spine1", "Neck1"],
            &["lButtock", "rButtock", "abdomen", "chest"],
            &["root", "lhipjoint", "upperback", "lowerneck", "upperneck"],
        ];
        Self::builtins().into_iter().zip(sig).collect()
    }

    /// The built-in maps.
    pub fn builtins() -> Vec<JointMap> {
        vec![
            // cgspeed MotionBuilder-friendly CMU BVH.
            Self::builtin(
                "cmu-bvh-motionbuilder",
                [
                    &["Hips"],
                    &["RightUpLeg"],
                    &["RightLeg"],
                    &["RightFoot"],
                    &["LeftUpLeg"],
                    &["LeftLeg"],
                    &["LeftFoot"],
                    &["Spine"],
                    &["Neck"],
                    &["Head"],
                    &["Head_end"],
                    &["LeftArm"],
                    &["LeftForeArm"],
                    &["LeftHand"],
                    &["RightArm"],
                    &["RightForeArm"],
                    &["RightHand"],
                ],
            ),
            // cgspeed Daz-friendly CMU BVH (one Daz figure; the eyes stand in for the head top).
            Self::builtin(
                "cmu-bvh-daz",
                [
                    &["hip"],
                    &["rThigh"],
                    &["rShin"],
                    &["rFoot"],
                    &["lThigh"],
                    &["lShin"],
                    &["lFoot"],
                    &["abdomen"],
                    &["neck"],
                    &["head"],
                    &["leftEye", "rightEye"],
                    &["lShldr"],
                    &["lForeArm"],
                    &["lHand"],
                    &["rShldr"],
                    &["rForeArm"],
                    &["rHand"],
                ],
            ),
            // CMU ASF/AMC, joints as pivots: a bone's name stands for its start point.
            Self::builtin(
                "cmu-asf",
                [
                    &["root"],
                    &["rfemur"],
                    &["rtibia"],
                    &["rfoot"],
                    &["lfemur"],
                    &["ltibia"],
                    &["lfoot"],
                    &["upperback"],
                    &["lowerneck"],
                    &["head"],
                    &["head_end"],
                    &["lhumerus"],
                    &["lradius"],
                    &["lwrist"],
                    &["rhumerus"],
                    &["rradius"],
                    &["rwrist"],
                ],
            ),
        ]
    }

    /// Read a user map: JSON `{"pelvis": "Hips", "spine": ["LowerBack", "Spine"], ...}`
    /// with every one of the 17 H36M names (see `H36M_NAMES`).
    ///
    /// # Errors
    /// On unreadable files, unknown or missing H36M names.
    pub fn read(path: &Path) -> Result<JointMap> {
        let text = crate::data::textfile::read_text(path)?;
        let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| Error::Parse {
            path: path.to_path_buf(),
            position: format!("line {}", e.line()),
            msg: e.to_string(),
        })?;
        let obj = v.as_object().ok_or_else(|| Error::Parse {
            path: path.to_path_buf(),
            position: "top level".into(),
            msg: "expected a JSON object {\"pelvis\": \"Hips\", ...}".into(),
        })?;
        let mut sources = vec![Vec::new(); J];
        for (k, val) in obj {
            let j = H36M_NAMES
                .iter()
                .position(|n| n == k)
                .ok_or_else(|| Error::Parse {
                    path: path.to_path_buf(),
                    position: format!("key {k:?}"),
                    msg: format!(
                        "not an H36M joint name; expected one of {}",
                        H36M_NAMES.join(", ")
                    ),
                })?;
            sources[j] = match val {
                serde_json::Value::String(s) => vec![s.clone()],
                serde_json::Value::Array(a) => a
                    .iter()
                    .map(|x| x.as_str().map(String::from))
                    .collect::<Option<Vec<_>>>()
                    .ok_or_else(|| Error::Parse {
                        path: path.to_path_buf(),
                        position: format!("key {k:?}"),
                        msg: "expected a joint name or a list of names".into(),
                    })?,
                _ => {
                    return Err(Error::Parse {
                        path: path.to_path_buf(),
                        position: format!("key {k:?}"),
                        msg: "expected a joint name or a list of names".into(),
                    })
                }
            };
        }
        let missing: Vec<&str> = (0..J)
            .filter(|&j| sources[j].is_empty())
            .map(|j| H36M_NAMES[j])
            .collect();
        if !missing.is_empty() {
            return Err(Error::Parse {
                path: path.to_path_buf(),
                position: "keys".into(),
                msg: format!("no source joint for: {}", missing.join(", ")),
            });
        }
        Ok(JointMap {
            name: path.display().to_string(),
            sources,
        })
    }

    /// Source names this map needs that `names` lacks.
    pub fn missing_in(&self, names: &[String]) -> Vec<String> {
        self.sources
            .iter()
            .flatten()
            .filter(|s| !names.contains(s))
            .cloned()
            .collect()
    }
}

/// Standing-height proxy of a pose: ankle-knee-hip (mean of both legs) plus pelvis-spine-thorax-nose-head.
pub fn height_proxy(p: &[[f32; 3]; J]) -> f32 {
    let d = |a: usize, b: usize| ((0..3).map(|c| (p[a][c] - p[b][c]).powi(2)).sum::<f32>()).sqrt();
    let leg = 0.5
        * (d(h36m::L_ANKLE, h36m::L_KNEE)
            + d(h36m::L_KNEE, h36m::L_HIP)
            + d(h36m::R_ANKLE, h36m::R_KNEE)
            + d(h36m::R_KNEE, h36m::R_HIP));
    // The hips sit beside the pelvis, not below it, so the hip-pelvis bones add no height.
    leg + d(h36m::PELVIS, h36m::SPINE)
        + d(h36m::SPINE, h36m::THORAX)
        + d(h36m::THORAX, h36m::NOSE)
        + d(h36m::NOSE, h36m::HEAD)
}
