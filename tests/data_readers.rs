//! Motion readers and skeleton mappings on hand-written and real files.
//!
//! One file though past 600 lines: every file under tests/ is its own test
//! binary, linked against the whole library, so each file more adds a link
//! to every build of the suite; the tests of one area share one file.

use sta_tfm::data::motion::{self, LoadOptions, Units};
use sta_tfm::data::skeleton::{h36m, Format2d, BONES, J};
use sta_tfm::data::{asfamc, bvh};
use std::path::{Path, PathBuf};

fn fx(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/mocap")
        .join(name)
}

/// Files made from the real ones for these tests (tests/fixtures/mocap_formats/README.md).
fn fmt(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/mocap_formats")
        .join(name)
}

const TWO_JOINTS: &str = "HIERARCHY
ROOT root
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT arm
  {
    OFFSET 1 0 0
    CHANNELS 3 Xrotation Yrotation Zrotation
    End Site
    {
      OFFSET 0 2 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.5
0 0 0 0 0 0 0 0 0
1 2 3 90 0 0 0 0 90
";

#[test]
fn bvh_forward_kinematics_by_hand() {
    let b = bvh::parse(Path::new("two.bvh"), TWO_JOINTS).unwrap();
    assert_eq!(b.names(), ["root", "arm", "arm_end"]);
    let p = b.positions();
    // Frame 0: rest pose. root (0,0,0), arm at offset (1,0,0), end at (1,2,0).
    let close = |a: glam::DVec3, b: [f64; 3]| (a - glam::DVec3::from_array(b)).length() < 1e-12;
    assert!(
        close(p[0][0], [0., 0., 0.])
            && close(p[0][1], [1., 0., 0.])
            && close(p[0][2], [1., 2., 0.])
    );
    // Frame 1: root at (1,2,3) turned 90 deg about z: (1,0,0) -> (0,1,0), so arm at (1,3,3).
    // The arm turns another 90 deg about z: end offset (0,2,0) -> Rz(180)(0,2,0) = (0,-2,0): end at (1,1,3).
    assert!(close(p[1][0], [1., 2., 3.]), "{:?}", p[1][0]);
    assert!(close(p[1][1], [1., 3., 3.]), "{:?}", p[1][1]);
    assert!(close(p[1][2], [1., 1., 3.]), "{:?}", p[1][2]);
}

#[test]
fn malformed_bvh_gives_errors_with_line_numbers() {
    let cases: Vec<(&str, String, &str)> = vec![
        ("empty", String::new(), "empty file"),
        (
            "truncated",
            TWO_JOINTS[..TWO_JOINTS.len() - 12].to_string(),
            "frame 1",
        ),
        (
            "text in a number",
            TWO_JOINTS.replace("1 2 3 90", "1 2 x 90"),
            "line 20",
        ),
        (
            "wrong channel count",
            TWO_JOINTS.replace(
                "CHANNELS 3 Xrotation Yrotation Zrotation",
                "CHANNELS 2 Xrotation Yrotation Zrotation",
            ),
            "line 9",
        ),
        (
            "extra values",
            TWO_JOINTS.replace("0 0 0 0 0 0 0 0 0", "0 0 0 0 0 0 0 0 0 0"),
            "more than the 9 values",
        ),
        (
            "missing brace",
            TWO_JOINTS.replacen("{", "", 1),
            "expected `{`",
        ),
        (
            "nan",
            TWO_JOINTS.replace("1 2 3 90", "1 2 NaN 90"),
            "not finite",
        ),
    ];
    for (what, text, needle) in cases {
        let e = bvh::parse(Path::new("bad.bvh"), &text)
            .err()
            .unwrap_or_else(|| panic!("{what}: parsed"))
            .to_string();
        assert!(e.contains("bad.bvh") && e.contains(needle), "{what}: {e}");
    }
}

#[test]
fn real_cmu_files_parse_map_and_keep_bone_lengths() {
    let opts = LoadOptions::default();
    for f in ["02_01.bvh", "12_01.bvh", "02_01.amc"] {
        let m = motion::load_file(&fx(f), &opts).unwrap();
        assert!(m.joints.len() > 100, "{f}");
        assert!((m.fps - 120.0).abs() < 0.01, "{f}: {} Hz", m.fps);
        // Standing height in metres and Z up: the head is above the ankles by 1.2-2.0 m.
        let fr = &m.joints[0];
        let h = fr[h36m::HEAD][2] - fr[h36m::L_ANKLE][2];
        assert!(
            (1.1..2.1).contains(&h),
            "{f}: head above ankle by {h} m; notes {:?}",
            m.notes
        );
        // Limb bones (one rigid segment each in every source skeleton) keep their length
        // over the clip up to file precision. (H36M's spine and neck bones span several
        // source segments, so their lengths legitimately vary.)
        let limbs = [
            (1, 2),
            (2, 3),
            (4, 5),
            (5, 6),
            (11, 12),
            (12, 13),
            (14, 15),
            (15, 16),
        ];
        assert!(limbs.iter().all(|l| BONES.contains(l)));
        for &(a, b) in &limbs {
            let len = |fr: &[[f32; 3]; J]| {
                ((0..3).map(|c| (fr[a][c] - fr[b][c]).powi(2)).sum::<f32>()).sqrt()
            };
            let l0 = len(&m.joints[0]);
            for fr in &m.joints {
                // 1e-4 m: positions are f32 metres after FK in f64 from 4-6 digit files.
                assert!(
                    (len(fr) - l0).abs() < 1e-4,
                    "{f}: bone {a}-{b} changes from {l0} to {}",
                    len(fr)
                );
            }
        }
    }
}

#[test]
fn every_source_segment_is_rigid() {
    for f in ["02_01.bvh", "12_01.bvh"] {
        let b = bvh::read(&fx(f)).unwrap();
        let pos = b.positions();
        for (i, j) in b.joints.iter().enumerate() {
            let Some(p) = j.parent else { continue };
            let l0 = (pos[0][i] - pos[0][p]).length();
            let worst = pos
                .iter()
                .map(|fr| ((fr[i] - fr[p]).length() - l0).abs())
                .fold(0.0, f64::max);
            // f64 FK of 4-6 digit angles: rigid to rounding.
            assert!(
                worst < 1e-9 * l0.max(1.0),
                "{f}: {} -> {} varies by {worst}",
                b.joints[p].name,
                j.name
            );
        }
    }
}

#[test]
fn bvh_and_amc_of_the_same_trial_agree_on_the_legs() {
    // cgspeed's BVH prepends a reference frame; BVH frame k+1 is AMC frame k, and the
    // leg joints match exactly (shared/data README).
    let opts = LoadOptions {
        units: Units::parse("cmu").unwrap(),
        ..Default::default()
    };
    let b = motion::load_file(&fx("02_01.bvh"), &opts).unwrap();
    let a = motion::load_file(&fx("02_01.amc"), &LoadOptions::default()).unwrap();
    assert!(
        b.notes.iter().any(|n| n.contains("dropped frame 0")),
        "{:?}",
        b.notes
    );
    assert_eq!(b.joints.len(), a.joints.len());
    let legs = [
        h36m::PELVIS,
        h36m::R_HIP,
        h36m::R_KNEE,
        h36m::R_ANKLE,
        h36m::L_HIP,
        h36m::L_KNEE,
        h36m::L_ANKLE,
    ];
    let mut worst = 0.0f32;
    for (fb, fa) in b.joints.iter().zip(&a.joints) {
        for &j in &legs {
            for c in 0..3 {
                worst = worst.max((fb[j][c] - fa[j][c]).abs());
            }
        }
    }
    // Both files print 4-6 significant digits; 1 mm covers their rounding.
    assert!(worst < 1e-3, "legs differ by up to {worst} m");
}

#[test]
fn asf_is_found_by_longest_prefix() {
    let dir = std::env::temp_dir().join(format!("sta-asf-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for f in ["HDM.asf", "HDM_dg.asf", "02.asf"] {
        std::fs::write(dir.join(f), "").unwrap();
    }
    assert_eq!(
        asfamc::find_asf(&dir.join("HDM_dg_01-03_01_120.amc")).unwrap(),
        dir.join("HDM_dg.asf")
    );
    assert_eq!(
        asfamc::find_asf(&dir.join("02_01.amc")).unwrap(),
        dir.join("02.asf")
    );
    let e = asfamc::find_asf(&dir.join("07_01.amc"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("--asf") && e.contains("07_01"), "{e}");
}

#[test]
fn amc_errors_name_bone_and_line() {
    let asf = asfamc::read_asf(&fx("02.asf")).unwrap();
    let good = std::fs::read_to_string(fx("02_01.amc")).unwrap();
    let bad = good.replacen("lfemur", "lfemurx", 1);
    let e = asfamc::parse_amc(Path::new("x.amc"), &bad, &asf)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("x.amc") && e.contains("lfemurx") && e.contains("line"),
        "{e}"
    );
    let short = good.replacen("\nroot ", "\nroot 1 2 ", 1);
    let e = asfamc::parse_amc(Path::new("x.amc"), &short, &asf)
        .unwrap_err()
        .to_string();
    assert!(e.contains("root has 8 values"), "{e}");
}

#[test]
fn unmapped_skeletons_list_their_joints() {
    let text = TWO_JOINTS;
    let p = std::env::temp_dir().join(format!("two-{}.bvh", std::process::id()));
    std::fs::write(&p, text).unwrap();
    let e = motion::load_file(
        &p,
        &LoadOptions {
            units: Units::MetresPer(1.0),
            ..Default::default()
        },
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("no built-in joint map")
            && e.contains("root, arm, arm_end")
            && e.contains("--mapping"),
        "{e}"
    );
}

#[test]
fn resampling_120_to_30_hz_keeps_every_fourth_frame() {
    let m = motion::load_file(&fx("02_01.amc"), &LoadOptions::default()).unwrap();
    let r = motion::resample(&m, 30.0).unwrap();
    assert_eq!(r.fps, 30.0);
    assert_eq!(r.joints.len(), (m.joints.len() - 1) / 4 + 1);
    assert_eq!(r.joints[3], m.joints[12]);
}

fn kp(n: usize, f: impl Fn(usize) -> [f32; 3]) -> Vec<[f32; 3]> {
    (0..n).map(f).collect()
}

#[test]
fn coco_mapping_derives_pelvis_thorax_spine_head() {
    // Keypoint i at (i, 10 i) with confidence 0.5 + i / 100.
    let mut k = kp(17, |i| [i as f32, 10.0 * i as f32, 0.5 + i as f32 / 100.0]);
    let h = Format2d::Coco17.to_h36m(&k).unwrap();
    assert_eq!(h[h36m::PELVIS], [11.5, 115.0, 0.61]); // mid-hips, weakest confidence (lhip 0.61)
    assert_eq!(h[h36m::THORAX], [5.5, 55.0, 0.55]);
    assert_eq!(h[h36m::SPINE], [8.5, 85.0, 0.55]);
    assert_eq!(h[h36m::HEAD], [1.5, 15.0, 0.51]); // mid-eyes
    assert_eq!(h[h36m::R_WRIST], [10.0, 100.0, 0.6]);
    // A missing hip (confidence 0) makes pelvis and spine missing too, with zero position.
    k[12] = [300.0, 300.0, 0.0];
    let h = Format2d::Coco17.to_h36m(&k).unwrap();
    assert_eq!(h[h36m::R_HIP], [0.0; 3]);
    assert_eq!(h[h36m::PELVIS], [0.0; 3]);
    assert_eq!(h[h36m::SPINE], [0.0; 3]);
    assert!(h[h36m::THORAX][2] > 0.0);
}

#[test]
fn body25b_thorax_is_the_shoulders_midpoint_not_the_upper_neck() {
    // Keypoint i at (i, 10 i) with confidence 0.5 + i / 100; the upper neck (17)
    // far from the shoulders' midpoint (5.5, 55), so reading it would show.
    let mut k = kp(25, |i| [i as f32, 10.0 * i as f32, 0.5 + i as f32 / 100.0]);
    k[17] = [500.0, -500.0, 0.99];
    let h = Format2d::Body25B.to_h36m(&k).unwrap();
    assert_eq!(h[h36m::THORAX], [5.5, 55.0, 0.55]); // weakest shoulder: 0.55
    assert_eq!(h[h36m::HEAD], [18.0, 180.0, 0.68]); // head top
    assert_eq!(h[h36m::PELVIS], [11.5, 115.0, 0.61]);
    assert_eq!(h[h36m::SPINE], [8.5, 85.0, 0.55]); // midway pelvis-thorax
                                                   // A missing shoulder makes the thorax missing, whatever the upper neck says.
    k[6] = [0.0, 0.0, 0.0];
    let h = Format2d::Body25B.to_h36m(&k).unwrap();
    assert_eq!(h[h36m::THORAX], [0.0; 3]);
}

#[test]
fn every_format_maps_a_hand_made_person() {
    for fmt in Format2d::ALL {
        let n = fmt.num_keypoints();
        let k = kp(n, |i| [i as f32, 0.0, 1.0]);
        let h = fmt.to_h36m(&k).unwrap();
        assert!(h.iter().all(|p| p[2] == 1.0), "{fmt:?}: {h:?}");
        // Left and right are not swapped: H36M's left hip comes from the format's left hip.
        let (lhip, rhip) = match fmt {
            Format2d::Coco17 | Format2d::Halpe26 | Format2d::Body25B => (11.0, 12.0),
            Format2d::Body25 => (12.0, 9.0),
            Format2d::BlazePose33 => (23.0, 24.0),
        };
        assert_eq!(
            (h[h36m::L_HIP][0], h[h36m::R_HIP][0]),
            (lhip, rhip),
            "{fmt:?}"
        );
        assert!(fmt
            .to_h36m(&k[..n - 1])
            .unwrap_err()
            .to_string()
            .contains(&format!("{n} keypoints")));
    }
    // NaN coordinates count as missing.
    let mut k = kp(25, |i| [i as f32, 0.0, 1.0]);
    k[8] = [f32::NAN, 0.0, 0.9];
    assert_eq!(
        Format2d::Body25.to_h36m(&k).unwrap()[h36m::PELVIS],
        [0.0; 3]
    );
}

#[test]
fn a_user_mapping_file_maps_other_skeletons() {
    let dir = std::env::temp_dir().join(format!("sta-map-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // The two-joint file cannot cover H36M; use the MotionBuilder names under different keys.
    let names = [
        "Hips",
        "RightUpLeg",
        "RightLeg",
        "RightFoot",
        "LeftUpLeg",
        "LeftLeg",
        "LeftFoot",
        "Spine",
        "Neck",
        "Head",
        "Head_end",
        "LeftArm",
        "LeftForeArm",
        "LeftHand",
        "RightArm",
        "RightForeArm",
        "RightHand",
    ];
    let mut obj = serde_json::Map::new();
    for (h, n) in sta_tfm::data::skeleton::H36M_NAMES.iter().zip(names) {
        obj.insert(h.to_string(), serde_json::Value::String(n.to_string()));
    }
    // The spine as the mean of two joints.
    obj.insert("spine".into(), serde_json::json!(["LowerBack", "Spine1"]));
    let p = dir.join("map.json");
    std::fs::write(&p, serde_json::Value::Object(obj.clone()).to_string()).unwrap();
    let map = motion::JointMap::read(&p).unwrap();
    let m = motion::load_file(
        &fx("02_01.bvh"),
        &LoadOptions {
            mapping: Some(map),
            ..Default::default()
        },
    )
    .unwrap();
    let builtin = motion::load_file(&fx("02_01.bvh"), &LoadOptions::default()).unwrap();
    assert_eq!(m.joints[5][h36m::L_KNEE], builtin.joints[5][h36m::L_KNEE]);
    assert_ne!(m.joints[5][h36m::SPINE], builtin.joints[5][h36m::SPINE]);
    // Errors: an unknown H36M name, a missing one, and a joint the file lacks.
    obj.insert("tail".into(), serde_json::json!("Hips"));
    std::fs::write(&p, serde_json::Value::Object(obj.clone()).to_string()).unwrap();
    assert!(motion::JointMap::read(&p)
        .unwrap_err()
        .to_string()
        .contains("not an H36M joint name"));
    obj.remove("tail");
    obj.remove("head");
    std::fs::write(&p, serde_json::Value::Object(obj.clone()).to_string()).unwrap();
    assert!(motion::JointMap::read(&p)
        .unwrap_err()
        .to_string()
        .contains("head"));
    obj.insert("head".into(), serde_json::json!("NoSuchJoint"));
    std::fs::write(&p, serde_json::Value::Object(obj).to_string()).unwrap();
    let map = motion::JointMap::read(&p).unwrap();
    let e = motion::load_file(
        &fx("02_01.bvh"),
        &LoadOptions {
            mapping: Some(map),
            ..Default::default()
        },
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("NoSuchJoint"), "{e}");
}

/// The H36M joints every family must place exactly where the MotionBuilder
/// reference puts them (the fixtures keep the CMU geometry; see names/make.py).
const LIMBS_AND_PELVIS: [usize; 13] = [
    h36m::PELVIS,
    h36m::R_HIP,
    h36m::R_KNEE,
    h36m::R_ANKLE,
    h36m::L_HIP,
    h36m::L_KNEE,
    h36m::L_ANKLE,
    h36m::L_SHOULDER,
    h36m::L_ELBOW,
    h36m::L_WRIST,
    h36m::R_SHOULDER,
    h36m::R_ELBOW,
    h36m::R_WRIST,
];

#[test]
fn every_naming_family_is_guessed_and_lands_on_the_same_joints() {
    let reference = motion::load_file(&fx("02_01.bvh"), &LoadOptions::default()).unwrap();
    assert!(reference.source.contains("cmu-bvh-motionbuilder"));
    // (family, H36M joint, the file joint the guess must pick)
    let telling = [
        ("cgspeed_3dsmax", h36m::L_HIP, "LeftHip"),
        ("cgspeed_3dsmax", h36m::L_SHOULDER, "LeftShoulder"),
        ("asf_names", h36m::L_HIP, "lfemur"),
        ("asf_names", h36m::THORAX, "lowerneck"),
        ("mocapbank", h36m::L_SHOULDER, "LeftShoulder"),
        ("mocapbank", h36m::R_WRIST, "RightWrist"),
        ("mixamo", h36m::HEAD, "mixamorig:HeadTop_End"),
        ("mixamo", h36m::L_SHOULDER, "mixamorig:LeftArm"),
        ("humanik", h36m::PELVIS, "Character1_Hips"),
        ("sfu", h36m::R_KNEE, "RightLeg"),
        ("lafan", h36m::HEAD, "Head"),
        ("daz_genesis", h36m::L_HIP, "lThighBend"),
        ("daz_genesis", h36m::L_SHOULDER, "lShldrBend"),
        ("daz_genesis", h36m::R_ELBOW, "rForearmBend"),
        ("truebones", h36m::R_KNEE, "Bip01_R_Calf"),
        ("truebones", h36m::HEAD, "Bip01_HeadNub"),
        ("rokoko", h36m::L_HIP, "LeftThigh"),
        ("rokoko", h36m::L_KNEE, "LeftShin"),
    ];
    let families = [
        "cgspeed_3dsmax",
        "asf_names",
        "mocapbank",
        "mixamo",
        "humanik",
        "sfu",
        "lafan",
        "daz_genesis",
        "truebones",
        "rokoko",
    ];
    for fam in families {
        let m = motion::load_file(&fmt(&format!("names/{fam}.bvh")), &LoadOptions::default())
            .unwrap_or_else(|e| panic!("{fam}: {e}"));
        assert!(m.source.contains("guessed"), "{fam}: {}", m.source);
        assert_eq!(m.joints.len(), 24, "{fam}");
        for (f, (a, b)) in m.joints.iter().zip(&reference.joints).enumerate() {
            for &j in &LIMBS_AND_PELVIS {
                for c in 0..3 {
                    // Same CMU numbers through the same f64 FK; 1e-5 m covers f32 rounding.
                    assert!(
                        (a[j][c] - b[j][c]).abs() < 1e-5,
                        "{fam}: frame {f}, {}: {:?} vs {:?}; map {:?}",
                        sta_tfm::data::skeleton::H36M_NAMES[j],
                        a[j],
                        b[j],
                        m.map.sources
                    );
                }
            }
            // The trunk joints the guess chooses may differ by family, but the torso stands.
            let up = a[h36m::THORAX][2] - a[h36m::PELVIS][2];
            assert!(
                (0.2..0.7).contains(&up),
                "{fam}: thorax {up} m above the pelvis"
            );
            assert!(
                a[h36m::HEAD][2] > a[h36m::THORAX][2],
                "{fam}: head below thorax"
            );
        }
        for &(f, j, want) in &telling {
            if f == fam {
                assert_eq!(
                    m.map.sources[j],
                    [want],
                    "{fam}: {}",
                    sta_tfm::data::skeleton::H36M_NAMES[j]
                );
            }
        }
    }
}

#[test]
fn a_wrong_guess_is_refused_with_the_map_and_how_to_fix_it() {
    // MotionBuilder names with left and right swapped: the toes point backwards.
    let e = motion::load_file(&fmt("names/swapped.bvh"), &LoadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("swapped.bvh") && e.contains("point backwards"),
        "{e}"
    );
    assert!(
        e.contains("--mapping map.json") && e.contains("\"left_hip\": \"LeftUpLeg\""),
        "{e}"
    );
}

#[test]
fn the_structural_check_refuses_legs_that_do_not_chain() {
    use sta_tfm::data::names::{check, guess, Skeleton};
    let b = bvh::read(&fx("02_01.bvh")).unwrap();
    let sk = Skeleton {
        names: b.names(),
        parents: b.joints.iter().map(|j| j.parent).collect(),
        rest: b.fk(&vec![0.0; b.frames[0].len()]),
    };
    let good = guess(&sk).unwrap();
    assert!(check(&good, &sk).is_empty(), "{:?}", check(&good, &sk));
    // Knee and ankle exchanged: the ankle is no longer below the knee.
    let mut bad = good.clone();
    bad.sources.swap(h36m::L_KNEE, h36m::L_ANKLE);
    assert!(
        check(&bad, &sk).iter().any(|p| p.contains("is not below")),
        "{:?}",
        check(&bad, &sk)
    );
    // The hip on the zero-length LHipJoint: the hip width collapses.
    let mut bad = good.clone();
    bad.sources[h36m::L_HIP] = vec!["LHipJoint".into()];
    bad.sources[h36m::R_HIP] = vec!["RHipJoint".into()];
    assert!(
        check(&bad, &sk).iter().any(|p| p.contains("zero length")),
        "{:?}",
        check(&bad, &sk)
    );
    // An arm on the leg.
    let mut bad = good;
    bad.sources[h36m::L_SHOULDER] = vec!["LeftUpLeg".into()];
    assert!(
        check(&bad, &sk)
            .iter()
            .any(|p| p.contains("hangs from the leg")),
        "{:?}",
        check(&bad, &sk)
    );
}

#[test]
fn joint_names_with_spaces_are_read_whole() {
    let text = TWO_JOINTS.replace("JOINT arm", "JOINT Bip01 L UpperArm");
    let b = bvh::parse(Path::new("spaces.bvh"), &text).unwrap();
    assert_eq!(
        b.names(),
        ["root", "Bip01 L UpperArm", "Bip01 L UpperArm_end"]
    );
}

#[test]
fn latin1_asf_and_amc_are_read() {
    let m = motion::load_file(&fmt("latin1/latin1_01.amc"), &LoadOptions::default()).unwrap();
    assert_eq!(m.joints.len(), 20);
    // Same numbers as the UTF-8 original.
    let a = motion::load_file(&fx("02_01.amc"), &LoadOptions::default()).unwrap();
    assert_eq!(m.joints[..], a.joints[..20]);
}

#[test]
fn amc_frames_must_be_complete() {
    let asf = asfamc::read_asf(&fx("02.asf")).unwrap();
    let good = std::fs::read_to_string(fx("02_01.amc")).unwrap();
    let n = asfamc::parse_amc(Path::new("x.amc"), &good, &asf)
        .unwrap()
        .frames();
    // Cut in the middle of the last frame: dropped, with a note saying what it lacked.
    let cut = &good[..good.trim_end().rfind("\nlfemur").unwrap()];
    let a = asfamc::parse_amc(Path::new("x.amc"), cut, &asf).unwrap();
    assert_eq!(a.frames(), n - 1);
    assert!(
        a.notes[0].contains("dropped the last frame") && a.notes[0].contains("lfemur"),
        "{:?}",
        a.notes
    );
    // A bone line missing in an earlier frame: an error naming the frame and the bone.
    let pos = good.find("\nrtibia").unwrap();
    let end = pos + 1 + good[pos + 1..].find('\n').unwrap();
    let holed = format!("{}{}", &good[..pos], &good[end..]);
    let e = asfamc::parse_amc(Path::new("x.amc"), &holed, &asf)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("x.amc") && e.contains("frame 1 lacks rtibia"),
        "{e}"
    );
    // A bone given twice, and frame numbers that skip.
    let twice = good.replacen("\nrtibia", "\nrtibia 1\nrtibia", 1);
    let e = asfamc::parse_amc(Path::new("x.amc"), &twice, &asf)
        .unwrap_err()
        .to_string();
    assert!(e.contains("given twice") || e.contains("values"), "{e}");
    let skip = good
        .replacen("\n2\r\n", "\n3\r\n", 1)
        .replacen("\n2\n", "\n3\n", 1);
    let e = asfamc::parse_amc(Path::new("x.amc"), &skip, &asf)
        .unwrap_err()
        .to_string();
    assert!(e.contains("frame number 3 follows frame 1"), "{e}");
}

#[test]
fn an_amc_of_frame_numbers_only_is_refused_at_once() {
    // The 4 MB input: frame numbers and nothing else (it used to allocate 4.6 GB).
    let asf = asfamc::read_asf(&fx("02.asf")).unwrap();
    let mut text = String::from(":FULLY-SPECIFIED\n:DEGREES\n");
    let mut i = 1;
    while text.len() < 4 << 20 {
        text.push_str(&format!("{i}\n"));
        i += 1;
    }
    let e = asfamc::parse_amc(Path::new("numbers.amc"), &text, &asf)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("numbers.amc") && e.contains("frame 1 lacks root"),
        "{e}"
    );
}

#[test]
fn deepmimic_clips_are_read_with_the_urdf_skeleton() {
    let m = motion::load_file(
        &fmt("deepmimic/humanoid3d_walk.txt"),
        &LoadOptions::default(),
    )
    .unwrap();
    // 39 keyframes of 0.033332 s (the last has duration 0), read as 30 Hz.
    assert_eq!(m.joints.len(), 39);
    assert_eq!(m.fps, 30.0);
    assert!(
        m.source.contains("deepmimic") && m.source.contains("guessed"),
        "{}",
        m.source
    );
    // Bone lengths of the URDF at globalScaling 0.25: thigh 1.686184 / 4, shin 1.639480 / 4,
    // upper arm 1.099152 / 4, forearm 1.035788 / 4 (to f32 rounding).
    let len = |f: &[[f32; 3]; J], a: usize, b: usize| {
        ((0..3).map(|c| (f[a][c] - f[b][c]).powi(2)).sum::<f32>()).sqrt()
    };
    for f in &m.joints {
        for (a, b, want) in [
            (h36m::L_HIP, h36m::L_KNEE, 0.421546),
            (h36m::R_KNEE, h36m::R_ANKLE, 0.40987),
            (h36m::L_SHOULDER, h36m::L_ELBOW, 0.274788),
            (h36m::R_ELBOW, h36m::R_WRIST, 0.258947),
        ] {
            assert!(
                (len(f, a, b) - want).abs() < 1e-5,
                "{a}-{b}: {}",
                len(f, a, b)
            );
        }
    }
    // The data pack's FK check through pybullet (shared/data README, given to 2 decimals):
    // the lowest joints at 0.05 m and 1.24 m of travel over the walk. Ours, to 0.01 m:
    let low = m
        .joints
        .iter()
        .flat_map(|f| [f[h36m::L_ANKLE][2], f[h36m::R_ANKLE][2]])
        .fold(f32::MAX, f32::min);
    assert!((low - 0.05).abs() < 0.01, "ankles down to {low} m");
    let (a, b) = (m.joints[0][h36m::PELVIS], m.joints[38][h36m::PELVIS]);
    let travel = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
    assert!((travel - 1.24).abs() < 0.01, "travel {travel} m");
}

#[test]
fn deepmimic_keyframes_of_varying_duration_are_resampled() {
    let row = |dt: f64, x: f64| {
        let mut r = vec![0.0; 44];
        r[0] = dt;
        r[1] = x;
        r[2] = 0.85;
        for q in [4, 8, 12, 16, 21, 25, 30, 35, 39] {
            r[q] = 1.0;
        }
        r
    };
    let text = serde_json::json!({"Loop": "none", "Frames": [row(0.1, 0.0), row(0.2, 1.0), row(0.0, 3.0)]}).to_string();
    let p = std::env::temp_dir().join(format!("dm-{}.txt", std::process::id()));
    std::fs::write(&p, text).unwrap();
    let m = motion::load_file(&p, &LoadOptions::default()).unwrap();
    // Keyframes at 0, 0.1 and 0.3 s; the median duration (0.2 s, 5 Hz) gives frames at
    // 0, 0.2 s: x = 0 and 2 (halfway from 1 to 3); Y-up x stays x.
    assert_eq!(m.fps, 5.0);
    assert_eq!(m.joints.len(), 2);
    assert!(
        (m.joints[1][h36m::PELVIS][0] - 2.0).abs() < 1e-6,
        "{:?}",
        m.joints[1][h36m::PELVIS]
    );
    assert!(
        m.notes.iter().any(|n| n.contains("resampled")),
        "{:?}",
        m.notes
    );
    // Bad rows name the file and the frame.
    let mut r = row(0.1, 0.0);
    r.pop();
    std::fs::write(&p, serde_json::json!({"Frames": [r]}).to_string()).unwrap();
    let e = motion::load_file(&p, &LoadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("dm-") && e.contains("frame 0") && e.contains("43 values"),
        "{e}"
    );
    let _ = std::fs::remove_file(&p);
}

/// A BVH header of `depth` nested joints, each with one rotation channel.
fn deep_bvh(depth: usize, frames: &str) -> String {
    let mut s = String::from("HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 1 Zrotation\n");
    for i in 0..depth {
        s.push_str(&format!(
            "JOINT j{i}\n{{\nOFFSET 0 1 0\nCHANNELS 1 Zrotation\n"
        ));
    }
    s.push_str("End Site\n{\nOFFSET 0 1 0\n}\n");
    for _ in 0..=depth {
        s.push_str("}\n");
    }
    s.push_str(frames);
    s
}

#[test]
fn bvh_counts_from_the_file_are_bounded_by_the_data() {
    // The inputs: a frame count of u64::MAX (was a capacity-overflow panic) ...
    let e = bvh::parse(
        Path::new("huge.bvh"),
        &TWO_JOINTS.replace("Frames: 2", "Frames: 18446744073709551615"),
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("huge.bvh") && e.contains("file ends in frame 2 of the 18446744073709551615"),
        "{e}"
    );
    // ... and a 3 KB file of CHANNELS 0 joints claiming 10^9 frames (was 13 GB and rising).
    let mut text = String::from("HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 0\n");
    while text.len() < 3000 {
        text.push_str("JOINT b\n{\nOFFSET 0 1 0\nCHANNELS 0\nEnd Site\n{\nOFFSET 0 1 0\n}\n}\n");
    }
    text.push_str("}\nMOTION\nFrames: 1000000000\nFrame Time: 0.01\n");
    let e = bvh::parse(Path::new("still.bvh"), &text)
        .unwrap_err()
        .to_string();
    assert!(e.contains("still.bvh") && e.contains("no channels"), "{e}");
    // The same claim with channels and three frames present.
    let frames = "MOTION\nFrames: 1000000000\nFrame Time: 0.01\n0 0\n0 0\n0 0\n";
    let e = bvh::parse(Path::new("claim.bvh"), &deep_bvh(1, frames))
        .unwrap_err()
        .to_string();
    assert!(e.contains("file ends in frame 3 of the 1000000000"), "{e}");
}

#[test]
fn deep_bvh_hierarchies_parse_without_recursion_and_huge_ones_are_refused() {
    // 5,000 nested joints in a 2 MiB test thread: a recursive parser overflowed its stack
    // at the 18,000 (SIGABRT); the explicit stack reads them.
    let frames = format!(
        "MOTION\nFrames: 1\nFrame Time: 0.01\n{}\n",
        vec!["0"; 5001].join(" ")
    );
    let b = bvh::parse(Path::new("deep.bvh"), &deep_bvh(5000, &frames)).unwrap();
    assert_eq!(b.joints.len(), 5002);
    assert!((b.positions()[0][5001].y - 5001.0).abs() < 1e-9);
    // 18,000 deep: more joints than a skeleton may have, a clear error.
    let e = bvh::parse(Path::new("deeper.bvh"), &deep_bvh(18_000, "MOTION\n"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("deeper.bvh") && e.contains("more than 10000 joints"),
        "{e}"
    );
    // And the loader refuses the 5,000-deep chain as a skeleton, without panicking.
    let p = std::env::temp_dir().join(format!("deep-{}.bvh", std::process::id()));
    std::fs::write(&p, deep_bvh(5000, &frames)).unwrap();
    let e = motion::load_file(&p, &LoadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("deep-") && e.contains("--mapping"), "{e}");
    let _ = std::fs::remove_file(&p);
}

#[test]
fn frame_rates_from_flags_must_be_positive_and_finite() {
    for fps in [0.0, -30.0, f64::NAN, f64::INFINITY, 1e9] {
        let opts = LoadOptions {
            fps: Some(fps),
            ..Default::default()
        };
        let e = motion::load_paths(&[fx("02_01.amc")], &opts)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("--fps") && e.contains("frame rate"),
            "{fps}: {e}"
        );
    }
    let m = motion::load_file(&fx("02_01.amc"), &LoadOptions::default()).unwrap();
    for fps in [0.0, f64::NAN, 1e6] {
        assert!(motion::resample(&m, fps).is_err(), "{fps}");
    }
}

#[cfg(unix)]
#[test]
fn folders_with_symlink_loops_are_scanned_once() {
    let dir = std::env::temp_dir().join(format!("sta-loop-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("a")).unwrap();
    std::fs::copy(fx("02_01.bvh"), dir.join("a/walk.bvh")).unwrap();
    // a/self -> a, a/up -> the top folder, and a second name for the same file.
    std::os::unix::fs::symlink(dir.join("a"), dir.join("a/self")).unwrap();
    std::os::unix::fs::symlink(&dir, dir.join("a/up")).unwrap();
    std::os::unix::fs::symlink(dir.join("a/walk.bvh"), dir.join("again.bvh")).unwrap();
    let ms = motion::load_paths(std::slice::from_ref(&dir), &LoadOptions::default()).unwrap();
    assert_eq!(
        ms.len(),
        1,
        "{:?}",
        ms.iter().map(|m| &m.path).collect::<Vec<_>>()
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn nan_in_geometry_does_not_panic() {
    use sta_tfm::eval::savgol;
    use sta_tfm::linalg;
    let mut a = [
        [1.0, 0.5, 0.0, 0.0],
        [0.5, 2.0, 0.0, 0.0],
        [0.0, 0.0, 3.0, 0.0],
        [0.0, 0.0, 0.0, 4.0],
    ];
    a[1][2] = f64::NAN;
    a[2][1] = f64::NAN;
    let _ = linalg::extreme_eigenvector(a, true);
    let _ = linalg::extreme_eigenvector(a, false);
    let x = vec![f32::NAN; 9 * 2];
    assert_eq!(savgol::smooth(&x, 9, 2, 5, 2).len(), 18);
}

#[test]
fn odd_real_proportions_pass_and_implausible_ones_are_refused() {
    // CMU subject 05 (MotionBuilder-friendly BVH, first 12 frames of 05_01):
    // its fitted forearm is 0.45 times its upper arm, a real skeleton that
    // a 0.5-2 range refused.
    let m = motion::load_file(
        &fmt("subjects/cmu05_motionbuilder.bvh"),
        &LoadOptions::default(),
    )
    .unwrap();
    assert!(!m.joints.is_empty());
    assert!(m.source.contains("cmu-bvh-motionbuilder"), "{}", m.source);
    use sta_tfm::data::names::{check, Skeleton};
    let b = bvh::read(&fmt("subjects/cmu05_motionbuilder.bvh")).unwrap();
    let sk = Skeleton {
        names: b.names(),
        parents: b.joints.iter().map(|j| j.parent).collect(),
        rest: b.fk(&vec![0.0; b.frames[0].len()]),
    };
    let good = sta_tfm::data::names::guess(&sk).unwrap();
    assert!(check(&good, &sk).is_empty(), "{:?}", check(&good, &sk));
    // The elbow taken at the hand: a forearm of a few finger bones is far
    // below any human proportion.
    let mut bad = good;
    bad.sources[h36m::L_ELBOW] = vec!["LeftHand".into()];
    bad.sources[h36m::L_WRIST] = vec!["LeftHandIndex1_end".into()];
    let problems = check(&bad, &sk);
    assert!(
        problems.iter().any(|p| p.contains("left forearm is")),
        "{problems:?}"
    );
}
