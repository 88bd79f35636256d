//! The 2D keypoint files of the tools people run, each a fixture in the
//! tool's own layout made from the bundled sample (tests/fixtures/2d/make.py),
//! read with `--format auto` and checked against the sample itself; the keypoint
//! sets told by size and `--keypoints`; the bounds on frame numbers and values.
//!
//! Tolerance: the fixtures hold the sample's float32 values (normalised ones
//! for MediaPipe); a joint derived from two points is their mean, computed in
//! float64 by the generator and in float32 here, so joints agree to 1e-3 px
//! (float32 resolution at 2000 px is 1.2e-4 px; the normalised MediaPipe
//! values lose up to 1.2e-4 px more when scaled back).

use sta_tfm::data::skeleton::{h36m, J};
use sta_tfm::infer::source::{self, FileFormat, ImageSize, KeypointSet, Options, ViewSeq};
use std::path::{Path, PathBuf};

const TOL: f32 = 1e-3;

fn fx(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/2d")
        .join(rel)
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sta-2d-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn auto(p: &Path) -> ViewSeq {
    source::read_view(p, &Options::default()).unwrap_or_else(|e| panic!("{e}"))
}

fn with(format: &str) -> Options {
    Options {
        format: FileFormat::parse(format).unwrap(),
        ..Options::default()
    }
}

/// The bundled sample's cam01 (OpenPose BODY_25B), mapped to H36M.
fn sample() -> ViewSeq {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/data/pose2sim/cam01_json");
    let v = auto(&p);
    assert!(v.format.ends_with("BODY_25B"), "{}", v.format);
    v
}

/// The H36M joints every set gives from the same source points (hips, knees,
/// ankles, shoulders, elbows, wrists, the nose) and the pelvis (the mean of
/// the hips, or a hip point placed there).
const SHARED: [usize; 14] = [
    h36m::PELVIS,
    h36m::R_HIP,
    h36m::R_KNEE,
    h36m::R_ANKLE,
    h36m::L_HIP,
    h36m::L_KNEE,
    h36m::L_ANKLE,
    h36m::NOSE,
    h36m::L_SHOULDER,
    h36m::L_ELBOW,
    h36m::L_WRIST,
    h36m::R_SHOULDER,
    h36m::R_ELBOW,
    h36m::R_WRIST,
];

/// Every H36M joint but the thorax and the spine.
fn but_thorax() -> Vec<usize> {
    (0..J)
        .filter(|&j| j != h36m::THORAX && j != h36m::SPINE)
        .collect()
}

/// Frame by frame, the given joints of `got` equal the sample's (None where `gaps` says).
fn same_as_sample(got: &ViewSeq, joints: &[usize], gaps: &[usize]) {
    let want = sample();
    for (t, f) in got.frames.iter().enumerate() {
        if gaps.contains(&t) {
            assert!(f.is_none(), "{}: frame {t} should be empty", got.format);
            continue;
        }
        let (a, b) = (f.unwrap(), want.frames[t].unwrap());
        for &j in joints {
            for c in 0..3 {
                assert!(
                    (a[j][c] - b[j][c]).abs() <= TOL,
                    "{}: frame {t} joint {j} channel {c}: {} vs the sample's {}",
                    got.format,
                    a[j][c],
                    b[j][c]
                );
            }
        }
    }
}

#[test]
fn pose2sim_halpe26_folder_reads_as_the_sample() {
    let v = auto(&fx("pose2sim_halpe26/cam01_json"));
    assert_eq!(v.format, "openpose HALPE_26");
    assert_eq!(v.frames.len(), 8);
    // HALPE_26 has the sample's neck and head top (as Neck and Head) and a
    // Hip at the mid-hips: every H36M joint is the sample's but the thorax and
    // the spine (midway to it), which HALPE_26 takes from its Neck and BODY_25B
    // from the shoulders' midpoint (its upper neck sits above H36M's thorax).
    same_as_sample(&v, &but_thorax(), &[]);
    // The last frame's bystander slot is NaN (Pose2Sim's tracking keeps a lost
    // person's slot so): no candidate, so only 7 frames had several people.
    assert_eq!(v.multi_person_frames, 7);
}

#[test]
fn pose2sim_coco133_folder_reads_its_body_points() {
    let v = auto(&fx("pose2sim_coco133/cam01_json"));
    assert_eq!(v.format, "openpose COCO_133");
    assert_eq!(v.frames.len(), 4);
    same_as_sample(&v, &SHARED, &[]);
    // Without neck and head-top points: thorax = mid-shoulders, head = mid-eyes.
    let s = sample();
    let (f, b) = (v.frames[0].unwrap(), s.frames[0].unwrap());
    let mid = |a: [f32; 3], c: [f32; 3]| [(a[0] + c[0]) / 2.0, (a[1] + c[1]) / 2.0];
    let th = mid(b[h36m::L_SHOULDER], b[h36m::R_SHOULDER]);
    assert!((f[h36m::THORAX][0] - th[0]).abs() < TOL && (f[h36m::THORAX][1] - th[1]).abs() < TOL);
}

#[test]
fn alphapose_results_read_with_frames_in_place() {
    let p = fx("alphapose/alphapose-results.json");
    for opts in [Options::default(), with("coco-json"), with("alphapose")] {
        let v = source::read_view(&p, &opts).unwrap();
        assert_eq!(v.format, "coco HALPE_26");
        // Frame 5 has no detection, which AlphaPose leaves out: kept empty, in place.
        assert_eq!(v.frames.len(), 12);
        same_as_sample(&v, &but_thorax(), &[5]);
    }
}

#[test]
fn image_names_that_are_not_frame_numbers_sort_naturally() {
    let d = tmp("names");
    let det = |name: &str, x: f64| {
        let kp: Vec<f64> = (0..26)
            .flat_map(|j| [x + j as f64, 300.0 + 10.0 * j as f64, 0.9])
            .collect();
        serde_json::json!({"image_id": name, "category_id": 1, "keypoints": kp, "score": 2.5, "idx": [0.0]})
    };
    // Written out of order; "img_10" after "img_9" (string order would put it first).
    let list = serde_json::json!([
        det("img_10.jpg", 300.0),
        det("img_9.jpg", 200.0),
        det("img_1.jpg", 100.0)
    ]);
    let p = d.join("alphapose-results.json");
    std::fs::write(&p, list.to_string()).unwrap();
    let v = auto(&p);
    let xs: Vec<f32> = v.frames.iter().map(|f| f.unwrap()[h36m::NOSE][0]).collect();
    assert_eq!(xs, [100.0, 200.0, 300.0]);
}

#[test]
fn mmpose_per_image_folder_and_predictions_read_as_the_sample() {
    let v = auto(&fx("mmpose_images"));
    assert_eq!(v.format, "mmpose-images COCO_17");
    // frame_0 ... frame_11 in natural order (name order would put frame_10 second).
    assert_eq!(v.frames.len(), 12);
    same_as_sample(&v, &SHARED, &[]);
    let w = auto(&fx("mmpose_predictions.json"));
    assert_eq!(w.format, "mmpose COCO_17");
    assert_eq!(w.frames, v.frames[..w.frames.len()]);
}

#[test]
fn mediapipe_tasks_and_frame_lists_need_the_image_size() {
    for name in ["mediapipe_tasks.json", "mediapipe_frames.json"] {
        let p = fx(name);
        // Detected; no size in the file: a warning says what was assumed.
        let v = auto(&p);
        assert_eq!(v.format, "mediapipe BLAZEPOSE_33", "{name}");
        assert!(
            v.warnings.iter().any(|w| w.contains("--image-size")),
            "{name}: {:?}",
            v.warnings
        );
        let opts = Options {
            image_size: Some("1088x1920".parse::<ImageSize>().unwrap()),
            ..Options::default()
        };
        let v = source::read_view(&p, &opts).unwrap();
        assert!(v.warnings.is_empty(), "{name}: {:?}", v.warnings);
        assert_eq!(v.frames.len(), 6);
        // The legacy list has nobody in frame 3; Tasks has both people every frame.
        let gaps: &[usize] = if name.contains("frames") { &[3] } else { &[] };
        same_as_sample(&v, &SHARED, gaps);
        if gaps.is_empty() {
            assert_eq!(v.multi_person_frames, 6, "{name}");
        }
    }
}

#[test]
fn keypoints_flag_decides_where_sizes_collide_and_is_checked() {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/data/pose2sim/cam01_json");
    let opts = |k| Options {
        keypoints: Some(k),
        ..Options::default()
    };
    // 25 points: told apart by layout (BODY_25B here), or as the flag says.
    let v = source::read_view(&p, &opts(KeypointSet::Body25)).unwrap();
    assert_eq!(v.format, "openpose BODY_25");
    assert!(
        v.notes.iter().any(|n| n.contains("--keypoints")),
        "{:?}",
        v.notes
    );
    let e = source::read_view(&p, &opts(KeypointSet::Halpe26))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("cam01") && e.contains("25 keypoints") && e.contains("HALPE_26 (26"),
        "{e}"
    );
    // Names as Pose2Sim spells them are accepted.
    use clap::ValueEnum;
    assert_eq!(
        KeypointSet::from_str("HALPE_26", true),
        Ok(KeypointSet::Halpe26)
    );
    assert_eq!(
        KeypointSet::from_str("coco_133", true),
        Ok(KeypointSet::Coco133)
    );
}

#[test]
fn unknown_layouts_say_what_was_seen_and_what_was_tried() {
    let d = tmp("unknown");
    let p = d.join("tracks.json");
    std::fs::write(&p, r#"{"tracks": [{"points": [1, 2]}], "fps": 30}"#).unwrap();
    let e = source::read_view(&p, &Options::default())
        .unwrap_err()
        .to_string();
    for want in [
        "tracks.json",
        "keys tracks, points",
        "openpose",
        "mmpose",
        "coco",
        "mediapipe",
        "csv",
    ] {
        assert!(e.contains(want), "{want}: {e}");
    }
    let f = d.join("frames");
    std::fs::create_dir_all(&f).unwrap();
    std::fs::write(f.join("0001.json"), r#"{"bodies": []}"#).unwrap();
    let e = source::read_view(&f, &Options::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("0001.json") && e.contains("keys bodies") && e.contains("mmpose-images"),
        "{e}"
    );
}

fn csv_header() -> String {
    let mut h = String::from("frame");
    for n in sta_tfm::data::skeleton::H36M_NAMES {
        h.push_str(&format!(",{n}_x,{n}_y,{n}_c"));
    }
    h
}

fn csv_row(frame: u64, x: &str) -> String {
    let mut r = frame.to_string();
    for j in 0..J {
        r.push_str(&format!(
            ",{},{},0.9",
            if j == 3 { x } else { "500" },
            300 + j
        ));
    }
    r
}

#[test]
fn frame_numbers_far_past_the_frames_present_are_refused() {
    let d = tmp("span");
    // The issue's input: one CSV row numbered 10,000,000 (lifted 10 M empty frames).
    let p = d.join("far.csv");
    std::fs::write(
        &p,
        format!(
            "{}\n{}\n{}\n",
            csv_header(),
            csv_row(0, "500"),
            csv_row(10_000_000, "500")
        ),
    )
    .unwrap();
    let e = source::read_view(&p, &Options::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("far.csv") && e.contains("line 3") && e.contains("frame number 10000000"),
        "{e}"
    );
    // The same in an MMPose file, out of order (was 2.8-3.9 GB).
    let inst = serde_json::json!([{"keypoints": vec![[500.0, 300.0]; 17], "keypoint_scores": vec![0.9; 17]}]);
    let mm = serde_json::json!([
        {"frame_id": 10_000_000, "instances": inst},
        {"frame_id": 0, "instances": inst}
    ]);
    let p = d.join("far.json");
    std::fs::write(&p, mm.to_string()).unwrap();
    let e = source::read_view(&p, &Options::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("far.json") && e.contains("frame 0") && e.contains("frame number 10000000"),
        "{e}"
    );
    // Within the stated bound: gaps are empty frames.
    let limit = source::SPAN_FACTOR * 2 + source::SPAN_SLACK - 1;
    let q = d.join("near.csv");
    std::fs::write(
        &q,
        format!(
            "{}\n{}\n{}\n",
            csv_header(),
            csv_row(0, "500"),
            csv_row(limit, "500")
        ),
    )
    .unwrap();
    let v = source::read_view(&q, &Options::default()).unwrap();
    assert_eq!(v.frames.len() as u64, limit + 1);
    assert!(v.frames[1].is_none() && v.frames[limit as usize].is_some());
}

#[test]
fn absurd_keypoint_values_are_refused_at_their_position_and_nan_is_missing() {
    let d = tmp("values");
    // The issue's 3e38 (lifted to NaN poses written without a warning).
    let p = d.join("huge.csv");
    std::fs::write(&p, format!("{}\n{}\n", csv_header(), csv_row(0, "3e38"))).unwrap();
    let e = source::read_view(&p, &Options::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("huge.csv")
            && e.contains("line 2")
            && e.contains("3e38")
            && e.contains("right_ankle_x"),
        "{e}"
    );
    // In an OpenPose-layout frame file: the file, the person and the keypoint.
    let dir = d.join("op");
    std::fs::create_dir_all(&dir).unwrap();
    let mut kp: Vec<f64> = (0..26)
        .flat_map(|j| [500.0 + j as f64, 300.0, 0.9])
        .collect();
    kp[3 * 4 + 1] = 3e38;
    std::fs::write(
        dir.join("v_000000.json"),
        serde_json::json!({"people": [{"pose_keypoints_2d": kp}]}).to_string(),
    )
    .unwrap();
    let e = source::read_view(&dir, &Options::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("v_000000.json") && e.contains("people[0]") && e.contains("keypoint 4"),
        "{e}"
    );
    // Infinity (Python's json writes it) is refused with line and column.
    std::fs::write(
        dir.join("v_000000.json"),
        r#"{"people": [{"pose_keypoints_2d": [Infinity, 1, 1]}]}"#,
    )
    .unwrap();
    let e = source::read_view(&dir, &Options::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("v_000000.json") && e.contains("column"), "{e}");
    // NaN is how the tools write a keypoint not found: missing, never a NaN pose.
    let p = d.join("nan.csv");
    std::fs::write(&p, format!("{}\n{}\n", csv_header(), csv_row(0, "NaN"))).unwrap();
    let v = source::read_view(&p, &Options::default()).unwrap();
    let f = v.frames[0].unwrap();
    assert_eq!(f[3], [0.0; 3]);
    assert!(f.iter().flatten().all(|x| x.is_finite()));
}

#[test]
fn non_finite_poses_are_never_written() {
    use sta_tfm::infer::lift::{PoseFrame, PoseState};
    use sta_tfm::infer::output::{OutFormat, OutputOptions, PoseWriter, Scaling};
    let d = tmp("nanout");
    for (fmt, ext) in [
        (OutFormat::Json, "json"),
        (OutFormat::Csv, "csv"),
        (OutFormat::Safetensors, "safetensors"),
        (OutFormat::Trc, "trc"),
    ] {
        let out = d.join(format!("poses.{ext}"));
        let opts = OutputOptions::new(fmt, 30.0, Scaling::Height(1.7));
        let mut w = PoseWriter::create(&out, 3, &opts).unwrap();
        let pose = |t: usize| -> [[f32; 3]; J] {
            std::array::from_fn(|j| [0.01 * j as f32, 0.02 * t as f32, 0.1 * j as f32 - 0.8])
        };
        let mut r = Ok(());
        for t in 0..3 {
            let mut p = pose(t);
            if t == 1 {
                p[h36m::L_WRIST][2] = f32::NAN;
            }
            let f = PoseFrame {
                index: t,
                pose: p,
                confidence: 0.9,
                joint_confidence: [0.9; J],
                views: 1,
                state: PoseState::Lifted,
            };
            r = r.and_then(|_| w.push(f));
        }
        let e = r
            .and_then(|_| w.finish().map(|_| ()))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("frame 1") && e.contains("non-finite"),
            "{ext}: {e}"
        );
        assert!(!out.exists(), "{ext}: a file was written");
        let left: Vec<_> = std::fs::read_dir(&d).unwrap().collect();
        assert!(left.is_empty(), "{ext}: temporaries left: {left:?}");
    }
}
