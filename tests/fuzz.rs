//! The in-tree fuzz suite: for every parser, a seeded run of mutated real
//! inputs (bit flips, byte edits, deleted, repeated and swapped pieces,
//! extreme numbers and format keywords spliced in, truncation) through the
//! public loader, asserting that each input is read or refused with an error
//! that names its file, that nothing panics, and that memory stays bounded:
//! this binary's allocator refuses any allocation that would take the live
//! heap past 1 GiB (the process then aborts and the test fails), and each row
//! must stay within 256 MiB above where it started.
//!
//! One file though past 600 lines: every file under tests/ is its own test
//! binary, linked against the whole library, so each file more adds a link
//! to every build of the suite; the tests of one area share one file.
//!
//! Adding a parser is one row in `fuzz_rows!` below (named as its `cargo
//! fuzz` target with a `fuzz_` prefix; `STA_TFM_FUZZ_SEEDS=DIR` writes the
//! seeds to DIR/<target>/ as a starting corpus). `STA_TFM_FUZZ_CASES`
//! sets the cases per row (default 300, about a second per row here; the
//! `cargo fuzz` targets in fuzz/ run longer).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sta_tfm::data::motion::{self, LoadOptions};
use std::alloc::{GlobalAlloc, Layout, System};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// A heap that refuses to grow past `CAP` live bytes and records its peak.
struct Capped;

const CAP: usize = 1 << 30;
const ROW_CAP: usize = 256 << 20;
static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

fn grow(by: usize) -> bool {
    let now = LIVE.fetch_add(by, Ordering::Relaxed) + by;
    if now > CAP {
        LIVE.fetch_sub(by, Ordering::Relaxed);
        return false;
    }
    PEAK.fetch_max(now, Ordering::Relaxed);
    true
}

// SAFETY: every call is forwarded to the system allocator unchanged; the
// counters only decide whether to forward it (a refusal returns null, which
// the caller treats as allocation failure).
unsafe impl GlobalAlloc for Capped {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if !grow(l.size()) {
            return std::ptr::null_mut();
        }
        unsafe { System.alloc(l) }
    }
    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        if !grow(l.size()) {
            return std::ptr::null_mut();
        }
        unsafe { System.alloc_zeroed(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        LIVE.fetch_sub(l.size(), Ordering::Relaxed);
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, new: usize) -> *mut u8 {
        if new > l.size() && !grow(new - l.size()) {
            return std::ptr::null_mut();
        }
        let q = unsafe { System.realloc(p, l, new) };
        if q.is_null() {
            if new > l.size() {
                LIVE.fetch_sub(new - l.size(), Ordering::Relaxed);
            }
        } else if new < l.size() {
            LIVE.fetch_sub(l.size() - new, Ordering::Relaxed);
        }
        q
    }
}

#[global_allocator]
static HEAP: Capped = Capped;

/// Rows run one at a time, so each row's peak is its own.
static SERIAL: Mutex<()> = Mutex::new(());

fn fx(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

fn scratch(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sta-fuzz-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The first `lines` lines of a text fixture.
fn head(name: &str, lines: usize) -> Vec<u8> {
    let t = sta_tfm::data::textfile::decode(std::fs::read(fx(name)).unwrap());
    let mut s: String = t.lines().take(lines).collect::<Vec<_>>().join("\n");
    s.push('\n');
    s.into_bytes()
}

/// Extreme numbers and format words spliced into inputs.
const DICT: &[&str] = &[
    "18446744073709551615",
    "4294967296",
    "1000000000",
    "-1",
    "0",
    "-0",
    "1e308",
    "-1e308",
    "1e-320",
    "NaN",
    "inf",
    "-inf",
    "\n",
    " ",
    "{",
    "}",
    "[",
    "]",
    "\"",
    ":",
    ",",
    "JOINT J {\nOFFSET 0 0 0\nCHANNELS 3 Xrotation Yrotation Zrotation\n",
    "End Site",
    "CHANNELS 0",
    "CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation",
    "MOTION\nFrames: 18446744073709551615\nFrame Time: 0.01\n",
    "Frame Time: 0",
    "ROOT",
    "root",
    "begin\nname x\nend\n",
    ":hierarchy\nbegin\nroot lfemur\nlfemur lfemur\nend\n",
    "dof rx ry rz",
    "lfemur 1 2 3",
    "\"Frames\": [[]]",
    "\"dtype\":\"F32\"",
    "\"shape\":[1000000000,1000000000]",
    "\"data_offsets\":[0,18446744073709551615]",
    "\"views\": 100000",
    "\"window\": 1000000",
    "\"fps\": 0",
    "\"confidence\": [1, 0]",
    "heads",
    "depth",
];

fn mutate(rng: &mut ChaCha8Rng, seed: &[u8], extra: &[&str]) -> Vec<u8> {
    let mut b = seed.to_vec();
    for _ in 0..rng.random_range(1..=4) {
        let n = b.len();
        let at = if n == 0 { 0 } else { rng.random_range(0..n) };
        match rng.random_range(0..9) {
            0 if n > 0 => b[at] ^= 1 << rng.random_range(0..8),
            1 if n > 0 => b[at] = *b"\0\n{}-.e9 \xff".get(rng.random_range(0..10)).unwrap(),
            2 if n > 0 => {
                let len = rng.random_range(1..=64.min(n - at));
                b.drain(at..at + len);
            }
            3 if n > 0 => {
                let len = rng.random_range(1..=256.min(n - at));
                let piece = b[at..at + len].to_vec();
                let to = rng.random_range(0..=n);
                for _ in 0..rng.random_range(1..=4) {
                    b.splice(to..to, piece.iter().copied());
                }
            }
            4 | 5 => {
                let words = if extra.is_empty() || rng.random_bool(0.5) {
                    DICT
                } else {
                    extra
                };
                let w = words[rng.random_range(0..words.len())];
                b.splice(at..at, w.bytes());
            }
            6 if n > 0 => {
                // Replace a number (a run of digits) with an extreme one.
                let start = (at..n).find(|&i| b[i].is_ascii_digit());
                if let Some(s) = start {
                    let e = (s..n).find(|&i| !b[i].is_ascii_digit()).unwrap_or(n);
                    let w = DICT[rng.random_range(0..12)];
                    b.splice(s..e, w.bytes());
                }
            }
            7 => b.truncate(at),
            _ if n > 2 => {
                // Swap two lines.
                let lines: Vec<usize> = (0..n).filter(|&i| b[i] == b'\n').collect();
                if lines.len() > 2 {
                    let i = rng.random_range(0..lines.len() - 1);
                    let j = rng.random_range(0..lines.len() - 1);
                    let (a0, a1) = (lines[i] + 1, lines[i + 1]);
                    let (c0, c1) = (lines[j] + 1, lines[j + 1]);
                    if a1 < c0 {
                        let (x, y) = (b[a0..a1].to_vec(), b[c0..c1].to_vec());
                        b.splice(c0..c1, x);
                        b.splice(a0..a1, y);
                    }
                }
            }
            _ => {}
        }
    }
    b
}

/// A parser call on a file.
type Reader = Box<dyn Fn(&Path) -> sta_tfm::Result<()>>;

/// One parser under test.
struct Row {
    /// Seed inputs (real files or their heads) and the file name each is written as.
    seeds: Vec<(Vec<u8>, String)>,
    /// Words of this format to splice in, besides `DICT`.
    words: &'static [&'static str],
    /// Read the file at the path (in `dir`); any error must name that file.
    run: Reader,
    /// Files the parser reads besides the mutated one, written into the folder first.
    setup: Box<dyn Fn(&Path)>,
}

fn cases() -> usize {
    std::env::var("STA_TFM_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(300)
}

fn run_row(tag: &str, row: Row) {
    let _serial = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let dir = scratch(tag);
    (row.setup)(&dir);
    let base = LIVE.load(Ordering::Relaxed);
    PEAK.store(base, Ordering::Relaxed);
    let mut rng = ChaCha8Rng::seed_from_u64(0x5eed ^ tag.len() as u64);
    let (mut ok, mut refused) = (0usize, 0usize);
    let t0 = std::time::Instant::now();
    // STA_TFM_FUZZ_SEEDS=DIR: also write the seeds to DIR/<row>/ (a corpus for fuzz/).
    if let Some(out) = std::env::var_os("STA_TFM_FUZZ_SEEDS") {
        let out = Path::new(&out).join(tag.trim_start_matches("fuzz_"));
        std::fs::create_dir_all(&out).unwrap();
        for (k, (seed, _)) in row.seeds.iter().enumerate() {
            std::fs::write(out.join(format!("seed{k}")), seed).unwrap();
        }
    }
    // The seeds themselves must be read.
    for (seed, name) in &row.seeds {
        let p = dir.join(name);
        std::fs::write(&p, seed).unwrap();
        if let Err(e) = (row.run)(&p) {
            panic!("{tag}: the unmutated seed {name} fails: {e}");
        }
    }
    for case in 0..cases() {
        let (seed, name) = &row.seeds[case % row.seeds.len()];
        let input = mutate(&mut rng, seed, row.words);
        let p = dir.join(name);
        std::fs::write(&p, &input).unwrap();
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| (row.run)(&p)));
        match r {
            Ok(Ok(())) => ok += 1,
            Ok(Err(e)) => {
                let msg = e.to_string();
                let stem = Path::new(name)
                    .file_stem()
                    .unwrap()
                    .to_string_lossy()
                    .into_owned();
                assert!(
                    msg.contains(&stem) || msg.contains(&*dir.to_string_lossy()),
                    "{tag} case {case}: the error does not name the file: {msg}\ninput kept at {}",
                    keep(tag, case, &input)
                );
                refused += 1;
            }
            Err(_) => panic!(
                "{tag} case {case}: panicked; input kept at {}",
                keep(tag, case, &input)
            ),
        }
        let peak = PEAK.load(Ordering::Relaxed).saturating_sub(base);
        assert!(
            peak <= ROW_CAP,
            "{tag} case {case}: {} MiB allocated; input kept at {}",
            peak >> 20,
            keep(tag, case, &input)
        );
    }
    eprintln!(
        "{tag}: {} cases in {:.1} s, {ok} read, {refused} refused with an error naming the file, peak {} KiB above the start",
        cases(),
        t0.elapsed().as_secs_f64(),
        (PEAK.load(Ordering::Relaxed).saturating_sub(base)) >> 10
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Save a failing input where the message says.
fn keep(tag: &str, case: usize, input: &[u8]) -> String {
    let p = std::env::temp_dir().join(format!("sta-fuzz-failure-{tag}-{case}"));
    let _ = std::fs::write(&p, input);
    p.display().to_string()
}

fn load(p: &Path) -> sta_tfm::Result<()> {
    motion::load_file(p, &LoadOptions::default()).map(|_| ())
}

fn nothing(_: &Path) {}

macro_rules! fuzz_rows {
    ($($name:ident => $row:expr,)*) => {
        $(
            #[test]
            fn $name() {
                run_row(stringify!($name), $row);
            }
        )*
    };
}

fn small_dataset(dir: &Path) -> PathBuf {
    let d = dir.join("ds");
    if !d.join("dataset.json").exists() {
        let m = motion::load_file(
            &fx("mocap_formats/latin1/latin1_01.amc"),
            &LoadOptions::default(),
        )
        .unwrap();
        let rig = sta_tfm::data::rig::RigConfig {
            window: 4,
            stride: 4,
            fps: 30.0,
            ..Default::default()
        };
        let split = sta_tfm::data::dataset::SplitConfig {
            test: 0.0,
            val: 0.0,
            ..Default::default()
        };
        sta_tfm::data::dataset::write(&d, &[m], &rig, &split, &mut |_, _| {}).unwrap();
    }
    d
}

fn tiny_model_bytes(checkpoint: bool) -> Vec<u8> {
    use sta_tfm::model::LoadedModel;
    let dir = scratch(if checkpoint {
        "seed-ckpt"
    } else {
        "seed-model"
    });
    let p = dir.join("m.safetensors");
    let m = LoadedModel::init("mpl", "tiny", &sta_tfm::Device::Cpu, 0).unwrap();
    if checkpoint {
        use sta_tfm::ops::adamw::AdamWConfig;
        use sta_tfm::train::checkpoint::save_checkpoint;
        use sta_tfm::train::config::TrainConfig;
        use sta_tfm::train::optimizer::AdamW;
        use sta_tfm::train::precision::LossScaler;
        let opt = AdamW::new(AdamWConfig::default(), &m.store);
        let scaler = LossScaler::new(1.0);
        save_checkpoint(&p, &m, &opt, 1, &TrainConfig::default(), &scaler).unwrap();
    } else {
        m.save(&p, &Default::default()).unwrap();
    }
    let b = std::fs::read(&p).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    b
}

/// A 2D fixture (tests/fixtures/2d).
fn fx2d(rel: &str) -> Vec<u8> {
    std::fs::read(fx("2d").join(rel)).unwrap()
}

/// The first `n` elements of a 2D fixture that is a JSON list, as JSON.
fn first_of(rel: &str, n: usize) -> Vec<u8> {
    let v: serde_json::Value = serde_json::from_slice(&fx2d(rel)).unwrap();
    let a: Vec<serde_json::Value> = v.as_array().unwrap().iter().take(n).cloned().collect();
    serde_json::Value::Array(a).to_string().into_bytes()
}

/// Copy the named frame files of a fixture folder into `dir`.
fn frames_into(dir: &Path, folder: &str, names: &[&str]) {
    for n in names {
        std::fs::write(dir.join(n), fx2d(&format!("{folder}/{n}"))).unwrap();
    }
}

/// Read a 2D view the way `infer --format auto` does.
fn view(p: &Path) -> sta_tfm::Result<()> {
    sta_tfm::infer::source::read_view(p, &Default::default()).map(|_| ())
}

/// Read the folder a frame file is in, as a view.
fn folder_view(p: &Path) -> sta_tfm::Result<()> {
    view(p.parent().unwrap())
}

/// Words of the 2D formats.
const WORDS_2D: &[&str] = &[
    "\"people\"",
    "\"pose_keypoints_2d\"",
    "\"person_id\"",
    "NaN",
    "Infinity",
    "-Infinity",
    "3e38",
    "\"frame_id\": 10000000",
    "\"frame_id\": 18446744073709551615",
    "\"image_id\"",
    "\"image_id\": \"9.jpg\"",
    "\"image_id\": \"999999999999999999.jpg\"",
    "\"idx\"",
    "\"instances\"",
    "\"instance_info\"",
    "\"predictions\"",
    "\"keypoints\"",
    "\"keypoint_scores\"",
    "\"track_id\"",
    "\"frames\"",
    "\"image_width\": 0",
    "\"image_height\": 1e308",
    "\"visibility\"",
    "\"presence\"",
    "\"pose_landmarks\"",
    "\"x\"",
    "null",
    "[[[[[[[[[[[[",
];

fuzz_rows! {
    fuzz_source_openpose => Row {
        // The first frame file of a Pose2Sim HALPE_26 folder (detection reads it).
        seeds: vec![(fx2d("pose2sim_halpe26/cam01_json/cam01_000000.json"), "cam01_000000.json".into())],
        words: WORDS_2D,
        run: Box::new(folder_view),
        setup: Box::new(|d: &Path| {
            frames_into(d, "pose2sim_halpe26/cam01_json", &["cam01_000001.json", "cam01_000007.json"]);
        }),
    },
    fuzz_source_mmpose_images => Row {
        seeds: vec![(fx2d("mmpose_images/frame_0.json"), "frame_0.json".into())],
        words: WORDS_2D,
        run: Box::new(folder_view),
        setup: Box::new(|d: &Path| {
            frames_into(d, "mmpose_images", &["frame_1.json", "frame_10.json"]);
        }),
    },
    fuzz_source_mmpose => Row {
        seeds: vec![
            (first_of("mmpose_predictions.json", 4), "predictions.json".into()),
            ({
                // The video layout, MMPose's {"meta_info", "instance_info"} object.
                let v: serde_json::Value = serde_json::from_slice(&first_of("mmpose_predictions.json", 4)).unwrap();
                let frames: Vec<serde_json::Value> = v.as_array().unwrap().iter().enumerate()
                    .map(|(i, r)| serde_json::json!({"frame_id": i, "instances": r["predictions"][0]}))
                    .collect();
                serde_json::json!({"meta_info": {"dataset_name": "coco"}, "instance_info": frames}).to_string().into_bytes()
            }, "video.json".into()),
        ],
        words: WORDS_2D,
        run: Box::new(view),
        setup: Box::new(nothing),
    },
    fuzz_source_alphapose => Row {
        seeds: vec![(first_of("alphapose/alphapose-results.json", 9), "alphapose-results.json".into())],
        words: WORDS_2D,
        run: Box::new(view),
        setup: Box::new(nothing),
    },
    fuzz_source_mediapipe => Row {
        seeds: vec![
            (first_of("mediapipe_tasks.json", 3), "tasks.json".into()),
            (first_of("mediapipe_frames.json", 4), "frames.json".into()),
        ],
        words: WORDS_2D,
        run: Box::new(view),
        setup: Box::new(nothing),
    },
    fuzz_source_csv => Row {
        seeds: vec![({
            let names = sta_tfm::data::skeleton::H36M_NAMES;
            let head: Vec<String> = names.iter().flat_map(|n| ["x", "y", "c"].map(|a| format!("{n}_{a}"))).collect();
            let mut s = format!("frame,{}\n", head.join(","));
            for f in [0, 1, 3, 2] {
                let row: Vec<String> = (0..51).map(|k| if k % 3 == 2 { "0.9".into() } else { format!("{:.2}", 500.0 + 40.0 * (k as f64 * 0.3 + f as f64 * 0.1).sin()) }).collect();
                s.push_str(&format!("{f},{}\n", row.join(",")));
            }
            s.into_bytes()
        }, "keypoints.csv".into())],
        words: &["pelvis_x", "frame", ",", "10000000", "3e38", "NaN", "inf", "-1"],
        run: Box::new(view),
        setup: Box::new(nothing),
    },
    fuzz_bvh => Row {
        seeds: vec![
            (std::fs::read(fx("mocap_formats/names/asf_names.bvh")).unwrap(), "asf.bvh".into()),
            (std::fs::read(fx("mocap_formats/names/mixamo.bvh")).unwrap(), "mixamo.bvh".into()),
            (std::fs::read(fx("mocap_formats/names/daz_genesis.bvh")).unwrap(), "daz.bvh".into()),
        ],
        words: &["HIERARCHY", "OFFSET", "Frames:", "mixamorig:", "LeftUpLeg", "Head_end", "Xposition"],
        run: Box::new(load),
        setup: Box::new(nothing),
    },
    fuzz_asf => Row {
        seeds: vec![(std::fs::read(fx("mocap/02.asf")).unwrap(), "skel.asf".into())],
        words: &[":bonedata", ":hierarchy", ":root", "axis 0 0 0 XYZ", "length 1e308", "direction 0 0 0", "order TX TY TZ RX RY RZ RX"],
        run: Box::new(|p: &Path| {
            let opts = LoadOptions { asf: Some(p.to_path_buf()), ..Default::default() };
            motion::load_file(&p.with_file_name("skel_01.amc"), &opts).map(|_| ())
        }),
        setup: Box::new(|d: &Path| {
            std::fs::write(d.join("skel_01.amc"), head("mocap_formats/latin1/latin1_01.amc", 100)).unwrap();
        }),
    },
    fuzz_amc => Row {
        seeds: vec![(head("mocap_formats/latin1/latin1_01.amc", 200), "skel_01.amc".into())],
        words: &["root 0 0 0 0 0 0", "lfemur", "head 0", ":DEGREES", "1\n"],
        run: Box::new(load),
        setup: Box::new(|d: &Path| {
            std::fs::copy(fx("mocap/02.asf"), d.join("skel.asf")).unwrap();
        }),
    },
    fuzz_csv3d => Row {
        seeds: vec![({
            let names = sta_tfm::data::skeleton::H36M_NAMES;
            let head: Vec<String> = names.iter().flat_map(|n| ["x", "y", "z"].map(|a| format!("{n}_{a}"))).collect();
            let mut s = format!("frame,{}\n", head.join(","));
            for f in 0..4 {
                let row: Vec<String> = (0..51).map(|k| format!("{:.3}", (k as f64 * 0.01 + f as f64 * 0.1).sin())).collect();
                s.push_str(&format!("{f},{}\n", row.join(",")));
            }
            s.into_bytes()
        }, "joints.csv".into())],
        words: &["pelvis_x", ",", "#"],
        run: Box::new(|p: &Path| {
            motion::load_file(p, &LoadOptions { fps: Some(30.0), ..Default::default() }).map(|_| ())
        }),
        setup: Box::new(nothing),
    },
    fuzz_deepmimic => Row {
        seeds: vec![({
            let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(fx("mocap_formats/deepmimic/humanoid3d_walk.txt")).unwrap()).unwrap();
            let frames: Vec<serde_json::Value> = v["Frames"].as_array().unwrap()[..6].to_vec();
            serde_json::json!({"Loop": "wrap", "Frames": frames}).to_string().into_bytes()
        }, "walk.txt".into())],
        words: &["\"Frames\"", "\"Loop\"", "0.0333", "[0,0,0]", "1e400"],
        run: Box::new(load),
        setup: Box::new(nothing),
    },
    fuzz_motion_safetensors => Row {
        seeds: vec![({
            let d = scratch("seed-st");
            let p = d.join("m.safetensors");
            let data: Vec<f32> = (0..3 * 17 * 3).map(|i| (i as f32 * 0.1).sin()).collect();
            let meta = std::collections::HashMap::from([("fps".to_string(), "30".to_string())]);
            sta_tfm::io::tensors::write(&p, &[("joints3d".to_string(), vec![3, 17, 3], &data[..])], &meta).unwrap();
            let b = std::fs::read(&p).unwrap();
            let _ = std::fs::remove_dir_all(&d);
            b
        }, "joints.safetensors".into())],
        words: &["joints3d", "\"fps\":\"1e9\"", "\"units\":\"inf\""],
        run: Box::new(load),
        setup: Box::new(nothing),
    },
    fuzz_weights => Row {
        seeds: vec![(tiny_model_bytes(false), "model.safetensors".into())],
        words: &["\"arch\":\"mpl\"", "\"heads\":\"0\"", "\"dim\":\"1000000000\"", "\"depth\":\"1000000000\"", "\"mlp_ratio\":\"1e9\"", "\"views\":\"100000\""],
        run: Box::new(|p: &Path| sta_tfm::model::LoadedModel::load(p, &sta_tfm::Device::Cpu).map(|_| ())),
        setup: Box::new(nothing),
    },
    fuzz_checkpoint => Row {
        seeds: vec![(tiny_model_bytes(true), "latest.safetensors".into())],
        words: &["\"batch\":0", "\"epochs\":0", "\"lr\":NaN", "\"step\":\"18446744073709551615\"", "train_config"],
        run: Box::new(|p: &Path| sta_tfm::train::checkpoint::load_checkpoint(p, &sta_tfm::Device::Cpu).map(|_| ())),
        setup: Box::new(nothing),
    },
    fuzz_manifest => Row {
        seeds: vec![({
            let d = scratch("seed-ds");
            let b = std::fs::read(small_dataset(&d).join("dataset.json")).unwrap();
            let _ = std::fs::remove_dir_all(&d);
            b
        }, "ds/dataset.json".into())],
        words: &["\"rig\"", "\"views\":", "\"window\":", "\"stride\":", "\"fps\":", "\"shards\"", "\"../x.safetensors\""],
        run: Box::new(|p: &Path| {
            let ds = sta_tfm::data::dataset::Dataset::open(p.parent().unwrap())?;
            for s in [sta_tfm::data::dataset::Split::Train, sta_tfm::data::dataset::Split::Val, sta_tfm::data::dataset::Split::Test] {
                ds.load(s)?;
            }
            Ok(())
        }),
        setup: Box::new(|d: &Path| {
            small_dataset(d);
        }),
    },
}
