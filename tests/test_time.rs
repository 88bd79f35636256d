//! Test-time flip (`model::test_time`): a flipped view is the mirrored subject seen
//! by the mirrored rig, whose anchored frame is the original one reflected in Y;
//! and averaging with the reflected-back answer makes any model mirror-equivariant
//! (exactly for anchored and monocular models, up to a turn about Z for yaw-free ones).

mod common;

use glam::{DMat3, DVec3};
use sta_tfm::data::camera::Camera;
use sta_tfm::data::rig::{self, normalise_2d, RigConfig};
use sta_tfm::data::skeleton::J;
use sta_tfm::model::batch::{best_yaw, to_anchored_frame, turn_about_z, Input, TargetYaw};
use sta_tfm::model::test_time::{mirror_keypoints, mirror_pose, predict, TestTime};
use sta_tfm::model::{LoadedModel, ViewSlots};
use sta_tfm::Device;

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(p, q)| (p - q).abs())
        .fold(0.0, f32::max)
}

/// Normalised 2D ([J, 3], confidence 1) of one root-centred pose frame ([J, 3]) seen by `cam`.
fn view_of(cam: &Camera, pose: &[f32]) -> Vec<f32> {
    let mut kp = [[0.0f32; 3]; J];
    for (j, k) in kp.iter_mut().enumerate() {
        let p = DVec3::new(
            pose[3 * j] as f64,
            pose[3 * j + 1] as f64,
            pose[3 * j + 2] as f64,
        );
        let (u, v, _) = cam.project(p);
        *k = [u as f32, v as f32, 1.0];
    }
    normalise_2d(&mut kp);
    kp.iter().flatten().copied().collect()
}

#[test]
fn a_flipped_view_is_the_mirrored_subject_seen_by_the_mirrored_rig() {
    let m = &common::walk_clips(1, 0, 60)[0];
    let w = rig::clip_windows(&RigConfig::wide(), m, 0)
        .unwrap()
        .remove(0);
    let views = w.cameras.len() / 18;
    // The world reflected in its XZ plane (Y negated), left and right swapped.
    let reflect = DMat3::from_diagonal(DVec3::new(1.0, -1.0, 1.0));
    let turn_x = DMat3::from_diagonal(DVec3::new(-1.0, 1.0, 1.0));
    let mirrored_pose = mirror_pose(&w.target, 1);
    let mut mirrored = w.clone();
    for v in 0..views {
        let cam = Camera::from_array(&w.cameras[v * 18..(v + 1) * 18]);
        // The reflected camera with its x axis turned back: proper, upright, right-handed.
        let m_cam = Camera {
            r: turn_x * cam.r * reflect,
            t: turn_x * cam.t,
            ..cam
        };
        // (The rig's cameras are stored in f32: rotations orthonormal to about 1e-7.)
        assert!((m_cam.r.determinant() - cam.r.determinant()).abs() < 1e-9);
        assert!((cam.r.determinant() - 1.0).abs() < 1e-5);
        let (c, mc) = (cam.centre(), m_cam.centre());
        assert!(
            (mc - reflect * c).length() < 1e-9 * c.length().max(1.0),
            "{c} -> {mc}"
        );
        // Its image x axis stays as level as the original's (no roll from the flip).
        assert!((m_cam.r.row(0).z.abs() - cam.r.row(0).z.abs()).abs() < 1e-12);
        mirrored.cameras[v * 18..(v + 1) * 18].copy_from_slice(&m_cam.to_array());
        for t in 0..w.target.len() / (J * 3) {
            let frame = t * J * 3..(t + 1) * J * 3;
            let flipped = mirror_keypoints(&view_of(&cam, &w.target[frame.clone()]));
            let seen = view_of(&m_cam, &mirrored_pose[frame]);
            // f32 projection and normalisation of coordinates of order 1.
            let d = max_diff(&flipped, &seen);
            assert!(d < 1e-4, "view {v} frame {t}: {d}");
        }
    }
    // In the anchored frame (the first camera on +X) the mirrored subject is the
    // original reflected in Y: what `predict` undoes on a multi-view answer.
    let d = max_diff(
        &to_anchored_frame(&mirrored_pose, &mirrored),
        &mirror_pose(&to_anchored_frame(&w.target, &w), 1),
    );
    assert!(d < 1e-5, "{d}");
    // Both mirrors are involutions.
    let x: Vec<f32> = common::f32s(&common::rand_vec(5, 4 * J * 3, -1.0, 1.0));
    assert_eq!(mirror_keypoints(&mirror_keypoints(&x)), x);
    assert_eq!(mirror_pose(&mirror_pose(&x, 0), 0), x);
    assert_eq!(mirror_pose(&mirror_pose(&x, 1), 1), x);
}

const V: usize = 4;
const T: usize = 9;

fn input(views: usize, seed: u64) -> Input {
    let mut x = common::f32s(&common::rand_vec(seed, 2 * views * T * J * 3, -1.0, 1.0));
    for c in x.iter_mut().skip(2).step_by(3) {
        *c = 0.65 + 0.35 * *c;
    }
    Input {
        n: 2,
        views,
        frames: T,
        x,
        mask: vec![1.0; 2 * views * T],
    }
}

fn mirrored(i: &Input) -> Input {
    Input {
        x: mirror_keypoints(&i.x),
        ..i.clone()
    }
}

/// (equivariance error with flip, the same without) for `m` on a random input, each
/// relative to the largest output coordinate.
fn equivariance(m: &LoadedModel, views: usize, yaw: TargetYaw, axis: usize) -> (f32, f32) {
    let x = input(views, 11);
    let err = |tt: TestTime| {
        let y = predict(m, &x, yaw, tt).unwrap();
        let scale = y.iter().fold(0.0f32, |a, v| a.max(v.abs()));
        assert!(scale > 0.0);
        let back = mirror_pose(&predict(m, &mirrored(&x), yaw, tt).unwrap(), axis);
        // A yaw-free answer is compared after its best turn about Z, window by window.
        let row = T * J * 3;
        y.chunks(row)
            .zip(back.chunks(row))
            .map(|(a, b)| {
                let b = match yaw {
                    TargetYaw::Free => turn_about_z(b, best_yaw(a, b, &[1.0; T])),
                    TargetYaw::Anchored => b.to_vec(),
                };
                max_diff(a, &b) / scale
            })
            .fold(0.0, f32::max)
    };
    (err(TestTime::Flip), err(TestTime::Plain))
}

#[test]
fn flip_averaging_makes_every_kind_of_model_mirror_equivariant() {
    let dev = Device::Cpu;
    // Per-slot STA-TFM (anchored: Y reflected), the monocular DSTformer (its camera's
    // frame: X reflected), shared slots with a yaw-free answer (up to a turn about Z).
    let per_slot = LoadedModel::init("sta-tfm", "tiny", &dev, 3).unwrap();
    let mono = LoadedModel::init("dstformer", "tiny", &dev, 3).unwrap();
    let shared = {
        use sta_tfm::model::{ModelConfig, StaTfmConfig};
        use sta_tfm::nn::{Builder, ParamStore};
        let cfg = StaTfmConfig {
            view_slots: ViewSlots::Shared,
            ..StaTfmConfig::tiny()
        };
        let mut store = ParamStore::new();
        let model = cfg.build(&mut Builder::new(&mut store, &dev, 3)).unwrap();
        LoadedModel { model, store }
    };
    for (name, m, views, yaw, axis) in [
        ("per-slot sta-tfm", &per_slot, V, TargetYaw::Anchored, 1),
        ("dstformer", &mono, 1, TargetYaw::Anchored, 0),
        ("shared-slot sta-tfm", &shared, V, TargetYaw::Free, 1),
    ] {
        let (flip, plain) = equivariance(m, views, yaw, axis);
        // Exact in arithmetic; f32 sums of two passes (and a turn about Z): relative 1e-4.
        assert!(flip < 1e-4, "{name}: flip {flip}");
        // The check can fail: a random model alone is far from mirror-equivariant.
        assert!(plain > 1e-2, "{name}: plain {plain}");
        eprintln!("{name}: relative equivariance error {flip:.1e} with flip, {plain:.1e} plain");
    }
}
