//! Camera layouts of the synthetic rig: the paper's (see the parent module)
//! and a wide one that covers the studios people actually record in.
//!
//! The wide rig ([`WideCameras`], `synth --rig wide`) draws every camera of a
//! clip independently:
//! - azimuths: with probability `ring_subset` a subset of an evenly spaced ring
//!   of N positions (N from V up to as many as fit `min_gap_deg` apart), chosen
//!   at random and jittered by up to `ring_jitter_deg` (never below the gap);
//!   otherwise free irregular azimuths, every neighbouring gap at least
//!   `min_gap_deg` (360/V when V cameras do not fit) and the rest of the circle
//!   shared out uniformly (uniform spacings). Views are numbered in azimuth
//!   order, counter-clockwise seen from above, from a random start;
//! - horizontal distance uniform in `distance_m` and height of the camera
//!   centre above the floor uniform in `height_m`, both converted to the
//!   normalised world with the clip's own scale and floor ([`Subject`]); the
//!   camera looks at the root (so its pitch follows its height) with the rig's
//!   `angle_noise_deg` on top;
//! - image: a landscape size from `image_sizes`, turned to portrait with
//!   probability `portrait`; with probability `same_model` every view has the
//!   first view's size and orientation (a studio of identical cameras), else
//!   each view draws its own (mixed resolutions);
//! - focal length log-uniform over `focal_long_side` times the image's long side
//!   (about 0.5 for wide webcams and action cameras, 0.7-0.9 for phones' main
//!   cameras, up to 2.5 for machine-vision lenses), narrowed to the lengths at
//!   which the subject (extent 1) fills `subject_fill` of the image height (a
//!   camera set up to frame the subject; when the two ranges do not meet the
//!   framing wins); fx and fy then each get the rig's `focal_noise`;
//! - principal point: the image centre plus the rig's `principal_noise`.
//!
//! Keypoints that fall outside their image are lost (confidence 0) when the
//! rig's `lose_outside` is set, as a real detector loses them.
//! World: Z up, normalised (the skeleton's extent is 1 per frame).
//! Camera: OpenCV (x right, y down, z forward). Legend: V views, T frames, J joints.

use super::{look_at, sym, RigConfig};
use crate::data::camera::Camera;
use crate::data::skeleton::J;
use crate::error::{Error, Result};
use glam::{DMat3, DVec3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// The wide rig's ranges (see the module header for how each is drawn).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct WideCameras {
    /// Horizontal distance from the subject's root, metres (uniform in [min, max]).
    pub distance_m: (f64, f64),
    /// Height of the camera centre above the floor, metres (uniform in [min, max]).
    pub height_m: (f64, f64),
    /// Smallest azimuth gap between neighbouring cameras, degrees.
    pub min_gap_deg: f64,
    /// Probability that a clip's layout is a subset of an evenly spaced ring.
    pub ring_subset: f64,
    /// Largest jitter of a ring position, degrees.
    pub ring_jitter_deg: f64,
    /// Focal length over the image's long side (log-uniform in [min, max]).
    pub focal_long_side: (f64, f64),
    /// Fraction of the image height the subject's extent covers, [min, max].
    pub subject_fill: (f64, f64),
    /// Landscape image sizes (width, height) in pixels that a view draws from.
    pub image_sizes: Vec<(f64, f64)>,
    /// Probability that a view's image is portrait (its size turned).
    pub portrait: f64,
    /// Probability that every view of a clip has the first view's image size.
    pub same_model: f64,
}

impl Default for WideCameras {
    fn default() -> Self {
        WideCameras {
            distance_m: (2.0, 8.0),
            height_m: (0.1, 2.5),
            min_gap_deg: 30.0,
            ring_subset: 0.3,
            ring_jitter_deg: 5.0,
            focal_long_side: (0.5, 2.5),
            subject_fill: (0.15, 0.9),
            // VGA and HD webcams, phones' 1080p and 4K, 4:3 and 5:4 machine-vision sensors.
            image_sizes: vec![
                (640.0, 480.0),
                (1280.0, 720.0),
                (1280.0, 1024.0),
                (1440.0, 1080.0),
                (1920.0, 1080.0),
                (1920.0, 1088.0),
                (2048.0, 1536.0),
                (2448.0, 2048.0),
                (3840.0, 2160.0),
            ],
            portrait: 0.3,
            same_model: 0.5,
        }
    }
}

impl WideCameras {
    /// Check every range against its meaning.
    ///
    /// # Errors
    /// Naming the field, its value and what is allowed.
    pub fn validate(&self) -> Result<()> {
        let bad = |what: &str, v: String, allowed: &str| {
            Err(Error::Invalid(format!("rig wide.{what} = {v}: {allowed}")))
        };
        let range = |what: &str, (lo, hi): (f64, f64), min: f64, max: f64| -> Result<()> {
            if lo.is_finite() && hi.is_finite() && min <= lo && lo <= hi && hi <= max {
                Ok(())
            } else {
                bad(
                    what,
                    format!("{lo}-{hi}"),
                    &format!("MIN-MAX with {min} <= MIN <= MAX <= {max}"),
                )
            }
        };
        range("distance_m", self.distance_m, 0.1, 1e3)?;
        range("height_m", self.height_m, -1e3, 1e3)?;
        range(
            "min_gap_deg",
            (self.min_gap_deg, self.min_gap_deg),
            0.0,
            180.0,
        )?;
        range(
            "ring_subset",
            (self.ring_subset, self.ring_subset),
            0.0,
            1.0,
        )?;
        range(
            "ring_jitter_deg",
            (self.ring_jitter_deg, self.ring_jitter_deg),
            0.0,
            90.0,
        )?;
        range("focal_long_side", self.focal_long_side, 0.05, 100.0)?;
        range("subject_fill", self.subject_fill, 0.01, 10.0)?;
        range("portrait", (self.portrait, self.portrait), 0.0, 1.0)?;
        range("same_model", (self.same_model, self.same_model), 0.0, 1.0)?;
        if self.image_sizes.is_empty() {
            return bad("image_sizes", "[]".into(), "at least one (width, height)");
        }
        for &(w, h) in &self.image_sizes {
            if !(w.is_finite()
                && h.is_finite()
                && (1.0..=1e5).contains(&w)
                && (1.0..=1e5).contains(&h))
            {
                return bad(
                    "image_sizes",
                    format!("{w}x{h}"),
                    "sizes of 1 to 100000 pixels",
                );
            }
        }
        Ok(())
    }
}

/// What the wide rig needs to know about a clip's subject to place cameras in
/// metres: the normalised world is scaled by the skeleton's extent per frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Subject {
    /// Metres per normalised unit (the clip's median extent).
    pub metres_per_unit: f64,
    /// Height of the floor relative to the root, normalised (negative).
    pub floor: f64,
    /// Farthest joint from the root over the clip, normalised.
    pub reach: f64,
}

/// Height of the ankle joints above the floor, metres (an adult's).
const ANKLE_HEIGHT_M: f64 = 0.08;

impl Subject {
    /// An adult standing: 1.7 m extent, root 0.95 m above the floor.
    pub const NOMINAL: Subject = Subject {
        metres_per_unit: 1.7,
        floor: -0.95 / 1.7,
        reach: 0.75,
    };

    /// Measured on a clip: `norm` and `metres` as [`super::normalise_3d`] returns them ([T][J]).
    /// The floor is the median over frames of the lowest joint, less an ankle's height.
    pub fn of(norm: &[[DVec3; J]], metres: &[[DVec3; J]]) -> Subject {
        let median = |mut v: Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v.get(v.len() / 2).copied().unwrap_or(0.0)
        };
        let extent = |f: &[DVec3; J]| {
            let (lo, hi) = f.iter().fold((DVec3::MAX, DVec3::MIN), |(lo, hi), q| {
                (lo.min(*q), hi.max(*q))
            });
            (hi - lo).max_element()
        };
        let mpu = median(metres.iter().map(extent).collect()).max(1e-6);
        let lowest = median(
            metres
                .iter()
                .map(|f| f.iter().map(|p| p.z).fold(f64::MAX, f64::min))
                .collect(),
        );
        let reach = norm
            .iter()
            .flat_map(|f| f.iter().map(|p| p.length()))
            .fold(0.0, f64::max);
        Subject {
            metres_per_unit: mpu,
            floor: (lowest - ANKLE_HEIGHT_M) / mpu,
            reach,
        }
    }
}

/// Uniform spacings: `n` non-negative numbers summing to 1.
fn spacings(n: usize, rng: &mut ChaCha8Rng) -> Vec<f64> {
    let e: Vec<f64> = (0..n)
        .map(|_| -rng.random_range(f64::MIN_POSITIVE..1.0f64).ln())
        .collect();
    let s: f64 = e.iter().sum();
    e.into_iter().map(|x| x / s).collect()
}

/// Azimuths of `v` cameras in radians, increasing from a random start.
pub fn draw_azimuths(w: &WideCameras, v: usize, rng: &mut ChaCha8Rng) -> Vec<f64> {
    let gap = w.min_gap_deg.min(360.0 / v as f64);
    let start = rng.random_range(0.0..360.0);
    let deg: Vec<f64> = if rng.random_bool(w.ring_subset) {
        // The most ring positions that keep neighbours `gap` apart (at least v).
        let most = ((360.0 / gap.max(1e-9)).floor() as usize).clamp(v, 360);
        let n = rng.random_range(v..=most);
        let step = 360.0 / n as f64;
        let jitter = w.ring_jitter_deg.min(((step - gap) / 2.0).max(0.0));
        let mut slots: Vec<usize> = (0..n).collect();
        for k in (1..n).rev() {
            slots.swap(k, rng.random_range(0..=k));
        }
        let mut chosen = slots[..v].to_vec();
        chosen.sort_unstable();
        chosen
            .into_iter()
            .map(|s| s as f64 * step + sym(rng, jitter))
            .collect()
    } else {
        let free = 360.0 - gap * v as f64;
        let mut at = 0.0;
        spacings(v, rng)
            .into_iter()
            .map(|s| {
                let a = at;
                at += gap + free.max(0.0) * s;
                a
            })
            .collect()
    };
    deg.into_iter().map(|d| (start + d).to_radians()).collect()
}

/// The wide rig's cameras for a clip whose subject is `subject`.
pub fn draw_wide(
    cfg: &RigConfig,
    w: &WideCameras,
    subject: &Subject,
    rng: &mut ChaCha8Rng,
) -> Vec<Camera> {
    let azimuths = draw_azimuths(w, cfg.views, rng);
    let turn = |(a, b): (f64, f64), portrait: bool| if portrait { (b, a) } else { (a, b) };
    let draw_size = |rng: &mut ChaCha8Rng| {
        let s = w.image_sizes[rng.random_range(0..w.image_sizes.len())];
        turn(s, rng.random_bool(w.portrait))
    };
    let first = draw_size(rng);
    let shared = rng.random_bool(w.same_model);
    let mpu = subject.metres_per_unit;
    let e = cfg.angle_noise_deg.to_radians();
    azimuths
        .into_iter()
        .enumerate()
        .map(|(v, az)| {
            let size = if v == 0 || shared {
                first
            } else {
                draw_size(rng)
            };
            // Keep every joint well in front of the camera, however close it is asked to be.
            let d =
                (rng.random_range(w.distance_m.0..=w.distance_m.1) / mpu).max(subject.reach + 0.3);
            let h = rng.random_range(w.height_m.0..=w.height_m.1) / mpu + subject.floor;
            let c = DVec3::new(d * az.cos(), d * az.sin(), h);
            let (da, db, dg) = (sym(rng, e), sym(rng, e), sym(rng, e));
            let r = DMat3::from_rotation_z(dg)
                * DMat3::from_rotation_y(db)
                * DMat3::from_rotation_x(da)
                * look_at(c);
            // Subject extent 1 at range |c| spans f / |c| pixels: the framing's focal range.
            let long = size.0.max(size.1);
            let frame = (
                w.subject_fill.0 * size.1 * c.length(),
                w.subject_fill.1 * size.1 * c.length(),
            );
            let lens = (w.focal_long_side.0 * long, w.focal_long_side.1 * long);
            let (lo, hi) = if lens.0.max(frame.0) <= lens.1.min(frame.1) {
                (lens.0.max(frame.0), lens.1.min(frame.1))
            } else {
                frame
            };
            let f = (rng.random_range(lo.ln()..=hi.ln())).exp();
            let fx = f * (1.0 + sym(rng, cfg.focal_noise));
            let fy = f * (1.0 + sym(rng, cfg.focal_noise));
            let cx = size.0 * (0.5 + sym(rng, cfg.principal_noise));
            let cy = size.1 * (0.5 + sym(rng, cfg.principal_noise));
            Camera {
                fx,
                fy,
                cx,
                cy,
                r,
                t: -(r * c),
                size,
            }
        })
        .collect()
}

/// Azimuth of a camera about the world Z axis through the origin, degrees in [0, 360).
pub fn azimuth_deg(cam: &Camera) -> f64 {
    let c = cam.centre();
    c.y.atan2(c.x).to_degrees().rem_euclid(360.0)
}

/// Gaps between neighbouring azimuths (degrees, in increasing azimuth order, wrapping).
pub fn azimuth_gaps_deg(cams: &[Camera]) -> Vec<f64> {
    let mut a: Vec<f64> = cams.iter().map(azimuth_deg).collect();
    a.sort_by(f64::total_cmp);
    let n = a.len();
    (0..n)
        .map(|i| {
            if n == 1 {
                360.0
            } else {
                (a[(i + 1) % n] - a[i]).rem_euclid(360.0)
            }
        })
        .collect()
}
