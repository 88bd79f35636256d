//! Output files as OpenSim and Pose2Sim read them: a TRC and `.mot` written
//! by `sta-tfm infer` (with frames nobody is seen in) go through
//! tests/opensim_check.py, which re-expresses OpenSim's TRC and storage
//! readers and runs Pose2Sim's TRC reading logic (with pandas when installed).
//! Plus frame-rate validation and NaN-free JSON.

use sta_tfm::data::skeleton::J;
use sta_tfm::model::LoadedModel;
use sta_tfm::Device;
use std::path::{Path, PathBuf};
use std::process::Command;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sta-out-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_sta-tfm"));
    c.env("STA_TFM_DEVICE", "cpu").env_remove("RUST_BACKTRACE");
    c
}

fn run(c: &mut Command) -> (i32, String, String) {
    let o = c.output().unwrap();
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stdout).into(),
        String::from_utf8_lossy(&o.stderr).into(),
    )
}

fn tiny_weights(d: &Path) -> PathBuf {
    let p = d.join("m.safetensors");
    LoadedModel::init("sta-tfm", "tiny", &Device::Cpu, 1)
        .unwrap()
        .save(&p, &Default::default())
        .unwrap();
    p
}

/// A walking-ish 2D person in pixels.
fn person(t: usize, v: usize) -> [[f32; 3]; J] {
    std::array::from_fn(|j| {
        let s = (t as f32 * 0.2 + v as f32).sin();
        [
            500.0 + 13.0 * j as f32 + 20.0 * s,
            300.0 + 29.0 * ((j * 7) % 17) as f32,
            0.9,
        ]
    })
}

/// Two CSV views of `n` frames whose rows in `gone` are absent from both.
fn csv_views(d: &Path, n: usize, gone: &[usize]) -> Vec<PathBuf> {
    (0..2)
        .map(|v| {
            let mut s = String::from("frame");
            for nm in sta_tfm::data::skeleton::H36M_NAMES {
                s.push_str(&format!(",{nm}_x,{nm}_y,{nm}_c"));
            }
            s.push('\n');
            for t in (0..n).filter(|t| !gone.contains(t)) {
                s.push_str(&t.to_string());
                for k in person(t, v) {
                    s.push_str(&format!(",{},{},{}", k[0], k[1], k[2]));
                }
                s.push('\n');
            }
            let p = d.join(format!("cam{v}.csv"));
            std::fs::write(&p, s).unwrap();
            p
        })
        .collect()
}

/// Run the checker; None when python3 is missing (and not required).
fn check(kind: &str, file: &Path) -> Option<Result<serde_json::Value, String>> {
    check_with(kind, file, false)
}

/// `stand_in`: parse as pandas does without pandas, even where it is installed.
fn check_with(
    kind: &str,
    file: &Path,
    stand_in: bool,
) -> Option<Result<serde_json::Value, String>> {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/opensim_check.py");
    let mut c = Command::new("python3");
    if stand_in {
        c.env("STA_CHECK_NO_PANDAS", "1");
    }
    match c.arg(&script).arg(kind).arg(file).output() {
        Ok(o) => {
            let out = String::from_utf8_lossy(&o.stdout).to_string();
            Some(if o.status.success() {
                Ok(serde_json::from_str(&out).unwrap_or_else(|e| panic!("{e}: {out}")))
            } else {
                Err(format!("{out}{}", String::from_utf8_lossy(&o.stderr)))
            })
        }
        Err(e) => {
            assert!(
                std::env::var_os("STA_TFM_REQUIRE_PYTHON").is_none(),
                "python3 is required (STA_TFM_REQUIRE_PYTHON is set) but cannot run: {e}"
            );
            eprintln!("notice: python3 not found; the OpenSim/Pose2Sim reader checks are skipped");
            None
        }
    }
}

const POSE2SIM: [&str; J] = sta_tfm::infer::output::POSE2SIM_NAMES;

#[test]
fn a_trc_and_mot_from_infer_load_as_opensim_and_pose2sim_read_them() {
    let d = tmp("trc");
    let w = tiny_weights(&d);
    let n = 60;
    // Nobody is seen in frames 10-13 and 40-41 by any camera.
    let gone = [10, 11, 12, 13, 40, 41];
    let views = csv_views(&d, n, &gone);
    let out = d.join("out/trial.trc");
    let (code, stdout, stderr) = run(bin()
        .args(["infer", "--view"])
        .arg(&views[0])
        .arg("--view")
        .arg(&views[1])
        .arg("--weights")
        .arg(&w)
        .args(["--fps", "50", "--height", "1.8", "--angles", "--out"])
        .arg(&out));
    assert_eq!(code, 0, "{stdout}{stderr}");
    assert!(
        stdout.contains("Y up") && stdout.contains("6 frames have no pose"),
        "{stdout}"
    );
    let mot = d.join("out/trial.mot");
    assert!(stdout.contains(&mot.display().to_string()), "{stdout}");
    let Some(trc) = check("trc", &out) else {
        return;
    };
    let trc = trc.unwrap();
    let os = &trc["opensim"];
    assert_eq!(os["units"], "m");
    assert_eq!(os["rate"], 50.0);
    assert_eq!(os["frames"], n);
    let names: Vec<String> = serde_json::from_value(os["markers"].clone()).unwrap();
    assert_eq!(names, POSE2SIM);
    // Frame# counts from 1.
    let want: Vec<usize> = gone.iter().map(|t| t + 1).collect();
    assert_eq!(
        os["missing_rows"],
        serde_json::json!(want),
        "rows without anyone are empty"
    );
    assert_eq!(os["partly_missing_rows"], serde_json::json!([]));
    // Time is (Frame# - 1) / rate exactly: one step, no rounding alternation.
    assert_eq!(os["time_error"], 0.0);
    assert_eq!(os["distinct_steps"], 1);
    let p2s = &trc["pose2sim"];
    assert_eq!(p2s["frames"], n);
    assert_eq!(p2s["markers"], os["markers"]);
    assert_eq!(p2s["nan_rows"], serde_json::json!(want));
    assert_eq!(p2s["last_time"], (n - 1) as f64 / 50.0);
    // The pandas stand-in reads it alike (compared with pandas itself where installed).
    let alt = check_with("trc", &out, true).unwrap().unwrap();
    for k in ["markers", "frames", "nan_rows", "last_time"] {
        assert_eq!(alt["pose2sim"][k], p2s[k], "{k}");
    }
    // The .mot: one row per frame with a pose, times on the same grid, degrees.
    let m = check("mot", &mot).unwrap().unwrap();
    let m = &m["opensim"];
    assert_eq!(m["rows"], n - gone.len());
    assert_eq!(m["in_degrees"], "yes");
    let labels: Vec<String> = serde_json::from_value(m["labels"].clone()).unwrap();
    assert_eq!(labels[0], "time");
    assert_eq!(&labels[1..], sta_tfm::infer::angles::NAMES);
    let times: Vec<f64> = serde_json::from_value(m["times"].clone()).unwrap();
    let want: Vec<f64> = (0..n)
        .filter(|t| !gone.contains(t))
        .map(|t| t as f64 / 50.0)
        .collect();
    assert_eq!(times, want);
}

#[test]
fn the_reader_checks_reject_what_opensim_and_pose2sim_reject() {
    let d = tmp("reject");
    let names: String = POSE2SIM.iter().map(|n| format!("{n}\t\t\t")).collect();
    let xyz: String = (1..=J).map(|j| format!("X{j}\tY{j}\tZ{j}\t")).collect();
    let row = |f: usize, t: &str, last_missing: bool, trailing: bool| {
        let mut s = format!("{f}\t{t}");
        for j in 0..J {
            if last_missing && j == J - 1 {
                s.push_str("\t\t\t");
            } else {
                s.push_str("\t0.1\t0.2\t0.3");
            }
        }
        if trailing {
            s.push('\t');
        }
        s
    };
    let trc = |units: &str, rows: &[String]| {
        format!(
            "PathFileType\t4\t(X/Y/Z)\tx.trc\nDataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\n60\t60\t{n}\t{J}\t{units}\t60\t1\t{n}\nFrame#\tTime\t{names}\n\t\t{xyz}\n\n{}\n",
            rows.join("\n"),
            n = rows.len()
        )
    };
    let cases: Vec<(&str, String, &str)> = vec![
        (
            "units",
            trc(
                "normalised",
                &[row(1, "0", false, true), row(2, "0.01667", false, true)],
            ),
            "Units",
        ),
        (
            // A missing last marker without a trailing tab loses its fields.
            "short",
            trc(
                "m",
                &[row(1, "0", false, false), row(2, "0.01667", true, false)],
            ),
            "RowLengthMismatch",
        ),
        (
            "order",
            trc(
                "m",
                &[row(1, "0.1", false, true), row(2, "0.05", false, true)],
            ),
            "does not increase",
        ),
    ];
    for (name, text, want) in cases {
        let p = d.join(format!("{name}.trc"));
        std::fs::write(&p, text).unwrap();
        let Some(r) = check("trc", &p) else {
            return;
        };
        let e = r.expect_err(name);
        assert!(e.contains(want), "{name}: {e}");
    }
    // The same missing marker with every field followed by a tab is fine.
    let p = d.join("ok.trc");
    std::fs::write(
        &p,
        trc(
            "m",
            &[row(1, "0", false, true), row(2, "0.025", true, true)],
        ),
    )
    .unwrap();
    let ok = check("trc", &p).unwrap().unwrap();
    assert_eq!(ok["opensim"]["partly_missing_rows"], serde_json::json!([2]));
    // Five-decimal times at 60 fps do not sit on the frame grid: reported, not hidden.
    let rows: Vec<String> = (0..4)
        .map(|k| row(k + 1, &format!("{:.5}", k as f64 / 60.0), false, true))
        .collect();
    std::fs::write(&p, trc("m", &rows)).unwrap();
    let r = check("trc", &p).unwrap().unwrap();
    assert!(r["opensim"]["time_error"].as_f64().unwrap() > 1e-6);
    assert_eq!(r["opensim"]["distinct_steps"], 2);
    // .mot rules.
    let mot = |head: &str, body: &str| {
        format!("angles\nversion=1\n{head}inDegrees=yes\nendheader\ntime\ta\tb\n{body}")
    };
    let cases = [
        (
            "rows",
            mot("nRows=3\nnColumns=3\n", "0\t1\t2\n0.1\t1\t2\n"),
            "nRows=3 but 2",
        ),
        (
            "nan",
            mot("nRows=2\nnColumns=3\n", "0\t1\t2\n0.1\tnan\t2\n"),
            "non-finite",
        ),
        (
            "empty",
            mot("nRows=2\nnColumns=3\n", "0\t1\t2\n0.1\t\t2\n"),
            "2 values",
        ),
        ("nocount", mot("", "0\t1\t2\n"), "nRows and nColumns"),
        (
            "dataheader",
            mot("nRows=1\nnColumns=3\n0 1 2\n", "0\t1\t2\n"),
            "looks like data",
        ),
    ];
    for (name, text, want) in cases {
        let p = d.join(format!("{name}.mot"));
        std::fs::write(&p, text).unwrap();
        let e = check("mot", &p).unwrap().expect_err(name);
        assert!(e.contains(want), "{name}: {e}");
    }
}

#[test]
fn the_frame_rate_is_validated_and_a_default_is_announced() {
    let d = tmp("fps");
    let w = tiny_weights(&d);
    let views = csv_views(&d, 20, &[]);
    let infer = |extra: &[&str], out: &str| {
        run(bin()
            .args(["infer", "--view"])
            .arg(&views[0])
            .arg("--view")
            .arg(&views[1])
            .arg("--weights")
            .arg(&w)
            .args(extra)
            .arg("--out")
            .arg(d.join(out)))
    };
    for bad in ["0", "-30", "nan", "inf"] {
        let flag = format!("--fps={bad}");
        let (code, out, err) = infer(&[&flag], "bad.json");
        assert_eq!(code, 2, "--fps {bad}: a usage error: {out}");
        assert!(
            err.contains("--fps") && err.contains("positive"),
            "--fps {bad}: {err}"
        );
        assert!(!d.join("bad.json").exists());
    }
    let (code, out, err) = infer(&[], "default.json");
    assert_eq!(code, 0, "{err}");
    assert!(
        format!("{out}{err}").contains("assume 30 fps"),
        "no warning about the assumed rate: {out}{err}"
    );
    let (code, out, err) = infer(&["--fps", "59.94"], "given.json");
    assert_eq!(code, 0, "{err}");
    assert!(!format!("{out}{err}").contains("assume 30 fps"));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("given.json")).unwrap()).unwrap();
    assert_eq!(v["fps"], 59.94);
    assert_eq!(v["frames"][3]["time"], 3.0 / 59.94);
}

#[test]
fn frames_without_a_pose_are_null_in_json_and_nothing_is_nan() {
    let d = tmp("json");
    let w = tiny_weights(&d);
    let views = csv_views(&d, 30, &[5, 6]);
    for ext in ["json", "csv"] {
        let out = d.join(format!("p.{ext}"));
        let (code, _, err) = run(bin()
            .args(["infer", "--view"])
            .arg(&views[0])
            .arg("--view")
            .arg(&views[1])
            .arg("--weights")
            .arg(&w)
            .args(["--fps", "30", "--angles", "--out"])
            .arg(&out));
        assert_eq!(code, 0, "{err}");
        let text = std::fs::read_to_string(&out).unwrap();
        assert!(
            !text.to_lowercase().contains("nan") && !text.contains("inf"),
            "{ext}"
        );
        if ext == "json" {
            let v: serde_json::Value = serde_json::from_str(&text).unwrap();
            let f = &v["frames"];
            assert_eq!(f[5]["state"], "missing");
            assert!(f[5]["pose"].is_null() && f[5]["angles"].is_null());
            assert_eq!(f[4]["state"], "lifted");
            assert_eq!(f[4]["pose"].as_array().unwrap().len(), J);
            assert_eq!(v["missing_frames"], 2);
            assert_eq!(v["units"]["position"], "m");
            assert_eq!(v["units"]["angles"], "deg");
        } else {
            let row: Vec<&str> = text.lines().nth(6).unwrap().split(',').collect();
            assert_eq!(row[2], "missing");
            assert!(row[5..5 + 3 * J].iter().all(|c| c.is_empty()));
        }
    }
}
