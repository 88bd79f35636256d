//! Motion collections as `synth` reads them: subjects and the subject-disjoint
//! split over the shared collections' naming, takes found twice, and the 3D
//! augmentations (mirroring, rotation about the vertical, speed), each measured
//! on generated data.

use sta_tfm::data::dataset::{self, Split, SplitConfig};
use sta_tfm::data::motion::{self, LoadOptions, Motion3d};
use std::path::Path;

fn fixture(name: &str) -> Motion3d {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/mocap")
        .join(name);
    motion::load_file(&p, &LoadOptions::default()).unwrap()
}

#[test]
fn subjects_follow_each_collections_naming() {
    // CMU in all three conversions: the number before `_`.
    for (name, source) in [
        ("02_01", "asf/amc, map cmu-asf"),
        ("02_01", "bvh, map cmu-bvh-motionbuilder"),
        ("13_32", "bvh, map cmu-bvh-daz"),
    ] {
        let s = dataset::subject_of(name, source);
        assert_eq!(s, &name[..2], "{name} from {source}");
    }
    // DeepMimic: one retargeted humanoid, whatever the file is called.
    let dm = "deepmimic, map guessed from the joint names";
    for name in [
        "humanoid3d_walk",
        "humanoid3d_spinkick",
        "turn_left0",
        "0walk_forward",
    ] {
        assert_eq!(dataset::subject_of(name, dm), "deepmimic", "{name}");
    }
    // Others: the text before the first `_`, or the whole name.
    assert_eq!(dataset::subject_of("S1_walking", "csv"), "S1");
    assert_eq!(
        dataset::subject_of("Walking", "bvh, map guessed"),
        "Walking"
    );
}

/// The shared pack's clips as names and readers: CMU subjects 01-09 (BVH; 02
/// and 03 also as ASF/AMC), 12-14 (Daz BVH) and the 20 DeepMimic clips.
fn shared_like() -> (Vec<String>, Vec<String>) {
    let mut names = Vec::new();
    let mut sources = Vec::new();
    for s in [1, 2, 3, 5, 6, 7, 8, 9, 12, 13, 14] {
        for t in 1..=6 {
            names.push(format!("{s:02}_{t:02}"));
            sources.push("bvh, map cmu-bvh-motionbuilder".to_string());
            if s == 2 || s == 3 {
                names.push(format!("{s:02}_{t:02}"));
                sources.push("asf/amc, map cmu-asf".to_string());
            }
        }
    }
    for n in [
        "humanoid3d_walk",
        "humanoid3d_run",
        "turn_left0",
        "turn_right1",
        "0walk_forward",
    ] {
        names.push(n.to_string());
        sources.push("deepmimic, map guessed from the joint names".to_string());
    }
    (names, sources)
}

#[test]
fn the_subject_split_keeps_every_subject_in_one_split() {
    let (names, sources) = shared_like();
    let subjects: Vec<String> = names
        .iter()
        .zip(&sources)
        .map(|(n, s)| dataset::subject_of(n, s))
        .collect();
    for seed in 0..8 {
        let cfg = SplitConfig {
            by_subject: true,
            seed,
            ..Default::default()
        };
        let split = dataset::split_keys(&names, &subjects, &cfg);
        let mut of = std::collections::HashMap::new();
        for (s, sp) in subjects.iter().zip(&split) {
            assert_eq!(
                *of.entry(s.clone()).or_insert(*sp),
                *sp,
                "seed {seed}: subject {s} in two splits"
            );
        }
        // 12 subjects (11 CMU + DeepMimic): round(0.3 * 12) = 4 test, round(0.2 * 8) = 2 val.
        let count = |x: Split| of.values().filter(|&&y| y == x).count();
        assert_eq!(
            (count(Split::Test), count(Split::Val), count(Split::Train)),
            (4, 2, 6),
            "seed {seed}"
        );
    }
    // By clip, a take's two conversions still share a split (they share a name).
    let split = dataset::split_keys(&names, &subjects, &SplitConfig::default());
    for i in 0..names.len() {
        for k in 0..names.len() {
            if names[i] == names[k] {
                assert_eq!(split[i], split[k], "{} split apart from itself", names[i]);
            }
        }
    }
}

#[test]
fn a_take_read_twice_is_kept_once_in_its_original_format() {
    // 02_01 as CMU's ASF/AMC and as cgspeed's BVH: the same take.
    let (amc, bvh) = (fixture("02_01.amc"), fixture("02_01.bvh"));
    let daz = fixture("12_01.bvh");
    let (kept, notes) = dataset::drop_duplicate_takes(vec![bvh.clone(), daz.clone(), amc.clone()]);
    let kept_paths: Vec<_> = kept.iter().map(|c| c.path.clone()).collect();
    assert_eq!(kept_paths, vec![daz.path.clone(), amc.path.clone()]);
    assert_eq!(notes.len(), 1);
    assert!(
        notes[0].contains("02_01.bvh") && notes[0].contains("02_01.amc"),
        "{}",
        notes[0]
    );
    // Another motion that happens to share the name is not a duplicate: the
    // same take moved 1 m (its pelvis path 1 m from the other's).
    let mut moved = bvh.clone();
    for f in &mut moved.joints {
        for p in f.iter_mut() {
            p[0] += 1.0;
        }
    }
    let (kept, notes) = dataset::drop_duplicate_takes(vec![amc.clone(), moved]);
    assert_eq!((kept.len(), notes.len()), (2, 0));
    // Nor is a clip of another length (more than 1% apart).
    let mut short = bvh;
    short.joints.truncate(short.joints.len() * 9 / 10);
    let (kept, _) = dataset::drop_duplicate_takes(vec![amc, short]);
    assert_eq!(kept.len(), 2);
}

use sta_tfm::data::augment::{self, AugmentConfig};
use sta_tfm::data::dataset::Dataset;
use sta_tfm::data::rig::{self, RigConfig, Window};
use sta_tfm::data::skeleton::{h36m, mirror_joint, BONES, J};

/// Eight clips of the fixture walk at 30 Hz (subjects 00-07), all training clips,
/// written with `aug`; returns the dataset and the clips as given.
fn augmented_dataset(tag: &str, aug: &AugmentConfig, rotation: bool) -> (Dataset, Vec<Motion3d>) {
    let walk = motion::resample(&fixture("02_01.amc"), 30.0).unwrap();
    let clips: Vec<Motion3d> = (0..8)
        .map(|i| {
            let mut c = walk.clone();
            c.name = format!("{i:02}_01");
            c
        })
        .collect();
    let rig = RigConfig {
        window: 36,
        stride: 36,
        random_rotation: rotation,
        view_drop: 0.0,
        flicker: 0.0,
        ..Default::default()
    };
    let split = SplitConfig {
        test: 0.0,
        val: 0.0,
        ..Default::default()
    };
    let dir = std::env::temp_dir().join(format!("sta-aug-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dataset::write_augmented(&dir, &clips, &rig, &split, aug, &mut |_, _| {}).unwrap();
    (Dataset::open(&dir).unwrap(), clips)
}

/// The augmented copies of a dataset: (clip index, what was done).
fn copies_of(ds: &Dataset) -> Vec<(usize, &augment::Augmentation)> {
    ds.manifest
        .clips
        .iter()
        .enumerate()
        .filter_map(|(i, c)| c.augment.as_ref().map(|a| (i, a)))
        .collect()
}

fn first_window_of(ws: &[Window], clip: usize) -> &Window {
    ws.iter().find(|w| w.clip == clip && w.start == 0).unwrap()
}

fn at(w: &Window, t: usize, j: usize) -> [f32; 3] {
    let b = (t * J + j) * 3;
    [w.target[b], w.target[b + 1], w.target[b + 2]]
}

#[test]
fn mirrored_copies_are_the_reflected_motion_with_left_and_right_exchanged() {
    let aug = AugmentConfig {
        copies: 32,
        mirror: 0.5,
        speed: (1.0, 1.0),
        seed: 4,
        bones: 0.0,
        limbs: 0.0,
        sites: 0.0,
        holds: 0.0,
    };
    let (ds, clips) = augmented_dataset("mirror", &aug, false);
    let ws = ds.load(Split::Train).unwrap();
    let copies = copies_of(&ds);
    assert_eq!(copies.len(), 8 * 32);
    // The mirrored fraction: 256 draws with p = 0.5 have a standard deviation of
    // 0.031; 4 of them is 0.125.
    let mirrored = copies.iter().filter(|(_, a)| a.mirrored).count() as f64 / copies.len() as f64;
    assert!(
        (mirrored - 0.5).abs() <= 0.125,
        "mirrored fraction {mirrored}"
    );
    // On the generated 3D targets (no heading drawn, speed 1): a mirrored copy's
    // joint j is its clip's mirror joint reflected in x = 0; an unmirrored copy is
    // its clip. Normalisation (root, largest extent) commutes with both, so they
    // agree to f32 rounding (1e-6 of the unit extent).
    let bone =
        |p: [f32; 3], q: [f32; 3]| ((0..3).map(|k| (p[k] - q[k]).powi(2)).sum::<f32>()).sqrt();
    for (i, a) in &copies {
        let (w, o) = (first_window_of(&ws, *i), first_window_of(&ws, a.of));
        for t in 0..36 {
            for j in 0..J {
                let (p, q) = (
                    at(w, t, j),
                    at(o, t, if a.mirrored { mirror_joint(j) } else { j }),
                );
                let want = if a.mirrored { [-q[0], q[1], q[2]] } else { q };
                for k in 0..3 {
                    assert!(
                        (p[k] - want[k]).abs() <= 1e-6,
                        "copy {i} frame {t} joint {j}: {p:?} vs {want:?}"
                    );
                }
            }
            for &(x, y) in &BONES {
                let (lw, lo) = (
                    bone(at(w, t, x), at(w, t, y)),
                    bone(at(o, t, x), at(o, t, y)),
                );
                let lo_m = bone(at(o, t, mirror_joint(x)), at(o, t, mirror_joint(y)));
                assert!((lw - if a.mirrored { lo_m } else { lo }).abs() <= 1e-6);
            }
        }
    }
    // And a mirrored walk is no longer the walk: the left wrist takes the right's path.
    let m = augment::mirror(&clips[0]);
    let f = clips[0].joints[10];
    assert_eq!(
        m.joints[10][h36m::L_WRIST],
        [
            -f[h36m::R_WRIST][0],
            f[h36m::R_WRIST][1],
            f[h36m::R_WRIST][2]
        ]
    );
}

/// Mean speed of the pelvis over a clip, metres per second.
fn pelvis_speed(m: &Motion3d) -> f64 {
    let d: f64 = m
        .joints
        .windows(2)
        .map(|w| {
            (0..3)
                .map(|k| f64::from(w[1][0][k] - w[0][0][k]).powi(2))
                .sum::<f64>()
                .sqrt()
        })
        .sum();
    d * m.fps / (m.joints.len() - 1) as f64
}

#[test]
fn speed_copies_move_that_much_faster_and_draw_log_uniform_factors() {
    let aug = AugmentConfig {
        copies: 32,
        mirror: 0.0,
        speed: (0.8, 1.25),
        seed: 1,
        bones: 0.0,
        limbs: 0.0,
        sites: 0.0,
        holds: 0.0,
    };
    let (ds, clips) = augmented_dataset("speed", &aug, true);
    let copies: Vec<&dataset::ClipInfo> = ds
        .manifest
        .clips
        .iter()
        .filter(|c| c.augment.is_some())
        .collect();
    let logs: Vec<f64> = copies
        .iter()
        .map(|c| c.augment.as_ref().unwrap().speed.ln())
        .collect();
    // ln(s) uniform on [ln 0.8, ln 1.25] = [-0.223, 0.223]: mean 0, standard deviation
    // 0.129, so the mean of 256 draws has a standard deviation of 0.008 (4 of them: 0.032).
    assert!(
        logs.iter().all(|l| (-0.2232..=0.2232).contains(l)),
        "{logs:?}"
    );
    let mean = logs.iter().sum::<f64>() / logs.len() as f64;
    assert!(mean.abs() <= 0.032, "mean ln(speed) {mean}");
    let n = clips[0].joints.len();
    let base = pelvis_speed(&clips[0]);
    for c in &copies {
        let s = c.augment.as_ref().unwrap().speed;
        // Frames at the rig's 30 Hz: the clip's duration over s.
        let want = ((n - 1) as f64 / s).floor() as usize + 1;
        assert!(
            c.frames.abs_diff(want) <= 1,
            "speed {s}: {} frames, want {want}",
            c.frames
        );
        // Measured on the generated copy (resampled to 30 Hz as the dataset is):
        // the pelvis moves s times as fast. Linear interpolation cuts corners of
        // the path between the 30 Hz samples; within 2%.
        let copy =
            motion::resample(&c.augment.as_ref().unwrap().apply(&clips[0]).unwrap(), 30.0).unwrap();
        let ratio = pelvis_speed(&copy) / base;
        assert!(
            (ratio / s - 1.0).abs() <= 0.02,
            "speed {s}: the pelvis moved {ratio:.3} times as fast"
        );
    }
}

/// Heading of the hips (left minus right) in the floor plane, radians.
fn heading(p: [f32; 3], q: [f32; 3]) -> f64 {
    f64::from(p[1] - q[1]).atan2(f64::from(p[0] - q[0]))
}

#[test]
fn every_copy_is_seen_from_a_heading_of_its_own() {
    let aug = AugmentConfig {
        copies: 32,
        mirror: 0.0,
        speed: (1.0, 1.0),
        seed: 2,
        bones: 0.0,
        limbs: 0.0,
        sites: 0.0,
        holds: 0.0,
    };
    for rotation in [true, false] {
        let (ds, clips) = augmented_dataset(&format!("rot{rotation}"), &aug, rotation);
        let ws = ds.load(Split::Train).unwrap();
        let recorded = rig::normalise_3d(&clips[0].joints).0[0];
        let h0 = heading(
            recorded[h36m::L_HIP].as_vec3().to_array(),
            recorded[h36m::R_HIP].as_vec3().to_array(),
        );
        let yaws: Vec<f64> = (0..ds.manifest.clips.len())
            .map(|i| {
                let w = first_window_of(&ws, i);
                heading(at(w, 0, h36m::L_HIP), at(w, 0, h36m::R_HIP)) - h0
            })
            .collect();
        if !rotation {
            assert!(
                yaws.iter().all(|y| y.sin().abs() < 1e-5 && y.cos() > 0.0),
                "{yaws:?}"
            );
            continue;
        }
        // Uniform on the circle: the mean resultant length of n = 264 headings is
        // about 1/sqrt(n) = 0.06; P(R > 0.2) = exp(-n 0.2^2) < 3e-5 (Rayleigh).
        let n = yaws.len() as f64;
        let (c, s) = (
            yaws.iter().map(|y| y.cos()).sum::<f64>() / n,
            yaws.iter().map(|y| y.sin()).sum::<f64>() / n,
        );
        assert!(
            (c * c + s * s).sqrt() < 0.2,
            "headings not spread: R = {}",
            (c * c + s * s).sqrt()
        );
        // Every quadrant: 66 expected, standard deviation 7; within 4 of them.
        for q in 0..4 {
            let k = yaws
                .iter()
                .filter(|y| {
                    (y.rem_euclid(std::f64::consts::TAU) / std::f64::consts::FRAC_PI_2) as usize
                        == q
                })
                .count();
            assert!((38..=94).contains(&k), "quadrant {q}: {k} of {n}");
        }
    }
}

#[test]
fn eval_split_all_reads_every_clip_once() {
    use sta_tfm::data::dataset::SplitChoice;
    use sta_tfm::eval::run::{windows, Condition};
    let aug = AugmentConfig {
        copies: 2,
        mirror: 0.5,
        speed: (0.8, 1.25),
        seed: 0,
        bones: 0.0,
        limbs: 0.0,
        sites: 0.0,
        holds: 0.0,
    };
    let (ds, clips) = augmented_dataset("all", &aug, true);
    let cond = Condition::default();
    // Eval cuts non-overlapping windows (stride = window = 36) of each clip.
    let per_clip = rig::window_starts(clips[0].joints.len(), 36, 36).len();
    let (_, all) = windows(&ds, SplitChoice::All, &cond).unwrap();
    assert_eq!(
        all.len(),
        8 * per_clip,
        "every clip once, the copies left out"
    );
    assert!(all
        .iter()
        .all(|w| ds.manifest.clips[w.clip].augment.is_none()));
    // The training split holds the copies too, remade from their clips.
    let (_, train) = windows(&ds, SplitChoice::Train, &cond).unwrap();
    let copies: usize = ds.manifest.clips[8..]
        .iter()
        .map(|c| rig::window_starts(c.frames, 36, 36).len())
        .sum();
    assert_eq!(train.len(), 8 * per_clip + copies);
    let (_, test) = windows(&ds, SplitChoice::Test, &cond).unwrap();
    assert!(test.is_empty());
}

fn length(p: [f32; 3], q: [f32; 3]) -> f64 {
    (0..3)
        .map(|k| f64::from(p[k] - q[k]).powi(2))
        .sum::<f64>()
        .sqrt()
}

#[test]
fn proportion_copies_scale_each_bone_group_by_its_drawn_factor() {
    let aug = AugmentConfig {
        copies: 32,
        mirror: 0.0,
        speed: (1.0, 1.0),
        seed: 3,
        bones: 0.2,
        limbs: 0.0,
        sites: 0.0,
        holds: 0.0,
    };
    let (ds, clips) = augmented_dataset("bones", &aug, false);
    let copies = copies_of(&ds);
    assert_eq!(copies.len(), 8 * 32);
    // The draws: one factor per group, left and right alike, ln f uniform on
    // [-ln 1.2, ln 1.2] (standard deviation ln(1.2)/sqrt(3) = 0.105). The mean of
    // the 2,560 group draws has a standard deviation of 0.0021 (4 of them: 0.0084);
    // their standard deviation is within 0.01 of 0.105 (its own is 0.0015).
    let span = 1.2f64.ln();
    let mut logs = Vec::new();
    for (_, a) in &copies {
        assert_eq!(a.bones.len(), BONES.len());
        for (name, group) in augment::PROPORTION_GROUPS {
            let f = a.bones[group[0]];
            assert!(
                group.iter().all(|&b| a.bones[b] == f),
                "{name}: {:?}",
                a.bones
            );
            assert!(f.ln().abs() <= span + 1e-12, "{name}: factor {f}");
            logs.push(f.ln());
        }
    }
    let n = logs.len() as f64;
    let mean = logs.iter().sum::<f64>() / n;
    let sd = (logs.iter().map(|l| (l - mean).powi(2)).sum::<f64>() / n).sqrt();
    assert!(mean.abs() <= 0.0084, "mean ln factor {mean}");
    assert!(
        (sd - span / 3f64.sqrt()).abs() <= 0.01,
        "sd of ln factor {sd}"
    );
    // Every group is drawn: all 16 bones covered once by the groups.
    let mut covered: Vec<usize> = augment::PROPORTION_GROUPS
        .iter()
        .flat_map(|(_, g)| g.iter().copied())
        .collect();
    covered.sort_unstable();
    assert_eq!(covered, (0..BONES.len()).collect::<Vec<_>>());

    // Measured on the generated 3D targets (no heading, speed 1, no mirroring):
    // each window is normalised by its own scale, so a copy's bone over its
    // clip's bone is the drawn factor times one constant per frame; against
    // bone 0's, every ratio is the factors' ratio and every bone keeps its
    // direction. f32 rounding of unit-scale targets: 1e-4 relative. The
    // targets' pelvis is the mid-hip point (`rig::normalise_3d`), which the hip
    // width factor moves along the recorded pelvis's offset from it, so the
    // lower torso (bone 6, pelvis-spine) is checked in metres below instead.
    let ws = ds.load(Split::Train).unwrap();
    for (i, a) in &copies {
        let (w, o) = (first_window_of(&ws, *i), first_window_of(&ws, a.of));
        for t in (0..36).step_by(7) {
            let r = |b: usize| {
                let (x, y) = BONES[b];
                length(at(w, t, x), at(w, t, y)) / length(at(o, t, x), at(o, t, y))
            };
            let r0 = r(0);
            for b in (1..BONES.len()).filter(|&b| b != 6) {
                let want = a.bones[b] / a.bones[0];
                assert!(
                    (r(b) / r0 / want - 1.0).abs() <= 1e-4,
                    "copy {i} frame {t} bone {b}: ratio {} want {want}",
                    r(b) / r0
                );
                let (x, y) = BONES[b];
                let (p, q) = (at(w, t, x), at(w, t, y));
                let (u, v) = (at(o, t, x), at(o, t, y));
                let (lp, lu) = (length(p, q), length(u, v));
                let cos: f64 = (0..3)
                    .map(|k| f64::from(q[k] - p[k]) * f64::from(v[k] - u[k]))
                    .sum::<f64>()
                    / (lp * lu);
                assert!(cos >= 1.0 - 1e-6, "copy {i} bone {b} turned: cos {cos}");
            }
        }
    }
    // In metres, on the copy itself: bones the factor longer, the lowest joint as high.
    let a = copies[0].1;
    let c = a.apply(&clips[0]).unwrap();
    let low = |m: &Motion3d| {
        m.joints
            .iter()
            .flat_map(|f| f.iter().map(|p| p[2]))
            .fold(f32::INFINITY, f32::min)
    };
    assert!((low(&c) - low(&clips[0])).abs() <= 1e-5);
    for (f, g) in c.joints.iter().zip(&clips[0].joints) {
        for (b, &(x, y)) in BONES.iter().enumerate() {
            let want = a.bones[b] * length(g[x], g[y]);
            assert!((length(f[x], f[y]) - want).abs() <= 1e-5 * want.max(0.01));
        }
    }
    // Proportions are drawn after the other terms: the same seed without them
    // draws the same mirroring and speed, and no factors.
    let plain = AugmentConfig {
        bones: 0.0,
        ..aug.clone()
    };
    let (with, without) = (aug.draw(3, 5), plain.draw(3, 5));
    assert_eq!(
        (with.mirrored, with.speed),
        (without.mirrored, without.speed)
    );
    assert!(without.bones.is_empty());
    // Bad factors are refused, naming the clip.
    let e = augment::proportions(&clips[0], &[1.0; 3])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("00_01") && e.contains("16 positive factors"),
        "{e}"
    );
}

/// `v` turned by `angle` about the unit `k` (Rodrigues), for checking swings.
fn turned(v: [f64; 3], k: [f64; 3], angle: f64) -> [f64; 3] {
    let (s, c) = angle.sin_cos();
    let kv = k[0] * v[0] + k[1] * v[1] + k[2] * v[2];
    let kxv = [
        k[1] * v[2] - k[2] * v[1],
        k[2] * v[0] - k[0] * v[2],
        k[0] * v[1] - k[1] * v[0],
    ];
    [0, 1, 2].map(|i| v[i] * c + kxv[i] * s + k[i] * kv * (1.0 - c))
}

fn unit(v: [f64; 3]) -> [f64; 3] {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    v.map(|x| x / n)
}

#[test]
fn limb_swings_turn_each_drawn_limb_about_its_root_by_the_drawn_angle() {
    let aug = AugmentConfig {
        copies: 32,
        mirror: 0.0,
        speed: (1.0, 1.0),
        seed: 5,
        bones: 0.0,
        limbs: 60.0,
        sites: 0.0,
        holds: 0.5,
    };
    let (ds, clips) = augmented_dataset("limbs", &aug, false);
    let copies = copies_of(&ds);
    assert_eq!(copies.len(), 8 * 32);
    // The draws: 1,024 limbs each swung with p = 1/2 (standard deviation of the
    // fraction 0.0156; 4 of them 0.0625); amplitudes uniform in [0, 60] degrees
    // (the mean of about 512 has a standard deviation of 0.77; 4 of them 3.1);
    // periods within 1-4 s; unit axes whose sign carries a hanging limb
    // (along the body frame's -up) away from the midline.
    let swings: Vec<&augment::LimbSwing> = copies.iter().flat_map(|(_, a)| &a.swings).collect();
    let fraction = swings.len() as f64 / (copies.len() * 4) as f64;
    assert!(
        (fraction - 0.5).abs() <= 0.0625,
        "swung fraction {fraction}"
    );
    // Each swing held with p = 1/2: about 512 of them (standard deviation of the fraction
    // 0.022; 4 of them 0.088). The measurement below covers held and swinging limbs alike.
    let held = swings.iter().filter(|s| s.hold).count() as f64 / swings.len() as f64;
    assert!((held - 0.5).abs() <= 0.088, "held fraction {held}");
    let mean_amp = swings.iter().map(|s| s.amplitude_deg).sum::<f64>() / swings.len() as f64;
    assert!((mean_amp - 30.0).abs() <= 3.1, "mean amplitude {mean_amp}");
    for s in &swings {
        assert!((0.0..=60.0).contains(&s.amplitude_deg), "{s:?}");
        assert!((1.0..=4.0).contains(&s.period_s), "{s:?}");
        let n = s.axis.iter().map(|a| a * a).sum::<f64>().sqrt();
        assert!((n - 1.0).abs() <= 1e-9, "{s:?}");
        let side = augment::SWING_LIMBS[s.limb].3;
        // A hanging limb d = -up moves along axis x d = (-a1, a0, 0): outward is -a1 * side >= 0.
        assert!(-s.axis[1] * side >= 0.0, "{s:?} moves the limb inward");
    }
    // Every limb is drawn.
    for l in 0..4 {
        assert!(swings.iter().any(|s| s.limb == l), "limb {l} never swung");
    }

    // Measured on the generated 3D targets (no heading, speed 1, no mirroring, 30 Hz):
    // in frame t of a copy's first window, each carried joint's offset from the
    // limb's root is the source clip's offset turned by theta(t / 30) about the
    // axis mapped through the recorded pose's body frame. Each window is normalised
    // by its own translation and scale, so directions are compared (f32 rounding of
    // unit-scale targets: 1e-4), and lengths as ratios to an unswung bone's (the
    // spine-thorax bone; 1e-4 relative). Every joint of an unswung limb keeps its
    // offset's direction from the pelvis.
    let ws = ds.load(Split::Train).unwrap();
    let sub = |p: [f32; 3], q: [f32; 3]| [0, 1, 2].map(|k| f64::from(p[k]) - f64::from(q[k]));
    let mut turned_checked = 0;
    for (i, a) in &copies {
        let (w, o) = (first_window_of(&ws, *i), first_window_of(&ws, a.of));
        for t in (0..36).step_by(5) {
            // The targets' pelvis is the mid-hip point (`rig::normalise_3d`), so the
            // body frame is the recorded pose's (window 0 starts at the clip's frame 0).
            let frame = augment::body_frame(&clips[a.of].joints[t]).unwrap();
            let scale = length(at(w, t, h36m::SPINE), at(w, t, h36m::THORAX))
                / length(at(o, t, h36m::SPINE), at(o, t, h36m::THORAX));
            let mut moved = [false; J];
            for s in &a.swings {
                let (name, root, carried, _) = augment::SWING_LIMBS[s.limb];
                let axis = [0, 1, 2].map(|k| (0..3).map(|r| s.axis[r] * frame[r][k]).sum::<f64>());
                let angle = s.angle(t as f64 / 30.0);
                for j in carried {
                    moved[j] = true;
                    let (u, v) = (
                        sub(at(w, t, j), at(w, t, root)),
                        sub(at(o, t, j), at(o, t, root)),
                    );
                    let (got, want) = (unit(u), unit(turned(v, axis, angle)));
                    let err = (0..3).map(|k| (got[k] - want[k]).abs()).fold(0.0, f64::max);
                    assert!(
                        err <= 1e-4,
                        "copy {i} frame {t} {name} joint {j}: {got:?} vs {want:?}"
                    );
                    let ratio = (u.iter().map(|x| x * x).sum::<f64>()
                        / v.iter().map(|x| x * x).sum::<f64>())
                    .sqrt();
                    assert!(
                        (ratio / scale - 1.0).abs() <= 1e-4,
                        "copy {i} frame {t} joint {j}: length ratio {ratio} vs {scale}"
                    );
                    turned_checked += 1;
                }
            }
            for j in (1..J).filter(|&j| !moved[j]) {
                let (u, v) = (
                    unit(sub(at(w, t, j), at(w, t, h36m::PELVIS))),
                    unit(sub(at(o, t, j), at(o, t, h36m::PELVIS))),
                );
                let cos: f64 = (0..3).map(|k| u[k] * v[k]).sum();
                assert!(
                    cos >= 1.0 - 1e-6,
                    "copy {i} frame {t} joint {j} moved: cos {cos}"
                );
            }
        }
    }
    assert!(
        turned_checked > 1000,
        "{turned_checked} swung joints checked"
    );

    // In metres, on a copy itself: bone lengths kept.
    let (_, a) = copies.iter().find(|(_, a)| !a.swings.is_empty()).unwrap();
    let c = a.apply(&clips[0]).unwrap();
    for (f, g) in c.joints.iter().zip(&clips[0].joints) {
        for &(x, y) in BONES.iter() {
            let want = length(g[x], g[y]);
            assert!((length(f[x], f[y]) - want).abs() <= 1e-5 * want.max(0.01));
        }
    }
    // Swings are drawn last: the same seed without them draws the same mirroring,
    // speed and proportions, and no swings.
    // (Mirroring and speed drawn too, so that the check covers them.)
    let drawn = AugmentConfig {
        bones: 0.1,
        mirror: 0.5,
        speed: (0.8, 1.25),
        ..aug.clone()
    };
    let plain = AugmentConfig {
        limbs: 0.0,
        sites: 0.0,
        ..drawn.clone()
    };
    let with = drawn.draw(3, 5);
    let without = plain.draw(3, 5);
    assert_eq!(
        (with.mirrored, with.speed, &with.bones),
        (without.mirrored, without.speed, &without.bones)
    );
    assert!(without.swings.is_empty());
    // Without holds no swing holds; a manifest from before them reads as none.
    let unheld = AugmentConfig {
        holds: 0.0,
        ..drawn.clone()
    };
    assert!((0..16).all(|c| unheld.draw(3, c).swings.iter().all(|s| !s.hold)));
    let mut old = serde_json::to_value(&aug).unwrap();
    old.as_object_mut().unwrap().remove("holds");
    let old: AugmentConfig = serde_json::from_value(old).unwrap();
    assert_eq!(old.holds, 0.0);
    // Bad amplitudes and swings are refused, naming the field or the clip.
    let e = AugmentConfig {
        limbs: 200.0,
        sites: 0.0,
        ..aug.clone()
    }
    .validate()
    .unwrap_err()
    .to_string();
    assert!(e.contains("limbs = 200"), "{e}");
    let e = AugmentConfig {
        holds: 1.5,
        ..aug.clone()
    }
    .validate()
    .unwrap_err()
    .to_string();
    assert!(e.contains("holds = 1.5"), "{e}");
    let bad = augment::LimbSwing {
        limb: 0,
        axis: [1.0, 1.0, 0.0],
        amplitude_deg: 10.0,
        period_s: 2.0,
        phase: 0.0,
        hold: false,
    };
    let e = augment::swing_limbs(&clips[0], &[bad])
        .unwrap_err()
        .to_string();
    assert!(e.contains("00_01") && e.contains("unit axis"), "{e}");
    // A frame with the hips on top of each other takes the previous frame's body
    // frame: its limb is turned as the frame before's would be; a clip with no
    // body frame at all is refused, naming it.
    let good = augment::LimbSwing {
        limb: 0,
        axis: [0.0, 1.0, 0.0],
        amplitude_deg: 40.0,
        period_s: 2.0,
        phase: 1.0,
        hold: false,
    };
    let mut holed = clips[0].clone();
    holed.joints[5][h36m::L_HIP] = holed.joints[5][h36m::R_HIP];
    let swung = augment::swing_limbs(&holed, std::slice::from_ref(&good)).unwrap();
    let frame4 = augment::body_frame(&holed.joints[4]).unwrap();
    let axis = [0, 1, 2].map(|k| (0..3).map(|r| good.axis[r] * frame4[r][k]).sum::<f64>());
    let f = &holed.joints[5];
    let want = turned(
        sub(f[h36m::R_ANKLE], f[h36m::R_HIP]),
        axis,
        good.angle(5.0 / holed.fps),
    );
    let got = sub(swung.joints[5][h36m::R_ANKLE], f[h36m::R_HIP]);
    for k in 0..3 {
        assert!((got[k] - want[k]).abs() <= 1e-5, "{got:?} vs {want:?}");
    }
    let mut flat = clips[0].clone();
    for p in &mut flat.joints {
        p[h36m::L_HIP] = p[h36m::R_HIP];
    }
    let e = augment::swing_limbs(&flat, &[good])
        .unwrap_err()
        .to_string();
    assert!(e.contains("00_01") && e.contains("no body frame"), "{e}");
}

#[test]
fn a_limb_swing_moves_a_hanging_leg_outward_by_the_closed_form_angle() {
    // A hand-built upright pose, independent of the library's body frame: the
    // hips on the X axis (left at +X), the trunk up Z, both legs hanging straight
    // down 0.8 m. The body frame is then the world's (first axis +X, up +Z, second
    // Z x X = +Y). A right-leg swing about the body's +Y (outward for a right limb:
    // -a1 * side = 1 >= 0) with phase pi is at its amplitude at t = 0, and at half
    // of it a quarter period later: theta(t) = A (1 - cos(2 pi t / P + pi)) / 2.
    // Turned by +90 degrees about +Y, the hanging offset (0, 0, -0.8) becomes
    // (-0.8, 0, 0): the ankle straight out to the right (-X); by 45 degrees,
    // (-0.8, 0, -0.8) / sqrt 2. 1e-5 m covers f32 rounding of metre-scale positions.
    let mut m = fixture("02_01.amc");
    let mut pose = [[0.0f32; 3]; J];
    pose[h36m::R_HIP] = [-0.1, 0.0, 1.0];
    pose[h36m::L_HIP] = [0.1, 0.0, 1.0];
    pose[h36m::PELVIS] = [0.0, 0.0, 1.0];
    pose[h36m::SPINE] = [0.0, 0.0, 1.25];
    pose[h36m::THORAX] = [0.0, 0.0, 1.5];
    pose[h36m::R_KNEE] = [-0.1, 0.0, 0.6];
    pose[h36m::R_ANKLE] = [-0.1, 0.0, 0.2];
    pose[h36m::L_KNEE] = [0.1, 0.0, 0.6];
    pose[h36m::L_ANKLE] = [0.1, 0.0, 0.2];
    m.joints = vec![pose; 2];
    m.fps = 1.0; // frame 1 is at t = 1 s
    let swing = augment::LimbSwing {
        limb: 0, // the right leg
        axis: [0.0, 1.0, 0.0],
        amplitude_deg: 90.0,
        period_s: 4.0,
        phase: std::f64::consts::PI,
        hold: false,
    };
    assert_eq!(augment::SWING_LIMBS[0].1, h36m::R_HIP);
    let c = augment::swing_limbs(&m, std::slice::from_ref(&swing)).unwrap();
    let h = std::f32::consts::FRAC_1_SQRT_2;
    for (t, ankle, knee) in [
        (0, [-0.9, 0.0, 1.0], [-0.5, 0.0, 1.0]),
        (
            1,
            [-0.1 - 0.8 * h, 0.0, 1.0 - 0.8 * h],
            [-0.1 - 0.4 * h, 0.0, 1.0 - 0.4 * h],
        ),
    ] {
        let (a, k) = (c.joints[t][h36m::R_ANKLE], c.joints[t][h36m::R_KNEE]);
        for i in 0..3 {
            assert!(
                (a[i] - ankle[i]).abs() <= 1e-5,
                "frame {t}: ankle {a:?}, want {ankle:?}"
            );
            assert!(
                (k[i] - knee[i]).abs() <= 1e-5,
                "frame {t}: knee {k:?}, want {knee:?}"
            );
        }
        // The left leg and the trunk are not moved.
        for j in [h36m::L_KNEE, h36m::L_ANKLE, h36m::THORAX, h36m::R_HIP] {
            assert_eq!(c.joints[t][j], pose[j], "frame {t} joint {j}");
        }
    }
    // Held, the leg stays at the amplitude (90 degrees: straight out) in every frame.
    let held = augment::swing_limbs(
        &m,
        &[augment::LimbSwing {
            hold: true,
            phase: 0.0,
            ..swing.clone()
        }],
    )
    .unwrap();
    for t in 0..2 {
        let (a, k) = (held.joints[t][h36m::R_ANKLE], held.joints[t][h36m::R_KNEE]);
        for (i, (want_a, want_k)) in [(-0.9f32, -0.5f32), (0.0, 0.0), (1.0, 1.0)]
            .into_iter()
            .enumerate()
        {
            assert!((a[i] - want_a).abs() <= 1e-5, "held frame {t}: ankle {a:?}");
            assert!((k[i] - want_k).abs() <= 1e-5, "held frame {t}: knee {k:?}");
        }
    }
    // A swing whose period is not positive, or whose amplitude is not finite, is refused.
    for bad in [
        augment::LimbSwing {
            period_s: 0.0,
            ..swing_of(0)
        },
        augment::LimbSwing {
            amplitude_deg: f64::NAN,
            ..swing_of(0)
        },
    ] {
        let e = augment::swing_limbs(&m, &[bad]).unwrap_err().to_string();
        assert!(e.contains("positive period"), "{e}");
    }
}

fn swing_of(limb: usize) -> augment::LimbSwing {
    augment::LimbSwing {
        limb,
        axis: [1.0, 0.0, 0.0],
        amplitude_deg: 30.0,
        period_s: 2.0,
        phase: 0.0,
        hold: false,
    }
}

/// The unit trunk axis, its length, the face's forward unit direction and the
/// head's length of one recorded pose, computed here independently of the crate.
fn sites_geometry(p: &[[f32; 3]; J]) -> ([f64; 3], f64, [f64; 3], f64) {
    let v = |a: usize, b: usize| [0, 1, 2].map(|k| f64::from(p[b][k]) - f64::from(p[a][k]));
    let n = |a: [f64; 3]| (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
    let (trunk, head) = (v(h36m::PELVIS, h36m::THORAX), v(h36m::NOSE, h36m::HEAD));
    // The person's left, crossed with the head's up, points where the face looks.
    let left = v(h36m::R_SHOULDER, h36m::L_SHOULDER);
    let fwd = [
        left[1] * head[2] - left[2] * head[1],
        left[2] * head[0] - left[0] * head[2],
        left[0] * head[1] - left[1] * head[0],
    ];
    (unit(trunk), n(trunk), unit(fwd), n(head))
}

#[test]
fn joint_sites_move_each_joint_by_its_drawn_amount() {
    // The draws: each term uniform in [0, sites x its range]. 4,000 draws give a
    // mean with a standard deviation of range / sqrt(12 * 4000) = 0.0046 range;
    // 4 of them: 0.018 range.
    let ranges = augment::SITE_RANGES;
    for sites in [1.0, 0.5] {
        let aug = AugmentConfig {
            copies: 8,
            seed: 3,
            sites,
            ..Default::default()
        };
        aug.validate().unwrap();
        let draws: Vec<augment::JointSites> = (0..500)
            .flat_map(|clip| (0..8).map(move |copy| (clip, copy)))
            .map(|(clip, copy)| aug.draw(clip, copy).sites.unwrap())
            .collect();
        let terms = |s: &augment::JointSites| {
            [
                s.nose_forward,
                s.head_forward,
                s.thorax_up,
                s.hips_up,
                s.spine_to_mid,
            ]
        };
        for (k, &range) in ranges.iter().enumerate() {
            let top = range * sites;
            let vals: Vec<f64> = draws.iter().map(|s| terms(s)[k]).collect();
            assert!(
                vals.iter().all(|v| (0.0..=top).contains(v)),
                "term {k} outside [0, {top}]"
            );
            let mean = vals.iter().sum::<f64>() / vals.len() as f64;
            assert!(
                (mean - top / 2.0).abs() <= 0.018 * range,
                "term {k}: mean {mean}, want {}",
                top / 2.0
            );
        }
    }
    // Without sites nothing is drawn, and the other draws are as before.
    let plain = AugmentConfig {
        copies: 2,
        seed: 3,
        mirror: 0.5,
        speed: (0.8, 1.25),
        bones: 0.15,
        limbs: 60.0,
        ..Default::default()
    };
    let with = AugmentConfig {
        sites: 1.0,
        ..plain.clone()
    };
    for copy in 0..2 {
        let (a, b) = (plain.draw(4, copy), with.draw(4, copy));
        assert!(a.sites.is_none() && b.sites.is_some());
        assert_eq!(
            (a.mirrored, a.speed, &a.bones, &a.swings),
            (b.mirrored, b.speed, &b.bones, &b.swings)
        );
    }

    // Measured on a generated copy, in metres: frame by frame, against the
    // recorded pose's own geometry (f32 positions of about 1 m: 1e-5 m).
    let walk = fixture("02_01.amc");
    let s = augment::JointSites {
        nose_forward: 0.9,
        head_forward: 0.4,
        thorax_up: 0.2,
        hips_up: 0.1,
        spine_to_mid: 0.7,
    };
    let c = augment::move_sites(&walk, &s).unwrap();
    let d = |p: [f32; 3], q: [f32; 3]| [0, 1, 2].map(|k| f64::from(p[k]) - f64::from(q[k]));
    let close = |got: [f64; 3], want: [f64; 3], what: &str| {
        let e = (0..3).map(|k| (got[k] - want[k]).abs()).fold(0.0, f64::max);
        assert!(e <= 1e-5, "{what}: moved by {got:?}, want {want:?}");
    };
    for (t, (f, g)) in c.joints.iter().zip(&walk.joints).enumerate() {
        let (up, trunk, fwd, head) = sites_geometry(g);
        // The face direction looks the way the pelvis-hip frame faces (a walk looks ahead).
        let body = augment::body_frame(g).unwrap();
        let ahead: f64 = (0..3).map(|k| -body[1][k] * fwd[k]).sum();
        assert!(
            ahead > 0.5,
            "frame {t}: the face's direction is {ahead} along the body's front"
        );
        close(
            d(f[h36m::NOSE], g[h36m::NOSE]),
            fwd.map(|x| x * 0.9 * head),
            "nose",
        );
        close(
            d(f[h36m::HEAD], g[h36m::HEAD]),
            fwd.map(|x| x * 0.4 * head),
            "head top",
        );
        close(
            d(f[h36m::THORAX], g[h36m::THORAX]),
            up.map(|x| x * 0.2 * trunk),
            "thorax",
        );
        for j in [h36m::PELVIS, h36m::R_HIP, h36m::L_HIP] {
            close(d(f[j], g[j]), up.map(|x| x * 0.1 * trunk), "a hip");
        }
        let mid = [0, 1, 2]
            .map(|k| 0.5 * (f64::from(f[h36m::PELVIS][k]) + f64::from(f[h36m::THORAX][k])));
        let spine = [0, 1, 2].map(|k| {
            let g = f64::from(g[h36m::SPINE][k]);
            g + 0.7 * (mid[k] - g) - g
        });
        close(d(f[h36m::SPINE], g[h36m::SPINE]), spine, "spine");
        for j in [3, 2, 5, 6, 11, 12, 13, 14, 15, 16] {
            assert_eq!(f[j], g[j], "frame {t}: joint {j} moved");
        }
    }
    assert!(c.notes.iter().any(|n| n.starts_with("joint sites")));

    // In a dataset: training copies record their sites and are remade from them;
    // validation and test clips are never augmented.
    let aug = AugmentConfig {
        copies: 2,
        seed: 1,
        sites: 1.0,
        ..Default::default()
    };
    let (ds, clips) = augmented_dataset("sites", &aug, false);
    let copies = copies_of(&ds);
    assert_eq!(copies.len(), 16);
    for (_, a) in &copies {
        let got = a.sites.as_ref().unwrap();
        // The manifest's JSON keeps each term to within a unit in the last place.
        let want = aug.draw(a.of, a.copy).sites.unwrap();
        let pairs = [
            (got.nose_forward, want.nose_forward),
            (got.head_forward, want.head_forward),
            (got.thorax_up, want.thorax_up),
            (got.hips_up, want.hips_up),
            (got.spine_to_mid, want.spine_to_mid),
        ];
        assert!(
            pairs.iter().all(|(g, w)| (g - w).abs() <= 1e-12),
            "{got:?} vs {want:?}"
        );
        let remade = a.apply(&clips[a.of]).unwrap();
        let moved = augment::move_sites(&clips[a.of], got).unwrap();
        assert_eq!(remade.joints, moved.joints);
    }

    // Bad input: a fraction outside [0, 1], a term that is not finite.
    let e = AugmentConfig {
        sites: 1.5,
        ..Default::default()
    }
    .validate()
    .unwrap_err()
    .to_string();
    assert!(e.contains("sites = 1.5") && e.contains("[0, 1]"), "{e}");
    let bad = augment::JointSites {
        nose_forward: f64::NAN,
        ..s.clone()
    };
    let e = augment::move_sites(&walk, &bad).unwrap_err().to_string();
    assert!(e.contains(&walk.name) && e.contains("finite"), "{e}");
    let bad = augment::JointSites {
        spine_to_mid: 1.5,
        ..s
    };
    assert!(augment::move_sites(&walk, &bad).is_err());
}
