//! `synth --rig calib:FILE`: the rig of a real studio's cameras (`data::rig::studio`).

use glam::{DMat3, DVec3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sta_tfm::data::camera::Camera;
use sta_tfm::data::motion::{self, LoadOptions, Motion3d};
use sta_tfm::data::rig::{self, studio, DetectorErrors, RigChoice, RigConfig, StudioRig};
use sta_tfm::data::skeleton::{h36m, J};
use sta_tfm::infer::compare::read_calibration;
use std::path::{Path, PathBuf};

fn sample_calib(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("examples/data/pose2sim")
        .join(name)
}

/// The first 12 frames of a fixture walk at 30 fps.
fn walk() -> Motion3d {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/mocap/02_01.amc");
    let mut m = motion::resample(
        &motion::load_file(&p, &LoadOptions::default()).unwrap(),
        30.0,
    )
    .unwrap();
    m.joints.truncate(12);
    m
}

#[test]
fn a_studio_rig_projects_through_the_calibrations_own_cameras() {
    for file in ["Calib.qca.txt", "Calib.toml"] {
        let path = sample_calib(file);
        let cfg = RigConfig {
            noise: 0.0,
            kp_drop: (0, 0),
            detector: DetectorErrors::default(),
            ..RigChoice::parse(&format!("calib:{}", path.display()))
                .unwrap()
                .config(&read_calibration)
                .unwrap()
        };
        cfg.validate().unwrap();
        let s = cfg.studio.clone().unwrap();
        // The bundled sample's Qualisys world is Z up; its cameras stand about 3.1-3.6 m from the subject point.
        assert_eq!(s.up, [0.0, 0.0, 1.0], "{file}");
        let m = walk();
        let rc = rig::rig_clip(&cfg, &m, &mut ChaCha8Rng::seed_from_u64(3)).unwrap();
        // The calibration as compare-triangulation reads it.
        let cams = read_calibration(&path).unwrap();
        assert_eq!(cams.len(), cfg.views);
        let heights = studio::root_heights(&m.joints);
        let mean = heights.iter().sum::<f64>() / heights.len() as f64;
        let mpu = rig::Subject::of(&rc.norm, &rc.metres).metres_per_unit;
        let mut worst = 0.0f64;
        for (t, f) in rc.metres.iter().enumerate() {
            let placed = s.place(f, heights[t]);
            // The root stands on the subject point's vertical, its own height above the floor.
            let root = placed[h36m::PELVIS] - s.subject_point();
            assert!(
                (root - DVec3::Z * heights[t]).length() < 1e-12,
                "{file} frame {t}: root {root}"
            );
            for (v, cam) in cams.iter().enumerate() {
                for j in 0..J {
                    let (u, w, _) = cam.project(placed[j]);
                    let got = rc.px_clean[v][t][j];
                    // The pixels are stored as f32: 1e-6 px beyond the rounding of the value.
                    for (a, b) in [(got[0], u), (got[1], w)] {
                        let tol = 1e-6 + f64::from(b as f32 - (b as f32).next_down()) / 2.0;
                        worst = worst.max((f64::from(a) - b).abs() - tol);
                    }
                    // The window's cameras (the rig's world: Z up, origin at the mean root,
                    // units of the clip's extent) give the same pixels, in f64, to 1e-6 px.
                    let y = (f[j] + DVec3::Z * (heights[t] - mean)) / mpu;
                    let (u2, w2, _) = rc.cameras[v].project(y);
                    assert!(
                        (u2 - u).abs() < 1e-6 && (w2 - w).abs() < 1e-6,
                        "{file} view {v} frame {t} joint {j}: {u2},{w2} vs {u},{w}"
                    );
                }
            }
        }
        assert!(worst <= 0.0, "{file}: {worst} px beyond the tolerance");
    }
}

/// A camera at `c` looking at `target` in a Z-up world, image up along +Z.
fn looking_at(c: DVec3, target: DVec3) -> Camera {
    let z = (target - c).normalize();
    let x = z.cross(DVec3::Z).normalize();
    let y = z.cross(x);
    let r = DMat3::from_cols(x, y, z).transpose();
    Camera {
        fx: 1500.0,
        fy: 1500.0,
        cx: 960.0,
        cy: 540.0,
        r,
        t: -(r * c),
        size: (1920.0, 1080.0),
    }
}

#[test]
fn the_subject_point_of_a_camera_ring_is_its_centre_whichever_axis_is_up() {
    // Five cameras 2.2 m high on an irregular ring of radius 3.5 m about (1, -2),
    // aimed at a point 1 m above the floor there.
    let centre = DVec3::new(1.0, -2.0, 0.0);
    let ring: Vec<Camera> = [10.0f64, 80.0, 150.0, 230.0, 300.0]
        .iter()
        .map(|a| {
            let a = a.to_radians();
            let c = centre + DVec3::new(3.5 * a.cos(), 3.5 * a.sin(), 2.2);
            looking_at(c, centre + DVec3::Z)
        })
        .collect();
    let s = StudioRig::from_cameras(&ring, "ring").unwrap();
    assert_eq!(s.up, [0.0, 0.0, 1.0]);
    // The axes all pass through (1, -2, 1): exact up to rounding.
    assert!(
        (s.subject_point() - centre).length() < 1e-9,
        "{}",
        s.subject_point()
    );
    // The same studio in a Y-up world (x' = x, y' = z, z' = -y).
    let q = DMat3::from_cols(DVec3::X, -DVec3::Z, DVec3::Y);
    let turned: Vec<Camera> = ring
        .iter()
        .map(|c| Camera {
            r: c.r * q.transpose(),
            ..*c
        })
        .collect();
    let sy = StudioRig::from_cameras(&turned, "ring, Y up").unwrap();
    assert_eq!(sy.up, [0.0, 1.0, 0.0]);
    assert!((sy.subject_point() - q * centre).length() < 1e-9);
    // Both place a subject the same way relative to the cameras (the Y-up world's
    // horizontal axes are the Z-up world's turned by q): every camera sees every
    // joint at the same pixel, to 1e-6 px.
    let pose: [DVec3; J] =
        std::array::from_fn(|j| DVec3::new(0.1 * j as f64, -0.05, 0.03 * j as f64));
    let (a, b) = (s.place(&pose, 0.95), sy.place(&pose, 0.95));
    for (c, cy) in s.world_cameras().iter().zip(sy.world_cameras()) {
        for j in 0..J {
            let (p, py) = (c.project(a[j]), cy.project(b[j]));
            assert!(
                (p.0 - py.0).abs() < 1e-6 && (p.1 - py.1).abs() < 1e-6,
                "joint {j}: {p:?} vs {py:?}"
            );
        }
    }
}

#[test]
fn bad_calibrations_are_refused_naming_the_file() {
    let dir = std::env::temp_dir().join(format!("sta-tfm-studio-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let not_calib = dir.join("notes.txt");
    std::fs::write(&not_calib, "these are not cameras\n").unwrap();
    let no_cams = dir.join("Calib.toml");
    std::fs::write(&no_cams, "[metadata]\nadjusted = false\nerror = 0.0\n").unwrap();
    for (f, what) in [(&not_calib, "not valid TOML"), (&no_cams, "no camera")] {
        let e = RigChoice::Calib(f.clone())
            .config(&read_calibration)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(&f.display().to_string()) && e.contains(what),
            "{e}"
        );
    }
    let missing = RigChoice::Calib(dir.join("absent.qca.txt"))
        .config(&read_calibration)
        .unwrap_err();
    assert!(missing.to_string().contains("absent.qca.txt"), "{missing}");
    std::fs::remove_dir_all(&dir).unwrap();
    // One camera pins no subject point.
    let one = [looking_at(DVec3::new(3.0, 0.0, 2.0), DVec3::Z)];
    let e = StudioRig::from_cameras(&one, "one.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("one.toml") && e.contains("do not meet"), "{e}");
    // --views must be the file's count.
    let mut cfg = RigChoice::parse(&format!("calib:{}", sample_calib("Calib.toml").display()))
        .unwrap()
        .config(&read_calibration)
        .unwrap();
    cfg.views = 3;
    let e = cfg.validate().unwrap_err().to_string();
    assert!(e.contains("Calib.toml has 4 cameras"), "{e}");
    assert!(RigChoice::parse("calib:").is_err());
    assert_eq!(
        RigChoice::parse("wide").unwrap(),
        RigChoice::Preset(rig::RigPreset::Wide)
    );
}
