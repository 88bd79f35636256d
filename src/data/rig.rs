//! The synthetic multi-view rig (STA-TFM paper, "Training Data Generation"):
//! any 3D pose sequence becomes multi-view 2D training windows.
//!
//! Per clip (a "sequence"): a random rotation of the subject about the
//! vertical axis (so no camera is always "front") and V cameras placed
//! radially (azimuth 360 v / V degrees), at distance d + dd, with rotation
//! noise R = Rz(dg) Ry(db) Rx(da) applied to the nominal look-at rotation
//! (dd, da, db, dg uniform in [-eps, eps]), t = -R c, and phone-like intrinsics
//! with uniform noise on the focal lengths and principal point. Cameras are
//! fixed within a clip and redrawn for each clip.
//!
//! Per frame: root = midpoint of the hips; X - X_root; scale by s_t, the
//! largest extent of the skeleton over x, y, z; project; add 2D noise
//! N(0, (eps_v h_v)^2) with h_v the body height in pixels in view v and eps_v
//! varying across views; drop n_min..=n_max keypoints per view and frame
//! (confidence 0). Per window: view dropout (re-enabling one random view if all
//! were dropped) and per-frame flicker dropout. Finally each view's 2D is
//! root-centred and scale-normalised, with the confidence as third channel.
//! World: Z up. Camera: OpenCV (x right, y down, z forward).
//!
//! Two presets ([`RigPreset`]): `paper`, the rig above ([`RigConfig::paper`],
//! also `RigConfig::default()`, and what a manifest without the newer fields
//! means), and `wide` ([`RigConfig::wide`], the default of `synth`), whose
//! cameras are drawn independently over the distances, heights, irregular
//! layouts, lenses and image sizes of real studios ([`cameras`] says how), and
//! which loses keypoints outside the image (`lose_outside`). A third rig,
//! [`RigConfig::studio`] (`synth --rig calib:FILE`), uses a real studio's
//! cameras from a calibration file, the subject placed among them in metres
//! ([`studio`] says how), with the wide rig's other settings. On top of any,
//! detector-like 2D errors ([`detector`]: per-joint noise scales, correlated
//! jitter, outliers, confidence that falls with the error, runs of missed
//! joints and of left/right swaps of a whole view), each a term of
//! [`DetectorErrors`], off unless asked for (`synth --detector measured`, the
//! default of `synth`, uses the bundled real sample's values).
//!
//! The 2D normalisation ([`normalise_2d`]) is a translation and one uniform
//! scale of each view-frame's pixels, so it does not depend on the image's
//! size, aspect or principal point (tested); only the pixel aspect (fx / fy)
//! and the perspective (focal length against distance) reach the model.
//! Legend: V views, T frames, J = 17 joints.

use crate::data::camera::Camera;
use crate::data::motion::Motion3d;
use crate::data::skeleton::{h36m, J};
use crate::error::{Error, Result};
use glam::{DMat3, DVec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

pub mod cameras;
pub mod detector;
pub mod order;
pub mod studio;
pub use cameras::{Subject, WideCameras};
pub use detector::{DetectorErrors, DetectorPreset};
pub use order::ViewOrder;
pub use studio::StudioRig;

/// Rig and augmentation parameters (defaults: the paper's rig, ours where the
/// paper gives no number). Fields a manifest lacks take these defaults.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct RigConfig {
    pub views: usize,
    pub window: usize,
    pub stride: usize,
    /// Frame rate clips are resampled to before windowing.
    pub fps: f64,
    /// Camera distance d from the subject, in units of the normalised skeleton (extent 1).
    pub distance: f64,
    /// eps_d: uniform noise on the distance.
    pub distance_noise: f64,
    /// Camera height above the root, normalised units.
    pub height: f64,
    /// eps for the three rotation angles, degrees.
    pub angle_noise_deg: f64,
    /// Image size (width, height) in pixels; a phone camera in landscape.
    pub image: (f64, f64),
    /// Focal length in pixels (26 mm-equivalent lens on 1920 px: about 1400 px).
    pub focal: f64,
    /// Relative uniform noise on each focal length.
    pub focal_noise: f64,
    /// Uniform noise on the principal point, as a fraction of the image size.
    pub principal_noise: f64,
    /// 2D noise standard deviation as a fraction of the body height in pixels (0.01 = 1%).
    pub noise: f64,
    /// eps_v = noise * U(1 - spread, 1 + spread): the noise level varies across views.
    pub noise_view_spread: f64,
    /// Keypoints dropped per view and frame: uniform in min..=max.
    pub kp_drop: (usize, usize),
    /// Probability that a view is dropped for a whole window.
    pub view_drop: f64,
    /// Probability that a view is dropped in one frame.
    pub flicker: f64,
    /// Random rotation of the subject about the vertical axis per clip.
    pub random_rotation: bool,
    /// Confidence drawn uniformly in this range for visible keypoints.
    pub confidence: (f64, f64),
    pub seed: u64,
    /// The wide rig's cameras ([`cameras`]); None: the paper's radial rig
    /// (`distance`, `height`, `image` and `focal` apply only then).
    pub wide: Option<WideCameras>,
    /// Keypoints outside their image are lost (confidence 0).
    pub lose_outside: bool,
    /// Detector-like 2D errors on top of the paper's noise ([`detector`]; default: none).
    pub detector: DetectorErrors,
    /// A real studio's cameras from a calibration file ([`studio`]); when set
    /// they replace the paper's and the wide rig's (`wide` is then unused).
    pub studio: Option<StudioRig>,
}

/// The rig presets.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum RigPreset {
    /// The STA-TFM paper's rig: V cameras evenly around the subject, one
    /// distance and height, one landscape phone camera.
    Paper,
    /// Real studios: per camera distance 2-8 m, height 0.1-2.5 m, irregular
    /// azimuths (neighbours at least 30 degrees apart) or subsets of a ring,
    /// webcam / phone / machine-vision lenses, portrait and landscape, mixed resolutions.
    #[default]
    Wide,
}

impl RigPreset {
    /// The preset's configuration.
    pub fn config(self) -> RigConfig {
        match self {
            RigPreset::Paper => RigConfig::paper(),
            RigPreset::Wide => RigConfig::wide(),
        }
    }
}

/// What `synth --rig` names: a preset, or `calib:FILE`, a real studio's cameras.
#[derive(Clone, Debug, PartialEq)]
pub enum RigChoice {
    Preset(RigPreset),
    /// A Qualisys `.qca.txt` or Pose2Sim `Calib.toml` calibration ([`studio`]).
    Calib(std::path::PathBuf),
}

impl RigChoice {
    /// Parse `wide`, `paper` or `calib:FILE`.
    ///
    /// # Errors
    /// Anything else, or `calib:` without a file (the message lists the forms).
    pub fn parse(s: &str) -> std::result::Result<RigChoice, String> {
        match s {
            "wide" => Ok(RigChoice::Preset(RigPreset::Wide)),
            "paper" => Ok(RigChoice::Preset(RigPreset::Paper)),
            _ => match s.strip_prefix("calib:") {
                Some(f) if !f.is_empty() => Ok(RigChoice::Calib(f.into())),
                _ => Err(format!(
                    "{s:?}: expected wide, paper or calib:FILE (a Qualisys .qca.txt or Pose2Sim Calib.toml)"
                )),
            },
        }
    }

    /// The rig's configuration; a calibration is read with `read` (see [`StudioRig::read`]).
    ///
    /// # Errors
    /// As [`StudioRig::read`].
    pub fn config(
        &self,
        read: &dyn Fn(&std::path::Path) -> Result<Vec<Camera>>,
    ) -> Result<RigConfig> {
        match self {
            RigChoice::Preset(p) => Ok(p.config()),
            RigChoice::Calib(f) => Ok(RigConfig::studio(StudioRig::read(f, read)?)),
        }
    }
}

impl Default for RigConfig {
    fn default() -> Self {
        RigConfig {
            views: 4,
            window: 36,
            stride: 12,
            fps: 30.0,
            distance: 2.5,
            distance_noise: 0.5,
            height: 0.1,
            angle_noise_deg: 5.0,
            image: (1920.0, 1080.0),
            focal: 1400.0,
            focal_noise: 0.05,
            principal_noise: 0.02,
            noise: 0.01,
            noise_view_spread: 0.5,
            kp_drop: (0, 1),
            view_drop: 0.25,
            flicker: 0.01,
            random_rotation: true,
            confidence: (0.6, 1.0),
            seed: 0,
            wide: None,
            lose_outside: false,
            detector: DetectorErrors::default(),
            studio: None,
        }
    }
}

impl RigConfig {
    /// The paper's rig (the default).
    pub fn paper() -> RigConfig {
        RigConfig::default()
    }

    /// The wide rig ([`WideCameras::default`]): cameras aimed at the subject
    /// within 3 degrees, square pixels within 1%, principal points within 4%
    /// of the image size of the centre, keypoints outside the image lost;
    /// confidences over 0.3-1.0 (detectors differ in their scale: OpenPose's
    /// on the bundled sample are 0.44-0.72); the paper's detector terms (the
    /// detector-like ones are chosen apart: `synth --detector`).
    pub fn wide() -> RigConfig {
        RigConfig {
            wide: Some(WideCameras::default()),
            angle_noise_deg: 3.0,
            focal_noise: 0.01,
            principal_noise: 0.04,
            lose_outside: true,
            confidence: (0.3, 1.0),
            ..RigConfig::default()
        }
    }
}

impl RigConfig {
    /// A rig of a real studio's cameras ([`studio`]): the wide rig's settings
    /// (keypoints outside an image lost, confidences 0.3-1.0, the same noise)
    /// with the studio's cameras, one view per camera.
    pub fn studio(s: StudioRig) -> RigConfig {
        RigConfig {
            views: s.cameras.len(),
            wide: None,
            studio: Some(s),
            ..RigConfig::wide()
        }
    }
}

/// One training sample.
#[derive(Clone, Debug, PartialEq)]
pub struct Window {
    /// x2d: [V, T, J, 3] normalised 2D (x, y, confidence); zeros where masked.
    pub x2d: Vec<f32>,
    /// x2d_px: [V, T, J, 3] noisy pixels (u, v, confidence); zeros where masked.
    pub x2d_px: Vec<f32>,
    /// mask: [V, T] 1 valid, 0 dropped, flickered or padding.
    pub mask: Vec<f32>,
    /// frame_weight: [T] 0 on padding frames.
    pub frame_weight: Vec<f32>,
    /// target: [T, J, 3] root-centred, scale-normalised 3D (world, Z up).
    pub target: Vec<f32>,
    /// target_m: [T, J, 3] root-centred 3D in metres (same frame).
    pub target_m: Vec<f32>,
    /// cameras: [V, 18] (see `Camera::to_array`), for the normalised world.
    pub cameras: Vec<f32>,
    /// Index of the clip and first frame.
    pub clip: usize,
    pub start: usize,
}

/// The most cameras a rig may have.
pub const MAX_VIEWS: usize = 64;
/// The longest window, in frames.
pub const MAX_WINDOW: usize = 2048;
/// The most memory the rigged 2D of one clip may take (views x frames x 2 x 204 bytes).
pub const MAX_CLIP_RIG_BYTES: usize = 2 << 30;

impl RigConfig {
    /// Check every field against its meaning and the documented limits
    /// ([`MAX_VIEWS`], [`MAX_WINDOW`], rates up to `motion::MAX_FPS`), so a
    /// configuration from a flag or a manifest cannot make the rig panic or
    /// allocate without bound.
    ///
    /// # Errors
    /// Naming the field, its value and what is allowed.
    pub fn validate(&self) -> Result<()> {
        let bad = |what: &str, v: String, allowed: &str| {
            Err(Error::Invalid(format!("rig {what} = {v}: {allowed}")))
        };
        let finite_in = |what: &str, v: f64, lo: f64, hi: f64| -> Result<()> {
            if v.is_finite() && (lo..=hi).contains(&v) {
                Ok(())
            } else {
                bad(
                    what,
                    v.to_string(),
                    &format!("must be a finite number in [{lo}, {hi}]"),
                )
            }
        };
        if !(1..=MAX_VIEWS).contains(&self.views) {
            return bad(
                "views",
                self.views.to_string(),
                &format!("1 to {MAX_VIEWS} cameras"),
            );
        }
        if !(2..=MAX_WINDOW).contains(&self.window) {
            return bad(
                "window",
                self.window.to_string(),
                &format!("2 to {MAX_WINDOW} frames"),
            );
        }
        if !(1..=crate::data::motion::MAX_FRAMES).contains(&self.stride) {
            return bad("stride", self.stride.to_string(), "at least 1 frame");
        }
        crate::data::motion::check_fps("rig fps", self.fps)?;
        finite_in("distance", self.distance, 1e-3, 1e3)?;
        finite_in("distance_noise", self.distance_noise, 0.0, 1e3)?;
        if self.distance_noise >= self.distance {
            return bad(
                "distance_noise",
                self.distance_noise.to_string(),
                &format!("must be smaller than the distance {}", self.distance),
            );
        }
        finite_in("height", self.height, -1e3, 1e3)?;
        finite_in("angle_noise_deg", self.angle_noise_deg, 0.0, 90.0)?;
        finite_in("image width", self.image.0, 1.0, 1e5)?;
        finite_in("image height", self.image.1, 1.0, 1e5)?;
        finite_in("focal", self.focal, 1e-3, 1e6)?;
        finite_in("focal_noise", self.focal_noise, 0.0, 0.99)?;
        finite_in("principal_noise", self.principal_noise, 0.0, 0.5)?;
        finite_in("noise", self.noise, 0.0, 1.0)?;
        finite_in("noise_view_spread", self.noise_view_spread, 0.0, 1.0)?;
        finite_in("view_drop", self.view_drop, 0.0, 1.0)?;
        finite_in("flicker", self.flicker, 0.0, 1.0)?;
        let (lo, hi) = self.kp_drop;
        if lo > hi || hi > J {
            return bad(
                "kp_drop",
                format!("{lo}-{hi}"),
                &format!("MIN-MAX with MIN <= MAX <= {J}"),
            );
        }
        let (clo, chi) = self.confidence;
        finite_in("confidence min", clo, 0.0, 1.0)?;
        finite_in("confidence max", chi, 0.0, 1.0)?;
        if clo > chi {
            return bad(
                "confidence",
                format!("{clo}-{chi}"),
                "an empty range (MIN > MAX)",
            );
        }
        if let Some(w) = &self.wide {
            w.validate()?;
        }
        if let Some(s) = &self.studio {
            if s.cameras.len() != self.views {
                return bad(
                    "views",
                    self.views.to_string(),
                    &format!(
                        "the calibration {} has {} cameras (leave --views out, or give that count)",
                        s.source,
                        s.cameras.len()
                    ),
                );
            }
        }
        self.detector.validate()?;
        Ok(())
    }

    /// Bytes of one window in memory (every tensor of [`Window`], f32).
    pub fn window_bytes(&self) -> usize {
        let (v, t) = (self.views, self.window);
        4 * (2 * v * t * J * 3 + v * t + t + 2 * t * J * 3 + v * 18 + 2)
    }
}

/// A standard normal draw (Box-Muller); shared with `calib::synth`.
pub(crate) fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.random_range(f64::MIN_POSITIVE..1.0);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

/// Uniform in [-eps, eps] (0 when eps is 0); shared with `calib::synth`.
pub(crate) fn sym(rng: &mut ChaCha8Rng, eps: f64) -> f64 {
    if eps > 0.0 {
        rng.random_range(-eps..=eps)
    } else {
        0.0
    }
}

/// World-to-camera rotation of a camera at `c` looking at the origin, Z up.
pub(crate) fn look_at(c: DVec3) -> DMat3 {
    let z = (-c).normalize(); // forward
    let x = z.cross(DVec3::Z).normalize(); // right (world up is -y in the image)
    let y = z.cross(x); // down
    DMat3::from_cols(x, y, z).transpose()
}

/// The cameras of one clip, for a subject of [`Subject::NOMINAL`] size.
pub fn draw_cameras(cfg: &RigConfig, rng: &mut ChaCha8Rng) -> Vec<Camera> {
    draw_cameras_for(cfg, &Subject::NOMINAL, rng)
}

/// The cameras of one clip whose subject is `subject` (used by the wide rig
/// only: the paper's is in units of the skeleton's extent).
pub fn draw_cameras_for(cfg: &RigConfig, subject: &Subject, rng: &mut ChaCha8Rng) -> Vec<Camera> {
    if let Some(s) = &cfg.studio {
        let mpu = subject.metres_per_unit;
        return s.rig_cameras(-subject.floor * mpu, mpu);
    }
    if let Some(w) = &cfg.wide {
        return cameras::draw_wide(cfg, w, subject, rng);
    }
    (0..cfg.views)
        .map(|v| {
            let az = 2.0 * std::f64::consts::PI * v as f64 / cfg.views as f64;
            let d = cfg.distance + sym(rng, cfg.distance_noise);
            let c = DVec3::new(d * az.cos(), d * az.sin(), cfg.height);
            let e = cfg.angle_noise_deg.to_radians();
            let (da, db, dg) = (sym(rng, e), sym(rng, e), sym(rng, e));
            let noise = DMat3::from_rotation_z(dg)
                * DMat3::from_rotation_y(db)
                * DMat3::from_rotation_x(da);
            let r = noise * look_at(c);
            let fx = cfg.focal * (1.0 + sym(rng, cfg.focal_noise));
            let fy = cfg.focal * (1.0 + sym(rng, cfg.focal_noise));
            let cx = cfg.image.0 * (0.5 + sym(rng, cfg.principal_noise));
            let cy = cfg.image.1 * (0.5 + sym(rng, cfg.principal_noise));
            Camera {
                fx,
                fy,
                cx,
                cy,
                r,
                t: -(r * c),
                size: cfg.image,
            }
        })
        .collect()
}

/// Root-centre at the mid-hips (the root joint is set to it) and scale each
/// frame by its largest extent: (normalised, metres), both [T][J].
pub fn normalise_3d(joints: &[[[f32; 3]; J]]) -> (Vec<[DVec3; J]>, Vec<[DVec3; J]>) {
    joints
        .iter()
        .map(|f| {
            let p: [DVec3; J] =
                std::array::from_fn(|j| DVec3::new(f[j][0] as f64, f[j][1] as f64, f[j][2] as f64));
            let root = (p[h36m::L_HIP] + p[h36m::R_HIP]) * 0.5;
            let mut m: [DVec3; J] = std::array::from_fn(|j| p[j] - root);
            m[h36m::PELVIS] = DVec3::ZERO;
            let (lo, hi) = m.iter().fold(
                (DVec3::splat(f64::MAX), DVec3::splat(f64::MIN)),
                |(lo, hi), q| (lo.min(*q), hi.max(*q)),
            );
            let s = (hi - lo).max_element().max(1e-9);
            (m.map(|q| q / s), m)
        })
        .unzip()
}

/// Normalise one view-frame of 2D keypoints in place: subtract the root (mid
/// hips, else the mean of the visible points) and divide by the larger side of
/// the visible points' bounding box. Confidence is untouched; zeros stay zeros.
pub fn normalise_2d(kp: &mut [[f32; 3]; J]) {
    let vis: Vec<usize> = (0..J).filter(|&j| kp[j][2] > 0.0).collect();
    if vis.is_empty() {
        return;
    }
    let (l, r) = (kp[h36m::L_HIP], kp[h36m::R_HIP]);
    let root = if l[2] > 0.0 && r[2] > 0.0 {
        [(l[0] + r[0]) * 0.5, (l[1] + r[1]) * 0.5]
    } else {
        let n = vis.len() as f32;
        [
            vis.iter().map(|&j| kp[j][0]).sum::<f32>() / n,
            vis.iter().map(|&j| kp[j][1]).sum::<f32>() / n,
        ]
    };
    let (mut lo, mut hi) = ([f32::MAX; 2], [f32::MIN; 2]);
    for &j in &vis {
        for c in 0..2 {
            lo[c] = lo[c].min(kp[j][c]);
            hi[c] = hi[c].max(kp[j][c]);
        }
    }
    let s = (hi[0] - lo[0]).max(hi[1] - lo[1]).max(1e-6);
    for &j in &vis {
        kp[j][0] = (kp[j][0] - root[0]) / s;
        kp[j][1] = (kp[j][1] - root[1]) / s;
    }
}

/// Everything the rig makes of one clip before windowing.
#[derive(Clone, Debug)]
pub struct RiggedClip {
    pub cameras: Vec<Camera>,
    /// [T][J] normalised world and metres.
    pub norm: Vec<[DVec3; J]>,
    pub metres: Vec<[DVec3; J]>,
    /// [V][T][J] noisy pixels with confidence (before masking) and the noise-free projections.
    pub px: Vec<Vec<[[f32; 3]; J]>>,
    pub px_clean: Vec<Vec<[[f32; 3]; J]>>,
    /// Noise level eps_v of each view.
    pub eps_view: Vec<f64>,
}

/// Rig one clip (its frames at `cfg.fps`) with the clip's own random stream.
///
/// # Errors
/// When the clip has no frames or a camera sees a joint behind it.
pub fn rig_clip(cfg: &RigConfig, m: &Motion3d, rng: &mut ChaCha8Rng) -> Result<RiggedClip> {
    if m.joints.is_empty() {
        return Err(Error::Invalid(format!("{}: no frames", m.name)));
    }
    let (mut norm, mut metres) = normalise_3d(&m.joints);
    if cfg.random_rotation {
        let rz = DMat3::from_rotation_z(rng.random_range(0.0..2.0 * std::f64::consts::PI));
        for f in norm.iter_mut().chain(metres.iter_mut()) {
            for p in f.iter_mut() {
                *p = rz * *p;
            }
        }
    }
    let subject = Subject::of(&norm, &metres);
    // A studio's cameras see the subject in metres, placed among them (its
    // root height per frame); the other rigs see the normalised world.
    let (cameras, placed) = match &cfg.studio {
        Some(s) => {
            let heights = studio::root_heights(&m.joints);
            let mean = heights.iter().sum::<f64>() / heights.len() as f64;
            let world = s.world_cameras();
            (
                s.rig_cameras(mean, subject.metres_per_unit),
                Some((s, world, heights)),
            )
        }
        None => (draw_cameras_for(cfg, &subject, rng), None),
    };
    let eps_view: Vec<f64> = (0..cfg.views)
        .map(|_| cfg.noise * (1.0 + sym(rng, cfg.noise_view_spread)))
        .collect();
    let mut px = Vec::with_capacity(cfg.views);
    let mut px_clean = Vec::with_capacity(cfg.views);
    for (v, cam) in cameras.iter().enumerate() {
        let mut clean_frames = Vec::with_capacity(norm.len());
        for (t, f) in norm.iter().enumerate() {
            let mut clean = [[0.0f32; 3]; J];
            let world = placed.as_ref().map(|(s, _, h)| s.place(&metres[t], h[t]));
            for j in 0..J {
                let (u, w, z) = match (&placed, &world) {
                    (Some((_, cams, _)), Some(p)) => cams[v].project(p[j]),
                    _ => cam.project(f[j]),
                };
                if z <= 1e-6 {
                    let why = match &cfg.studio {
                        Some(s) => format!("the subject stands too close to it in {}", s.source),
                        None => format!("distance {} too small?", cfg.distance),
                    };
                    return Err(Error::Invalid(format!(
                        "{}: frame {t}, joint {j} is behind camera {v} ({why})",
                        m.name
                    )));
                }
                clean[j] = [u as f32, w as f32, 1.0];
            }
            clean_frames.push(clean);
        }
        px.push(detector::detect(cfg, cam, &clean_frames, eps_view[v], rng));
        px_clean.push(clean_frames);
    }
    Ok(RiggedClip {
        cameras,
        norm,
        metres,
        px,
        px_clean,
        eps_view,
    })
}

/// Window starts for a clip of `n` frames: every `stride` frames while a whole
/// window fits; a clip shorter than a window gives one padded window at 0.
pub fn window_starts(n: usize, window: usize, stride: usize) -> Vec<usize> {
    if n <= window {
        return vec![0];
    }
    (0..=n - window).step_by(stride.max(1)).collect()
}

/// Cut one window, applying view dropout and flicker with `rng`.
pub fn make_window(
    cfg: &RigConfig,
    rc: &RiggedClip,
    clip: usize,
    start: usize,
    rng: &mut ChaCha8Rng,
) -> Window {
    let (v_n, t_n) = (cfg.views, cfg.window);
    let n = rc.norm.len();
    let mut mask = vec![0.0f32; v_n * t_n];
    let mut frame_weight = vec![0.0f32; t_n];
    let mut keep: Vec<bool> = (0..v_n)
        .map(|_| !rng.random_bool(cfg.view_drop.clamp(0.0, 1.0)))
        .collect();
    if !keep.iter().any(|&k| k) {
        let v = rng.random_range(0..v_n);
        keep[v] = true;
    }
    let mut x2d = vec![0.0f32; v_n * t_n * J * 3];
    let mut x2d_px = vec![0.0f32; v_n * t_n * J * 3];
    let mut target = vec![0.0f32; t_n * J * 3];
    let mut target_m = vec![0.0f32; t_n * J * 3];
    for t in 0..t_n {
        let src = start + t;
        let real = src < n;
        let s = src.min(n - 1); // padding repeats the last frame, with weight 0
        frame_weight[t] = real as u8 as f32;
        for j in 0..J {
            for c in 0..3 {
                target[(t * J + j) * 3 + c] = rc.norm[s][j][c] as f32;
                target_m[(t * J + j) * 3 + c] = rc.metres[s][j][c] as f32;
            }
        }
        for v in 0..v_n {
            let flick = rng.random_bool(cfg.flicker.clamp(0.0, 1.0));
            if !(real && keep[v] && !flick) {
                continue;
            }
            mask[v * t_n + t] = 1.0;
            let kp = rc.px[v][s];
            let mut nk = kp;
            normalise_2d(&mut nk);
            let base = (v * t_n + t) * J * 3;
            for j in 0..J {
                x2d[base + 3 * j..base + 3 * j + 3].copy_from_slice(&nk[j]);
                x2d_px[base + 3 * j..base + 3 * j + 3].copy_from_slice(&kp[j]);
            }
        }
    }
    let cameras = rc.cameras.iter().flat_map(|c| c.to_array()).collect();
    Window {
        x2d,
        x2d_px,
        mask,
        frame_weight,
        target,
        target_m,
        cameras,
        clip,
        start,
    }
}

/// Every window of a clip, deterministic in (`cfg.seed`, `clip`).
///
/// # Errors
/// As [`rig_clip`]; for an invalid configuration; when the clip's 2D would
/// take more than [`MAX_CLIP_RIG_BYTES`].
pub fn clip_windows(cfg: &RigConfig, m: &Motion3d, clip: usize) -> Result<Vec<Window>> {
    cfg.validate()?;
    let rig_bytes = m
        .joints
        .len()
        .saturating_mul(cfg.views)
        .saturating_mul(2 * J * 12);
    if rig_bytes > MAX_CLIP_RIG_BYTES {
        return Err(Error::Invalid(format!(
            "{}: {} frames seen by {} cameras need {} MiB of 2D; at most {} MiB per clip (split the clip)",
            m.name,
            m.joints.len(),
            cfg.views,
            rig_bytes >> 20,
            MAX_CLIP_RIG_BYTES >> 20
        )));
    }
    let mut rng =
        ChaCha8Rng::seed_from_u64(cfg.seed ^ (clip as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    let rc = rig_clip(cfg, m, &mut rng)?;
    Ok(window_starts(m.joints.len(), cfg.window, cfg.stride)
        .into_iter()
        .map(|s| make_window(cfg, &rc, clip, s, &mut rng))
        .collect())
}
