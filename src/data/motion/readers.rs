//! One reader per motion format: each parses its file (bvh.rs, asfamc/,
//! deepmimic.rs, or here for the 3D tables) and hands the poses to
//! `Clip::finish`, which maps, converts and checks them.

use super::{check_fps, h36m_map, h36m_skeleton, Clip, LoadOptions, Motion3d, Units, MAX_FRAMES};
use crate::data::names::Skeleton;
use crate::data::skeleton::{H36M_NAMES, J};
use crate::data::{asfamc, bvh, deepmimic};
use crate::error::{Error, Result};
use glam::DVec3;
use std::path::Path;

/// Read a BVH clip.
///
/// # Errors
/// On parse errors or an unmapped skeleton.
pub fn load_bvh(path: &Path, opts: &LoadOptions) -> Result<Motion3d> {
    let b = bvh::read(path)?;
    let mut notes = Vec::new();
    let drop = opts
        .drop_first_frame
        .unwrap_or_else(|| b.has_reference_frame());
    let mut start = 0;
    if drop && b.frames.len() > 1 {
        start = 1;
        notes.push("dropped frame 0 (a reference pose added by the BVH converter)".into());
    }
    let lead = b.frames[start..]
        .iter()
        .take_while(|row| b.fk(row)[0] == DVec3::ZERO)
        .count();
    if lead > 0 && start + lead < b.frames.len() {
        start += lead;
        notes.push(format!("dropped {lead} leading frame(s) whose root is exactly at the origin (placeholder frames)"));
    }
    let fps = opts.fps.unwrap_or(1.0 / b.frame_time);
    if opts.fps.is_some() {
        notes.push(format!(
            "frame rate {fps} Hz from the command line (the header says {:.3} Hz)",
            1.0 / b.frame_time
        ));
    }
    let sk = Skeleton {
        names: b.names(),
        parents: b.joints.iter().map(|j| j.parent).collect(),
        rest: b.fk(&vec![0.0; b.frames[0].len()]),
    };
    let c = Clip {
        path,
        sk: &sk,
        n: b.frames.len() - start,
        fps,
        units: opts.units,
        y_up: true,
        reader: "bvh",
    };
    c.finish(&mut |f| b.fk(&b.frames[start + f]), opts, None, notes)
}

/// Read an AMC clip with its ASF skeleton.
///
/// # Errors
/// On parse errors, no skeleton found, or an unmapped skeleton.
pub fn load_amc(path: &Path, opts: &LoadOptions) -> Result<Motion3d> {
    let asf_path = match &opts.asf {
        Some(p) => p.clone(),
        None => asfamc::find_asf(path)?,
    };
    let asf = asfamc::read_asf(&asf_path)?;
    let amc = asfamc::read_amc(path, &asf)?;
    let mut notes = vec![format!("skeleton {}", asf_path.display())];
    notes.extend(amc.notes.iter().cloned());
    let fps = match opts.fps {
        Some(f) => f,
        None => {
            notes.push("frame rate 120 Hz assumed (AMC stores none; CMU captures at 120 Hz; set --fps otherwise)".into());
            120.0
        }
    };
    let units = match opts.units {
        Units::Auto => {
            notes.push(format!(
                "units from the ASF: {:.6} m per unit",
                asf.metres_per_unit
            ));
            Units::MetresPer(asf.metres_per_unit)
        }
        u => u,
    };
    let (names, parents) = asf.skeleton();
    let sk = Skeleton {
        names,
        parents,
        rest: asf.pose(None),
    };
    let c = Clip {
        path,
        sk: &sk,
        n: amc.frames(),
        fps,
        units,
        y_up: true,
        reader: "asf/amc",
    };
    let stride = amc.stride;
    c.finish(
        &mut |f| asf.pose(Some(&amc.values[f * stride..(f + 1) * stride])),
        opts,
        None,
        notes,
    )
}

/// Read a DeepMimic motion (`.txt` JSON; metres, Y up; see `deepmimic.rs`).
///
/// # Errors
/// On parse errors (file and position named).
pub fn load_deepmimic(path: &Path, opts: &LoadOptions) -> Result<Motion3d> {
    let text = crate::data::textfile::read_text(path)?;
    let d = deepmimic::parse(path, &text, MAX_FRAMES)?;
    let mut notes = d.notes;
    let fps = match opts.fps {
        Some(f) => {
            notes.push(format!(
                "frame rate {f} Hz from the command line (the keyframes say {} Hz)",
                d.fps
            ));
            f
        }
        None => d.fps,
    };
    let units = match opts.units {
        Units::Auto => Units::MetresPer(1.0),
        u => u,
    };
    let c = Clip {
        path,
        sk: &d.skeleton,
        n: d.frames.len(),
        fps,
        units,
        y_up: true,
        reader: "deepmimic",
    };
    c.finish(&mut |f| d.frames[f].clone(), opts, None, notes)
}

/// Read `joints3d` [T, 17, 3] from safetensors (metadata: `fps`, `units`
/// (metres per unit or a unit name), `up` (`z` default or `y`), `source`).
///
/// # Errors
/// On a missing tensor or wrong shape.
pub fn load_safetensors(path: &Path, opts: &LoadOptions) -> Result<Motion3d> {
    let f = crate::io::tensors::read(path)?;
    let t = f.tensors.get("joints3d").ok_or_else(|| Error::Parse {
        path: path.to_path_buf(),
        position: "tensors".into(),
        msg: "no tensor `joints3d` [T, 17, 3]".into(),
    })?;
    if t.shape.len() != 3 || t.shape[1] != J || t.shape[2] != 3 {
        return Err(Error::Parse {
            path: path.to_path_buf(),
            position: "tensor joints3d".into(),
            msg: format!("shape {:?}; expected [T, 17, 3]", t.shape),
        });
    }
    let meta_units = f
        .metadata
        .get("units")
        .map(|u| Units::parse(u))
        .transpose()?;
    let units = if opts.units == Units::Auto {
        meta_units.unwrap_or(Units::MetresPer(1.0))
    } else {
        opts.units
    };
    let fps = match (opts.fps, f.metadata.get("fps")) {
        (Some(v), _) => v,
        (None, Some(s)) => s.parse().map_err(|_| Error::Parse {
            path: path.to_path_buf(),
            position: "metadata fps".into(),
            msg: format!("{s:?} is not a number"),
        })?,
        (None, None) => {
            return Err(Error::Parse {
                path: path.to_path_buf(),
                position: "metadata".into(),
                msg: "no `fps`; pass --fps".into(),
            })
        }
    };
    let y_up = f
        .metadata
        .get("up")
        .is_some_and(|u| u.eq_ignore_ascii_case("y"));
    let fps = check_fps("metadata fps", fps).map_err(|e| Error::Parse {
        path: path.to_path_buf(),
        position: "metadata fps".into(),
        msg: e.to_string(),
    })?;
    let n = t.data.len() / (J * 3);
    let data = &t.data;
    let mut pose = |f: usize| -> Vec<DVec3> {
        data[f * J * 3..(f + 1) * J * 3]
            .chunks(3)
            .map(|p| DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64))
            .collect()
    };
    let c = Clip {
        path,
        sk: &h36m_skeleton(),
        n,
        fps,
        units,
        y_up,
        reader: "safetensors",
    };
    c.finish(&mut pose, opts, Some(h36m_map()), vec![])
}

/// Read CSV: a header of 51 columns `pelvis_x, pelvis_y, pelvis_z, ...` in H36M
/// order (an optional leading `frame` or `time` column is ignored), one row per
/// frame; metres and Z up unless `--units` says otherwise. Needs `--fps`.
///
/// # Errors
/// On a wrong header, wrong column counts, or text in numbers (line named).
pub fn load_csv(path: &Path, opts: &LoadOptions) -> Result<Motion3d> {
    let text = crate::data::textfile::read_text(path)?;
    let perr = |line: usize, msg: String| Error::Parse {
        path: path.to_path_buf(),
        position: format!("line {line}"),
        msg,
    };
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty() && !l.starts_with('#'));
    let (hl, header) = lines.next().ok_or_else(|| {
        perr(
            1,
            "empty file; expected a header of 51 joint columns".into(),
        )
    })?;
    let cols: Vec<&str> = header.split(',').map(str::trim).collect();
    let skip = usize::from(cols.first().is_some_and(|c| *c == "frame" || *c == "time"));
    let expected: Vec<String> = H36M_NAMES
        .iter()
        .flat_map(|n| ["x", "y", "z"].map(|a| format!("{n}_{a}")))
        .collect();
    if cols[skip..] != expected.iter().map(String::as_str).collect::<Vec<_>>()[..] {
        return Err(perr(
            hl + 1,
            format!(
                "header must be [frame,] {} ... (51 columns, H36M order)",
                expected[..3].join(",")
            ),
        ));
    }
    let mut frames = Vec::new();
    for (i, l) in lines {
        let vals: Vec<&str> = l.split(',').map(str::trim).collect();
        if vals.len() != cols.len() {
            return Err(perr(
                i + 1,
                format!("{} columns; the header has {}", vals.len(), cols.len()),
            ));
        }
        let mut fr = Vec::with_capacity(J);
        for j in 0..J {
            let mut p = [0.0; 3];
            for (a, pa) in p.iter_mut().enumerate() {
                let s = vals[skip + 3 * j + a];
                *pa = s
                    .parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| {
                        perr(
                            i + 1,
                            format!(
                                "column {}: `{s}` is not a finite number",
                                expected[3 * j + a]
                            ),
                        )
                    })?;
            }
            fr.push(DVec3::from_array(p));
        }
        if frames.len() == MAX_FRAMES {
            return Err(perr(
                i + 1,
                format!("more than {MAX_FRAMES} frames; split the file"),
            ));
        }
        frames.push(fr);
    }
    let fps = opts.fps.ok_or_else(|| {
        Error::Invalid(format!(
            "{}: CSV stores no frame rate; pass --fps",
            path.display()
        ))
    })?;
    let units = if opts.units == Units::Auto {
        Units::MetresPer(1.0)
    } else {
        opts.units
    };
    let c = Clip {
        path,
        sk: &h36m_skeleton(),
        n: frames.len(),
        fps,
        units,
        y_up: false,
        reader: "csv",
    };
    c.finish(&mut |f| frames[f].clone(), opts, Some(h36m_map()), vec![])
}
