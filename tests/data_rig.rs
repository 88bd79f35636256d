//! Cameras, triangulation, the synthetic rig and dataset files.

use glam::{DMat3, DVec3};
use rand::SeedableRng;
use sta_tfm::data::camera::{triangulate, Camera};
use sta_tfm::data::dataset::{self, Dataset, Split, SplitConfig};
use sta_tfm::data::motion::{self, LoadOptions, Motion3d};
use sta_tfm::data::rig::{self, RigConfig};
use sta_tfm::data::skeleton::J;
use std::path::Path;

fn walk() -> Motion3d {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/mocap/02_01.amc");
    motion::resample(
        &motion::load_file(&p, &LoadOptions::default()).unwrap(),
        30.0,
    )
    .unwrap()
}

#[test]
fn projecting_a_known_point() {
    // Camera at the origin looking down +z: pixel = (f x / z + cx, f y / z + cy).
    let cam = Camera {
        fx: 1000.0,
        fy: 800.0,
        cx: 960.0,
        cy: 540.0,
        r: DMat3::IDENTITY,
        t: DVec3::ZERO,
        size: (1920.0, 1080.0),
    };
    let (u, v, z) = cam.project(DVec3::new(0.5, -0.25, 2.0));
    assert_eq!(
        (u, v, z),
        (1000.0 * 0.25 + 960.0, 800.0 * -0.125 + 540.0, 2.0)
    );
    // The same camera moved to c = (0, 0, -3): t = -R c.
    let cam2 = Camera {
        t: DVec3::new(0.0, 0.0, 3.0),
        ..cam
    };
    assert_eq!(cam2.centre(), DVec3::new(0.0, 0.0, -3.0));
    assert_eq!(
        cam2.project(DVec3::new(0.5, 0.0, 2.0)).0,
        1000.0 * 0.1 + 960.0
    );
    // Round trip through the stored array form.
    assert_eq!(
        Camera::from_array(&cam2.to_array()).project(DVec3::new(0.3, 0.2, 1.0)),
        cam2.project(DVec3::new(0.3, 0.2, 1.0))
    );
}

#[test]
fn triangulating_noise_free_projections_recovers_the_pose() {
    let cfg = RigConfig {
        noise: 0.0,
        kp_drop: (0, 0),
        ..Default::default()
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let m = walk();
    let rc = rig::rig_clip(&cfg, &m, &mut rng).unwrap();
    let mut worst = 0.0f64;
    for t in (0..rc.norm.len()).step_by(7) {
        for j in 0..J {
            // px_clean is f32; the DLT itself is exact, so the error is f32 rounding of pixels.
            let obs: Vec<_> = (0..cfg.views)
                .map(|v| {
                    let (u, w, _) = rc.cameras[v].project(rc.norm[t][j]);
                    (rc.cameras[v], u, w, 1.0)
                })
                .collect();
            let x = triangulate(&obs).unwrap();
            let scale = rc.norm[t].iter().map(|p| p.length()).fold(0.0, f64::max);
            worst = worst.max((x - rc.norm[t][j]).length() / scale);
        }
    }
    assert!(worst < 1e-6, "relative error {worst}");
    // Fewer than two weighted views: no answer.
    let one = [
        (rc.cameras[0], 1.0, 1.0, 1.0),
        (rc.cameras[1], 1.0, 1.0, 0.0),
    ];
    assert!(triangulate(&one).is_none());
}

#[test]
fn normalisation_centres_and_scales() {
    let m = walk();
    let (norm, metres) = rig::normalise_3d(&m.joints);
    for (n, me) in norm.iter().zip(&metres) {
        assert_eq!(n[0], DVec3::ZERO);
        let (lo, hi) = n
            .iter()
            .fold((DVec3::splat(9.0), DVec3::splat(-9.0)), |(a, b), p| {
                (a.min(*p), b.max(*p))
            });
        assert!(((hi - lo).max_element() - 1.0).abs() < 1e-12);
        // Mid-hips at the origin in metres too.
        assert!(((me[1] + me[4]) * 0.5).length() < 1e-12);
    }
}

#[test]
fn measured_2d_noise_matches_eps_times_body_height() {
    let cfg = RigConfig {
        noise: 0.03,
        kp_drop: (0, 0),
        ..Default::default()
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let rc = rig::rig_clip(&cfg, &walk(), &mut rng).unwrap();
    for v in 0..cfg.views {
        let (mut ss, mut n) = (0.0f64, 0usize);
        for (noisy, clean) in rc.px[v].iter().zip(&rc.px_clean[v]) {
            let h = clean.iter().map(|p| p[1]).fold(f32::MIN, f32::max)
                - clean.iter().map(|p| p[1]).fold(f32::MAX, f32::min);
            for j in 0..J {
                for c in 0..2 {
                    let e = (noisy[j][c] - clean[j][c]) as f64 / h as f64;
                    ss += e * e;
                    n += 1;
                }
            }
        }
        let measured = (ss / n as f64).sqrt();
        // n ~ 3,000 samples: the standard error of a standard deviation is sigma / sqrt(2n) ~ 1.3%;
        // allow 5%.
        let want = rc.eps_view[v];
        assert!(
            (measured / want - 1.0).abs() < 0.05,
            "view {v}: measured {measured:.5}, eps_v {want:.5}"
        );
        assert!((want / cfg.noise - 1.0).abs() <= cfg.noise_view_spread + 1e-12);
    }
}

#[test]
fn dropout_rates_and_padding() {
    let cfg = RigConfig {
        view_drop: 0.25,
        flicker: 0.01,
        kp_drop: (1, 3),
        ..Default::default()
    };
    let m = walk();
    let mut dropped_views = 0;
    let mut views = 0;
    let mut masked_kp = 0;
    let mut kp = 0;
    for clip in 0..40 {
        for w in rig::clip_windows(&cfg, &m, clip).unwrap() {
            let live: Vec<bool> = (0..cfg.views)
                .map(|v| (0..cfg.window).any(|t| w.mask[v * cfg.window + t] > 0.0))
                .collect();
            assert!(live.iter().any(|&l| l), "a window with every view dropped");
            dropped_views += live.iter().filter(|&&l| !l).count();
            views += cfg.views;
            for v in 0..cfg.views {
                for t in 0..cfg.window {
                    if w.mask[v * cfg.window + t] > 0.0 {
                        for j in 0..J {
                            kp += 1;
                            masked_kp +=
                                (w.x2d[((v * cfg.window + t) * J + j) * 3 + 2] == 0.0) as usize;
                        }
                    }
                }
            }
        }
    }
    let rate = dropped_views as f64 / views as f64;
    // p = 0.25, minus the re-enabled all-dropped case (0.25^4 / 4 ~ 0.001); ~3,000 views: sd ~ 0.008.
    assert!((rate - 0.25).abs() < 0.04, "view dropout rate {rate}");
    // 1..=3 dropped keypoints per view-frame (duplicates possible): mean just under 2 of 17.
    let kp_rate = masked_kp as f64 / kp as f64;
    assert!(
        (0.09..0.12).contains(&kp_rate),
        "keypoint dropout rate {kp_rate}"
    );
    // A clip shorter than the window: one window, padding masked and weighted 0.
    let mut short = m.clone();
    short.joints.truncate(20);
    let ws = rig::clip_windows(&cfg, &short, 0).unwrap();
    assert_eq!(ws.len(), 1);
    assert_eq!(ws[0].frame_weight.iter().sum::<f32>(), 20.0);
    for v in 0..cfg.views {
        assert!((20..cfg.window).all(|t| ws[0].mask[v * cfg.window + t] == 0.0));
    }
}

fn clips() -> Vec<Motion3d> {
    let m = walk();
    (0..10)
        .map(|i| {
            let mut c = m.clone();
            c.name = format!("{:02}_{:02}", i / 3, i);
            c.joints.drain(..i * 3);
            c
        })
        .collect()
}

#[test]
fn same_seed_gives_byte_identical_datasets() {
    let base = std::env::temp_dir().join(format!("sta-ds-{}", std::process::id()));
    let cfg = RigConfig {
        seed: 5,
        ..Default::default()
    };
    let sc = SplitConfig::default();
    let cs = clips();
    let a = base.join("a");
    let b = base.join("b");
    let c = base.join("c");
    dataset::write(&a, &cs, &cfg, &sc, &mut |_, _| {}).unwrap();
    dataset::write(&b, &cs, &cfg, &sc, &mut |_, _| {}).unwrap();
    dataset::write(
        &c,
        &cs,
        &RigConfig {
            seed: 6,
            ..cfg.clone()
        },
        &sc,
        &mut |_, _| {},
    )
    .unwrap();
    let files = |d: &Path| {
        let mut v: Vec<_> = std::fs::read_dir(d)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        v.sort();
        v
    };
    assert_eq!(files(&a), files(&b));
    for f in files(&a) {
        assert_eq!(
            std::fs::read(a.join(&f)).unwrap(),
            std::fs::read(b.join(&f)).unwrap(),
            "{f:?} differs between equal seeds"
        );
    }
    let name = "train-00000.safetensors";
    assert_ne!(
        std::fs::read(a.join(name)).unwrap(),
        std::fs::read(c.join(name)).unwrap(),
        "different seeds gave equal data"
    );
    // Reading back.
    let ds = Dataset::open(&a).unwrap();
    let train = ds.load(Split::Train).unwrap();
    assert_eq!(train.len(), ds.manifest.windows[&Split::Train]);
    let total: usize = ds.manifest.clips.iter().map(|c| c.windows).sum();
    assert_eq!(total, ds.manifest.windows.values().sum::<usize>());
    let again = rig::clip_windows(
        &cfg,
        &motion::resample(&cs[train[0].clip], 30.0).unwrap(),
        train[0].clip,
    )
    .unwrap();
    assert_eq!(again[0].x2d, train[0].x2d);
}

#[test]
fn splits_follow_the_paper_and_can_go_by_subject() {
    let names: Vec<String> = (0..100)
        .map(|i| format!("{:02}_{:02}", i / 10, i))
        .collect();
    let s = dataset::split_clips(&names, &SplitConfig::default());
    let count = |x: Split| s.iter().filter(|&&y| y == x).count();
    assert_eq!(
        (count(Split::Test), count(Split::Val), count(Split::Train)),
        (30, 14, 56)
    );
    assert_eq!(s, dataset::split_clips(&names, &SplitConfig::default()));
    let by = dataset::split_clips(
        &names,
        &SplitConfig {
            by_subject: true,
            ..Default::default()
        },
    );
    for i in 0..100 {
        assert_eq!(by[i], by[(i / 10) * 10], "clips of one subject split apart");
    }
}

#[test]
fn rig_configurations_are_validated_with_the_field_named() {
    let ok = RigConfig::default();
    ok.validate().unwrap();
    let cases: Vec<(RigConfig, &str)> = vec![
        (
            RigConfig {
                confidence: (0.9, 0.6),
                ..ok.clone()
            },
            "confidence",
        ),
        (
            RigConfig {
                distance_noise: 1e308,
                ..ok.clone()
            },
            "distance_noise",
        ),
        (
            RigConfig {
                fps: 0.0,
                ..ok.clone()
            },
            "rig fps",
        ),
        (
            RigConfig {
                fps: 1e9,
                ..ok.clone()
            },
            "rig fps",
        ),
        (
            RigConfig {
                fps: f64::NAN,
                ..ok.clone()
            },
            "rig fps",
        ),
        (
            RigConfig {
                views: 100_000,
                ..ok.clone()
            },
            "views",
        ),
        (
            RigConfig {
                views: 0,
                ..ok.clone()
            },
            "views",
        ),
        (
            RigConfig {
                window: 1_000_000,
                ..ok.clone()
            },
            "window",
        ),
        (
            RigConfig {
                noise: f64::NAN,
                ..ok.clone()
            },
            "noise",
        ),
        (
            RigConfig {
                kp_drop: (3, 40),
                ..ok.clone()
            },
            "kp_drop",
        ),
        (
            RigConfig {
                view_drop: 2.0,
                ..ok.clone()
            },
            "view_drop",
        ),
    ];
    for (cfg, needle) in cases {
        let e = cfg.validate().unwrap_err().to_string();
        assert!(e.contains(needle), "{needle}: {e}");
        // The rig itself refuses it too (no panic in random_range, no huge allocation).
        assert!(rig::clip_windows(&cfg, &walk(), 0).is_err(), "{needle}");
    }
}

#[test]
fn bad_manifests_are_refused_when_opened() {
    let dir = std::env::temp_dir().join(format!("sta-manifest-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let rig = RigConfig {
        window: 8,
        stride: 8,
        ..Default::default()
    };
    dataset::write(
        &dir,
        &[walk()],
        &rig,
        &SplitConfig::default(),
        &mut |_, _| {},
    )
    .unwrap();
    let p = dir.join("dataset.json");
    let good: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    Dataset::open(&dir).unwrap();
    let edits: Vec<(&str, serde_json::Value, &str)> = vec![
        ("confidence", serde_json::json!([0.9, 0.1]), "empty range"),
        ("distance_noise", serde_json::json!(1e308), "distance_noise"),
        ("fps", serde_json::json!(0.0), "rig fps"),
        ("fps", serde_json::json!(1e9), "rig fps"),
        ("views", serde_json::json!(100000), "views"),
    ];
    for (key, v, needle) in edits {
        let mut m = good.clone();
        m["rig"][key] = v;
        std::fs::write(&p, m.to_string()).unwrap();
        let e = Dataset::open(&dir).unwrap_err().to_string();
        assert!(
            e.contains("dataset.json") && e.contains(needle),
            "{key}: {e}"
        );
    }
    let mut m = good.clone();
    m["shards"]["train"] = serde_json::json!(["../../etc/passwd"]);
    std::fs::write(&p, m.to_string()).unwrap();
    let e = Dataset::open(&dir).unwrap_err().to_string();
    assert!(e.contains("not a shard file name"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn synth_and_eval_refuse_flags_that_ask_for_too_much() {
    let bin = env!("CARGO_BIN_EXE_sta-tfm");
    let clip = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/mocap/02_01.amc");
    let out = std::env::temp_dir().join(format!("sta-synth-flags-{}", std::process::id()));
    for (flag, value, needle) in [
        ("--rate", "1000000", "--rate"),
        ("--views", "100000", "views"),
        ("--window", "1000000", "window"),
    ] {
        let o = std::process::Command::new(bin)
            .args([
                "synth",
                clip.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
                flag,
                value,
            ])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{flag} {value}: {err}");
        assert!(err.contains(needle), "{flag} {value}: {err}");
    }
    for fps in ["0", "-30", "NaN"] {
        let o = std::process::Command::new(bin)
            .args(["motions", clip.to_str().unwrap(), &format!("--fps={fps}")])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "--fps {fps}: {err}");
        assert!(
            err.contains("--fps") && !err.contains("inf min"),
            "--fps {fps}: {err}"
        );
    }
    let o = std::process::Command::new(bin)
        .args([
            "eval",
            "--data",
            out.to_str().unwrap(),
            "--noise",
            "NaN",
            "--baselines",
            "triangulation",
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("--noise") && err.contains("NaN"), "{err}");
}
