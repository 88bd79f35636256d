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
    assert_eq!(code, 2);
    assert!(err.contains("out of range"), "{err}");
}

#[test]
fn bad_input_gets_a_message_not_a_panic() {
    let d = tmp("bad");
    let empty = d.join("empty.bvh");
    std::fs::write(&empty, "").unwrap();
    let (code, _, err) = run(bin().arg("motions").arg(&empty));
    assert_eq!(code, 2);
    assert!(
        err.contains("empty.bvh") && err.contains("empty file") && !err.contains("panicked"),
        "{err}"
    );
    let (code, _, err) = run(bin().args(["inspect", "--weights", "/nonexistent/w.safetensors"]));
    assert_eq!(code, 2);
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
}
