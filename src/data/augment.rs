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
//!   the dataset's resampling to the rig's rate does the interpolation).
//!
//! **Rotation** about the vertical is the rig's: every clip and copy gets a
//! heading of its own relative to the cameras (`RigConfig::random_rotation`,
//! uniform over the full circle; `synth --rotation`). Validation and test
//! clips are never augmented, so their numbers stay comparable.
//! Legend: T frames, J = 17 joints.

use crate::data::motion::Motion3d;
use crate::data::skeleton::{mirror_joint, J};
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
}

impl Default for AugmentConfig {
    fn default() -> Self {
        AugmentConfig {
            copies: 0,
            mirror: 0.0,
            speed: (1.0, 1.0),
            seed: 0,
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
        Augmentation {
            of: clip,
            copy,
            mirrored,
            speed,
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

impl Augmentation {
    /// The copy made from its source clip `m`; its name is the clip's with `~COPY` appended.
    ///
    /// # Errors
    /// As [`speed`].
    pub fn apply(&self, m: &Motion3d) -> Result<Motion3d> {
        let mut c = if self.mirrored { mirror(m) } else { m.clone() };
        if self.speed != 1.0 {
            c = speed(&c, self.speed)?;
        }
        c.name = format!("{}~{}", m.name, self.copy + 1);
        Ok(c)
    }
}
