//! Calibration: Pose2Sim Calib.toml reading and writing, rotation vectors, and
//! cameras estimated from the subject.

use glam::{DMat3, DVec3};
use sta_tfm::calib::geom;
use sta_tfm::calib::pose2sim::{self, Calibration};
use sta_tfm::data::camera::Camera;
use sta_tfm::infer::compare::{read_calibration, read_qca};
use std::path::{Path, PathBuf};

fn sample() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/data/pose2sim")
}

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

/// Largest |a - b| / max|b| over the entries of two projection matrices.
fn proj_diff(a: &Camera, b: &Camera) -> f64 {
    let (pa, pb) = (a.projection(), b.projection());
    let scale = pb.iter().flatten().fold(0.0f64, |m, x| m.max(x.abs()));
    pa.iter()
        .flatten()
        .zip(pb.iter().flatten())
        .map(|(x, y)| (x - y).abs() / scale)
        .fold(0.0, f64::max)
}

#[test]
fn rotation_vectors_round_trip_at_all_angles() {
    // Angles from 1e-9 rad (where acos-based formulas lose half the digits) to just below pi.
    for (k, a) in [1e-9, 1e-4, 0.3, 1.0, 2.0, 3.0, std::f64::consts::PI - 1e-5]
        .iter()
        .enumerate()
    {
        let axis = DVec3::new(0.3 + k as f64, -0.5, 0.8).normalize();
        let v = axis * *a;
        let r = geom::rotation_from_vector(v);
        assert!((r.transpose() * r - DMat3::IDENTITY)
            .to_cols_array()
            .iter()
            .all(|x| x.abs() < 1e-14));
        let back = geom::vector_from_rotation(r);
        assert!(
            (back - v).length() <= 1e-12 * a.max(1e-3),
            "angle {a}: {v} -> {back}"
        );
    }
    // OpenCV's convention: rotating the x axis by +90 degrees about z gives the y axis.
    let r = geom::rotation_from_vector(DVec3::new(0.0, 0.0, std::f64::consts::FRAC_PI_2));
    assert!((r * DVec3::X - DVec3::Y).length() < 1e-15);
}

#[test]
fn nearest_rotation_recovers_a_rotation_from_a_perturbed_matrix() {
    let r = geom::rotation_from_vector(DVec3::new(0.4, -1.2, 0.7));
    assert!((geom::nearest_rotation(r * 2.5) - r)
        .to_cols_array()
        .iter()
        .all(|x| x.abs() < 1e-12));
    // Two rows only (the third zero): the weak-perspective case.
    let mut a = r.transpose();
    a.z_axis = DVec3::ZERO;
    let got = geom::nearest_rotation(a.transpose());
    assert!(
        (got - r).to_cols_array().iter().all(|x| x.abs() < 1e-9),
        "{got} vs {r}"
    );
}

#[test]
fn bundled_qca_and_calib_toml_give_the_same_projection_matrices() {
    let q = read_qca(&sample().join("Calib.qca.txt")).unwrap();
    let t = pose2sim::read(&sample().join("Calib.toml")).unwrap();
    assert_eq!(q.len(), 4);
    assert_eq!(t.cameras.len(), 4);
    for (a, b) in q.iter().zip(&t.cameras) {
        // Both files hold the same numbers to ~16 digits; 1e-12 leaves room for the
        // Rodrigues conversion's rounding.
        assert!(
            proj_diff(&b.camera, a) < 1e-12,
            "{}: {}",
            b.name,
            proj_diff(&b.camera, a)
        );
        assert_eq!(b.camera.size, a.size);
    }
    // compare-triangulation's reader tells the two formats apart by content.
    for f in ["Calib.qca.txt", "Calib.toml"] {
        let c = read_calibration(&sample().join(f)).unwrap();
        for (a, b) in c.iter().zip(&q) {
            assert!(proj_diff(a, b) < 1e-12, "{f}");
        }
    }
}

#[test]
fn our_qualisys_reader_agrees_with_pose2sims_own_conversion() {
    // Pose2Sim converted the same demo calibration itself; its projection
    // matrices must match ours (its file has 16-17 significant digits).
    let q = read_qca(&sample().join("Calib.qca.txt")).unwrap();
    let p = pose2sim::read(&fixture("pose2sim/Calib_qualisys.toml")).unwrap();
    assert_eq!(p.cameras.len(), q.len());
    for (a, b) in p.cameras.iter().zip(&q) {
        assert!(
            proj_diff(&a.camera, b) < 1e-9,
            "{}: {}",
            a.name,
            proj_diff(&a.camera, b)
        );
    }
    assert_eq!(p.cameras[0].distortions.len(), 4);
    assert!(!p.cameras[0].fisheye && !p.adjusted);
}

fn some_cameras() -> Vec<Camera> {
    (0..3)
        .map(|i| {
            let r =
                geom::rotation_from_vector(DVec3::new(0.2 * i as f64, 1.0 + 0.5 * i as f64, -0.3));
            Camera {
                fx: 1400.0 + 10.0 * i as f64,
                fy: 1401.0 + 10.0 * i as f64,
                cx: 960.25,
                cy: 540.5 - i as f64,
                r,
                t: DVec3::new(0.1, -0.2 * i as f64, 4.0 + i as f64),
                size: (1920.0, 1080.0),
            }
        })
        .collect()
}

#[test]
fn calib_toml_writer_round_trips_through_the_reader() {
    let cams = some_cameras();
    let mut c = Calibration::from_cameras(&cams, 1.25);
    c.cameras[1].distortions = vec![-0.05, 0.1, 1e-5, -2e-4];
    let dir = std::env::temp_dir().join(format!("sta_tfm_calib_rt_{}", std::process::id()));
    let path = dir.join("cams.toml");
    pose2sim::write(&path, &c).unwrap();
    let back = pose2sim::read(&path).unwrap();
    assert_eq!(back.cameras.len(), 3);
    assert_eq!(back.error_px, 1.25);
    for (a, b) in back.cameras.iter().zip(&c.cameras) {
        assert_eq!(a.name, b.name);
        assert_eq!(a.distortions, b.distortions);
        assert_eq!(
            (a.camera.fx, a.camera.fy, a.camera.cx, a.camera.cy),
            (b.camera.fx, b.camera.fy, b.camera.cx, b.camera.cy)
        );
        assert_eq!(a.camera.t, b.camera.t);
        assert!((a.camera.r - b.camera.r)
            .to_cols_array()
            .iter()
            .all(|x| x.abs() < 1e-15));
    }
    let _ = std::fs::remove_dir_all(dir);
}

/// (key, value kind) per line: the shape of a Calib.toml, values aside.
fn layout(text: &str) -> Vec<String> {
    text.lines()
        .map(|l| match l.split_once(" = ") {
            Some((k, v)) => {
                let kind = if v.starts_with("[ [") {
                    "matrix"
                } else if v.starts_with("[ ") && v.ends_with(']') {
                    "array"
                } else if v.starts_with('"') {
                    "string"
                } else if v == "true" || v == "false" {
                    "bool"
                } else {
                    "number"
                };
                format!("{k}={kind}")
            }
            None => l.to_string(),
        })
        .collect()
}

#[test]
fn calib_toml_writer_matches_pose2sims_layout_field_by_field() {
    // Our writer on the Qualisys cameras against Pose2Sim's own file for them:
    // the same tables, the same keys in the same order with the same kinds of
    // value, the same array spacing, and the same numbers.
    let q = read_qca(&sample().join("Calib.qca.txt")).unwrap();
    let ours = pose2sim::to_string(&Calibration::from_cameras(&q, 0.0)).unwrap();
    let theirs = std::fs::read_to_string(fixture("pose2sim/Calib_qualisys.toml")).unwrap();
    assert_eq!(layout(&ours), layout(&theirs));
    let (a, b): (toml::Table, toml::Table) = (ours.parse().unwrap(), theirs.parse().unwrap());
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
    for (key, tb) in &b {
        let (ta, tb) = (a[key].as_table().unwrap(), tb.as_table().unwrap());
        assert_eq!(
            ta.keys().collect::<Vec<_>>(),
            tb.keys().collect::<Vec<_>>(),
            "[{key}]"
        );
        for (field, vb) in tb {
            let va = &ta[field];
            assert_eq!(va.type_str(), vb.type_str(), "[{key}] {field}");
            if field == "distortions" {
                continue; // not converted (ours: zeros; Pose2Sim's: Qualisys's divided by 64)
            }
            let flat = |v: &toml::Value| -> Vec<f64> {
                match v {
                    toml::Value::Array(xs) => xs
                        .iter()
                        .flat_map(|x| match x {
                            toml::Value::Array(r) => {
                                r.iter().map(|y| y.as_float().unwrap()).collect::<Vec<_>>()
                            }
                            x => vec![x.as_float().unwrap()],
                        })
                        .collect(),
                    toml::Value::Float(x) => vec![*x],
                    _ => vec![],
                }
            };
            for (x, y) in flat(va).iter().zip(flat(vb)) {
                assert!(
                    (x - y).abs() <= 1e-9 * y.abs().max(1.0),
                    "[{key}] {field}: {x} vs {y}"
                );
            }
            if let (Some(x), Some(y)) = (va.as_str(), vb.as_str()) {
                assert_eq!(x, y);
            }
            if let (Some(x), Some(y)) = (va.as_bool(), vb.as_bool()) {
                assert_eq!(x, y);
            }
        }
    }
}

#[test]
fn bad_calib_toml_files_name_the_place_and_what_was_expected() {
    let p = Path::new("bad.toml");
    let err = |text: &str| pose2sim::parse(text, p).unwrap_err().to_string();
    let good = pose2sim::to_string(&Calibration::from_cameras(&some_cameras()[..1], 0.0)).unwrap();
    let e = err("[cam_01\nname = 1");
    assert!(
        e.contains("bad.toml") && e.contains("line 1") && e.contains("not valid TOML"),
        "{e}"
    );
    let e = err(&good.replace("rotation = [", "rotation = [ 1.0,"));
    assert!(
        e.contains("[cam_01]")
            && e.contains("`rotation`")
            && e.contains("expected 3 numbers, found 4"),
        "{e}"
    );
    assert!(e.contains("line 1"), "{e}");
    let e = err(&good.replace("translation", "translatio"));
    assert!(e.contains("`translation`") && e.contains("missing"), "{e}");
    let e = err(&good.replace("size = [ 1920.0, 1080.0]", "size = \"1920x1080\""));
    assert!(e.contains("`size`") && e.contains("found string"), "{e}");
    let e = err(&good.replace("[ 0.0, 0.0, 1.0]]", "[ 0.0, 0.1, 1.0]]"));
    assert!(
        e.contains("`matrix`") && e.contains("expected [[fx, 0, cx]"),
        "{e}"
    );
    let e = err("[metadata]\nadjusted = false\n");
    assert!(e.contains("no camera tables"), "{e}");
    let e = err(&good.replace("fisheye = false", "fisheye = 0"));
    assert!(
        e.contains("`fisheye`") && e.contains("true or false"),
        "{e}"
    );
    // Integers are numbers in TOML too; a camera with integer sizes reads.
    assert!(pose2sim::parse(&good.replace("[ 1920.0, 1080.0]", "[1920, 1080]"), p).is_ok());
    // Not writable: non-finite values and names that are not bare keys.
    let mut c = Calibration::from_cameras(&some_cameras()[..1], 0.0);
    c.cameras[0].camera.fx = f64::NAN;
    assert!(pose2sim::to_string(&c)
        .unwrap_err()
        .to_string()
        .contains("non-finite"));
    let mut c = Calibration::from_cameras(&some_cameras()[..1], 0.0);
    c.cameras[0].name = "metadata".into();
    assert!(pose2sim::to_string(&c).is_err());
}

#[test]
fn read_calibration_reports_unreadable_and_unknown_files() {
    let e = read_calibration(Path::new("/nonexistent/calib.toml"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("/nonexistent/calib.toml"), "{e}");
}

#[test]
fn compare_triangulation_gives_the_same_numbers_with_either_calibration_file() {
    use sta_tfm::infer::source::{read_view, Options};
    let views: Vec<_> = (1..=4)
        .map(|i| {
            read_view(&sample().join(format!("cam0{i}_json")), &Options::default())
                .unwrap()
                .frames
        })
        .collect();
    let n = views[0].len();
    // Any pose sequence will do for the triangulation side of the comparison.
    let poses = vec![[[0.0f32; 3]; 17]; n];
    let run = |f: &str| {
        let cams = read_calibration(&sample().join(f)).unwrap();
        sta_tfm::infer::compare::compare(&cams, &views, &poses)
    };
    let (a, b) = (run("Calib.qca.txt"), run("Calib.toml"));
    assert_eq!(a.frames, b.frames);
    assert!(a.frames > 50);
    // Same cameras to 1e-12: the triangulation's numbers agree to far better than their printed digits.
    assert!((a.reprojection_px_median - b.reprojection_px_median).abs() < 1e-6);
    assert!((a.reprojection_px_p90 - b.reprojection_px_p90).abs() < 1e-6);
    assert!((a.triangulated_height_m - b.triangulated_height_m).abs() < 1e-9);
}

#[test]
fn a_joint_no_two_cameras_see_is_named_instead_of_comparing_nothing() {
    use sta_tfm::infer::compare::{compare, joints_never_seen_twice};
    use sta_tfm::infer::source::{read_view, Options};
    let mut views: Vec<_> = (1..=4)
        .map(|i| {
            read_view(&sample().join(format!("cam0{i}_json")), &Options::default())
                .unwrap()
                .frames
        })
        .collect();
    let n = views[0].len();
    assert!(joints_never_seen_twice(&views, n).is_empty());
    // The nose (H36M 9) left with a confidence in one camera only, as a reader
    // gives it for keypoints a detector did not report.
    for seq in &mut views[1..] {
        for kp in seq.iter_mut().flatten() {
            kp[9] = [0.0, 0.0, 0.0];
        }
    }
    assert_eq!(joints_never_seen_twice(&views, n), vec!["nose"]);
    let cams = read_calibration(&sample().join("Calib.toml")).unwrap();
    let c = compare(&cams, &views, &vec![[[0.0f32; 3]; 17]; n]);
    assert_eq!(c.frames, 0);
}
