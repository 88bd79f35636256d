//! Synthetic calibration scenes shared by the calibration tests: CMU 02_01 seen
//! by the rig's cameras (`calib::synth`), exact or with errors added per test.

use glam::DVec3;
use sta_tfm::calib::synth::{scene, Scene, SceneOptions};
use sta_tfm::calib::CalibOptions;
use sta_tfm::data::motion::{self, LoadOptions, Motion3d};
use sta_tfm::data::rig::RigConfig;
use sta_tfm::data::skeleton::J;
use sta_tfm::eval::procrustes;
use std::path::Path;
use std::sync::OnceLock;

/// CMU 02_01 (a walk, 2.9 s) at 20 fps: 57 frames keep each solve well under a
/// second. Loaded once per test binary.
pub fn walk() -> &'static Motion3d {
    static WALK: OnceLock<Motion3d> = OnceLock::new();
    WALK.get_or_init(|| {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/mocap/02_01.bvh");
        motion::resample(
            &motion::load_file(&p, &LoadOptions::default()).unwrap(),
            20.0,
        )
        .unwrap()
    })
}

/// Frames of [`walk`].
pub fn walk_frames() -> usize {
    walk().joints.len()
}

/// The rig's cameras with no noise of any kind: centred principal points, no
/// 2D noise, nothing dropped, seed 3.
pub fn exact_options() -> SceneOptions {
    SceneOptions {
        rig: RigConfig {
            noise: 0.0,
            kp_drop: (0, 0),
            principal_noise: 0.0,
            flicker: 0.0,
            seed: 3,
            ..RigConfig::default()
        },
        ..SceneOptions::default()
    }
}

/// The walk seen under `o`.
pub fn walk_scene(o: &SceneOptions) -> Scene {
    scene(walk(), o).unwrap()
}

/// The walk seen under [`exact_options`].
pub fn exact_scene() -> Scene {
    walk_scene(&exact_options())
}

/// Calibration options for a scene: its image size, the defaults otherwise.
pub fn options(s: &Scene) -> CalibOptions {
    CalibOptions {
        image_size: Some(s.cameras[0].size),
        ..CalibOptions::default()
    }
}

/// [`options`] without the focal tie (`focal_sigma` 0): the tie is a prior, so
/// exact cameras of different focal lengths (the rig draws them +-5%) come back
/// off by up to 0.25% with it; the solver's exactness is checked without it,
/// the tie in tests of its own.
pub fn untied_options(s: &Scene) -> CalibOptions {
    CalibOptions {
        focal_sigma: 0.0,
        ..options(s)
    }
}

/// Mean joint distance (m) of the refined poses to the truth after one
/// similarity alignment over the whole clip (the world's gauge is arbitrary).
pub fn pose_error(s: &Scene, poses: &[Option<[DVec3; J]>]) -> f64 {
    let (mut est, mut gt) = (Vec::new(), Vec::new());
    for (p, g) in poses.iter().zip(&s.joints) {
        if let Some(p) = p {
            est.extend_from_slice(p);
            gt.extend_from_slice(g);
        }
    }
    let a = procrustes::align(&est, &gt);
    a.iter()
        .zip(&gt)
        .map(|(x, y)| (*x - *y).length())
        .sum::<f64>()
        / gt.len() as f64
}
