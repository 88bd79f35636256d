//! Motion clips in the canonical form: H36M-17 joint positions in metres in a
//! right-handed **Z-up** world (x, y on the floor), at a known frame rate.
//! Readers: BVH, ASF/AMC, safetensors (`joints3d` [T, 17, 3]) and CSV; joint
//! names are mapped by a built-in map (CMU's MotionBuilder BVH, CMU's Daz BVH,
//! CMU's ASF bone names) or a user mapping file.

use crate::data::skeleton::{H36M_NAMES, J};
use crate::data::{asfamc, bvh};
use crate::error::{Error, Result};
use glam::DVec3;
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

/// One clip, canonical.
#[derive(Clone, Debug)]
pub struct Motion3d {
    pub name: String,
    pub path: PathBuf,
    /// Where the clip came from (reader and skeleton map).
    pub source: String,
    pub fps: f64,
    /// joints: [T][17] (x, y, z) metres, Z up.
    pub joints: Vec<[[f32; 3]; J]>,
    /// What the reader decided on the user's behalf (dropped frames, assumed rates and units).
    pub notes: Vec<String>,
    /// Source joints not used by the map.
    pub unmapped: Vec<String>,
}

/// Units of a file's positions.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Units {
    /// Guess from the standing height in file units (reported in the notes).
    Auto,
    /// Metres per file unit.
    MetresPer(f64),
}

impl Units {
    /// `auto`, `m`, `cm`, `mm`, `inch`, `cmu` (CMU/Acclaim: 1/0.45 inch) or a number of metres per unit.
    ///
    /// # Errors
    /// For anything else.
    pub fn parse(s: &str) -> Result<Units> {
        Ok(match s {
            "auto" => Units::Auto,
            "m" => Units::MetresPer(1.0),
            "cm" => Units::MetresPer(0.01),
            "mm" => Units::MetresPer(0.001),
            "inch" | "in" => Units::MetresPer(0.0254),
            "cmu" => Units::MetresPer(0.0254 / 0.45),
            o => Units::MetresPer(o.parse().ok().filter(|v: &f64| *v > 0.0).ok_or_else(|| {
                Error::Invalid(format!(
                    "units {o:?}: auto, m, cm, mm, inch, cmu or metres per unit"
                ))
            })?),
        })
    }
}

/// How clips are read.
#[derive(Clone, Debug)]
pub struct LoadOptions {
    /// Frame rate for formats that store none (AMC; CMU's is 120 Hz).
    pub fps: Option<f64>,
    /// The `.asf` for `.amc` files (else found beside them).
    pub asf: Option<PathBuf>,
    /// A user joint map (else a built-in one is chosen by the joint names).
    pub mapping: Option<JointMap>,
    pub units: Units,
    /// Resample to this rate.
    pub target_fps: Option<f64>,
    /// Drop a cgspeed reference frame 0 of BVH files: None = detect.
    pub drop_first_frame: Option<bool>,
}

impl Default for LoadOptions {
    fn default() -> Self {
        LoadOptions {
            fps: None,
            asf: None,
            mapping: None,
            units: Units::Auto,
            target_fps: None,
            drop_first_frame: None,
        }
    }
}

/// H36M joint -> source joint names whose mean gives it.
#[derive(Clone, Debug, PartialEq)]
pub struct JointMap {
    pub name: String,
    pub sources: Vec<Vec<String>>,
}

impl JointMap {
    fn builtin(name: &str, entries: [&[&str]; J]) -> JointMap {
        JointMap {
            name: name.into(),
            sources: entries
                .iter()
                .map(|e| e.iter().map(|s| s.to_string()).collect())
                .collect(),
        }
    }

    /// The built-in maps.
    pub fn builtins() -> Vec<JointMap> {
        vec![
            // cgspeed MotionBuilder-friendly CMU BVH.
            Self::builtin(
                "cmu-bvh-motionbuilder",
                [
                    &["Hips"],
                    &["RightUpLeg"],
                    &["RightLeg"],
                    &["RightFoot"],
                    &["LeftUpLeg"],
                    &["LeftLeg"],
                    &["LeftFoot"],
                    &["Spine"],
                    &["Neck"],
                    &["Head"],
                    &["Head_end"],
                    &["LeftArm"],
                    &["LeftForeArm"],
                    &["LeftHand"],
                    &["RightArm"],
                    &["RightForeArm"],
                    &["RightHand"],
                ],
            ),
            // cgspeed Daz-friendly CMU BVH (one Daz figure; the eyes stand in for the head top).
            Self::builtin(
                "cmu-bvh-daz",
                [
                    &["hip"],
                    &["rThigh"],
                    &["rShin"],
                    &["rFoot"],
                    &["lThigh"],
                    &["lShin"],
                    &["lFoot"],
                    &["abdomen"],
                    &["neck"],
                    &["head"],
                    &["leftEye", "rightEye"],
                    &["lShldr"],
                    &["lForeArm"],
                    &["lHand"],
                    &["rShldr"],
                    &["rForeArm"],
                    &["rHand"],
                ],
            ),
            // CMU ASF/AMC: a bone's name stands for its end point.
            Self::builtin(
                "cmu-asf",
                [
                    &["root"],
                    &["rhipjoint"],
                    &["rfemur"],
                    &["rtibia"],
                    &["lhipjoint"],
                    &["lfemur"],
                    &["ltibia"],
                    &["lowerback"],
                    &["thorax"],
                    &["upperneck"],
                    &["head"],
                    &["lclavicle"],
                    &["lhumerus"],
                    &["lradius"],
                    &["rclavicle"],
                    &["rhumerus"],
                    &["rradius"],
                ],
            ),
        ]
    }

    /// Read a user map: JSON `{"pelvis": "Hips", "spine": ["LowerBack", "Spine"], ...}`
    /// with every one of the 17 H36M names (see `H36M_NAMES`).
    ///
    /// # Errors
    /// On unreadable files, unknown or missing H36M names.
    pub fn read(path: &Path) -> Result<JointMap> {
        let text = std::fs::read_to_string(path).map_err(|err| Error::Io {
            path: path.to_path_buf(),
            err,
        })?;
        let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| Error::Parse {
            path: path.to_path_buf(),
            position: format!("line {}", e.line()),
            msg: e.to_string(),
        })?;
        let obj = v.as_object().ok_or_else(|| Error::Parse {
            path: path.to_path_buf(),
            position: "top level".into(),
            msg: "expected a JSON object {\"pelvis\": \"Hips\", ...}".into(),
        })?;
        let mut sources = vec![Vec::new(); J];
        for (k, val) in obj {
            let j = H36M_NAMES
                .iter()
                .position(|n| n == k)
                .ok_or_else(|| Error::Parse {
                    path: path.to_path_buf(),
                    position: format!("key {k:?}"),
                    msg: format!(
                        "not an H36M joint name; expected one of {}",
                        H36M_NAMES.join(", ")
                    ),
                })?;
            sources[j] = match val {
                serde_json::Value::String(s) => vec![s.clone()],
                serde_json::Value::Array(a) => a
                    .iter()
                    .map(|x| x.as_str().map(String::from))
                    .collect::<Option<Vec<_>>>()
                    .ok_or_else(|| Error::Parse {
                        path: path.to_path_buf(),
                        position: format!("key {k:?}"),
                        msg: "expected a joint name or a list of names".into(),
                    })?,
                _ => {
                    return Err(Error::Parse {
                        path: path.to_path_buf(),
                        position: format!("key {k:?}"),
                        msg: "expected a joint name or a list of names".into(),
                    })
                }
            };
        }
        let missing: Vec<&str> = (0..J)
            .filter(|&j| sources[j].is_empty())
            .map(|j| H36M_NAMES[j])
            .collect();
        if !missing.is_empty() {
            return Err(Error::Parse {
                path: path.to_path_buf(),
                position: "keys".into(),
                msg: format!("no source joint for: {}", missing.join(", ")),
            });
        }
        Ok(JointMap {
            name: path.display().to_string(),
            sources,
        })
    }

    /// Source names this map needs that `names` lacks.
    pub fn missing_in(&self, names: &[String]) -> Vec<String> {
        self.sources
            .iter()
            .flatten()
            .filter(|s| !names.contains(s))
            .cloned()
            .collect()
    }
}

fn choose_map(names: &[String], user: Option<&JointMap>, path: &Path) -> Result<JointMap> {
    if let Some(m) = user {
        let missing = m.missing_in(names);
        if !missing.is_empty() {
            return Err(Error::Invalid(format!(
                "{}: the joint map {} names joints the file lacks: {} (file joints: {})",
                path.display(),
                m.name,
                missing.join(", "),
                names.join(", ")
            )));
        }
        return Ok(m.clone());
    }
    JointMap::builtins().into_iter().find(|m| m.missing_in(names).is_empty()).ok_or_else(|| {
        Error::Invalid(format!(
            "{}: no built-in joint map fits this skeleton (joints: {}); write a mapping file (JSON from the 17 H36M names to joint names) and pass it with --mapping",
            path.display(),
            names.join(", ")
        ))
    })
}

/// Z-up from Y-up: (x, y, z) -> (x, -z, y) (a proper rotation about x).
fn y_up_to_z_up(p: DVec3) -> DVec3 {
    DVec3::new(p.x, -p.z, p.y)
}

/// Metres per unit guessed from the body height (max - min of the up
/// coordinate over the first frame's joints) in file units.
fn guess_units(height: f64) -> Option<(f64, &'static str)> {
    match height {
        h if (0.8..=2.6).contains(&h) => Some((1.0, "metres")),
        h if (14.0..=45.0).contains(&h) => Some((0.0254 / 0.45, "CMU/Acclaim units (1/0.45 inch)")),
        h if (45.0..=100.0).contains(&h) => Some((0.0254, "inches")),
        h if (100.0..=260.0).contains(&h) => Some((0.01, "centimetres")),
        h if (800.0..=2600.0).contains(&h) => Some((0.001, "millimetres")),
        _ => None,
    }
}

/// Build the canonical clip from articulated positions (file units, `y_up`).
#[allow(clippy::too_many_arguments)]
fn finish(
    path: &Path,
    names: &[String],
    frames: Vec<Vec<DVec3>>,
    fps: f64,
    units: Units,
    y_up: bool,
    opts: &LoadOptions,
    mut notes: Vec<String>,
    reader: &str,
) -> Result<Motion3d> {
    if frames.is_empty() {
        return Err(Error::Invalid(format!("{}: no frames", path.display())));
    }
    let map = choose_map(names, opts.mapping.as_ref(), path)?;
    let idx: HashMap<&str, usize> = names
        .iter()
        .enumerate()
        .map(|(i, n)| (n.as_str(), i))
        .collect();
    let used: std::collections::HashSet<&str> =
        map.sources.iter().flatten().map(String::as_str).collect();
    let unmapped: Vec<String> = names
        .iter()
        .filter(|n| !used.contains(n.as_str()))
        .cloned()
        .collect();
    let up = |p: DVec3| if y_up { p.y } else { p.z };
    let h = frames[0].iter().map(|p| up(*p)).fold(f64::MIN, f64::max)
        - frames[0].iter().map(|p| up(*p)).fold(f64::MAX, f64::min);
    let mpu = match units {
        Units::MetresPer(m) => m,
        Units::Auto => {
            let (m, what) = guess_units(h).ok_or_else(|| Error::Invalid(format!("{}: cannot guess the units from a body height of {h:.3} file units; pass --units", path.display())))?;
            notes.push(format!(
                "units: {what} (guessed from a body height of {h:.2} file units)"
            ));
            m
        }
    };
    let mut joints = Vec::with_capacity(frames.len());
    for (f, fr) in frames.iter().enumerate() {
        let mut out = [[0.0f32; 3]; J];
        for (j, srcs) in map.sources.iter().enumerate() {
            let mut p = DVec3::ZERO;
            for s in srcs {
                p += fr[idx[s.as_str()]];
            }
            p /= srcs.len() as f64;
            let p = if y_up { y_up_to_z_up(p) } else { p } * mpu;
            if !p.is_finite() {
                return Err(Error::Invalid(format!(
                    "{}: frame {f}, joint {}: non-finite position",
                    path.display(),
                    H36M_NAMES[j]
                )));
            }
            out[j] = [p.x as f32, p.y as f32, p.z as f32];
        }
        joints.push(out);
    }
    let name = path
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("clip")
        .to_string();
    let mut m = Motion3d {
        name,
        path: path.to_path_buf(),
        source: format!("{reader}, map {}", map.name),
        fps,
        joints,
        notes,
        unmapped,
    };
    if let Some(t) = opts.target_fps {
        m = resample(&m, t);
    }
    Ok(m)
}

/// Read a BVH clip.
///
/// # Errors
/// On parse errors or an unmapped skeleton.
pub fn load_bvh(path: &Path, opts: &LoadOptions) -> Result<Motion3d> {
    let mut b = bvh::read(path)?;
    let mut notes = Vec::new();
    let drop = opts
        .drop_first_frame
        .unwrap_or_else(|| b.has_reference_frame());
    if drop && b.frames.len() > 1 {
        b.frames.remove(0);
        notes.push("dropped frame 0 (a reference pose added by the BVH converter)".into());
    }
    let mut pos = b.positions();
    let root = |f: &Vec<DVec3>| f[0];
    let lead = pos.iter().take_while(|f| root(f) == DVec3::ZERO).count();
    if lead > 0 && lead < pos.len() {
        pos.drain(..lead);
        notes.push(format!("dropped {lead} leading frame(s) whose root is exactly at the origin (placeholder frames)"));
    }
    let fps = opts.fps.unwrap_or(1.0 / b.frame_time);
    if opts.fps.is_some() {
        notes.push(format!(
            "frame rate {fps} Hz from the command line (the header says {:.3} Hz)",
            1.0 / b.frame_time
        ));
    }
    finish(
        path,
        &b.names(),
        pos,
        fps,
        opts.units,
        true,
        opts,
        notes,
        "bvh",
    )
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
    finish(
        path,
        &asf.names(),
        asf.positions(&amc),
        fps,
        units,
        true,
        opts,
        notes,
        "asf/amc",
    )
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
    let frames: Vec<Vec<DVec3>> = t
        .data
        .chunks(J * 3)
        .map(|fr| {
            fr.chunks(3)
                .map(|p| DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64))
                .collect()
        })
        .collect();
    let names: Vec<String> = H36M_NAMES.iter().map(|s| s.to_string()).collect();
    let opts = LoadOptions {
        mapping: Some(JointMap {
            name: "h36m".into(),
            sources: names.iter().map(|n| vec![n.clone()]).collect(),
        }),
        ..opts.clone()
    };
    finish(
        path,
        &names,
        frames,
        fps,
        units,
        y_up,
        &opts,
        vec![],
        "safetensors",
    )
}

/// Read CSV: a header of 51 columns `pelvis_x, pelvis_y, pelvis_z, ...` in H36M
/// order (an optional leading `frame` or `time` column is ignored), one row per
/// frame; metres and Z up unless `--units` says otherwise. Needs `--fps`.
///
/// # Errors
/// On a wrong header, wrong column counts, or text in numbers (line named).
pub fn load_csv(path: &Path, opts: &LoadOptions) -> Result<Motion3d> {
    let text = std::fs::read_to_string(path).map_err(|err| Error::Io {
        path: path.to_path_buf(),
        err,
    })?;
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
        frames.push(fr);
    }
    let fps = opts.fps.ok_or_else(|| {
        Error::Invalid(format!(
            "{}: CSV stores no frame rate; pass --fps",
            path.display()
        ))
    })?;
    let names: Vec<String> = H36M_NAMES.iter().map(|s| s.to_string()).collect();
    let units = if opts.units == Units::Auto {
        Units::MetresPer(1.0)
    } else {
        opts.units
    };
    let opts = LoadOptions {
        mapping: Some(JointMap {
            name: "h36m".into(),
            sources: names.iter().map(|n| vec![n.clone()]).collect(),
        }),
        ..opts.clone()
    };
    finish(
        path,
        &names,
        frames,
        fps,
        units,
        false,
        &opts,
        vec![],
        "csv",
    )
}

/// Read every clip under the paths (files or folders, recursively): `.bvh`,
/// `.amc` (with its `.asf`), `.safetensors` (joints3d), `.csv`. Folders skip
/// other files; a file named explicitly must be one of these.
///
/// # Errors
/// On the first clip that fails, naming it.
pub fn load_paths(paths: &[PathBuf], opts: &LoadOptions) -> Result<Vec<Motion3d>> {
    let mut files = BTreeMap::new();
    for p in paths {
        if p.is_dir() {
            collect(p, &mut files)?;
        } else if p.exists() {
            files.insert(p.clone(), ());
        } else {
            return Err(Error::Io {
                path: p.clone(),
                err: std::io::Error::new(std::io::ErrorKind::NotFound, "no such file or folder"),
            });
        }
    }
    files.keys().map(|f| load_file(f, opts)).collect()
}

fn collect(dir: &Path, out: &mut BTreeMap<PathBuf, ()>) -> Result<()> {
    for e in std::fs::read_dir(dir).map_err(|err| Error::Io {
        path: dir.to_path_buf(),
        err,
    })? {
        let p = e
            .map_err(|err| Error::Io {
                path: dir.to_path_buf(),
                err,
            })?
            .path();
        if p.is_dir() {
            collect(&p, out)?;
        } else if matches!(ext(&p).as_str(), "bvh" | "amc") {
            out.insert(p, ());
        }
    }
    Ok(())
}

fn ext(p: &Path) -> String {
    p.extension()
        .and_then(|x| x.to_str())
        .unwrap_or("")
        .to_lowercase()
}

/// Read one file by its extension.
///
/// # Errors
/// As the readers.
pub fn load_file(p: &Path, opts: &LoadOptions) -> Result<Motion3d> {
    match ext(p).as_str() {
        "bvh" => load_bvh(p, opts),
        "amc" => load_amc(p, opts),
        "safetensors" => load_safetensors(p, opts),
        "csv" => load_csv(p, opts),
        e => Err(Error::Invalid(format!(
            "{}: unknown motion format `.{e}` (bvh, amc, safetensors, csv)",
            p.display()
        ))),
    }
}

/// Linear resampling in time to `fps`.
pub fn resample(m: &Motion3d, fps: f64) -> Motion3d {
    if (fps - m.fps).abs() < 1e-9 || m.joints.len() < 2 {
        return m.clone();
    }
    let dur = (m.joints.len() - 1) as f64 / m.fps;
    let n = (dur * fps).floor() as usize + 1;
    let joints = (0..n)
        .map(|i| {
            let src = i as f64 * m.fps / fps;
            let a = (src.floor() as usize).min(m.joints.len() - 1);
            let b = (a + 1).min(m.joints.len() - 1);
            let w = (src - a as f64) as f32;
            let mut out = [[0.0f32; 3]; J];
            for j in 0..J {
                for c in 0..3 {
                    out[j][c] = m.joints[a][j][c] * (1.0 - w) + m.joints[b][j][c] * w;
                }
            }
            out
        })
        .collect();
    let mut r = m.clone();
    r.joints = joints;
    r.fps = fps;
    r.notes
        .push(format!("resampled from {:.3} Hz to {fps} Hz", m.fps));
    r
}
