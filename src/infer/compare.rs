//! A check against a calibrated method on real data: triangulate the same 2D
//! keypoints with the real camera calibration (Qualisys QCA, as shipped with
//! the Pose2Sim demo, or Pose2Sim's Calib.toml) and compare with STA-TFM's calibration-free lifting:
//! the Procrustes-aligned difference, bone-length consistency (coefficient of
//! variation per bone over the clip) of both, and the triangulation's
//! reprojection error.

use crate::data::camera::{triangulate, Camera};
use crate::data::skeleton::{h36m, BONES, H36M_NAMES, J};
use crate::error::{Error, Result};
use crate::eval::procrustes;
use crate::infer::lift::Frame2d;
use glam::{DMat3, DVec3};
use std::fmt::Write;
use std::path::Path;

fn attr(tag: &str, name: &str) -> Option<f64> {
    let key = format!(" {name}=\"");
    let i = tag.find(&key)? + key.len();
    let j = tag[i..].find('"')? + i;
    tag[i..j].trim().parse().ok()
}

fn element<'a>(block: &'a str, name: &str) -> Option<&'a str> {
    let i = block.find(&format!("<{name} "))?;
    let j = block[i..].find("/>")? + i;
    Some(&block[i..j])
}

/// Read the cameras of a Qualisys `.qca.txt` calibration. Conversion (verified
/// on the Pose2Sim demo by DLT reprojection, see shared/data's notes): focal
/// lengths and principal point are in 1/64 pixel; R_w2c is the `transform`'s r_ij
/// read row-wise, the camera centre is (x, y, z) / 1000 metres, t = -R c, and
/// [R | t] is left-multiplied by diag(1, -1, -1). Lens distortion is ignored.
///
/// # Errors
/// When the file cannot be read or a camera lacks a needed attribute.
pub fn read_qca(path: &Path) -> Result<Vec<Camera>> {
    parse_qca(&read_text(path)?, path)
}

fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|err| Error::Io {
        path: path.to_path_buf(),
        err,
    })
}

/// Read a camera calibration: a Qualisys `.qca.txt` (XML with `<camera>`
/// elements) or a Pose2Sim `Calib.toml`, told apart by content.
///
/// # Errors
/// When the file cannot be read or is neither format (the error says what
/// the file looked like and what each reader expected).
pub fn read_calibration(path: &Path) -> Result<Vec<Camera>> {
    let text = read_text(path)?;
    if text.trim_start().starts_with('<') || text.contains("<camera ") {
        parse_qca(&text, path)
    } else {
        Ok(crate::calib::pose2sim::parse(&text, path)?.cams())
    }
}

/// [`read_qca`] on text already read (`path` names the file in errors).
///
/// # Errors
/// When a camera lacks a needed attribute or there is no camera.
pub fn parse_qca(text: &str, path: &Path) -> Result<Vec<Camera>> {
    let mut cams = Vec::new();
    for (k, block) in text.split("<camera ").skip(1).enumerate() {
        let perr = |what: &str| Error::Parse {
            path: path.to_path_buf(),
            position: format!("camera {}", k + 1),
            msg: format!("missing or malformed {what}"),
        };
        let tr = element(block, "transform").ok_or_else(|| perr("<transform>"))?;
        let intr = element(block, "intrinsic").ok_or_else(|| perr("<intrinsic>"))?;
        let g = |t: &str, n: &str| attr(t, n).ok_or_else(|| perr(n));
        let m = DMat3::from_cols(
            DVec3::new(g(tr, "r11")?, g(tr, "r21")?, g(tr, "r31")?),
            DVec3::new(g(tr, "r12")?, g(tr, "r22")?, g(tr, "r32")?),
            DVec3::new(g(tr, "r13")?, g(tr, "r23")?, g(tr, "r33")?),
        );
        let c = DVec3::new(g(tr, "x")?, g(tr, "y")?, g(tr, "z")?) / 1000.0;
        let d = DMat3::from_diagonal(DVec3::new(1.0, -1.0, -1.0));
        let r = d * m;
        let t = d * (-(m * c));
        let fov = element(block, "fov_video");
        let size = fov
            .and_then(|f| Some((attr(f, "right")? + 1.0, attr(f, "bottom")? + 1.0)))
            .unwrap_or((0.0, 0.0));
        cams.push(Camera {
            fx: g(intr, "focalLengthU")? / 64.0,
            fy: g(intr, "focalLengthV")? / 64.0,
            cx: g(intr, "centerPointU")? / 64.0,
            cy: g(intr, "centerPointV")? / 64.0,
            r,
            t,
            size,
        });
    }
    if cams.is_empty() {
        return Err(Error::Parse {
            path: path.to_path_buf(),
            position: "top level".into(),
            msg: "no <camera> elements (is this a Qualisys .qca.txt calibration?)".into(),
        });
    }
    Ok(cams)
}

/// The comparison's numbers.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Comparison {
    pub frames: usize,
    /// Procrustes-aligned mean joint distance between the two 3D results (mm): mean and median over frames.
    pub aligned_diff_mm_mean: f64,
    pub aligned_diff_mm_median: f64,
    /// Each joint's distance between the two after alignment (mm): median over frames, in
    /// H36M order. Joints far above the rest point at a definition the two skeletons do not
    /// share (a detector's "head" or "hip" is not a mocap marker's) more than at a bad pose.
    pub joint_diff_mm_median: Vec<(String, f64)>,
    /// Each bone's median length over the clip (mm), per method, STA-TFM after the alignment
    /// (so in the triangulation's scale).
    pub bone_mm_triangulation: Vec<(String, f64)>,
    pub bone_mm_sta_tfm: Vec<(String, f64)>,
    /// Coefficient of variation of each bone's length over the clip (percent), per method.
    pub bone_cv_triangulation: Vec<(String, f64)>,
    pub bone_cv_sta_tfm: Vec<(String, f64)>,
    /// Reprojection error of the triangulation (pixels): median and 90th percentile.
    pub reprojection_px_median: f64,
    pub reprojection_px_p90: f64,
    /// Triangulated body height range (z of head minus lowest ankle), metres, median.
    pub triangulated_height_m: f64,
    /// How far the lift's vertical leans from the calibration's Z (degrees): the angle
    /// between Z and R Z for the rotation R that aligns the lift with the triangulation,
    /// one R for the whole clip (both root-centred per frame) and the median over frames of
    /// each frame's own. A model whose output is Z up with the heading free shows 0 here
    /// up to its pose error; a lean that stays over the clip is a tilted output frame.
    pub tilt_deg_clip: f64,
    pub tilt_deg_median: f64,
}

/// The lift's lean from Z against a Z-up reference ([`Comparison::tilt_deg_clip`]): (one
/// rotation for all frames, median of the per-frame rotations), degrees. `pred[t]` and
/// `gt[t]` are the same joints of frame t; each frame is centred on its mid-hip first.
pub fn tilt_deg(pred: &[Vec<DVec3>], gt: &[Vec<DVec3>]) -> (f64, f64) {
    let centred = |p: &Vec<DVec3>| -> Vec<DVec3> {
        let root = (p[h36m::L_HIP] + p[h36m::R_HIP]) * 0.5;
        p.iter().map(|q| *q - root).collect()
    };
    let lean = |r: DMat3| {
        (r * DVec3::Z)
            .dot(DVec3::Z)
            .clamp(-1.0, 1.0)
            .acos()
            .to_degrees()
    };
    let (mut all_p, mut all_g, mut per_frame) = (Vec::new(), Vec::new(), Vec::new());
    for (p, g) in pred.iter().zip(gt) {
        let (p, g) = (centred(p), centred(g));
        per_frame.push(lean(procrustes::similarity(&p, &g).1));
        all_p.extend(p);
        all_g.extend(g);
    }
    if all_p.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    (
        lean(procrustes::similarity(&all_p, &all_g).1),
        pct(per_frame, 0.5),
    )
}

fn pct(mut v: Vec<f64>, q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

fn bone_cv(poses: &[Vec<DVec3>]) -> Vec<(String, f64)> {
    BONES
        .iter()
        .map(|&(a, b)| {
            let l: Vec<f64> = poses.iter().map(|p| (p[a] - p[b]).length()).collect();
            let m = l.iter().sum::<f64>() / l.len() as f64;
            let s = (l.iter().map(|x| (x - m).powi(2)).sum::<f64>() / l.len() as f64).sqrt();
            (
                format!("{}-{}", H36M_NAMES[a], H36M_NAMES[b]),
                100.0 * s / m.max(1e-12),
            )
        })
        .collect()
}

/// Calibrated triangulation of a clip's 2D: the frames in which every joint
/// was seen by at least two cameras, their poses (metres, the calibration's
/// world) and the reprojection errors of every observation used (pixels).
#[derive(Clone, Debug, Default)]
pub struct Triangulated {
    pub frames: Vec<usize>,
    /// poses: [frames][J].
    pub poses: Vec<Vec<DVec3>>,
    pub reprojection_px: Vec<f64>,
}

/// The H36M joints that no frame of `0..n` shows in two or more of `views`
/// (with a confidence above 0): the ones that stop every frame from triangulating.
pub fn joints_never_seen_twice(views: &[Vec<Frame2d>], n: usize) -> Vec<&'static str> {
    (0..J)
        .filter(|&j| {
            (0..n).all(|t| {
                let seen = views
                    .iter()
                    .filter(|seq| {
                        seq.get(t)
                            .copied()
                            .flatten()
                            .is_some_and(|kp| kp[j][2] > 0.0)
                    })
                    .count();
                seen < 2
            })
        })
        .map(|j| H36M_NAMES[j])
        .collect()
}

/// Triangulate frames `0..n` of `views` (one sequence per camera of `cams`).
pub fn triangulate_clip(cams: &[Camera], views: &[Vec<Frame2d>], n: usize) -> Triangulated {
    let mut out = Triangulated::default();
    for t in 0..n {
        let mut pose = Vec::with_capacity(J);
        let mut reproj = Vec::new();
        for j in 0..J {
            let obs: Vec<(Camera, f64, f64, f64)> = views
                .iter()
                .zip(cams)
                .filter_map(|(seq, cam)| {
                    seq.get(t)
                        .copied()
                        .flatten()
                        .map(|kp| (*cam, kp[j][0] as f64, kp[j][1] as f64, kp[j][2] as f64))
                })
                .collect();
            let Some(x) = triangulate(&obs) else {
                break;
            };
            for (cam, u, v, w) in &obs {
                if *w > 0.0 {
                    let (pu, pv, _) = cam.project(x);
                    reproj.push(((pu - u).powi(2) + (pv - v).powi(2)).sqrt());
                }
            }
            pose.push(x);
        }
        if pose.len() == J {
            out.frames.push(t);
            out.poses.push(pose);
            out.reprojection_px.extend(reproj);
        }
    }
    out
}

/// Per triangulated frame that `poses` covers: `poses[t]` after similarity
/// (Procrustes) alignment to the triangulation, and that triangulated pose.
fn aligned_pairs<'a>(
    tri: &'a Triangulated,
    poses: &[[[f32; 3]; J]],
) -> Vec<(Vec<DVec3>, &'a Vec<DVec3>)> {
    tri.frames
        .iter()
        .zip(&tri.poses)
        .filter_map(|(&t, g)| {
            let p: Vec<DVec3> = poses
                .get(t)?
                .iter()
                .map(|q| DVec3::new(q[0] as f64, q[1] as f64, q[2] as f64))
                .collect();
            Some((procrustes::align(&p, g), g))
        })
        .collect()
}

/// Per triangulated frame: the mean joint distance (mm) between `poses[t]`
/// after similarity (Procrustes) alignment and the triangulation.
pub fn aligned_errors_mm(tri: &Triangulated, poses: &[[[f32; 3]; J]]) -> Vec<f64> {
    aligned_pairs(tri, poses)
        .iter()
        .map(|(a, g)| {
            1000.0
                * a.iter()
                    .zip(*g)
                    .map(|(x, y)| (*x - *y).length())
                    .sum::<f64>()
                / J as f64
        })
        .collect()
}

/// Each bone's median length (mm) over `poses`.
fn bone_mm(poses: &[&Vec<DVec3>]) -> Vec<(String, f64)> {
    BONES
        .iter()
        .map(|&(a, b)| {
            let l = poses
                .iter()
                .map(|p| 1000.0 * (p[a] - p[b]).length())
                .collect();
            (format!("{}-{}", H36M_NAMES[a], H36M_NAMES[b]), pct(l, 0.5))
        })
        .collect()
}

/// The median of `v` (NaN when empty).
pub fn median(v: Vec<f64>) -> f64 {
    pct(v, 0.5)
}

type Named = Vec<(String, f64)>;

/// Per joint the median aligned distance (mm), and per bone the median length (mm)
/// of the triangulation and of the aligned `sta` poses, over the triangulated frames.
fn joints_and_bones(tri: &Triangulated, sta: &[[[f32; 3]; J]]) -> (Named, Named, Named) {
    let pairs = aligned_pairs(tri, sta);
    let joints = (0..J)
        .map(|j| {
            let d = pairs
                .iter()
                .map(|(a, g)| 1000.0 * (a[j] - g[j]).length())
                .collect();
            (H36M_NAMES[j].to_string(), pct(d, 0.5))
        })
        .collect();
    let tri_poses: Vec<&Vec<DVec3>> = pairs.iter().map(|p| p.1).collect();
    let sta_poses: Vec<&Vec<DVec3>> = pairs.iter().map(|p| &p.0).collect();
    (joints, bone_mm(&tri_poses), bone_mm(&sta_poses))
}

/// Compare triangulation with the cameras against STA-TFM poses for the same views.
pub fn compare(cams: &[Camera], views: &[Vec<Frame2d>], sta: &[[[f32; 3]; J]]) -> Comparison {
    let tri = triangulate_clip(cams, views, sta.len());
    let diffs = aligned_errors_mm(&tri, sta);
    let sta_used: Vec<Vec<DVec3>> = tri
        .frames
        .iter()
        .map(|&t| {
            sta[t]
                .iter()
                .map(|q| DVec3::new(q[0] as f64, q[1] as f64, q[2] as f64))
                .collect()
        })
        .collect();
    let heights: Vec<f64> = tri
        .poses
        .iter()
        .map(|p| p[10].z - p[3].z.min(p[6].z))
        .collect();
    let (joint_diff_mm_median, bone_mm_triangulation, bone_mm_sta_tfm) =
        joints_and_bones(&tri, sta);
    let (tilt_deg_clip, tilt_deg_median) = tilt_deg(&sta_used, &tri.poses);
    Comparison {
        frames: tri.poses.len(),
        joint_diff_mm_median,
        bone_mm_triangulation,
        bone_mm_sta_tfm,
        aligned_diff_mm_mean: diffs.iter().sum::<f64>() / diffs.len().max(1) as f64,
        aligned_diff_mm_median: pct(diffs, 0.5),
        bone_cv_triangulation: bone_cv(&tri.poses),
        bone_cv_sta_tfm: bone_cv(&sta_used),
        reprojection_px_median: pct(tri.reprojection_px.clone(), 0.5),
        reprojection_px_p90: pct(tri.reprojection_px, 0.9),
        triangulated_height_m: pct(heights, 0.5),
        tilt_deg_clip,
        tilt_deg_median,
    }
}

/// A plain-text report.
pub fn report(c: &Comparison) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "frames compared: {}", c.frames);
    let _ = writeln!(s, "STA-TFM vs calibrated triangulation, Procrustes-aligned: mean {:.1} mm, median {:.1} mm per joint", c.aligned_diff_mm_mean, c.aligned_diff_mm_median);
    let _ = writeln!(s, "triangulation reprojection error: median {:.1} px, 90th percentile {:.1} px (lens distortion ignored)", c.reprojection_px_median, c.reprojection_px_p90);
    let _ = writeln!(
        s,
        "triangulated height (head minus lowest ankle): {:.2} m",
        c.triangulated_height_m
    );
    let _ = writeln!(
        s,
        "the lift's vertical against the calibration's Z: {:.1} deg over the whole clip, {:.1} deg median per frame",
        c.tilt_deg_clip, c.tilt_deg_median
    );
    let _ = writeln!(
        s,
        "per joint, median over frames of the aligned distance (mm):"
    );
    for (name, d) in &c.joint_diff_mm_median {
        let _ = writeln!(s, "  {name:<14} {d:>6.1}");
    }
    let _ = writeln!(
        s,
        "bones: median length (mm; STA-TFM aligned to the triangulation's scale) and coefficient of variation over the clip (%):\n  {:<30} {:>13} {:>8} {:>13} {:>8}",
        "bone", "triangulation", "sta-tfm", "triangulation", "sta-tfm"
    );
    let rows = c.bone_mm_triangulation.iter().zip(&c.bone_mm_sta_tfm);
    for (((b, lt), (_, ls)), ((_, a), (_, p))) in
        rows.zip(c.bone_cv_triangulation.iter().zip(&c.bone_cv_sta_tfm))
    {
        let _ = writeln!(s, "  {b:<30} {lt:>13.0} {ls:>8.0} {a:>13.1} {p:>8.1}");
    }
    let mean = |v: &[(String, f64)]| v.iter().map(|x| x.1).sum::<f64>() / v.len().max(1) as f64;
    let _ = writeln!(
        s,
        "  {:<30} {:>13} {:>8} {:>13.1} {:>8.1}",
        "mean",
        "",
        "",
        mean(&c.bone_cv_triangulation),
        mean(&c.bone_cv_sta_tfm)
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A pose whose every bone has a different length (metres).
    fn pose(t: usize) -> Vec<DVec3> {
        (0..J)
            .map(|j| {
                DVec3::new(
                    0.1 * j as f64,
                    0.03 * (j * j % 7) as f64,
                    0.05 * t as f64 + 0.02 * (j % 3) as f64,
                )
            })
            .collect()
    }

    #[test]
    fn tilt_is_the_lean_of_the_aligning_rotation_and_ignores_heading() {
        let gt: Vec<Vec<DVec3>> = (0..5).map(pose).collect();
        let turned = |r: DMat3, s: f64| -> Vec<Vec<DVec3>> {
            gt.iter()
                .map(|p| p.iter().map(|q| r * (*q * s) + DVec3::X).collect())
                .collect()
        };
        // A heading alone (any turn about Z) leans nothing; f64 rounding only.
        let (clip, med) = tilt_deg(&turned(DMat3::from_rotation_z(2.0), 0.5), &gt);
        assert!(clip < 1e-5 && med < 1e-5, "{clip} {med}");
        // The lift leaning 12 degrees (about an axis in the floor) and turned: the
        // aligning rotation undoes the lean, which is what is reported.
        let lean = DMat3::from_rotation_z(-0.9)
            * DMat3::from_axis_angle(DVec3::new(0.6, 0.8, 0.0), 12f64.to_radians());
        let (clip, med) = tilt_deg(&turned(lean, 2.0), &gt);
        assert!(
            (clip - 12.0).abs() < 1e-6 && (med - 12.0).abs() < 1e-6,
            "{clip} {med}"
        );
        assert!(tilt_deg(&[], &[]).0.is_nan());
    }

    #[test]
    fn a_turned_scaled_copy_has_no_joint_difference_and_the_same_bones() {
        let tri = Triangulated {
            frames: vec![0, 1, 2],
            poses: (0..3).map(pose).collect(),
            reprojection_px: vec![],
        };
        // The lift in its own frame: turned 40 degrees about Z, half the size, moved.
        let r = glam::DMat3::from_rotation_z(0.7);
        let sta: Vec<[[f32; 3]; J]> = tri
            .poses
            .iter()
            .map(|p| {
                let mut f = [[0.0f32; 3]; J];
                for (j, q) in p.iter().enumerate() {
                    let x = r * (*q * 0.5) + DVec3::new(1.0, 2.0, 3.0);
                    f[j] = [x.x as f32, x.y as f32, x.z as f32];
                }
                f
            })
            .collect();
        let (joints, bt, bs) = joints_and_bones(&tri, &sta);
        // f32 coordinates of a few metres round at about 0.5 micrometres; 0.01 mm is far above that.
        assert!(joints.iter().all(|(_, d)| *d < 0.01), "{joints:?}");
        for ((name, a), (_, b)) in bt.iter().zip(&bs) {
            assert!((a - b).abs() < 0.01, "{name}: {a} vs {b}");
        }
        // And the lengths are the triangulation's: pelvis (0) to right hip (1) is 100 mm.
        assert!((bt[0].1 - (pose(0)[1] - pose(0)[0]).length() * 1000.0).abs() < 1e-9);
        // A displaced joint shows up on that joint alone.
        let mut moved = sta.clone();
        for f in &mut moved {
            f[15][2] += 0.05; // 50 mm in the lift's scale: 100 mm in the triangulation's
        }
        let (joints, _, _) = joints_and_bones(&tri, &moved);
        assert!(joints[15].1 > 50.0, "{joints:?}");
    }
}
