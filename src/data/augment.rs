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
//! - **limb swings** when `limbs` > 0: each of the four limbs ([`SWING_LIMBS`]:
//!   a thigh with its shin, an upper arm with its forearm) is, with
//!   probability [`SWING_PROBABILITY`], turned about its root joint (hip or
//!   shoulder) by an angle that rises from 0 to an amplitude and back,
//!   `theta(t) = A (1 - cos(2 pi t / P + phi)) / 2`, with A uniform in
//!   [0, `limbs`] degrees, the period P log-uniform in [`SWING_PERIOD_S`] (in
//!   the recorded clip's time: the copy's speed factor then scales it) and
//!   phi uniform. The axis is a direction in the body's frame (hips, trunk)
//!   drawn uniformly, its sign chosen so that the turn carries a hanging limb
//!   away from the body's midline, so swings mix abduction, flexion and
//!   extension, and twist. Bone lengths, the rest of the body and the root
//!   trajectory are kept (a swung stance leg leaves the floor). Recorded
//!   motion of a few subjects holds few raised, spread limbs; a model trained
//!   on it pulls a side leg raise or arms held out toward the legs and arms
//!   it has seen.
//! - **joint sites** when `sites` > 0: the joints whose definition differs
//!   between motion capture and 2D detectors are moved, per copy, by amounts
//!   drawn uniformly up to `sites` times [`SITE_RANGES`]: the nose forward
//!   (along the face's direction, from the shoulders and the head's axis) by
//!   up to 1.2 head lengths (mocap's "nose" is the head's pivot at the top
//!   of the neck, a detector's is the tip of the nose), the head top forward
//!   by up to 0.6 head lengths, the thorax up the trunk by up to 0.25 trunk
//!   lengths (mocap's neck base lies below the shoulders' midpoint that
//!   detector readers use, a detector's neck point above it), the pelvis and
//!   hips up the trunk by up to 0.15 (detector hips sit higher than joint
//!   centres), and the spine up to all the way onto the pelvis-thorax
//!   midpoint (what every 2D reader gives). The targets move with them: the
//!   model learns to lift the points it is given rather than snap them to
//!   one skeleton's definitions.
//!
//! **Rotation** about the vertical is the rig's: every clip and copy gets a
//! heading of its own relative to the cameras (`RigConfig::random_rotation`,
//! uniform over the full circle; `synth --rotation`). Validation and test
//! clips are never augmented, so their numbers stay comparable.
//! Legend: T frames, J = 17 joints.

use crate::data::motion::Motion3d;
use crate::data::skeleton::{h36m, mirror_joint, BONES, J};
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

/// The largest `limbs` amplitude, degrees.
pub const MAX_LIMB_SWING: f64 = 120.0;
/// The probability that a copy's limb is swung (when `limbs` > 0).
pub const SWING_PROBABILITY: f64 = 0.5;
/// The range of a swing's period, seconds (log-uniform).
pub const SWING_PERIOD_S: (f64, f64) = (1.0, 4.0);
/// The largest amount of each [`JointSites`] term at `sites` = 1, in the
/// order of its fields: nose forward and head top forward (head lengths),
/// thorax up and hips up (trunk lengths), spine to the midpoint (fraction).
pub const SITE_RANGES: [f64; 5] = [1.2, 0.6, 0.25, 0.15, 1.0];

/// The limbs a swing turns, by name: the root joint it turns about, the joints
/// it carries, and the side (+1 left, -1 right: the direction of the body
/// frame's first axis, from the right hip to the left).
pub const SWING_LIMBS: [(&str, usize, [usize; 2], f64); 4] = [
    (
        "right leg",
        h36m::R_HIP,
        [h36m::R_KNEE, h36m::R_ANKLE],
        -1.0,
    ),
    ("left leg", h36m::L_HIP, [h36m::L_KNEE, h36m::L_ANKLE], 1.0),
    (
        "left arm",
        h36m::L_SHOULDER,
        [h36m::L_ELBOW, h36m::L_WRIST],
        1.0,
    ),
    (
        "right arm",
        h36m::R_SHOULDER,
        [h36m::R_ELBOW, h36m::R_WRIST],
        -1.0,
    ),
];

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
    /// Limb swings: the largest amplitude, degrees (0: none; manifests from before
    /// this field read as 0).
    #[serde(default)]
    pub limbs: f64,
    /// Joint sites: the fraction of [`SITE_RANGES`] a copy's terms are drawn up to (0:
    /// none; manifests from before this field read as 0).
    #[serde(default)]
    pub sites: f64,
    /// Limb holds: the probability that a swung limb holds its amplitude for the whole
    /// copy instead of swinging (0: every swing swings; manifests from before this field
    /// read as 0).
    #[serde(default)]
    pub holds: f64,
}

impl Default for AugmentConfig {
    fn default() -> Self {
        AugmentConfig {
            copies: 0,
            mirror: 0.0,
            speed: (1.0, 1.0),
            seed: 0,
            bones: 0.0,
            limbs: 0.0,
            sites: 0.0,
            holds: 0.0,
        }
    }
}

/// Where one copy's detector-defined joints sit against the recorded ones
/// (see the module's comment): each frame's joints are moved from that
/// frame's own geometry.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct JointSites {
    /// The nose moved forward by this many head lengths (nose to head top).
    pub nose_forward: f64,
    /// The head top moved forward by this many head lengths.
    pub head_forward: f64,
    /// The thorax moved along the trunk (pelvis to thorax) by this many trunk lengths.
    pub thorax_up: f64,
    /// The pelvis and both hips moved along the trunk by this many trunk lengths.
    pub hips_up: f64,
    /// The fraction of the way the spine is moved onto the (moved) pelvis-thorax midpoint.
    pub spine_to_mid: f64,
}

/// One limb's swing in a copy: `theta(t) = amplitude (1 - cos(2 pi t / period + phase)) / 2`
/// about `axis`, a unit vector in the body frame of [`body_frame`]; a hold is the constant
/// turn `theta(t) = amplitude` (a limb held out, raised or bent for the whole copy).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LimbSwing {
    /// Index into [`SWING_LIMBS`].
    pub limb: usize,
    /// Unit axis in the body frame (first axis right hip to left hip, third the trunk's up).
    pub axis: [f64; 3],
    pub amplitude_deg: f64,
    pub period_s: f64,
    pub phase: f64,
    /// Held at the amplitude instead of swinging (swings from before holds read as false).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub hold: bool,
}

impl LimbSwing {
    /// The angle at time `t` (seconds from the clip's first frame), radians.
    pub fn angle(&self, t: f64) -> f64 {
        if self.hold {
            return self.amplitude_deg.to_radians();
        }
        let w = std::f64::consts::TAU * t / self.period_s + self.phase;
        self.amplitude_deg.to_radians() * (1.0 - w.cos()) / 2.0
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
    /// The limbs swung (empty: none; copies from before swings read as empty).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub swings: Vec<LimbSwing>,
    /// The joint sites (none: as recorded; copies from before sites read as none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sites: Option<JointSites>,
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
        if !(self.limbs.is_finite() && (0.0..=MAX_LIMB_SWING).contains(&self.limbs)) {
            return Err(Error::Invalid(format!(
                "augment limbs = {}: a swing amplitude in [0, {MAX_LIMB_SWING}] degrees",
                self.limbs
            )));
        }
        if !(self.holds.is_finite() && (0.0..=1.0).contains(&self.holds)) {
            return Err(Error::Invalid(format!(
                "augment holds = {}: a probability in [0, 1]",
                self.holds
            )));
        }
        if !(self.sites.is_finite() && (0.0..=1.0).contains(&self.sites)) {
            return Err(Error::Invalid(format!(
                "augment sites = {}: a fraction of the joint-site ranges in [0, 1]",
                self.sites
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
        // Drawn last, so datasets without swings are the same as before them.
        let mut swings = Vec::new();
        if self.limbs > 0.0 {
            for (limb, &(_, _, _, side)) in SWING_LIMBS.iter().enumerate() {
                let swung = rng.random_bool(SWING_PROBABILITY);
                // A uniform direction: a normalised 3D standard normal (Box-Muller).
                let mut axis = [0.0f64; 3];
                for a in &mut axis {
                    let (u, v) = (1.0 - rng.random::<f64>(), rng.random::<f64>());
                    *a = (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos();
                }
                let n = axis.iter().map(|a| a * a).sum::<f64>().sqrt().max(1e-12);
                // A limb hanging along -up moves by axis x (-up) = (-a1, a0, 0):
                // away from the midline when -a1 has the limb's side's sign.
                let sign = if -axis[1] * side >= 0.0 { 1.0 } else { -1.0 };
                let axis = axis.map(|a| sign * a / n);
                let amplitude_deg = rng.random::<f64>() * self.limbs;
                let (lo, hi) = SWING_PERIOD_S;
                let period_s = (lo.ln() + rng.random::<f64>() * (hi / lo).ln()).exp();
                let phase = rng.random::<f64>() * std::f64::consts::TAU;
                // Drawn only with holds, so datasets without them are the same as before.
                let hold = self.holds > 0.0 && rng.random_bool(self.holds);
                if swung {
                    swings.push(LimbSwing {
                        limb,
                        axis,
                        amplitude_deg,
                        period_s,
                        phase,
                        hold,
                    });
                }
            }
        }
        // Drawn after the swings, so datasets without sites are the same as before them.
        let sites = (self.sites > 0.0).then(|| {
            let mut d = SITE_RANGES.map(|r| rng.random::<f64>() * r * self.sites);
            d[4] = d[4].min(1.0);
            JointSites {
                nose_forward: d[0],
                head_forward: d[1],
                thorax_up: d[2],
                hips_up: d[3],
                spine_to_mid: d[4],
            }
        });
        Augmentation {
            of: clip,
            copy,
            mirrored,
            speed,
            bones,
            swings,
            sites,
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

/// The body frame of one pose, as rows: the first axis from the right hip to
/// the left, the third the pelvis-to-thorax direction made orthogonal to it,
/// the second their cross product (third x first). None for a degenerate pose
/// (hips on top of each other, or the trunk along the hips).
pub fn body_frame(p: &[[f32; 3]; J]) -> Option<[[f64; 3]; 3]> {
    let v = |a: usize, b: usize| [0, 1, 2].map(|k| f64::from(p[b][k]) - f64::from(p[a][k]));
    let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let unit = |a: [f64; 3]| {
        let n = dot(a, a).sqrt();
        (n > 1e-9).then(|| a.map(|x| x / n))
    };
    let x = unit(v(h36m::R_HIP, h36m::L_HIP))?;
    let up = v(h36m::PELVIS, h36m::THORAX);
    let d = dot(up, x);
    let z = unit([0, 1, 2].map(|k| up[k] - d * x[k]))?;
    let y = [
        z[1] * x[2] - z[2] * x[1],
        z[2] * x[0] - z[0] * x[2],
        z[0] * x[1] - z[1] * x[0],
    ];
    Some([x, y, z])
}

/// `v` turned by `angle` radians about the unit `axis` (Rodrigues).
fn rotate(v: [f64; 3], axis: [f64; 3], angle: f64) -> [f64; 3] {
    let (s, c) = angle.sin_cos();
    let k = axis;
    let kv = k[0] * v[0] + k[1] * v[1] + k[2] * v[2];
    let cross = [
        k[1] * v[2] - k[2] * v[1],
        k[2] * v[0] - k[0] * v[2],
        k[0] * v[1] - k[1] * v[0],
    ];
    [0, 1, 2].map(|i| v[i] * c + cross[i] * s + k[i] * kv * (1.0 - c))
}

/// The clip with each swing's limb turned about its root joint by the swing's
/// angle at every frame (time = frame / fps), about its axis taken from the
/// body frame of that frame ([`body_frame`]; a degenerate frame takes the
/// nearest earlier good one's); the other joints are unchanged.
///
/// # Errors
/// For a swing naming no limb of [`SWING_LIMBS`] or an axis that is not a unit vector,
/// and for a clip without one frame that has a body frame.
pub fn swing_limbs(m: &Motion3d, swings: &[LimbSwing]) -> Result<Motion3d> {
    for s in swings {
        let n = s.axis.iter().map(|a| a * a).sum::<f64>().sqrt();
        let finite = s.amplitude_deg.is_finite() && s.phase.is_finite();
        let period = s.period_s.is_finite() && s.period_s > 0.0;
        if s.limb >= SWING_LIMBS.len() || (n - 1.0).abs() > 1e-6 || !finite || !period {
            return Err(Error::Invalid(format!(
                "{}: a limb swing needs a limb index below {}, a unit axis, a finite amplitude and phase and a positive period, got {s:?}",
                m.name,
                SWING_LIMBS.len()
            )));
        }
    }
    // A frame whose body frame is degenerate borrows the nearest earlier one
    // (the first good one at the start), so one bad frame does not stop a swing.
    let mut r = m.clone();
    if swings.is_empty() || m.joints.is_empty() {
        return Ok(r);
    }
    let found: Vec<Option<[[f64; 3]; 3]>> = m.joints.iter().map(body_frame).collect();
    let mut last = found.iter().flatten().next().copied().ok_or_else(|| {
        Error::Invalid(format!(
            "{}: no frame has distinct hips and a trunk off their line, so no body frame for a limb swing",
            m.name
        ))
    })?;
    for (t, (out, f)) in r.joints.iter_mut().zip(&m.joints).enumerate() {
        last = found[t].unwrap_or(last);
        let frame = last;
        let time = t as f64 / m.fps;
        for s in swings {
            let (_, root, carried, _) = SWING_LIMBS[s.limb];
            let axis = [0, 1, 2].map(|k| (0..3).map(|i| s.axis[i] * frame[i][k]).sum::<f64>());
            let angle = s.angle(time);
            let o = f[root];
            for j in carried {
                let d = [0, 1, 2].map(|k| f64::from(f[j][k]) - f64::from(o[k]));
                let q = rotate(d, axis, angle);
                out[j] = [0, 1, 2].map(|k| o[k] + q[k] as f32);
            }
        }
    }
    let names: Vec<String> = swings
        .iter()
        .map(|s| {
            let how = if s.hold { "held at" } else { "up to" };
            format!("{} {how} {:.0} deg", SWING_LIMBS[s.limb].0, s.amplitude_deg)
        })
        .collect();
    r.notes.push(format!("limbs swung: {}", names.join(", ")));
    Ok(r)
}

/// The directions [`move_sites`] moves along in one pose: the trunk's unit
/// axis (pelvis to thorax), its length, the face's forward unit direction
/// (the shoulders' line, right to left, crossed with the head's axis) and the
/// head's length (nose to head top). None for a degenerate pose.
fn site_frame(p: &[[f32; 3]; J]) -> Option<([f64; 3], f64, [f64; 3], f64)> {
    let v = |a: usize, b: usize| [0, 1, 2].map(|k| f64::from(p[b][k]) - f64::from(p[a][k]));
    let norm = |a: [f64; 3]| (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
    let trunk = v(h36m::PELVIS, h36m::THORAX);
    let head = v(h36m::NOSE, h36m::HEAD);
    let (lt, lh) = (norm(trunk), norm(head));
    let across = v(h36m::R_SHOULDER, h36m::L_SHOULDER);
    let f = [
        across[1] * head[2] - across[2] * head[1],
        across[2] * head[0] - across[0] * head[2],
        across[0] * head[1] - across[1] * head[0],
    ];
    let lf = norm(f);
    if lt < 1e-6 || lh < 1e-6 || lf < 1e-9 {
        return None;
    }
    Some((trunk.map(|x| x / lt), lt, f.map(|x| x / lf), lh))
}

/// The clip with its detector-defined joints moved as `s` says (see the
/// module's comment), each frame from its own geometry ([`site_frame`]; a
/// degenerate frame takes the nearest earlier good one's, the first good one's
/// at the start).
///
/// # Errors
/// For a term that is not finite, or a clip without one frame that has a trunk,
/// a head and shoulders off the head's axis.
pub fn move_sites(m: &Motion3d, s: &JointSites) -> Result<Motion3d> {
    let terms = [
        s.nose_forward,
        s.head_forward,
        s.thorax_up,
        s.hips_up,
        s.spine_to_mid,
    ];
    if !terms.iter().all(|t| t.is_finite()) || !(0.0..=1.0).contains(&s.spine_to_mid) {
        return Err(Error::Invalid(format!(
            "{}: joint sites need finite terms and a spine fraction in [0, 1], got {s:?}",
            m.name
        )));
    }
    let mut r = m.clone();
    if m.joints.is_empty() {
        return Ok(r);
    }
    let found: Vec<_> = m.joints.iter().map(site_frame).collect();
    let mut last = found.iter().flatten().next().copied().ok_or_else(|| {
        Error::Invalid(format!(
            "{}: no frame has a trunk, a head and shoulders off the head's axis, so no joint sites",
            m.name
        ))
    })?;
    let shift = |p: [f32; 3], d: [f64; 3], by: f64| [0, 1, 2].map(|k| p[k] + (d[k] * by) as f32);
    for (t, out) in r.joints.iter_mut().enumerate() {
        last = found[t].unwrap_or(last);
        let (up, trunk, forward, head) = last;
        for j in [h36m::PELVIS, h36m::R_HIP, h36m::L_HIP] {
            out[j] = shift(out[j], up, s.hips_up * trunk);
        }
        out[h36m::THORAX] = shift(out[h36m::THORAX], up, s.thorax_up * trunk);
        let (pe, th, sp) = (out[h36m::PELVIS], out[h36m::THORAX], out[h36m::SPINE]);
        let w = s.spine_to_mid as f32;
        out[h36m::SPINE] = [0, 1, 2].map(|k| sp[k] + w * ((pe[k] + th[k]) * 0.5 - sp[k]));
        out[h36m::NOSE] = shift(out[h36m::NOSE], forward, s.nose_forward * head);
        out[h36m::HEAD] = shift(out[h36m::HEAD], forward, s.head_forward * head);
    }
    r.notes.push(format!(
        "joint sites: nose {:.2} and head top {:.2} head lengths forward, thorax {:.2} and hips {:.2} trunk lengths up, spine {:.0}% to the midpoint",
        s.nose_forward, s.head_forward, s.thorax_up, s.hips_up, 100.0 * s.spine_to_mid
    ));
    Ok(r)
}

impl Augmentation {
    /// The copy made from its source clip `m`; its name is the clip's with `~COPY` appended.
    ///
    /// # Errors
    /// As [`speed`], [`proportions`] and [`swing_limbs`].
    pub fn apply(&self, m: &Motion3d) -> Result<Motion3d> {
        let mut c = if self.mirrored { mirror(m) } else { m.clone() };
        if !self.bones.is_empty() {
            c = proportions(&c, &self.bones)?;
        }
        if !self.swings.is_empty() {
            c = swing_limbs(&c, &self.swings)?;
        }
        if let Some(s) = &self.sites {
            c = move_sites(&c, s)?;
        }
        if self.speed != 1.0 {
            c = speed(&c, self.speed)?;
        }
        c.name = format!("{}~{}", m.name, self.copy + 1);
        Ok(c)
    }
}
