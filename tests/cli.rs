//! The command line end to end on small inputs: exit codes, outputs, messages.

use std::path::{Path, PathBuf};
use std::process::Command;

fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_sta-tfm"));
    c.env("STA_TFM_DEVICE", "cpu").env_remove("RUST_BACKTRACE");
    c
}

fn fx(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(p)
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sta-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn run(c: &mut Command) -> (i32, String, String) {
    let o = c.output().unwrap();
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stdout).into(),
        String::from_utf8_lossy(&o.stderr).into(),
    )
}

#[test]
fn selftest_on_the_cpu_backend_passes_with_json() {
    let (code, out, _) = run(bin().args([
        "selftest",
        "--device",
        "cpu",
        "--kernel",
        "layernorm",
        "--json",
    ]));
    assert_eq!(code, 0);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["failed"], 0);
    assert!(v["passed"].as_u64().unwrap() > 5);
    assert!(v["device"].as_str().unwrap().starts_with("cpu"));
    let r = &v["results"][0];
    for k in [
        "kernel",
        "pass",
        "shape",
        "max_abs_err",
        "max_rel_err",
        "ok",
    ] {
        assert!(!r[k].is_null(), "result lacks {k}: {r}");
    }
}

#[test]
fn forward_reproduces_the_motionbert_fixture() {
    let d = tmp("fwd");
    let out = d.join("out.safetensors");
    let (code, stdout, err) = run(bin()
        .args(["forward", "--device", "cpu", "--weights"])
        .arg(fx("dstformer_small_weights.safetensors"))
        .arg("--input")
        .arg(fx("dstformer_small_io.safetensors"))
        .arg("--output")
        .arg(&out));
    assert_eq!(code, 0, "{err}");
    assert!(stdout.contains("rep: [2, 27, 17, 128]"));
    let got = sta_tfm::io::tensors::read(&out).unwrap();
    let want = sta_tfm::io::tensors::read(&fx("dstformer_small_io.safetensors")).unwrap();
    for k in ["rep", "out"] {
        let e = got.tensors[k]
            .data
            .iter()
            .zip(&want.tensors[k].data)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(e < 1e-4, "{k}: {e}");
    }
}

#[test]
fn init_then_inspect() {
    let d = tmp("init");
    let w = d.join("m.safetensors");
    let (code, out, err) = run(bin()
        .args([
            "init", "--arch", "mpl", "--preset", "tiny", "--seed", "4", "--out",
        ])
        .arg(&w));
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("parameters"));
    let (code, out, _) = run(bin().args(["inspect", "--weights"]).arg(&w));
    assert_eq!(code, 0);
    assert!(
        out.contains("arch: mpl")
            && out.contains("blocks.0.attn.qkv.weight")
            && out.contains("trainable")
    );
}

#[test]
fn motions_synth_and_render_sample() {
    let d = tmp("synth");
    let (code, out, err) = run(bin().arg("motions").arg(fx("mocap")));
    assert_eq!(code, 0, "{err}");
    assert!(
        out.contains("02_01") && out.contains("12_01") && out.contains("total: 3 clips"),
        "{out}"
    );
    let ds = d.join("ds");
    let (code, out, err) = run(bin()
        .arg("synth")
        .arg(fx("mocap"))
        .args(["--seed", "2", "--out"])
        .arg(&ds));
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("windows"), "{out}");
    let png = d.join("s.png");
    let (code, _, err) = run(bin()
        .arg("render-sample")
        .arg(&ds)
        .args(["--split", "train", "--index", "0", "--out"])
        .arg(&png));
    assert_eq!(code, 0, "{err}");
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[1..4], b"PNG");
    let (code, _, err) = run(bin()
        .arg("render-sample")
        .arg(&ds)
        .args(["--index", "100000", "--out"])
        .arg(&png));
    assert_eq!(
        code, 3,
        "an index the data does not have is an input error: {err}"
    );
    assert!(err.contains("out of range"), "{err}");
}

#[test]
fn bad_input_gets_a_message_not_a_panic() {
    let d = tmp("bad");
    let empty = d.join("empty.bvh");
    std::fs::write(&empty, "").unwrap();
    let (code, _, err) = run(bin().arg("motions").arg(&empty));
    assert_eq!(code, 3);
    assert!(
        err.contains("empty.bvh") && err.contains("empty file") && !err.contains("panicked"),
        "{err}"
    );
    let (code, _, err) = run(bin().args(["inspect", "--weights", "/nonexistent/w.safetensors"]));
    assert_eq!(code, 3);
    assert!(err.contains("/nonexistent/w.safetensors"), "{err}");
    let (code, _, err) = run(bin()
        .arg("synth")
        .arg(fx("mocap"))
        .args(["--kp-drop", "3-1", "--out"])
        .arg(d.join("x")));
    assert_eq!(code, 2);
    assert!(
        err.contains("kp-drop") || err.contains("MIN is larger"),
        "{err}"
    );
}

#[test]
fn principal_points_are_refused_with_the_flag_and_position_named() {
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/data/pose2sim");
    let d = tmp("pp");
    let infer = |extra: &[&str]| {
        let mut c = bin();
        c.arg("infer");
        for i in 1..=2 {
            c.arg("--view").arg(data.join(format!("cam0{i}_json")));
        }
        c.args(["--image-size", "1088x1920"])
            .args(extra)
            .arg("--out")
            .arg(d.join("p.json"));
        run(&mut c)
    };
    // Each case fails before anything is lifted or written, with exit status 3 (bad input).
    for (extra, expected) in [
        (
            &["--refine", "--principal-point", "544,960", "--principal-point", "544;960"][..],
            "--principal-point 2 of 2 (\"544;960\"): expected CX,CY",
        ),
        (
            &["--refine", "--principal-point", "540,", "--principal-point", "544,960"][..],
            "--principal-point 1 of 2",
        ),
        (
            &["--refine"]
                .into_iter()
                .chain(["--principal-point", "544,960"].repeat(3))
                .collect::<Vec<_>>()[..],
            "--principal-point given 3 times for 2 views",
        ),
        (
            &["--refine", "--principal-point", "544,2000"][..],
            "--principal-point 1 of 1 (544,2000): expected a point in the image, 0 to 1088 by 0 to 1920",
        ),
        (
            &["--principal-point", "544,960"][..],
            "--principal-point: the principal points are used only with --refine",
        ),
        // The other option of --refine alone.
        (
            &["--focal-tie", "0"][..],
            "--focal-tie: the focal tie is used only with --refine",
        ),
    ] {
        let (code, _, err) = infer(extra);
        assert_eq!(code, 3, "{extra:?}: {err}");
        assert!(
            err.contains(expected) && !err.contains("panicked"),
            "{extra:?}: {err}"
        );
        assert!(!d.join("p.json").exists());
    }
}

#[test]
fn demo_writes_poses_angles_and_a_gif() {
    if sta_tfm::model::default_weights().is_none() {
        panic!("weights/sta-tfm-small.safetensors is missing: the demo has no model to run");
    }
    let d = tmp("demo");
    let (code, out, err) = run(bin().args(["demo", "--out"]).arg(&d));
    assert_eq!(code, 0, "{err}");
    assert!(
        out.contains("poses.json") && out.contains("poses.gif"),
        "{out}"
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("poses.json")).unwrap()).unwrap();
    assert_eq!(v["frames"].as_array().unwrap().len(), 100);
    assert_eq!(v["units"]["position"], "m");
    let gif = std::fs::read(d.join("poses.gif")).unwrap();
    assert_eq!(&gif[..3], b"GIF");
    // The 100 frames of the 60 fps sample play in their own time, 1.67 s: every 2nd frame,
    // delays of whole 1/100 s (3, 4, 3, ...) that add up to the clip's clock, none under 2.
    let mut dec = gif::DecodeOptions::new()
        .read_info(std::io::Cursor::new(&gif))
        .unwrap();
    let mut delays = Vec::new();
    while let Some(f) = dec.read_next_frame().unwrap() {
        delays.push(f.delay as u32);
    }
    assert_eq!(delays.len(), 50);
    assert_eq!(delays.iter().sum::<u32>(), 167, "{delays:?}");
    assert!(delays.iter().all(|&x| x >= 2), "{delays:?}");
    assert!(out.contains("every 2nd frame"), "{out}");
}

#[test]
fn bench_times_the_attention_cases_and_reports_them_as_json() {
    let (code, out, err) = run(bin().args([
        "bench",
        "--device",
        "cpu",
        "--only",
        "attention",
        "--seconds",
        "0.01",
        "--json",
    ]));
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert!(v["device"].as_str().unwrap().starts_with("cpu"));
    let rows = v["results"].as_array().unwrap();
    // Four axes/shapes, forward and forward + backward each, nothing skipped at these sizes.
    assert_eq!(rows.len(), 8, "{out}");
    for r in rows {
        assert_eq!(r["group"], "attention");
        let (ms, gflop) = (r["ms"].as_f64().unwrap(), r["gflop"].as_f64().unwrap());
        assert!(
            ms > 0.0 && gflop > 0.0 && r["reps"].as_u64().unwrap() >= 1,
            "{r}"
        );
    }
    // A budget that cannot be met is refused with a message.
    let (code, _, err) = run(bin().args(["bench", "--device", "cpu", "--seconds", "0"]));
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--seconds"), "{err}");
}

#[test]
fn help_lists_commands_in_order_of_use_and_the_exit_statuses() {
    let (code, out, err) = run(bin().arg("--help"));
    assert_eq!(code, 0, "{err}");
    let order = [
        "demo",
        "infer",
        "batch",
        "compare-triangulation",
        "motions",
        "synth",
        "render-sample",
        "train",
        "eval",
        "experiments",
        "init",
        "inspect",
        "forward",
        "selftest",
        "devices",
        "bench",
    ];
    let at: Vec<usize> = order
        .iter()
        .map(|c| {
            out.find(&format!("\n  {c} "))
                .unwrap_or_else(|| panic!("{c} missing from --help:\n{out}"))
        })
        .collect();
    assert!(at.windows(2).all(|w| w[0] < w[1]), "order: {at:?}\n{out}");
    assert!(
        out.contains("2 usage error") && out.contains("3 input or data error"),
        "{out}"
    );
}

#[test]
fn choices_are_listed_by_help_and_refused_at_parse_time() {
    for (cmd, listed) in [
        (
            "eval",
            &[
                "ordered",
                "random",
                "triangulation",
                "mpl-sg",
                "test",
                "val",
            ][..],
        ),
        (
            "train",
            &[
                "dstformer",
                "sta-tfm",
                "mpl",
                "mb-lite",
                "openmpl",
                "f32",
                "mixed",
            ][..],
        ),
        (
            "infer",
            &["pose2sim", "h36m", "trc", "openpose", "body25b"][..],
        ),
        ("render-sample", &["train", "val", "test"][..]),
    ] {
        let (code, out, err) = run(bin().args([cmd, "--help"]));
        assert_eq!(code, 0, "{err}");
        for v in listed {
            assert!(out.contains(v), "{cmd} --help does not list {v}:\n{out}");
        }
    }
    for (args, needle) in [
        (
            &["eval", "--data", "d", "--drop", "sideways"][..],
            "ordered",
        ),
        (
            &["eval", "--data", "d", "--baselines", "triangulation,oracle"][..],
            "mpl-sg",
        ),
        (&["eval", "--data", "d", "--split", "tset"][..], "test"),
        (
            &["train", "--data", "d", "--out", "o", "--arch", "resnet"][..],
            "sta-tfm",
        ),
        (
            &["train", "--data", "d", "--out", "o", "--precision", "f8"][..],
            "mixed",
        ),
        (
            &["train", "--data", "d", "--out", "o", "--epochs", "0"][..],
            "--epochs",
        ),
        (
            &["init", "--arch", "mpl", "--preset", "huge", "--out", "o"][..],
            "openmpl",
        ),
        (
            &["infer", "--view", "v", "--out", "o.trc", "--height", "17"][..],
            "metres",
        ),
        (
            &[
                "infer",
                "--view",
                "v",
                "--out",
                "o.trc",
                "--markers",
                "opensim",
            ][..],
            "pose2sim",
        ),
        (
            &["synth", "x", "--out", "o", "--units", "furlong"][..],
            "cmu",
        ),
        (&["selftest", "--no-such-flag"][..], "--no-such-flag"),
        (
            &[
                "infer",
                "--view",
                "v",
                "--out",
                "o.json",
                "--refine",
                "--focal-tie",
                "-0.1",
            ][..],
            "expected a finite number of at least 0",
        ),
    ] {
        let (code, _, err) = run(bin().args(args));
        assert_eq!(code, 2, "{args:?} is a usage error: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
    }
}

#[test]
fn exit_statuses_tell_usage_input_and_failed_trials_apart() {
    let d = tmp("exit");
    // Input: a view that does not exist (the message names it), a batch file that does not parse.
    let missing = d.join("no-such-view");
    let (code, _, err) = run(bin()
        .args(["infer", "--view"])
        .arg(&missing)
        .arg("--out")
        .arg(d.join("p.json")));
    assert_eq!(code, 3, "{err}");
    assert!(err.contains("no-such-view"), "{err}");
    let bad = d.join("bad.toml");
    std::fs::write(&bad, "[[trial]]\nviews = [\"a\"]\nhieght = 1.8\n").unwrap();
    let (code, _, err) = run(bin().arg("batch").arg(&bad));
    assert_eq!(code, 3, "{err}");
    assert!(err.contains("bad.toml") && err.contains("hieght"), "{err}");
}

#[test]
fn batch_runs_every_trial_and_reports_the_failed_one() {
    let d = tmp("batch");
    let w = d.join("m.safetensors");
    sta_tfm::model::LoadedModel::init("sta-tfm", "tiny", &sta_tfm::Device::Cpu, 1)
        .unwrap()
        .save(&w, &Default::default())
        .unwrap();
    // Two CSV views of 30 frames of a still person.
    let mut views = Vec::new();
    for v in 0..2 {
        let mut s = String::from("frame");
        for nm in sta_tfm::data::skeleton::H36M_NAMES {
            s.push_str(&format!(",{nm}_x,{nm}_y,{nm}_c"));
        }
        s.push('\n');
        for t in 0..30 {
            s.push_str(&t.to_string());
            for j in 0..17 {
                let (x, y) = (
                    400.0 + 9.0 * j as f32 + v as f32,
                    200.0 + 23.0 * ((j * 7) % 17) as f32,
                );
                s.push_str(&format!(",{x},{y},0.9"));
            }
            s.push('\n');
        }
        let p = d.join(format!("cam{v}.csv"));
        std::fs::write(&p, s).unwrap();
        views.push(p);
    }
    let cfg = d.join("trials.toml");
    std::fs::write(
        &cfg,
        r#"
weights = "m.safetensors"
[defaults]
fps = 30
height = 1.8
[[trial]]
name = "good"
views = ["cam0.csv", "cam1.csv"]
angles = true
[[trial]]
name = "broken"
views = ["cam0.csv", "gone.csv"]
[[trial]]
name = "json"
views = ["cam1.csv", "cam0.csv"]
output = "p.json"
"#,
    )
    .unwrap();
    let (code, out, err) = run(bin().arg("batch").arg(&cfg));
    // One trial failed, so the batch did; the others still ran.
    assert_eq!(code, 1, "{out}{err}");
    let rows: Vec<&str> = out.lines().collect();
    assert!(
        rows[0].starts_with("trial") && rows[0].contains("status"),
        "{out}"
    );
    let row = |name: &str| {
        *rows
            .iter()
            .find(|r| r.starts_with(name))
            .unwrap_or_else(|| panic!("{name}: {out}"))
    };
    assert!(
        row("good").contains(" 30 ") && row("good").contains("ok"),
        "{out}"
    );
    assert!(row("json").contains("ok"), "{out}");
    assert!(row("broken").contains("FAILED"), "{out}");
    assert!(
        out.contains("broken: ") && out.contains("gone.csv"),
        "the error is named: {out}"
    );
    assert!(out.contains("2 of 3 trials lifted, 1 failed"), "{out}");
    let base = d.join("trials-out");
    assert!(base.join("good/poses.trc").is_file() && base.join("good/poses.mot").is_file());
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(base.join("json/p.json")).unwrap()).unwrap();
    assert_eq!(v["frames"].as_array().unwrap().len(), 30);
    assert!(!base.join("broken").join("poses.trc").exists());
    let summary = std::fs::read_to_string(base.join("summary.txt")).unwrap();
    assert!(
        summary.contains("FAILED") && summary.contains("good"),
        "{summary}"
    );
    // The trials' progress lines are on stderr, one per trial.
    assert!(
        err.contains("[1/3] good") && err.contains("[2/3] broken: failed"),
        "{err}"
    );
}
