//! Cameras from the subject: the solver on synthetic scenes with known
//! answers, the gauge, streaming, and the estimated cameras through Calib.toml.

mod common;

use common::calib::{
    exact_options, exact_scene, options, pose_error, untied_options, walk_frames, walk_scene,
};
use glam::{DMat3, DVec3};
use sta_tfm::calib::gauge::{self, Up};
use sta_tfm::calib::metrics::camera_errors;
use sta_tfm::calib::pose2sim::{self, Calibration};
use sta_tfm::calib::synth::SceneOptions;
use sta_tfm::calib::{calibrate, pnp, swap_sides, StreamingRefiner};
use sta_tfm::data::skeleton::{h36m, height_proxy, J};
use sta_tfm::eval::procrustes;

#[test]
fn exact_data_gives_the_exact_cameras_and_poses() {
    let s = exact_scene();
    let c = calibrate(&s.views, &s.lift, &untied_options(&s)).unwrap();
    // Noise-free projections of a lift that is the true pose: the solution is
    // exact, so what is left is the solver's convergence (its stopping rule is
    // a relative cost decrease of 1e-9), far below these bounds.
    for (v, e) in camera_errors(&c.cameras, &s.cameras, s.subject_centre())
        .iter()
        .enumerate()
    {
        assert!(
            e.rotation_deg < 1e-3 && e.centre_pct < 1e-3 && e.focal_pct.abs() < 1e-3,
            "camera {v}: {e:?}"
        );
    }
    assert!(
        c.reprojection_px.iter().all(|e| *e < 1e-3),
        "{:?}",
        c.reprojection_px
    );
    assert!(c.swapped.iter().all(|&k| k == 0), "{:?}", c.swapped);
    assert!(c.poses.iter().all(|p| p.is_some()));
    assert!(
        pose_error(&s, &c.poses) < 1e-5,
        "{}",
        pose_error(&s, &c.poses)
    );
}

#[test]
fn outliers_and_swapped_views_are_tolerated() {
    let mut o = exact_options();
    o.rig.noise = 0.005;
    o.rig.kp_drop = (0, 1);
    o.outliers = 0.05;
    o.lift_noise = 0.02;
    let n = walk_frames();
    // View 2 swapped throughout, view 0 over a run of a third of the clip.
    o.swap_runs = vec![(2, 0, n), (0, n / 3, n / 3)];
    let s = walk_scene(&o);
    let c = calibrate(&s.views, &s.lift, &options(&s)).unwrap();
    // The done-when targets at 1% noise (rotation <= 2 deg, centre <= 5% of the
    // distance) must hold with these errors on top; focal within 5%.
    for (v, e) in camera_errors(&c.cameras, &s.cameras, s.subject_centre())
        .iter()
        .enumerate()
    {
        assert!(
            e.rotation_deg <= 2.0 && e.centre_pct <= 5.0 && e.focal_pct.abs() <= 5.0,
            "camera {v}: {e:?}"
        );
    }
    // The labellings found: all of view 2, the run of view 0, almost nothing else
    // (a few frames may go either way where the pose is nearly symmetric).
    assert!(c.swapped[2] >= n * 9 / 10, "{:?}", c.swapped);
    assert!(
        (c.swapped[0] as i64 - (n / 3) as i64).abs() <= (n / 10) as i64,
        "{:?}",
        c.swapped
    );
    assert!(
        c.swapped[1] <= n / 10 && c.swapped[3] <= n / 10,
        "{:?}",
        c.swapped
    );
    // Refined joints: 0.5% 2D noise at 4-5 m is about 1 cm; 3 cm leaves room for the
    // outliers and the frames where only the prior holds a joint.
    assert!(
        pose_error(&s, &c.poses) < 0.03,
        "{}",
        pose_error(&s, &c.poses)
    );
}

#[test]
fn exact_data_with_the_principal_points_given_gives_the_exact_cameras() {
    // The rig's principal points, up to 2% of the image off its centre; given,
    // the solution is exact again (taken at the centre instead, a camera is
    // off by about the angle the offset subtends: 1.6 degrees for 38 px at 1400 px).
    let mut o = exact_options();
    o.rig.principal_noise = 0.02;
    let s = walk_scene(&o);
    let off = s
        .cameras
        .iter()
        .map(|c| {
            (c.cx - 0.5 * c.size.0)
                .abs()
                .max((c.cy - 0.5 * c.size.1).abs())
        })
        .fold(0.0, f64::max);
    assert!(
        off > 10.0,
        "the scene's principal points are {off} px off at most"
    );
    let mut opts = untied_options(&s);
    opts.principal_points = Some(s.cameras.iter().map(|c| (c.cx, c.cy)).collect());
    let c = calibrate(&s.views, &s.lift, &opts).unwrap();
    // As in exact_data_gives_the_exact_cameras_and_poses: the solver's convergence only.
    for (v, e) in camera_errors(&c.cameras, &s.cameras, s.subject_centre())
        .iter()
        .enumerate()
    {
        assert!(
            e.rotation_deg < 1e-3 && e.centre_pct < 1e-3 && e.focal_pct.abs() < 1e-3,
            "camera {v}: {e:?}"
        );
        assert_eq!(
            (c.cameras[v].cx, c.cameras[v].cy),
            (s.cameras[v].cx, s.cameras[v].cy)
        );
    }
    opts.principal_points = Some(vec![(960.0, 540.0); 3]);
    let e = calibrate(&s.views, &s.lift, &opts).unwrap_err().to_string();
    assert!(e.contains("3 principal points given for 4 views"), "{e}");
}

/// The worst (centre %, |focal| %) over the cameras of one calibration.
fn worst_errors(
    s: &sta_tfm::calib::synth::Scene,
    opts: &sta_tfm::calib::CalibOptions,
) -> (f64, f64) {
    let c = calibrate(&s.views, &s.lift, opts).unwrap();
    camera_errors(&c.cameras, &s.cameras, s.subject_centre())
        .iter()
        .fold((0.0, 0.0), |(a, b), e| {
            (f64::max(a, e.centre_pct), f64::max(b, e.focal_pct.abs()))
        })
}

#[test]
fn the_focal_tie_holds_the_focal_length_distance_valley() {
    // 1% noise correlated over frames (the rig's detector-like noise scales and
    // jitter; no swaps, no outliers), a lift with 2% noise, the true principal
    // points given: what is left is the focal length / distance valley of the
    // views that see little change of depth. Seeds 3 and 4 are scenes where it
    // shows: untied, some camera's focal length is over 6% off (measured 6.8%
    // and 8.9%; centres 3.7% and 4.8%), which is this test's control. Tied
    // (the default, 0.03) every camera's focal length comes back within 3% and
    // its centre within 2% (measured at most 1.5% and 0.8%; the bounds leave a
    // factor of two for other platforms' rounding and solver paths).
    for seed in [3, 4] {
        let mut o = exact_options();
        o.rig.noise = 0.01;
        o.rig.seed = seed;
        o.rig.principal_noise = 0.02;
        o.lift_noise = 0.02;
        o.rig.detector = sta_tfm::data::rig::DetectorErrors {
            swap_rate: 0.0,
            outlier_rate: 0.0,
            ..sta_tfm::data::rig::DetectorErrors::measured()
        };
        let s = walk_scene(&o);
        let given = Some(s.cameras.iter().map(|c| (c.cx, c.cy)).collect());
        let mut opts = untied_options(&s);
        opts.principal_points = given;
        let (_, focal) = worst_errors(&s, &opts);
        assert!(
            focal > 6.0,
            "seed {seed}, untied: focal {focal:.2} % (the control)"
        );
        opts.focal_sigma = sta_tfm::calib::CalibOptions::default().focal_sigma;
        let (centre, focal) = worst_errors(&s, &opts);
        assert!(
            centre <= 2.0 && focal <= 3.0,
            "seed {seed}, tied: centre {centre:.2} %, focal {focal:.2} %"
        );
    }
}

#[test]
fn the_focal_tie_gives_way_to_exact_data_from_a_mixed_rig() {
    // Exact data from cameras whose focal lengths differ by up to 58% (1102 to
    // 1745 px: the rig's focal noise at 40%): the tie (a prior towards one angle
    // of view) gives way to the data, measured within 2.3% on the focal length
    // and 1.5% on the centre; the bounds, 4% and 3%, say it stays small. With
    // the rig's own +-5% it is 0.24% and 0.15%.
    let mut o = exact_options();
    o.rig.focal_noise = 0.4;
    let s = walk_scene(&o);
    let (centre, focal) = worst_errors(&s, &options(&s));
    assert!(
        centre <= 3.0 && focal <= 4.0,
        "centre {centre:.2} %, focal {focal:.2} %"
    );
    let s = exact_scene();
    let (centre, focal) = worst_errors(&s, &options(&s));
    assert!(
        centre <= 0.5 && focal <= 0.5,
        "centre {centre:.2} %, focal {focal:.2} %"
    );
    // A tie that is no standard deviation is refused.
    for bad in [-0.1, f64::NAN] {
        let mut opts = options(&s);
        opts.focal_sigma = bad;
        let e = calibrate(&s.views, &s.lift, &opts).unwrap_err().to_string();
        assert!(e.contains("focal tie"), "{e}");
    }
}

/// Rotation error (degrees) of a PnP rotation (lift frame to camera) against the
/// true camera: the scene's lift is the world turned by `lift_yaw_deg` about Z.
fn pnp_rotation_error(r: DMat3, cam: &sta_tfm::data::camera::Camera, yaw_deg: f64) -> f64 {
    let yaw = DMat3::from_rotation_z(yaw_deg.to_radians());
    sta_tfm::calib::geom::rotation_angle(r * yaw * cam.r.transpose()).to_degrees()
}

#[test]
fn pnp_finds_each_camera_and_its_twin_whichever_way_the_view_is_labelled() {
    // 3% noise and a lift with 3% noise per joint: the level at which the PnP
    // used to return only the mirrored camera (every frame read swapped, 175-180
    // degrees off) for some views, which no later step recovers from.
    let mut o = exact_options();
    o.rig.noise = 0.03;
    o.rig.kp_drop = (0, 1);
    o.lift_noise = 0.03;
    let s = walk_scene(&o);
    let n = s.lift.len();
    for (v, cam) in s.cameras.iter().enumerate() {
        for swapped in [false, true] {
            let view: Vec<_> = s.views[v]
                .iter()
                .map(|k| k.map(|k| if swapped { swap_sides(&k) } else { k }))
                .collect();
            let hyps = pnp::estimate_view(
                v,
                &view,
                &s.lift,
                (0.5 * cam.size.0, 0.5 * cam.size.1),
                cam.size.0.max(cam.size.1),
                0,
            )
            .unwrap();
            let errs: Vec<f64> = hyps
                .iter()
                .map(|h| pnp_rotation_error(h.r, cam, o.lift_yaw_deg))
                .collect();
            // The true camera among the hypotheses: within 6 degrees (what 3% noise
            // on the 2D and on the lift leave of one view alone: see the measured
            // errors in the message), with the frames read the way they were labelled.
            let Some(k) = (0..hyps.len()).find(|&k| errs[k] < 6.0) else {
                panic!(
                    "view {v}, swapped {swapped}: no hypothesis near the camera: {errs:?} degrees"
                );
            };
            let read_swapped = hyps[k].swapped.iter().filter(|x| **x).count();
            let expected = if swapped { n } else { 0 };
            assert!(
                read_swapped.abs_diff(expected) <= n / 10,
                "view {v}, swapped {swapped}: {read_swapped} of {n} frames read swapped"
            );
            // And the twin, for the views together to rule out.
            assert!(
                errs.iter().any(|e| *e > 150.0),
                "view {v}, swapped {swapped}: no twin: {errs:?}"
            );
        }
    }
}

#[test]
fn three_percent_noise_with_swaps_and_outliers_flips_no_camera() {
    // The 3% condition of docs/RESULTS.md on the short test clip, with the true
    // pose plus 3% noise per joint as the lift: every camera is found, none turned
    // to its mirrored side. 3% noise leaves the centres noise-limited (3 times the
    // 1% errors), so the bounds are looser than the 1% targets: rotation 4 degrees,
    // centre 20% of the distance, focal 25%; a flipped camera is 170-180 degrees
    // and 50-120% off.
    let mut o = exact_options();
    o.rig.noise = 0.03;
    o.rig.kp_drop = (0, 1);
    o.lift_noise = 0.03;
    o.outliers = 0.03;
    let n = walk_frames();
    o.swap_runs = vec![(1, 0, n), (3, n / 3, n / 4)];
    let s = walk_scene(&o);
    let c = calibrate(&s.views, &s.lift, &options(&s)).unwrap();
    for (v, e) in camera_errors(&c.cameras, &s.cameras, s.subject_centre())
        .iter()
        .enumerate()
    {
        assert!(
            e.rotation_deg <= 4.0 && e.centre_pct <= 20.0 && e.focal_pct.abs() <= 25.0,
            "camera {v}: {e:?}"
        );
    }
    assert!(c.swapped[1] >= n * 9 / 10, "{:?}", c.swapped);
}

#[test]
fn focal_lengths_are_bounded_by_the_image_size() {
    // Inside the range nothing; beyond it a penalty that grows on both sides.
    let (lo, hi) = pnp::FOCAL_RANGE_OF_SIDE;
    for f in [lo, 0.5, 0.8, 2.5, hi] {
        assert_eq!(pnp::focal_bound(f.ln()), (0.0, 0.0, 0.0), "{f}");
    }
    let (c1, g1, _) = pnp::focal_bound((hi * 1.2).ln());
    let (c2, g2, _) = pnp::focal_bound((hi * 1.5).ln());
    assert!(c2 > c1 && c1 > 0.0 && g2 > g1 && g1 > 0.0);
    let (c3, g3, _) = pnp::focal_bound((lo / 1.2).ln());
    assert!(c3 > 0.0 && g3 < 0.0);
    // 20% past the bound costs (ln 1.2 / 0.05)^2 / 2 = 6.6, as a residual of 3.6.
    assert!((c1 - 0.5 * (1.2f64.ln() / pnp::FOCAL_BOUND_LOG_SIGMA).powi(2)).abs() < 1e-9);
}

#[test]
fn calibration_refuses_what_it_cannot_use() {
    let s = exact_scene();
    let e = calibrate(&s.views[..1], &s.lift, &options(&s))
        .unwrap_err()
        .to_string();
    assert!(e.contains("at least two views"), "{e}");
    let e = calibrate(&s.views, &s.lift[..10], &options(&s))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("view 1 has") && e.contains("the lift has 10"),
        "{e}"
    );
    let mut views = s.views.clone();
    views[1].iter_mut().for_each(|f| *f = None);
    let e = calibrate(&views, &s.lift, &options(&s))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("view 2") && e.contains("frames with at least"),
        "{e}"
    );
}

/// A standing pose (Z up, ankles at z = 0.08 m) moved by `offsets`.
fn poses_at(offsets: &[DVec3]) -> Vec<[DVec3; J]> {
    let s = exact_scene();
    let p0 = s.joints[0];
    let low = p0[h36m::L_ANKLE].z.min(p0[h36m::R_ANKLE].z);
    offsets
        .iter()
        .map(|o| p0.map(|q| q - DVec3::new(p0[0].x, p0[0].y, low) + *o))
        .collect()
}

#[test]
fn the_gauge_puts_the_floor_at_z_0_with_z_up_and_the_height_in_metres() {
    // Poses on a floor grid, then seen in a tilted, shifted, scaled world.
    let grid: Vec<DVec3> = (0..25)
        .map(|k| DVec3::new((k % 5) as f64 * 0.5, (k / 5) as f64 * 0.5, 0.0))
        .collect();
    let truth = poses_at(&grid);
    let tilt = DMat3::from_rotation_x(0.3) * DMat3::from_rotation_z(1.0);
    let seen: Vec<[DVec3; J]> = truth
        .iter()
        .map(|p| p.map(|q| tilt * q * 0.4 + DVec3::new(1.0, -2.0, 3.0)))
        .collect();
    // The lift's up is off by 10 degrees; the floor decides.
    let up = DMat3::from_rotation_y(0.17) * (tilt * DVec3::Z);
    let g = gauge::fix(&seen, up, 1.8);
    assert_eq!(g.up, Up::Floor);
    let out: Vec<[DVec3; J]> = seen.iter().map(|p| p.map(|q| g.point(q))).collect();
    for p in &out {
        // Exact geometry: only rounding is left (1e-9 m).
        assert!(p[h36m::L_ANKLE].z.min(p[h36m::R_ANKLE].z).abs() < 1e-9);
        assert!(
            p[h36m::HEAD].z > 1.0,
            "head above the floor: {}",
            p[h36m::HEAD].z
        );
        let h = height_proxy(&p.map(|q| q.as_vec3().to_array()));
        assert!((h - 1.8).abs() < 1e-5, "height {h}");
    }
    assert!(out[0][h36m::PELVIS].x.abs() < 1e-9 && out[0][h36m::PELVIS].y.abs() < 1e-9);
    // Distances on the floor scale by 1.8 / (the pose's own height proxy).
    let k = 1.8 / height_proxy(&truth[0].map(|q| q.as_vec3().to_array())) as f64;
    let d = (out[4][0] - out[0][0]).length();
    assert!((d - 2.0 * k).abs() < 1e-5, "{d} vs {}", 2.0 * k);

    // Along a line, the floor's tilt across it is unknown: the lift's up, made
    // perpendicular to the line, is used.
    let line: Vec<DVec3> = (0..10)
        .map(|k| DVec3::new(0.3 * k as f64, 0.0, 0.0))
        .collect();
    let up = DMat3::from_rotation_x(0.1) * DVec3::Z;
    let g = gauge::fix(&poses_at(&line), up, 1.7);
    assert_eq!(g.up, Up::Line);
    let z_axis = g.rotation.transpose() * DVec3::Z;
    assert!(
        z_axis.dot(DVec3::X).abs() < 1e-9 && (z_axis - up).length() < 1e-9,
        "{z_axis}"
    );
    // In place: the lift's up.
    let g = gauge::fix(&poses_at(&[DVec3::ZERO; 5]), up, 1.7);
    assert_eq!(g.up, Up::Lift);
    assert!((g.rotation.transpose() * DVec3::Z - up).length() < 1e-9);
}

#[test]
fn streaming_calibrates_on_the_first_frames_then_refines_each_frame() {
    let s = exact_scene();
    let n = s.lift.len();
    let first = 30;
    let mut st = StreamingRefiner::new(4, first, untied_options(&s));
    let mut out = Vec::new();
    for t in 0..n {
        let obs: Vec<_> = s.views.iter().map(|v| v[t]).collect();
        let got = st.push(&obs, &s.lift[t]).unwrap();
        // Nothing until the calibration, everything gathered then, one frame after.
        match t + 1 {
            k if k < first => assert!(got.is_empty()),
            k if k == first => assert_eq!(got.len(), first),
            _ => assert_eq!(got.len(), 1),
        }
        out.extend(got);
    }
    assert!(st.finish().unwrap().is_empty());
    assert_eq!(
        out.iter().map(|f| f.0).collect::<Vec<_>>(),
        (0..n).collect::<Vec<_>>()
    );
    let poses: Vec<_> = out.into_iter().map(|f| f.1).collect();
    // Exact data: frames after the calibration are as exact as those in it.
    assert!(pose_error(&s, &poses) < 1e-5, "{}", pose_error(&s, &poses));
}

#[test]
fn estimated_cameras_go_through_calib_toml_unchanged() {
    let s = exact_scene();
    let c = calibrate(&s.views, &s.lift, &options(&s)).unwrap();
    let cal = Calibration::from_cameras(&c.cameras, 0.5);
    let dir = std::env::temp_dir().join(format!("sta_tfm_calib_est_{}", std::process::id()));
    let path = dir.join("cams.toml");
    pose2sim::write(&path, &cal).unwrap();
    let back = pose2sim::read(&path).unwrap();
    assert_eq!(back.cameras.len(), 4);
    assert_eq!(back.error_px, 0.5);
    for (a, b) in back.cameras.iter().zip(&cal.cameras) {
        let (x, y) = (&a.camera, &b.camera);
        assert_eq!(a.name, b.name);
        assert_eq!(
            (x.fx, x.fy, x.cx, x.cy, x.size),
            (y.fx, y.fy, y.cx, y.cy, y.size)
        );
        assert_eq!(x.t, y.t);
        // Through a Rodrigues vector: rounding only.
        assert!((x.r - y.r).to_cols_array().iter().all(|d| d.abs() < 1e-14));
    }
    let _ = std::fs::remove_dir_all(dir);
}

/// Mean joint error (m) of `pose` against `truth` after a similarity alignment.
fn aligned_error(pose: &[DVec3], truth: &[DVec3]) -> f64 {
    procrustes::align(pose, truth)
        .iter()
        .zip(truth)
        .map(|(x, y)| (*x - *y).length())
        .sum::<f64>()
        / truth.len() as f64
}

/// `sta-tfm infer` on the bundled sample's four views (CPU backend), with its
/// image size, frame rate and a 1.7 m height; the caller adds the rest.
fn bundled_infer(data: &std::path::Path) -> std::process::Command {
    let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_sta-tfm"));
    cmd.env("STA_TFM_DEVICE", "cpu").arg("infer");
    for i in 1..=4 {
        cmd.arg("--view").arg(data.join(format!("cam0{i}_json")));
    }
    cmd.args([
        "--image-size",
        "1088x1920",
        "--fps",
        "60",
        "--height",
        "1.7",
    ]);
    cmd
}

#[test]
fn infer_refine_on_the_bundled_sample_writes_poses_and_a_calibration_that_reads_back() {
    use sta_tfm::data::camera::{triangulate, Camera};
    use sta_tfm::infer::source::{read_view, Options};
    let data = sta_tfm::infer::demo_data().expect("examples/data/pose2sim is beside the sources");
    let dir = std::env::temp_dir().join(format!("sta_tfm_refine_cli_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let (poses_path, cams_path) = (dir.join("poses.json"), dir.join("cams.toml"));
    let out = bundled_infer(&data)
        .arg("--refine")
        // Given once for every view: the image centre, which is also the default,
        // so the bound below is the one docs/RESULTS.md measures.
        .args(["--principal-point", "544,960"])
        .arg("--calib-out")
        .arg(&cams_path)
        .arg("--out")
        .arg(&poses_path)
        .output()
        .unwrap();
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    assert!(out.status.success(), "{stdout}\n{stderr}");
    assert!(
        stdout.contains("floor (the lower ankles) at z = 0")
            && stdout.contains("camera 4: focal")
            && stdout.contains("(Pose2Sim Calib.toml)")
            && stdout.contains("view 4: principal point given, (544.0, 960.0) px"),
        "{stdout}"
    );

    // The cameras read back through the project's reader, one per view, with the image size.
    let cams = pose2sim::read(&cams_path).unwrap().cams();
    assert_eq!(cams.len(), 4);
    assert!(cams.iter().all(|c| c.size == (1088.0, 1920.0)), "{cams:?}");

    // The refined poses against calibrated triangulation of the same 2D
    // (the Qualisys calibration), each frame under its own similarity.
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&poses_path).unwrap()).unwrap();
    let frames = json["frames"].as_array().unwrap();
    assert_eq!(frames.len(), 100);
    let truth = pose2sim::read(&data.join("Calib.toml")).unwrap().cams();
    let views: Vec<_> = (1..=4)
        .map(|i| {
            read_view(&data.join(format!("cam0{i}_json")), &Options::default())
                .unwrap()
                .frames
        })
        .collect();
    let mut errs = Vec::new();
    for (t, f) in frames.iter().enumerate() {
        let Some(pose) = f["pose"].as_array() else {
            continue;
        };
        let est: Vec<DVec3> = pose
            .iter()
            .map(|q| {
                let c: Vec<f64> = q
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|x| x.as_f64().unwrap())
                    .collect();
                DVec3::new(c[0], c[1], c[2])
            })
            .collect();
        let tri: Option<Vec<DVec3>> = (0..J)
            .map(|j| {
                let obs: Vec<(Camera, f64, f64, f64)> = views
                    .iter()
                    .zip(&truth)
                    .filter_map(|(seq, cam)| {
                        let kp = seq.get(t).copied().flatten()?;
                        Some((*cam, kp[j][0] as f64, kp[j][1] as f64, kp[j][2] as f64))
                    })
                    .collect();
                triangulate(&obs)
            })
            .collect();
        if let Some(tri) = tri {
            errs.push(aligned_error(&est, &tri));
        }
    }
    assert!(errs.len() >= 90, "{} frames compared", errs.len());
    let med = sta_tfm::calib::median(errs);
    // The bound for the refined 3D against calibrated triangulation is
    // 25 mm (the pure lift is 86 mm); docs/RESULTS.md measures about 11 mm.
    assert!(med <= 0.025, "median {:.1} mm", 1000.0 * med);

    // --focal-tie 0 reaches the calibration: untied, camera 3's focal length
    // comes out 1.5% longer than tied (1886 against 1858 px, docs/RESULTS.md);
    // some camera must move by more than 0.5%.
    let untied_path = dir.join("untied.toml");
    let out = bundled_infer(&data)
        .args(["--refine", "--focal-tie", "0", "--calib-out"])
        .arg(&untied_path)
        .arg("--out")
        .arg(dir.join("untied.json"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let untied = pose2sim::read(&untied_path).unwrap().cams();
    let moved = cams
        .iter()
        .zip(&untied)
        .map(|(a, b)| (b.fx / a.fx - 1.0).abs())
        .fold(0.0, f64::max);
    assert!(
        moved > 0.005,
        "focal lengths moved by at most {:.2} %",
        100.0 * moved
    );
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn the_lifts_yaw_about_z_is_not_assumed() {
    // A yaw-free model (train --target-yaw free) states no yaw: its horizontal axes
    // point anywhere. The calibration estimates every camera from the lift, so the
    // lift's frame turned about Z by any angle gives the exact cameras and poses all
    // the same (exact data; bounds as in exact_data_gives_the_exact_cameras_and_poses,
    // which runs the default 30 degrees).
    for yaw in [0.0, 137.0, -100.0] {
        let o = SceneOptions {
            lift_yaw_deg: yaw,
            ..exact_options()
        };
        let s = walk_scene(&o);
        let c = calibrate(&s.views, &s.lift, &untied_options(&s)).unwrap();
        for (v, e) in camera_errors(&c.cameras, &s.cameras, s.subject_centre())
            .iter()
            .enumerate()
        {
            assert!(
                e.rotation_deg < 1e-3 && e.centre_pct < 1e-3 && e.focal_pct.abs() < 1e-3,
                "lift turned {yaw} deg, camera {v}: {e:?}"
            );
        }
        assert!(pose_error(&s, &c.poses) < 1e-5, "lift turned {yaw} deg");
    }
}

/// The walk with its subject turned about the vertical through the pelvis by
/// `turns` full turns over the clip (left and right cross in every view).
fn turning_walk(turns: f64) -> sta_tfm::data::motion::Motion3d {
    let mut m = common::calib::walk().clone();
    let n = m.joints.len() as f64;
    for (t, p) in m.joints.iter_mut().enumerate() {
        let r = DMat3::from_rotation_z(turns * std::f64::consts::TAU * t as f64 / n);
        let c = DVec3::new(p[0][0] as f64, p[0][1] as f64, 0.0);
        for q in p.iter_mut() {
            let x = DVec3::new(q[0] as f64, q[1] as f64, q[2] as f64);
            *q = (c + r * (x - c)).as_vec3().to_array();
        }
    }
    m
}

#[test]
fn a_swap_run_in_the_2d_is_found_and_undone_and_a_turning_subject_is_not_relabelled() {
    use sta_tfm::calib::swaps::{find_swaps, undo_swaps, SwapOptions};
    // 1% noise (the done-when's level), a keypoint dropped now and then; view 2
    // swapped over a run of a quarter of the clip from a third in.
    let mut o = exact_options();
    o.rig.noise = 0.01;
    o.rig.kp_drop = (0, 1);
    let n = walk_frames();
    let run = n / 3..n / 3 + n / 4;
    o.swap_runs = vec![(1, run.start, run.len())];
    let s = walk_scene(&o);
    let mut views = s.views.clone();
    let undone = undo_swaps(&mut views, &SwapOptions::default());
    // Exactly the run, in that view only: its ends jump by the subject's width,
    // far above 1% noise.
    assert_eq!(undone, vec![0, run.len(), 0, 0]);
    let clean = walk_scene(&SceneOptions {
        swap_runs: vec![],
        ..o.clone()
    });
    assert_eq!(
        views, clean.views,
        "the 2D read back is the 2D drawn without the swaps"
    );

    // The subject turning round once and then twice over the clip: left and
    // right cross continuously, so no frame is read back, in any view.
    for turns in [1.0, 2.0] {
        let o = SceneOptions {
            swap_runs: vec![],
            ..o.clone()
        };
        let s = sta_tfm::calib::synth::scene(&turning_walk(turns), &o).unwrap();
        for (v, seq) in s.views.iter().enumerate() {
            let found = find_swaps(seq, &SwapOptions::default());
            assert!(
                found.iter().all(|x| !x),
                "{turns} turns, view {v}: frames read back {:?}",
                (0..n).filter(|&t| found[t]).collect::<Vec<_>>()
            );
        }
    }
}

#[test]
fn outlier_keypoints_in_the_2d_are_dropped_and_the_rest_kept() {
    use sta_tfm::calib::spikes::drop_all_spikes;
    // 1% noise with 5% of the keypoints thrown anywhere in the image.
    let mut o = exact_options();
    o.rig.noise = 0.01;
    o.outliers = 0.05;
    let s = walk_scene(&o);
    let mut views = s.views.clone();
    let dropped = drop_all_spikes(&mut views);
    // Each keypoint as drawn against its true projection, in units of the
    // subject's height in that view-frame's pixels.
    let (mut far, mut far_dropped, mut near, mut near_dropped, mut gone_all) = (0, 0, 0, 0, 0);
    for (v, cam) in s.cameras.iter().enumerate() {
        for t in 0..s.joints.len() {
            let (Some(a), Some(b)) = (s.views[v][t], views[v][t]) else {
                continue;
            };
            let px: Vec<(f64, f64)> = s.joints[t]
                .iter()
                .map(|x| {
                    let (u, w, _) = cam.project(*x);
                    (u, w)
                })
                .collect();
            let height = px.iter().map(|p| p.1).fold(f64::MIN, f64::max)
                - px.iter().map(|p| p.1).fold(f64::MAX, f64::min);
            for j in 0..J {
                if a[j][2] <= 0.0 {
                    continue;
                }
                let err = (a[j][0] as f64 - px[j].0).hypot(a[j][1] as f64 - px[j].1) / height;
                let gone = b[j][2] <= 0.0;
                gone_all += gone as usize;
                assert!(gone || a[j] == b[j], "view {v}, frame {t}, joint {j} moved");
                if err > 0.2 {
                    far += 1;
                    far_dropped += gone as usize;
                } else if err < 0.05 {
                    near += 1;
                    near_dropped += gone as usize;
                }
            }
        }
    }
    // The count returned is what was dropped; nothing else was changed.
    assert_eq!(dropped.iter().sum::<usize>(), gone_all);
    // Thrown keypoints land mostly far (uniform over the image); a few sit
    // where another frame's keypoint of the joint is and are kept, and the
    // first and last frames are not judged (neighbours on one side only).
    assert!(
        far_dropped * 10 >= far * 9,
        "{far_dropped} of {far} outliers dropped"
    );
    // 1% noise and the walk's motion stay well inside the 10% bound.
    assert!(
        near_dropped * 1000 <= near,
        "{near_dropped} of {near} good keypoints dropped"
    );
}

/// A synthetic scene lifted by the shipped model.
struct ModelScene {
    /// The scene, its 2D with the swap runs read back and outliers dropped.
    s: sta_tfm::calib::synth::Scene,
    /// [V][T] the 2D as drawn, outliers dropped.
    as_read: Vec<Vec<Option<sta_tfm::calib::Keypoints>>>,
    /// [T] the model's lift of the scene's 2D.
    lift: Vec<[[f32; 3]; J]>,
    model: sta_tfm::infer::Model,
}

/// A 3% noise scene as `calib_eval -- synth "only==3% noise + the rig's
/// detector-like errors"` makes it: CMU `clip` at 30 fps, `seed`, the rig's
/// detector-like errors, its swap runs read back and outliers dropped before
/// the shipped model's lift. Returns the scene (its 2D as read back), the 2D
/// as drawn (outliers dropped), the lift and the model.
fn three_percent_scene(clip: &str, seed: u64) -> ModelScene {
    use sta_tfm::calib::{spikes::drop_all_spikes, swaps};
    use sta_tfm::data::motion::{self, LoadOptions};
    use sta_tfm::data::rig::{DetectorErrors, RigConfig};
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/mocap")
        .join(clip);
    let m = motion::resample(
        &motion::load_file(&path, &LoadOptions::default()).unwrap(),
        30.0,
    )
    .unwrap();
    let o = SceneOptions {
        rig: RigConfig {
            noise: 0.03,
            kp_drop: (0, 1),
            flicker: 0.01,
            seed,
            detector: DetectorErrors::measured(),
            ..RigConfig::default()
        },
        ..SceneOptions::default()
    };
    let mut s = sta_tfm::calib::synth::scene(&m, &o).unwrap();
    let mut as_read = s.views.clone();
    swaps::undo_swaps(&mut s.views, &swaps::SwapOptions::default());
    drop_all_spikes(&mut s.views);
    drop_all_spikes(&mut as_read);
    // A lift that stays when the default model changes: these scenes pin what the
    // solver does with one lift's errors (the paper-rig model: this is the paper's
    // rig, its cameras given in ring order), run as when the scenes were chosen: one
    // pass (`TestTime::Plain`), not the flip average lifts have by default since.
    let (device, _) = sta_tfm::Device::default_compute_device();
    let weights = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("weights/sta-tfm-small-paper-rig.safetensors");
    let model = sta_tfm::infer::Model::load(&weights, &device)
        .unwrap()
        .with_test_time(sta_tfm::infer::TestTime::Plain);
    let lift = model.lift(&s.views).unwrap().poses;
    ModelScene {
        s,
        as_read,
        lift,
        model,
    }
}

/// A lift kept as a fixture (tests/fixtures/NAME: `poses` [T, 17, 3]), so that a
/// scene whose fault showed with one model's lift keeps it when the default changes.
fn pinned_lift(name: &str) -> Vec<[[f32; 3]; 17]> {
    let f = sta_tfm::io::tensors::read(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures")
            .join(name),
    )
    .unwrap();
    let p = &f.tensors["poses"];
    assert_eq!(&p.shape[1..], &[17, 3], "{name}");
    p.data
        .chunks_exact(51)
        .map(|c| std::array::from_fn(|j| [c[3 * j], c[3 * j + 1], c[3 * j + 2]]))
        .collect()
}

/// Every camera within `deg` degrees and `pct` % of the distance of the truth.
fn assert_cameras_within(
    s: &sta_tfm::calib::synth::Scene,
    cams: &[sta_tfm::data::camera::Camera],
    deg: f64,
    pct: f64,
) {
    for (v, e) in camera_errors(cams, &s.cameras, s.subject_centre())
        .iter()
        .enumerate()
    {
        assert!(
            e.rotation_deg <= deg && e.centre_pct <= pct,
            "camera {}: {e:?}",
            v + 1
        );
    }
}

#[test]
fn a_view_whose_samples_miss_its_camera_finds_it_from_its_twin() {
    // 12_01, seed 1 at 3% noise: view 2's PnP samples of its given labelling
    // never came near its camera: only its twin was found, and the views'
    // choice settled on a world turned half round (every camera 177-179 degrees
    // off, centres 10-85% off). Seeded from the twin turned half round it finds
    // its camera: measured at most 1.87 degrees and 3.9% (the 3% row of
    // docs/RESULTS.md); the bounds, 5 degrees and 10%, sit far below a turned
    // world and above 3% noise's spread.
    // The lift is pinned (a fixture): the default of 2026-12-18's lift of this
    // scene, the one that showed the fault; the later default's lift and the
    // paper-rig model's do not (with either, the scene calibrates without the
    // twin's seeds).
    let ModelScene { s, .. } = three_percent_scene("12_01.bvh", 1);
    let lift = pinned_lift("calib-lift-12_01-seed1.safetensors");
    assert_eq!(lift.len(), s.views[0].len());
    let c = calibrate(&s.views, &lift, &options(&s)).unwrap();
    assert_cameras_within(&s, &c.cameras, 5.0, 10.0);
}

#[test]
fn a_clip_refused_with_its_swap_runs_read_back_is_calibrated_as_read() {
    // 02_01, seed 5 at 3% noise: view 1's swap run starts while it sees the
    // subject side-on, so only its end is found and the rest of the clip is read
    // exchanged (70 view-frames wrong instead of the 52 drawn); with the lift of
    // that 2D view 4 has no camera that fits, and the calibration is refused
    // (the control). The fallback calibrates the 2D as drawn, lifted again:
    // measured at most 2.17 degrees and 3.3% with the 2026-12-18 default as the
    // lift; bounds as in the test above. The lift here is the paper-rig model's
    // (`three_percent_scene`), with which the control is refused as well. With the
    // 2026-12-23 default the fallback's answer for this scene is a world turned
    // half round (docs/RESULTS.md), which this test does not cover.
    use sta_tfm::infer::refine::calibrate_or_as_read;
    let ModelScene {
        s,
        as_read,
        lift,
        model,
    } = three_percent_scene("02_01.bvh", 5);
    let opts = options(&s);
    let refused = calibrate(&s.views, &lift, &opts).unwrap_err().to_string();
    let again = calibrate_or_as_read(&model, &s.views, &lift, None, &opts)
        .unwrap_err()
        .to_string();
    assert_eq!(again, refused, "without the 2D as read, the first error");
    let r = calibrate_or_as_read(&model, &s.views, &lift, Some(&as_read), &opts).unwrap();
    assert!(r.relifted.is_some());
    assert_cameras_within(&s, &r.calib.cameras, 5.0, 10.0);
}
