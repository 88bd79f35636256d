//! Inference on real OpenPose files and on bad input; outputs; the streaming API.
//!
//! One file though past 600 lines: every file under tests/ is its own test
//! binary, linked against the whole library, so each file more adds a link
//! to every build of the suite; the tests of one area share one file.

use sta_tfm::data::skeleton::J;
use sta_tfm::infer::lift::{Frame2d, Model, Streaming};
use sta_tfm::infer::output;
use sta_tfm::infer::source::{self, FileFormat, Options};
use sta_tfm::model::LoadedModel;
use sta_tfm::Device;
use std::path::{Path, PathBuf};

fn sample() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/data/pose2sim")
}

fn fmt(name: &str) -> Options {
    Options {
        format: FileFormat::parse(name).unwrap(),
        ..Options::default()
    }
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sta-infer-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn tiny_model() -> Model {
    let d = tmp(&format!("model-{:?}", std::thread::current().id()).replace(['(', ')'], ""));
    let p = d.join("m.safetensors");
    LoadedModel::init("sta-tfm", "tiny", &Device::Cpu, 1)
        .unwrap()
        .save(&p, &Default::default())
        .unwrap();
    Model::load(&p, &Device::Cpu).unwrap()
}

fn person(seed: usize) -> [[f32; 3]; J] {
    std::array::from_fn(|j| {
        [
            500.0 + 13.0 * j as f32 + seed as f32,
            300.0 + 29.0 * ((j * 7) % 17) as f32,
            0.9,
        ]
    })
}

#[test]
fn the_bundled_openpose_sample_reads_as_body25b_with_one_subject() {
    for cam in 1..=4 {
        let v = source::read_view(
            &sample().join(format!("cam0{cam}_json")),
            &Options::default(),
        )
        .unwrap();
        assert_eq!(v.frames.len(), 100);
        assert!(v.format.contains("BODY_25B"), "{}", v.format);
        assert!(v.frames.iter().all(|f| f.is_some()));
        // The subject, not the bystander: the pelvis moves little between frames.
        let jumps = v
            .frames
            .windows(2)
            .filter(|w| {
                let (a, b) = (w[0].unwrap()[0], w[1].unwrap()[0]);
                ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt() > 150.0
            })
            .count();
        assert_eq!(jumps, 0, "cam{cam}: the track jumps between people");
    }
}

#[test]
fn bad_openpose_input_names_file_and_problem() {
    let d = tmp("bad");
    let write = |name: &str, body: &str| {
        let dir = d.join(name);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("f.0000.json"), body).unwrap();
        dir
    };
    let cases = [
        ("empty", "", "empty file"),
        ("malformed", "{\"people\": [", "malformed JSON"),
        ("nopeople", "{\"version\": 1.3}", "no `people`"),
        (
            "count",
            "{\"people\": [{\"pose_keypoints_2d\": [1, 2, 0.5, 3, 4, 0.5]}]}",
            "2 keypoints",
        ),
        (
            "ragged",
            "{\"people\": [{\"pose_keypoints_2d\": [1, 2, 0.5, 3]}]}",
            "whole number",
        ),
    ];
    for (name, body, needle) in cases {
        let e = source::read_view(&write(name, body), &fmt("openpose"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(needle) && e.contains("f.0000.json"),
            "{name}: {e}"
        );
    }
    let e = source::read_view(&d.join("nothing-here"), &Options::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("nothing-here"), "{e}");
    // NaN coordinates become missing keypoints, not NaN poses.
    let mut kp = vec![0.0f64; 75];
    for (i, v) in kp.iter_mut().enumerate() {
        *v = if i % 3 == 2 { 0.9 } else { 100.0 + i as f64 };
    }
    let mut body = serde_json::json!({"people": [{"pose_keypoints_2d": kp}]}).to_string();
    body = body.replacen("100.0", "NaN", 1);
    let dir = write("nan", &body.replace("NaN", "null"));
    let v = source::read_view(&dir, &fmt("openpose")).unwrap();
    assert!(v.frames[0].unwrap().iter().flatten().all(|x| x.is_finite()));
}

#[test]
fn views_zero_one_many_and_ragged() {
    let m = tiny_model();
    let seq = |n: usize| -> Vec<Frame2d> { (0..n).map(|t| Some(person(t))).collect() };
    let e = m.lift(&[]).unwrap_err().to_string();
    assert!(e.contains("no views"), "{e}");
    let e = m.lift(&vec![seq(10); 5]).unwrap_err().to_string();
    assert!(e.contains("5 views") && e.contains("4 view slots"), "{e}");
    let one = m.lift(&[seq(20)]).unwrap();
    assert!(
        one.warnings
            .iter()
            .any(|w| w.contains("at least two views")),
        "{:?}",
        one.warnings
    );
    let ragged = m.lift(&[seq(40), seq(5)]).unwrap();
    assert_eq!(ragged.poses.len(), 40);
    assert!(ragged
        .warnings
        .iter()
        .any(|w| w.contains("different frame counts")));
    assert_eq!(ragged.valid_views[30], 1);
    assert!(ragged
        .poses
        .iter()
        .flatten()
        .flatten()
        .all(|v| v.is_finite()));
    // Shorter than a window: padded and masked; no frames at all: an error.
    assert_eq!(m.lift(&[seq(3), seq(3)]).unwrap().poses.len(), 3);
    assert!(m.lift(&[vec![], vec![]]).is_err());
    // Frames with nobody are masked, not errors.
    let mut gaps = seq(30);
    for t in (0..30).step_by(3) {
        gaps[t] = None;
    }
    assert_eq!(m.lift(&[gaps, seq(30)]).unwrap().valid_views[3], 1);
}

#[test]
fn long_inputs_stream_their_output_in_bounded_memory() {
    let m = tiny_model();
    let n = 5000;
    let views: Vec<Vec<Frame2d>> = (0..2)
        .map(|v| (0..n).map(|t| Some(person((t + 7 * v) % 50))).collect())
        .collect();
    let whole = m.lift(&views).unwrap();
    let plan = m.plan(&views).unwrap();
    assert_eq!((whole.poses.len(), plan.stride), (n, m.window / 2));
    // Frames come out in order while later windows are still to run: after each
    // batch, every frame before the next batch's first window has been handed out.
    let emitted = std::cell::Cell::new(0usize);
    let mut checks = 0;
    let mut progress = |done: usize, total: usize| {
        if done < total {
            assert!(
                emitted.get() >= plan.starts[done],
                "after {done} of {total} windows only {} frames were emitted",
                emitted.get()
            );
            checks += 1;
        }
    };
    let hooks = sta_tfm::infer::LiftHooks {
        progress: Some(&mut progress),
        ..Default::default()
    };
    m.lift_each(&views, hooks, &mut |f| {
        assert_eq!(f.index, emitted.get(), "frames out of order");
        assert_eq!(f.pose, whole.poses[f.index]);
        emitted.set(emitted.get() + 1);
        Ok(())
    })
    .unwrap();
    assert!(
        checks > 10,
        "too few progress calls to check streaming: {checks}"
    );
    assert_eq!(emitted.get(), n);
    // The writer streams too: with --height the scale is fixed by the first HEIGHT_FRAMES frames.
    let d = tmp("stream");
    let p = d.join("long.csv");
    let opts =
        output::OutputOptions::new(output::OutFormat::Csv, 30.0, output::Scaling::Height(1.7));
    let mut w = output::PoseWriter::create(&p, n, &opts).unwrap();
    for t in 0..n {
        w.push(whole.frame(t)).unwrap();
        assert_eq!(
            w.scale().is_some(),
            t + 1 >= output::HEIGHT_FRAMES,
            "frame {t}"
        );
    }
    let scale = w.finish().unwrap().scale;
    assert_eq!(
        scale,
        output::height_scale(&whole.poses[..output::HEIGHT_FRAMES], 1.7)
    );
    assert_eq!(std::fs::read_to_string(&p).unwrap().lines().count(), n + 1);
}

#[test]
fn an_interrupted_output_leaves_no_file() {
    let d = tmp("interrupted");
    let p = d.join("o.json");
    let frame = |t| sta_tfm::infer::lift::PoseFrame {
        index: t,
        pose: person(t),
        confidence: 1.0,
        joint_confidence: [1.0; J],
        views: 2,
        state: sta_tfm::infer::lift::PoseState::Lifted,
    };
    let opts =
        output::OutputOptions::new(output::OutFormat::Json, 30.0, output::Scaling::Fixed(1.0));
    {
        let mut w = output::PoseWriter::create(&p, 10, &opts).unwrap();
        w.push(frame(0)).unwrap();
        let e = w.push(frame(2)).unwrap_err().to_string();
        assert!(e.contains("frame 2 given where frame 1"), "{e}");
        // Dropped unfinished (a crash, an error upstream).
    }
    assert!(!p.exists());
    let mut w = output::PoseWriter::create(&p, 10, &opts).unwrap();
    w.push(frame(0)).unwrap();
    let e = w.finish().unwrap_err().to_string();
    assert!(e.contains("1 of 10 frames"), "{e}");
    assert!(!p.exists());
    assert_eq!(
        std::fs::read_dir(&d).unwrap().count(),
        0,
        "a temporary file was left behind"
    );
}

#[test]
fn a_single_window_equals_the_streaming_output() {
    let m = tiny_model();
    let t = m.window;
    let views: Vec<Vec<Frame2d>> = (0..2)
        .map(|v| (0..t).map(|k| Some(person(k + 3 * v))).collect())
        .collect();
    let whole = m.lift(&views).unwrap();
    let mut s = Streaming::new(&m, 2, 3);
    let mut got = Vec::new();
    for k in 0..t {
        got.extend(s.push(&[views[0][k], views[1][k]]).unwrap());
    }
    assert_eq!(got.len(), t, "the first full window returns every frame");
    for f in got {
        let (k, p) = (f.index, f.pose);
        assert_eq!(f.views, 2);
        for j in 0..J {
            for c in 0..3 {
                assert!((p[j][c] - whole.poses[k][j][c]).abs() < 1e-6);
            }
        }
    }
}

#[test]
fn a_stream_hands_out_every_frame_once_finished() {
    let m = tiny_model();
    // Longer than a window: push returns frames as windows complete, finish the tail.
    let n = 3 * m.window + 1;
    assert_ne!(
        (n - m.window) % 4,
        0,
        "the test needs a tail the stride does not reach"
    );
    let views: Vec<Vec<Frame2d>> = (0..2)
        .map(|v| (0..n).map(|k| Some(person(k + 5 * v))).collect())
        .collect();
    let mut s = Streaming::new(&m, 2, 4);
    let mut got = Vec::new();
    for k in 0..n {
        got.extend(s.push(&[views[0][k], views[1][k]]).unwrap());
    }
    let before = got.len();
    assert!(before < n);
    got.extend(s.finish().unwrap());
    assert_eq!(
        got.iter().map(|g| g.index).collect::<Vec<_>>(),
        (0..n).collect::<Vec<_>>(),
        "each frame exactly once, in order"
    );
    assert!(s.finish().unwrap().is_empty());
    // Shorter than a window: everything comes from finish, equal to lifting the whole (padded) sequence.
    let short: Vec<Vec<Frame2d>> = views.iter().map(|v| v[..m.window - 3].to_vec()).collect();
    let whole = m.lift(&short).unwrap();
    let mut s = Streaming::new(&m, 2, 4);
    for k in 0..short[0].len() {
        assert!(s.push(&[short[0][k], short[1][k]]).unwrap().is_empty());
    }
    let tail = s.finish().unwrap();
    assert_eq!(tail.len(), short[0].len());
    for f in tail {
        let (k, p) = (f.index, f.pose);
        // lift blends (w * pose) / w: two f32 roundings, so a few ulp apart at most.
        for j in 0..J {
            for c in 0..3 {
                let (a, b) = (p[j][c], whole.poses[k][j][c]);
                assert!(
                    (a - b).abs() <= 5e-7 * b.abs() + 1e-12,
                    "frame {k} joint {j}: {a} vs {b}"
                );
            }
        }
    }
}

#[test]
fn outputs_in_every_format() {
    let m = tiny_model();
    let views: Vec<Vec<Frame2d>> = (0..3)
        .map(|v| (0..20).map(|k| Some(person(k + v))).collect())
        .collect();
    let l = m.lift(&views).unwrap();
    let d = tmp("out");
    let scale = output::height_scale(&l.poses, 1.8);
    for ext in ["json", "csv", "trc", "safetensors"] {
        let p = d.join(format!("o.{ext}"));
        let f = output::OutFormat::choose(None, &p).unwrap();
        let opts = output::OutputOptions {
            angles: true,
            ..output::OutputOptions::new(f, 30.0, output::Scaling::Height(1.8))
        };
        let used = output::write(&p, &l, &opts).unwrap().scale;
        assert_eq!(
            used, scale,
            "{ext}: a clip shorter than HEIGHT_FRAMES is scaled by its whole median"
        );
        assert!(std::fs::metadata(&p).unwrap().len() > 100, "{ext}");
    }
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("o.json")).unwrap()).unwrap();
    assert_eq!(v["frames"].as_array().unwrap().len(), 20);
    assert_eq!(v["frames"][0]["pose"].as_array().unwrap().len(), J);
    assert_eq!(
        v["frames"][0]["angles"].as_array().unwrap().len(),
        sta_tfm::infer::angles::NAMES.len()
    );
    let trc = std::fs::read_to_string(d.join("o.trc")).unwrap();
    assert!(
        trc.starts_with("PathFileType\t4")
            && trc.contains("\tHip\t\t\tRHip\t")
            && trc.lines().count() == 6 + 20
    );
    // The safetensors output reads back as a motion clip (joints3d [T, 17, 3]).
    let clip =
        sta_tfm::data::motion::load_safetensors(&d.join("o.safetensors"), &Default::default())
            .unwrap();
    assert_eq!(clip.joints.len(), 20);
    // Height rescaling: the median standing height is 1.8 m.
    let mut h: Vec<f32> = l
        .poses
        .iter()
        .map(|p| output::height_proxy(&p.map(|q| q.map(|c| c * scale))))
        .collect();
    h.sort_by(f32::total_cmp);
    assert!((h[h.len() / 2] - 1.8).abs() < 1e-4);
    // With angles, the TRC has its .mot beside it.
    assert!(d.join("o.mot").exists());
    assert!(output::OutFormat::choose(None, Path::new("x.txt")).is_err());
}

#[test]
fn joint_angles_of_a_straight_and_a_bent_leg() {
    use sta_tfm::data::skeleton::h36m;
    use sta_tfm::infer::angles;
    // An upright T-ish pose, Z up: legs straight down, arms straight out sideways.
    let mut p = [[0.0f32; 3]; J];
    p[h36m::L_HIP] = [0.1, 0.0, 0.0];
    p[h36m::R_HIP] = [-0.1, 0.0, 0.0];
    p[h36m::L_KNEE] = [0.1, 0.0, -0.45];
    p[h36m::R_KNEE] = [-0.1, 0.0, -0.45];
    p[h36m::L_ANKLE] = [0.1, 0.0, -0.9];
    p[h36m::R_ANKLE] = [-0.1, 0.0, -0.9];
    p[h36m::SPINE] = [0.0, 0.0, 0.25];
    p[h36m::THORAX] = [0.0, 0.0, 0.5];
    p[h36m::L_SHOULDER] = [0.2, 0.0, 0.5];
    p[h36m::R_SHOULDER] = [-0.2, 0.0, 0.5];
    p[h36m::L_ELBOW] = [0.5, 0.0, 0.5];
    p[h36m::R_ELBOW] = [-0.5, 0.0, 0.5];
    p[h36m::L_WRIST] = [0.8, 0.0, 0.5];
    p[h36m::R_WRIST] = [-0.5, 0.0, 0.8]; // right elbow bent 90 degrees
    let a = angles::angles(&p);
    let get = |n: &str| a[angles::NAMES.iter().position(|x| *x == n).unwrap()];
    assert!(get("left_knee_flexion").abs() < 1e-3);
    assert!(get("left_hip_flexion").abs() < 1e-3 && get("left_hip_abduction").abs() < 1e-3);
    assert!(get("trunk_inclination").abs() < 1e-3);
    assert!((get("right_elbow_flexion") - 90.0).abs() < 1e-3);
    assert!(
        (get("left_shoulder_abduction") - 90.0).abs() < 1e-3,
        "{}",
        get("left_shoulder_abduction")
    );
    assert!(
        (get("right_shoulder_abduction") - 90.0).abs() < 1e-3,
        "{}",
        get("right_shoulder_abduction")
    );
    // Bend the left knee 90 degrees with the shank going backward (-y is back when forward is +y).
    p[h36m::L_ANKLE] = [0.1, -0.45, -0.45];
    assert!((angles::angles(&p)[0] - 90.0).abs() < 1e-3);
}

#[test]
fn mmpose_coco_and_mediapipe_files() {
    let d = tmp("formats");
    let kp17: Vec<[f64; 2]> = (0..17)
        .map(|j| [100.0 + j as f64, 200.0 + 3.0 * j as f64])
        .collect();
    let big: Vec<[f64; 2]> = kp17.iter().map(|p| [p[0] * 3.0, p[1] * 3.0]).collect();
    let mm = serde_json::json!([
        {"frame_id": 0, "instances": [{"keypoints": kp17, "keypoint_scores": vec![0.9; 17]}, {"keypoints": big, "keypoint_scores": vec![0.9; 17]}]},
        {"frame_id": 2, "instances": [{"keypoints": kp17, "keypoint_scores": vec![0.8; 17]}]}
    ]);
    let p = d.join("mm.json");
    std::fs::write(&p, mm.to_string()).unwrap();
    let v = source::read_view(&p, &Options::default()).unwrap();
    assert!(v.format.starts_with("mmpose"), "{}", v.format);
    assert_eq!(v.frames.len(), 3);
    assert!(v.frames[1].is_none(), "frame 1 is missing from the file");
    assert_eq!(v.multi_person_frames, 1);
    // The larger person is the main subject in frame 0 (pelvis of the 3x copy).
    assert!((v.frames[0].unwrap()[0][0] - 3.0 * 111.5).abs() < 1e-3);
    let coco: Vec<serde_json::Value> = (0..3).map(|i| serde_json::json!({"image_id": 10 + i, "keypoints": (0..51).map(|k| if k % 3 == 2 { 2.0 } else { k as f64 }).collect::<Vec<_>>(), "score": 0.9})).collect();
    let p = d.join("coco.json");
    std::fs::write(&p, serde_json::Value::Array(coco).to_string()).unwrap();
    let v = source::read_view(&p, &Options::default()).unwrap();
    assert_eq!(v.frames.len(), 3);
    assert!(v.format.starts_with("coco"));
    let lm: Vec<serde_json::Value> = (0..33)
        .map(|j| serde_json::json!({"x": 0.4 + 0.001 * j as f64, "y": 0.5, "visibility": 0.9}))
        .collect();
    let mp =
        serde_json::json!({"image_width": 1280, "image_height": 720, "frames": [lm, null, lm]});
    let p = d.join("mp.json");
    std::fs::write(&p, mp.to_string()).unwrap();
    let v = source::read_view(&p, &Options::default()).unwrap();
    assert_eq!(v.frames.len(), 3);
    assert!(v.frames[1].is_none());
    assert!(
        (v.frames[0].unwrap()[0][1] - 360.0).abs() < 1e-3,
        "pixels from normalised coordinates"
    );
    // Wrong keypoint counts for the declared format.
    let (k12, s12) = (vec![[1.0, 2.0]; 12], vec![0.5; 12]);
    let bad = serde_json::json!([{"frame_id": 0, "instances": [{"keypoints": k12, "keypoint_scores": s12}]}]);
    std::fs::write(d.join("bad.json"), bad.to_string()).unwrap();
    let e = source::read_view(&d.join("bad.json"), &fmt("mmpose"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("12 keypoints") && e.contains("bad.json"), "{e}");
}

fn csv_header() -> String {
    let mut h = String::from("frame");
    for n in sta_tfm::data::skeleton::H36M_NAMES {
        h.push_str(&format!(",{n}_x,{n}_y,{n}_c"));
    }
    h
}

fn csv_row(t: usize, kp: &[[f32; 3]; J]) -> String {
    let mut r = t.to_string();
    for k in kp {
        r.push_str(&format!(",{},{},{}", k[0], k[1], k[2]));
    }
    r
}

#[test]
fn csv_views_stream_frame_by_frame() {
    use sta_tfm::infer::source::FrameSource;
    let m = tiny_model();
    let d = tmp("csvstream");
    let n = 2000;
    let paths: Vec<PathBuf> = (0..2)
        .map(|v| {
            let p = d.join(format!("cam{v}.csv"));
            // Every 7th frame missing (rows may be absent).
            let rows: Vec<String> = (0..n)
                .filter(|t| t % 7 != 3)
                .map(|t| csv_row(t, &person((t + v) % 40)))
                .collect();
            std::fs::write(&p, format!("{}\n{}\n", csv_header(), rows.join("\n"))).unwrap();
            p
        })
        .collect();
    let whole: Vec<Vec<Frame2d>> = paths
        .iter()
        .map(|p| source::read_view(p, &Options::default()).unwrap().frames)
        .collect();
    assert_eq!(whole[0].len(), n);
    assert!(whole[0][3].is_none() && whole[0][4].is_some());
    let want = m.lift(&whole).unwrap();
    let mut streams: Vec<_> = paths
        .iter()
        .map(|p| source::open_view(p, &Options::default()).unwrap())
        .collect();
    assert_eq!(streams[0].frames(), n);
    let mut refs: Vec<&mut dyn FrameSource> = streams
        .iter_mut()
        .map(|s| s as &mut dyn FrameSource)
        .collect();
    let read = std::cell::Cell::new(0usize);
    let mut most_ahead = 0usize;
    let mut got = 0usize;
    let mut on_input = |t: usize, f: &[Frame2d]| {
        assert_eq!((t, f), (read.get(), &[whole[0][t], whole[1][t]][..]));
        read.set(t + 1);
    };
    let hooks = sta_tfm::infer::LiftHooks {
        input: Some(&mut on_input),
        ..Default::default()
    };
    m.lift_sources_with(&mut refs, hooks, &mut |f| {
        assert_eq!(f.pose, want.poses[f.index]);
        most_ahead = most_ahead.max(read.get() - f.index);
        got += 1;
        Ok(())
    })
    .unwrap();
    assert_eq!(got, n);
    // Reading runs ahead of the output by at most one batch of 8 windows plus a window.
    let bound = 8 * (m.window / 2) + m.window;
    assert!(
        most_ahead <= bound,
        "input ran {most_ahead} frames ahead of the output (bound {bound})"
    );
}

#[test]
fn a_bad_row_deep_in_a_streamed_view_names_its_line_and_leaves_no_output() {
    let d = tmp("csvbad");
    let rows: Vec<String> = (0..300)
        .map(|t| {
            if t == 250 {
                format!("{t},oops")
            } else {
                csv_row(t, &person(t % 9))
            }
        })
        .collect();
    let a = d.join("a.csv");
    std::fs::write(&a, format!("{}\n{}\n", csv_header(), rows.join("\n"))).unwrap();
    let e = source::open_view(&a, &fmt("csv")).unwrap_err().to_string();
    assert!(e.contains("line 252") && e.contains("columns"), "{e}");
    // Out-of-order rows still read, with a note.
    let b = d.join("b.csv");
    std::fs::write(
        &b,
        format!(
            "{}\n{}\n{}\n",
            csv_header(),
            csv_row(5, &person(1)),
            csv_row(2, &person(2))
        ),
    )
    .unwrap();
    let v = source::read_view(&b, &fmt("csv")).unwrap();
    assert_eq!(v.frames.len(), 6);
    assert!(v.frames[2].is_some() && v.frames[5].is_some() && v.frames[3].is_none());
    assert!(
        v.notes.iter().any(|n| n.contains("not in frame order")),
        "{:?}",
        v.notes
    );
    // An OpenPose folder whose late frame file is broken: the error names it, and
    // `infer` leaves no partial output behind.
    let op = d.join("op");
    std::fs::create_dir_all(&op).unwrap();
    let good = std::fs::read_to_string(
        sample()
            .join("cam01_json")
            .read_dir()
            .unwrap()
            .map(|e| e.unwrap().path())
            .min()
            .unwrap(),
    )
    .unwrap();
    for t in 0..260 {
        std::fs::write(
            op.join(format!("f{t:05}.json")),
            if t == 240 {
                "{\"people\": ["
            } else {
                good.as_str()
            },
        )
        .unwrap();
    }
    let out = d.join("poses.json");
    let req = sta_tfm::infer::InferRequest {
        weights: Some(tiny_model_path()),
        ..sta_tfm::infer::InferRequest::new(vec![op.clone(), op.clone()], out.clone())
    };
    let e = sta_tfm::infer::run(&req, &Device::Cpu)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("f00240.json") && e.contains("malformed JSON"),
        "{e}"
    );
    assert!(!out.exists());
    assert_eq!(
        std::fs::read_dir(&d)
            .unwrap()
            .filter(|e| e
                .as_ref()
                .unwrap()
                .file_name()
                .to_string_lossy()
                .starts_with("poses"))
            .count(),
        0,
        "a temporary output file was left"
    );
}

fn tiny_model_path() -> PathBuf {
    let d = tmp(&format!("modelp-{:?}", std::thread::current().id()).replace(['(', ')'], ""));
    let p = d.join("m.safetensors");
    LoadedModel::init("sta-tfm", "tiny", &Device::Cpu, 1)
        .unwrap()
        .save(&p, &Default::default())
        .unwrap();
    p
}

#[test]
fn single_document_json_views_stream_in_or_out_of_order() {
    let d = tmp("jsonstream");
    let n = 3000;
    let frame = |t: usize| {
        let kp: Vec<[f64; 2]> = (0..17)
            .map(|j| [300.0 + j as f64 + (t % 13) as f64, 200.0 + 5.0 * j as f64])
            .collect();
        serde_json::json!({"frame_id": t, "instances": [{"keypoints": kp, "keypoint_scores": vec![0.9; 17]}]})
    };
    // Every 10th frame absent; wrapped in MMPose's {"meta_info", "instance_info"} object.
    let frames: Vec<serde_json::Value> = (0..n).filter(|t| t % 10 != 4).map(frame).collect();
    let p = d.join("long.json");
    std::fs::write(
        &p,
        serde_json::json!({"meta_info": {"dataset_name": "coco"}, "instance_info": frames})
            .to_string(),
    )
    .unwrap();
    let streamed = source::read_view(&p, &Options::default()).unwrap();
    assert!(
        !streamed
            .notes
            .iter()
            .any(|x| x.contains("not in frame order")),
        "{:?}",
        streamed.notes
    );
    assert_eq!(streamed.frames.len(), n);
    for (t, f) in streamed.frames.iter().enumerate() {
        // COCO-17: the pelvis is the mean of the hips (points 11 and 12).
        let want = (t % 10 != 4).then_some([300.0 + 11.5 + (t % 13) as f32, 257.5, 0.9]);
        assert_eq!(f.map(|k| k[0]), want, "frame {t}");
    }
    // Out of frame order: held until each frame is read, with a note; the same
    // frames as the sorted file.
    let shuffled = serde_json::json!([frame(3), frame(1), frame(2)]);
    let q = d.join("shuffled.json");
    std::fs::write(&q, shuffled.to_string()).unwrap();
    let v = source::read_view(&q, &Options::default()).unwrap();
    assert!(
        v.notes.iter().any(|x| x.contains("not in frame order")),
        "{:?}",
        v.notes
    );
    assert_eq!(v.frames.len(), 4);
    assert!(v.frames[0].is_none());
    assert_eq!(v.frames[1..], streamed.frames[1..4]);
    // Malformed deep in the file: the error names the file, line and column.
    let mut text = serde_json::json!(frames[..200]).to_string();
    text.truncate(text.len() - 40);
    let r = d.join("cut.json");
    std::fs::write(&r, format!("{text}}}]")).unwrap();
    let e = source::read_view(&r, &fmt("mmpose"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("cut.json") && e.contains("line 1, column") && e.contains("malformed JSON"),
        "{e}"
    );
}

#[test]
fn a_lifted_sequence_carries_its_scale_to_metres() {
    use sta_tfm::infer::Joint;
    let m = tiny_model();
    let views: Vec<Vec<Frame2d>> = (0..2)
        .map(|v| (0..20).map(|k| Some(person(k + v))).collect())
        .collect();
    let mut l = m.lift(&views).unwrap();
    // By default for a subject of the default height: the median standing height is 1.7 m.
    assert_eq!(l.height_m, output::DEFAULT_HEIGHT_M);
    let mut h: Vec<f32> = l.poses_m().iter().map(output::height_proxy).collect();
    h.sort_by(f32::total_cmp);
    // One multiplication per coordinate and the proxy's sums: f32 rounding only.
    assert!((h[h.len() / 2] - 1.7).abs() < 1e-5, "{}", h[h.len() / 2]);
    // The writer's scale for the same height is the same number.
    l.set_height(1.8);
    let d = tmp("scale");
    let opts =
        output::OutputOptions::new(output::OutFormat::Json, 30.0, output::Scaling::Height(1.8));
    let written = output::write(&d.join("p.json"), &l, &opts).unwrap();
    assert_eq!(written.scale, l.scale);
    assert_eq!(
        l.pose_m(3)[Joint::Head],
        l.poses[3][10].map(|c| c * l.scale)
    );
}
