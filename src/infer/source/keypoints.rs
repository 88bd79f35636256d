//! The keypoint sets 2D tools write, told apart by their size (and, for the
//! two 25-point OpenPose sets, by their layout), each mapped to the H36M-17
//! joints the model reads.
//!
//! How each set gives the joints H36M has and the set may lack (a derived
//! joint's confidence is that of its weakest source; see
//! [`crate::data::skeleton`] for the tables of the first five):
//!
//! | set | pelvis | thorax | spine | head |
//! |---|---|---|---|---|
//! | BODY_25 | MidHip (8) | Neck (1) | midway pelvis-thorax | mid-eyes (15, 16) |
//! | BODY_25B | mid-hips (11, 12) | mid-shoulders (5, 6); not UpperNeck (17) | midway | HeadTop (18) |
//! | HALPE_26 | Hip (19) | Neck (18) | midway | Head (17) |
//! | COCO_17 | mid-hips (11, 12) | mid-shoulders (5, 6) | midway | mid-eyes (1, 2) |
//! | BLAZEPOSE_33 | mid-hips (23, 24) | mid-shoulders (11, 12) | midway | mid-eyes (2, 5) |
//! | COCO_133 | as COCO_17: its first 17 points are COCO_17's; feet, face, hands unused |
//! | HALPE_68, HALPE_136 | as HALPE_26: their first 26 points are HALPE_26's |
//! | H36M_17 | the joints themselves (CSV input) |
//!
//! Where a set has a point for a joint it is used (BODY_25's MidHip and Neck,
//! HALPE_26's Hip, Neck and Head), except BODY_25B's UpperNeck: it lies well
//! above H36M's thorax (on the bundled static trial about 15% of the trunk
//! above the shoulders' midpoint in all four cameras), and reading it as the
//! thorax cost the shipped model 4 mm on the bundled sample and 19 mm on its
//! static trial against calibrated triangulation (docs/RESULTS.md). Else the joint is the mean of its neighbours
//! (pelvis = mid-hips, thorax = mid-shoulders), the spine is always midway
//! between pelvis and thorax, and without a head-top point the head is the
//! mid-eyes, MotionBERT's convention for COCO input. The model's training
//! data puts the head joint at the top of the head, so sets with a head-top
//! point (BODY_25B, HALPE) match it best. Layouts: OpenPose's
//! `doc/02_output.md` and `openpose_train` experimental models (BODY_25B);
//! AlphaPose's Halpe-FullBody; COCO-WholeBody; as Pose2Sim's `skeletons.py`
//! lists them.

use crate::data::skeleton::{Format2d, J};
use crate::infer::source::frame::Person;

/// A 2D keypoint set (`--keypoints`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, clap::ValueEnum)]
pub enum KeypointSet {
    /// OpenPose BODY_25 (25 points, neck and mid-hip included).
    #[value(name = "body25", alias = "body_25")]
    Body25,
    /// OpenPose BODY_25B (25 points: COCO-17, then neck, head top, feet).
    #[value(name = "body25b", alias = "body_25b")]
    Body25B,
    /// Halpe-26 (AlphaPose; rtmlib's body-with-feet, Pose2Sim's default).
    #[value(name = "halpe26", alias = "halpe_26")]
    Halpe26,
    /// Halpe-68 (Halpe-26 plus hands).
    #[value(name = "halpe68", alias = "halpe_68")]
    Halpe68,
    /// Halpe-136 (Halpe-26 plus face and hands; AlphaPose full-body).
    #[value(name = "halpe136", alias = "halpe_136")]
    Halpe136,
    /// COCO-17 body keypoints (RTMPose, ViTPose, YOLO-pose, AlphaPose).
    #[value(name = "coco17", alias = "coco_17")]
    Coco17,
    /// COCO-WholeBody, 133 points (rtmlib's whole-body; body, feet, face, hands).
    #[value(name = "coco133", alias = "coco_133")]
    Coco133,
    /// MediaPipe BlazePose, 33 landmarks.
    #[value(name = "blazepose33", alias = "blazepose")]
    BlazePose33,
    /// The H36M-17 joints themselves.
    #[value(name = "h36m17", alias = "h36m")]
    H36m17,
}

/// Every set, in the order their sizes are listed in messages.
pub const ALL: [KeypointSet; 9] = [
    KeypointSet::Coco17,
    KeypointSet::Body25,
    KeypointSet::Body25B,
    KeypointSet::Halpe26,
    KeypointSet::BlazePose33,
    KeypointSet::Halpe68,
    KeypointSet::Coco133,
    KeypointSet::Halpe136,
    KeypointSet::H36m17,
];

/// Frames whose people decide between BODY_25 and BODY_25B.
pub const SCAN_FRAMES: usize = 200;

impl KeypointSet {
    /// Keypoints per person.
    pub fn size(self) -> usize {
        match self {
            KeypointSet::Coco17 | KeypointSet::H36m17 => 17,
            KeypointSet::Body25 | KeypointSet::Body25B => 25,
            KeypointSet::Halpe26 => 26,
            KeypointSet::BlazePose33 => 33,
            KeypointSet::Halpe68 => 68,
            KeypointSet::Coco133 => 133,
            KeypointSet::Halpe136 => 136,
        }
    }

    /// The name Pose2Sim and the tools use.
    pub fn name(self) -> &'static str {
        match self {
            KeypointSet::Body25 => "BODY_25",
            KeypointSet::Body25B => "BODY_25B",
            KeypointSet::Halpe26 => "HALPE_26",
            KeypointSet::Halpe68 => "HALPE_68",
            KeypointSet::Halpe136 => "HALPE_136",
            KeypointSet::Coco17 => "COCO_17",
            KeypointSet::Coco133 => "COCO_133",
            KeypointSet::BlazePose33 => "BLAZEPOSE_33",
            KeypointSet::H36m17 => "H36M_17",
        }
    }

    /// Map one person's keypoints (already checked, `size()` of them) to H36M-17.
    ///
    /// # Panics
    /// With fewer keypoints than the set has (callers check the count first).
    pub fn to_h36m(self, kp: &[[f32; 3]]) -> [[f32; 3]; J] {
        let table = |f: Format2d, n: usize| {
            f.to_h36m(&kp[..n])
                .expect("the prefix has the table's keypoint count")
        };
        match self {
            KeypointSet::Body25 => table(Format2d::Body25, 25),
            KeypointSet::Body25B => table(Format2d::Body25B, 25),
            KeypointSet::Halpe26 | KeypointSet::Halpe68 | KeypointSet::Halpe136 => {
                table(Format2d::Halpe26, 26)
            }
            KeypointSet::Coco17 | KeypointSet::Coco133 => table(Format2d::Coco17, 17),
            KeypointSet::BlazePose33 => table(Format2d::BlazePose33, 33),
            KeypointSet::H36m17 => std::array::from_fn(|j| {
                let p = kp[j];
                if p[2] > 0.0 {
                    p
                } else {
                    [0.0; 3]
                }
            }),
        }
    }

    /// The sizes this reader knows, for messages.
    pub fn sizes() -> String {
        let mut s: Vec<String> = Vec::new();
        for n in [17, 25, 26, 33, 68, 133, 136] {
            let names: Vec<&str> = ALL
                .iter()
                .filter(|k| k.size() == n && **k != KeypointSet::H36m17)
                .map(|k| k.name())
                .collect();
            s.push(format!("{n} ({})", names.join(" or ")));
        }
        s.join(", ")
    }
}

/// The set `n` keypoints per person stand for, and how it was decided; the
/// people of the first frames tell BODY_25 from BODY_25B. None for a size no
/// set has.
pub fn identify(n: usize, sample: &[&Person]) -> Option<(KeypointSet, String)> {
    let by_size = match n {
        17 => KeypointSet::Coco17,
        25 => {
            let v = guess_body25_variant(sample);
            return Some((
                v,
                format!(
                    "{} (told from {} by the keypoint layout; --keypoints overrides)",
                    v.name(),
                    if v == KeypointSet::Body25 {
                        "BODY_25B"
                    } else {
                        "BODY_25"
                    }
                ),
            ));
        }
        26 => KeypointSet::Halpe26,
        33 => KeypointSet::BlazePose33,
        68 => KeypointSet::Halpe68,
        133 => KeypointSet::Coco133,
        136 => KeypointSet::Halpe136,
        _ => return None,
    };
    Some((by_size, format!("{} ({n} keypoints)", by_size.name())))
}

/// Tell BODY_25 from BODY_25B: in BODY_25 point 1 is the neck, the midpoint of the
/// shoulders (points 2 and 5); in BODY_25B points 1 and 2 are the eyes.
pub fn guess_body25_variant(people: &[&Person]) -> KeypointSet {
    let (mut neck_like, mut n) = (0.0f32, 0);
    for p in people {
        let p = &p.keypoints;
        if p.len() != 25 || p[1][2] <= 0.0 || p[2][2] <= 0.0 || p[5][2] <= 0.0 {
            continue;
        }
        let mid = [(p[2][0] + p[5][0]) * 0.5, (p[2][1] + p[5][1]) * 0.5];
        let span = ((p[2][0] - p[5][0]).powi(2) + (p[2][1] - p[5][1]).powi(2))
            .sqrt()
            .max(1.0);
        let d = ((p[1][0] - mid[0]).powi(2) + (p[1][1] - mid[1]).powi(2)).sqrt() / span;
        neck_like += (d < 0.25) as u8 as f32;
        n += 1;
    }
    if n > 0 && neck_like / n as f32 > 0.5 {
        KeypointSet::Body25
    } else {
        KeypointSet::Body25B
    }
}
