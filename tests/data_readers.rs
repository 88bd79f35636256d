//! Motion readers and skeleton mappings on hand-written and real files.

use sta_tfm::data::motion::{self, LoadOptions, Units};
use sta_tfm::data::skeleton::{h36m, Format2d, BONES, J};
use sta_tfm::data::{asfamc, bvh};
use std::path::{Path, PathBuf};

fn fx(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/mocap")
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
        let m = motion::load_file(&fx(&format!("names/{fam}.bvh")), &LoadOptions::default())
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
            assert!((0.2..0.7).contains(&up), "{fam}: thorax {up} m above the pelvis");
            assert!(a[h36m::HEAD][2] > a[h36m::THORAX][2], "{fam}: head below thorax");
        }
        for &(f, j, want) in &telling {
            if f == fam {
                assert_eq!(m.map.sources[j], [want], "{fam}: {}", sta_tfm::data::skeleton::H36M_NAMES[j]);
            }
        }
    }
}

#[test]
fn a_wrong_guess_is_refused_with_the_map_and_how_to_fix_it() {
    // MotionBuilder names with left and right swapped: the toes point backwards.
    let e = motion::load_file(&fx("names/swapped.bvh"), &LoadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("swapped.bvh") && e.contains("point backwards"), "{e}");
    assert!(e.contains("--mapping map.json") && e.contains("\"left_hip\": \"LeftUpLeg\""), "{e}");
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
    assert!(check(&bad, &sk).iter().any(|p| p.contains("is not below")), "{:?}", check(&bad, &sk));
    // The hip on the zero-length LHipJoint: the hip width collapses.
    let mut bad = good.clone();
    bad.sources[h36m::L_HIP] = vec!["LHipJoint".into()];
    bad.sources[h36m::R_HIP] = vec!["RHipJoint".into()];
    assert!(check(&bad, &sk).iter().any(|p| p.contains("zero length")), "{:?}", check(&bad, &sk));
    // An arm on the leg.
    let mut bad = good;
    bad.sources[h36m::L_SHOULDER] = vec!["LeftUpLeg".into()];
    assert!(check(&bad, &sk).iter().any(|p| p.contains("hangs from the leg")), "{:?}", check(&bad, &sk));
}

#[test]
fn joint_names_with_spaces_are_read_whole() {
    let text = TWO_JOINTS.replace("JOINT arm", "JOINT Bip01 L UpperArm");
    let b = bvh::parse(Path::new("spaces.bvh"), &text).unwrap();
    assert_eq!(b.names(), ["root", "Bip01 L UpperArm", "Bip01 L UpperArm_end"]);
}
