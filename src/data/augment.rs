//! Augmentation of the 3D motion before it is rigged: more of the motion we
//! have. Each training clip gets `copies` augmented copies beside itself;
//! each copy draws, from a stream seeded by (seed, clip, copy):
//! - **mirroring** with probability `mirror`: the world is reflected in the
//!   vertical plane x = 0 and the left and right joints exchange labels, so
//!   the copy is the motion a mirror-image subject would make (a right-handed
//!   punch becomes a left-handed one; bone lengths and the skeleton's
//!   handedness are kept);
//! - a **speed** factor s, log-uniform in [speed.0, speed.1]: the copy is the
//!   same poses played s times as fast (its frame rate is multiplied by s and
//!   the dataset's resampling to the rig's rate does the interpolation);
//! - **proportions** when `bones` > 0: each bone group of
//!   [`PROPORTION_GROUPS`] (hip width, thigh, shin, lower and upper torso,
//!   neck, head, shoulder width, upper arm, forearm) is scaled by a factor
//!   log-uniform in [1/(1+bones), 1+bones], the same on the left and the
//!   right; every frame is rebuilt from the pelvis outwards with the bones'
//!   directions kept, and the clip is moved vertically so that its lowest
//!   joint is as high as before (the floor stays the floor). A model trained
//!   on a handful of subjects otherwise learns their proportions as a prior and
//!   does not read them from the 2D: a real subject, or a detector whose hip,
//!   shoulder and head keypoints sit elsewhere than mocap joint centres, then
//!   comes out with the training subjects' proportions.
//!
//! **Rotation** about the vertical is the rig's: every clip and copy gets a
//! heading of its own relative to the cameras (`RigConfig::random_rotation`,
//! uniform over the full circle; `synth --rotation`). Validation and test
//! clips are never augmented, so their numbers stay comparable.
//! Legend: T frames, J = 17 joints.

use crate::data::motion::Motion3d;
use crate::data::skeleton::{mirror_joint, BONES, J};
use crate::error::{Error, Result};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The subject's heading relative to the cameras, per clip and copy (the
/// rig's `random_rotation`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Rotation {
    /// Uniform over the full circle, drawn for every clip and copy (the default).
    Random,
    /// As recorded: the cameras always see the motion from the same sides.
    Off,
}

/// The most augmented copies per clip.
pub const MAX_COPIES: usize = 32;
/// The slowest and fastest speed factors.
pub const SPEED_RANGE: (f64, f64) = (0.25, 4.0);
/// The largest `bones`: factors within [1/1.5, 1.5].
pub const MAX_BONES: f64 = 0.5;

/// The bone groups that share a proportion factor, by name: indices into
/// [`BONES`] (left and right together, so a copy stays symmetric).
pub const PROPORTION_GROUPS: [(&str, &[usize]); 10] = [
    ("hip width", &[0, 3]),
    ("thigh", &[1, 4]),
    ("shin", &[2, 5]),
    ("lower torso", &[6]),
    ("upper torso", &[7]),
    ("neck", &[8]),
    ("head", &[9]),
    ("shoulder width", &[10, 13]),
    ("upper arm", &[11, 14]),
    ("forearm", &[12, 15]),
];

/// How training clips are augmented (default: not at all, as manifests written before augmentation).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AugmentConfig {
    /// Augmented copies of each training clip, beside the clip itself.
    pub copies: usize,
    /// Probability that a copy is mirrored left/right.
    pub mirror: f64,
    /// A copy's speed factor is log-uniform in [MIN, MAX] (1, 1: no change).
    pub speed: (f64, f64),
    pub seed: u64,
    /// Proportions: each bone group's factor is log-uniform in [1/(1+bones), 1+bones]
    /// (0: bones as recorded; manifests from before this field read as 0).
    #[serde(default)]
    pub bones: f64,
}

impl Default for AugmentConfig {
    fn default() -> Self {
        AugmentConfig {
            copies: 0,
            mirror: 0.0,
            speed: (1.0, 1.0),
            seed: 0,
            bones: 0.0,
        }
    }
}

/// What was done to one copy; recorded in the manifest, so [`Augmentation::apply`]
/// remakes the copy from its source clip.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Augmentation {
    /// The clip it is a copy of (its index in the manifest).
    pub of: usize,
    /// Which copy of that clip (0-based).
    pub copy: usize,
    pub mirrored: bool,
    pub speed: f64,
    /// Length factor of each bone of [`BONES`] (empty: as recorded; copies from before
    /// proportions were drawn read as empty).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub bones: Vec<f64>,
}

impl AugmentConfig {
    /// Check the fields against their meaning and [`MAX_COPIES`], [`SPEED_RANGE`].
    ///
    /// # Errors
    /// Naming the field and what is allowed.
    pub fn validate(&self) -> Result<()> {
        if self.copies > MAX_COPIES {
            return Err(Error::Invalid(format!(
                "augment copies = {}: at most {MAX_COPIES} per clip",
                self.copies
            )));
        }
        if !(self.mirror.is_finite() && (0.0..=1.0).contains(&self.mirror)) {
            return Err(Error::Invalid(format!(
                "augment mirror = {}: a probability in [0, 1]",
                self.mirror
            )));
        }
        let (lo, hi) = self.speed;
        let (a, b) = SPEED_RANGE;
        if !(lo.is_finite() && hi.is_finite() && a <= lo && lo <= hi && hi <= b) {
            return Err(Error::Invalid(format!(
                "augment speed = {lo}-{hi}: MIN-MAX with {a} <= MIN <= MAX <= {b}"
            )));
        }
        if !(self.bones.is_finite() && (0.0..=MAX_BONES).contains(&self.bones)) {
            return Err(Error::Invalid(format!(
                "augment bones = {}: a proportion spread in [0, {MAX_BONES}]",
                self.bones
            )));
        }
        Ok(())
    }

    /// The augmentation of copy `copy` of clip `clip`, deterministic in (seed, clip, copy).
    pub fn draw(&self, clip: usize, copy: usize) -> Augmentation {
        let mut rng = ChaCha8Rng::seed_from_u64(
            self.seed
                ^ 0xA0_6E17
                ^ (clip as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
                ^ (copy as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F),
        );
        let mirrored = rng.random_bool(self.mirror.clamp(0.0, 1.0));
        let (lo, hi) = self.speed;
        let speed = if hi > lo {
            (lo.ln() + rng.random::<f64>() * (hi / lo).ln()).exp()
        } else {
            lo
        };
        // Drawn after the fields above, so datasets without proportions are
        // the same as before they existed.
        let mut bones = Vec::new();
        if self.bones > 0.0 {
            let span = (1.0 + self.bones).ln();
            bones = vec![1.0; BONES.len()];
            for (_, group) in PROPORTION_GROUPS {
                let f = ((rng.random::<f64>() * 2.0 - 1.0) * span).exp();
                for &b in group {
                    bones[b] = f;
                }
            }
        }
        Augmentation {
            of: clip,
            copy,
            mirrored,
            speed,
            bones,
        }
    }
}

/// The clip mirrored: x -> -x in the world, left and right joints exchanged.
pub fn mirror(m: &Motion3d) -> Motion3d {
    let mut r = m.clone();
    for (out, f) in r.joints.iter_mut().zip(&m.joints) {
        for j in 0..J {
            let p = f[mirror_joint(j)];
            out[j] = [-p[0], p[1], p[2]];
        }
    }
    r.notes.push("mirrored left/right".into());
    r
}

/// The clip played `s` times as fast (the same frames at `s` times the rate).
///
/// # Errors
/// When the new rate is not a frame rate (`motion::MAX_FPS`).
pub fn speed(m: &Motion3d, s: f64) -> Result<Motion3d> {
    let fps = m.fps * s;
    crate::data::motion::check_fps(&format!("{}: the rate at speed {s}", m.name), fps)?;
    let mut r = m.clone();
    r.fps = fps;
    r.notes.push(format!("played at {s:.3} x speed"));
    Ok(r)
}

/// The clip with bone `b` of [`BONES`] `factors[b]` times as long in every
/// frame, its direction kept (rebuilt from the pelvis outwards), then moved
/// vertically so that its lowest joint over the clip is as high as before.
///
/// # Errors
/// When `factors` is not one positive finite factor per bone.
pub fn proportions(m: &Motion3d, factors: &[f64]) -> Result<Motion3d> {
    if factors.len() != BONES.len() || !factors.iter().all(|f| f.is_finite() && *f > 0.0) {
        return Err(Error::Invalid(format!(
            "{}: proportions need {} positive factors, one per bone, got {factors:?}",
            m.name,
            BONES.len()
        )));
    }
    let lowest = |joints: &[[[f32; 3]; J]]| {
        joints
            .iter()
            .flat_map(|f| f.iter().map(|p| p[2]))
            .fold(f32::INFINITY, f32::min)
    };
    let mut r = m.clone();
    for (out, f) in r.joints.iter_mut().zip(&m.joints) {
        // BONES lists every parent before its children.
        for (&(parent, child), &s) in BONES.iter().zip(factors) {
            for k in 0..3 {
                out[child][k] = out[parent][k] + (s as f32) * (f[child][k] - f[parent][k]);
            }
        }
    }
    if !m.joints.is_empty() {
        let dz = lowest(&m.joints) - lowest(&r.joints);
        for f in &mut r.joints {
            for p in f.iter_mut() {
                p[2] += dz;
            }
        }
    }
    let (lo, hi) = factors
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(a, b), &f| (a.min(f), b.max(f)));
    r.notes
        .push(format!("bones scaled by factors {lo:.3}-{hi:.3}"));
    Ok(r)
}

impl Augmentation {
    /// The copy made from its source clip `m`; its name is the clip's with `~COPY` appended.
    ///
    /// # Errors
    /// As [`speed`] and [`proportions`].
    pub fn apply(&self, m: &Motion3d) -> Result<Motion3d> {
        let mut c = if self.mirrored { mirror(m) } else { m.clone() };
        if !self.bones.is_empty() {
            c = proportions(&c, &self.bones)?;
        }
        if self.speed != 1.0 {
            c = speed(&c, self.speed)?;
        }
        c.name = format!("{}~{}", m.name, self.copy + 1);
        Ok(c)
    }
}
