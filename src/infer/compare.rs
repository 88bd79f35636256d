//! A check against a calibrated method on real data: triangulate the same 2D
//! keypoints with the real camera calibration (Qualisys QCA, as shipped with
//! the Pose2Sim demo, or Pose2Sim's Calib.toml) and compare with STA-TFM's calibration-free lifting:
//! the Procrustes-aligned difference, bone-length consistency (coefficient of
//! variation per bone over the clip) of both, and the triangulation's
//! reprojection error.

use crate::data::camera::{triangulate, Camera};
use crate::data::skeleton::{BONES, H36M_NAMES, J};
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
    /// Coefficient of variation of each bone's length over the clip (percent), per method.
    pub bone_cv_triangulation: Vec<(String, f64)>,
    pub bone_cv_sta_tfm: Vec<(String, f64)>,
    /// Reprojection error of the triangulation (pixels): median and 90th percentile.
    pub reprojection_px_median: f64,
    pub reprojection_px_p90: f64,
    /// Triangulated body height range (z of head minus lowest ankle), metres, median.
    pub triangulated_height_m: f64,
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

/// Per triangulated frame: the mean joint distance (mm) between `poses[t]`
/// after similarity (Procrustes) alignment and the triangulation.
pub fn aligned_errors_mm(tri: &Triangulated, poses: &[[[f32; 3]; J]]) -> Vec<f64> {
    tri.frames
        .iter()
        .zip(&tri.poses)
        .filter_map(|(&t, g)| {
            let p: Vec<DVec3> = poses
                .get(t)?
                .iter()
                .map(|q| DVec3::new(q[0] as f64, q[1] as f64, q[2] as f64))
                .collect();
            let a = procrustes::align(&p, g);
            Some(
                1000.0
                    * a.iter()
                        .zip(g)
                        .map(|(x, y)| (*x - *y).length())
                        .sum::<f64>()
                    / J as f64,
            )
        })
        .collect()
}

/// The median of `v` (NaN when empty).
pub fn median(v: Vec<f64>) -> f64 {
    pct(v, 0.5)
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
    Comparison {
        frames: tri.poses.len(),
        aligned_diff_mm_mean: diffs.iter().sum::<f64>() / diffs.len().max(1) as f64,
        aligned_diff_mm_median: pct(diffs, 0.5),
        bone_cv_triangulation: bone_cv(&tri.poses),
        bone_cv_sta_tfm: bone_cv(&sta_used),
        reprojection_px_median: pct(tri.reprojection_px.clone(), 0.5),
        reprojection_px_p90: pct(tri.reprojection_px, 0.9),
        triangulated_height_m: pct(heights, 0.5),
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
        "bone length coefficient of variation over the clip (%):\n  {:<30} {:>13} {:>8}",
        "bone", "triangulation", "sta-tfm"
    );
    for ((b, a), (_, p)) in c.bone_cv_triangulation.iter().zip(&c.bone_cv_sta_tfm) {
        let _ = writeln!(s, "  {b:<30} {a:>13.1} {p:>8.1}");
    }
    let mean = |v: &[(String, f64)]| v.iter().map(|x| x.1).sum::<f64>() / v.len().max(1) as f64;
    let _ = writeln!(
        s,
        "  {:<30} {:>13.1} {:>8.1}",
        "mean",
        mean(&c.bone_cv_triangulation),
        mean(&c.bone_cv_sta_tfm)
    );
    s
}
