//! Motion clips in the canonical form: H36M-17 joint positions in metres in a
//! right-handed **Z-up** world (x, y on the floor), at a known frame rate.
//! Readers: BVH, ASF/AMC, DeepMimic JSON, safetensors (`joints3d` [T, 17, 3])
//! and CSV. Joints are mapped by a user mapping file, else a built-in map
//! (CMU's MotionBuilder BVH, CMU's Daz BVH, CMU's ASF bones), else a map
//! guessed from the joint names (`names.rs`); built-in and guessed maps must
//! pass the structural check, and every clip records the map it used.
//!
//! Limits (checked before anything is allocated for them): a clip has at most
//! [`MAX_FRAMES`] frames, read or resampled; frame rates given as options are
//! finite and in (0, [`MAX_FPS`]]; folders are scanned once per real folder, so
//! symlink loops end.
//!
//! This file holds the clip, the options, the map choice and the conversion
//! every reader ends in (`Clip::finish`), folders and resampling; the readers,
//! one function per format, are in `motion/readers.rs`.

use crate::data::deepmimic;
use crate::data::names::{self, Skeleton};
pub use crate::data::skeleton::JointMap;
use crate::data::skeleton::{H36M_NAMES, J};
use crate::error::{Error, Result};
use glam::DVec3;
use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::{Path, PathBuf};

mod readers;
pub use readers::{load_amc, load_bvh, load_csv, load_deepmimic, load_safetensors};

/// The most frames a clip may have, as read or after resampling (4.6 hours
/// at 120 Hz; 136 bytes per frame in memory).
pub const MAX_FRAMES: usize = 2_000_000;
/// The highest frame rate an option may give (a clip's rate or a resampling target).
pub const MAX_FPS: f64 = 1000.0;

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
    /// The map from H36M-17 to the source joints.
    pub map: JointMap,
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
            o => Units::MetresPer(
                o.parse()
                    .ok()
                    .filter(|v: &f64| v.is_finite() && *v > 0.0)
                    .ok_or_else(|| {
                        Error::Invalid(format!(
                            "units {o:?}: auto, m, cm, mm, inch, cmu or metres per unit"
                        ))
                    })?,
            ),
        })
    }
}

impl std::str::FromStr for Units {
    type Err = Error;
    fn from_str(s: &str) -> Result<Units> {
        Units::parse(s)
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

/// A frame rate given as an option: finite and in (0, [`MAX_FPS`]].
///
/// # Errors
/// Naming `what` and the value otherwise.
pub fn check_fps(what: &str, fps: f64) -> Result<f64> {
    if fps.is_finite() && fps > 0.0 && fps <= MAX_FPS {
        Ok(fps)
    } else {
        Err(Error::Invalid(format!(
            "{what} {fps}: a frame rate must be a finite number of frames per second in (0, {MAX_FPS}]"
        )))
    }
}

impl LoadOptions {
    /// Check the options' numbers.
    ///
    /// # Errors
    /// For a frame rate outside (0, [`MAX_FPS`]] or a non-finite unit.
    pub fn validate(&self) -> Result<()> {
        if let Some(f) = self.fps {
            check_fps("--fps", f)?;
        }
        if let Some(f) = self.target_fps {
            check_fps("the target frame rate", f)?;
        }
        if let Units::MetresPer(m) = self.units {
            if !(m.is_finite() && m > 0.0) {
                return Err(Error::Invalid(format!(
                    "units {m}: metres per file unit must be positive and finite"
                )));
            }
        }
        Ok(())
    }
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

/// The map a clip is read with, and notes about the choice.
fn choose_map(
    sk: &Skeleton,
    user: Option<&JointMap>,
    path: &Path,
) -> Result<(JointMap, Vec<String>)> {
    let names = &sk.names;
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
        let notes = names::check(m, sk)
            .into_iter()
            .map(|p| format!("warning: the map {}: {p}", m.name))
            .collect();
        return Ok((m.clone(), notes));
    }
    let mut refused = Vec::new();
    for (m, sig) in JointMap::builtins_with_signatures() {
        if m.missing_in(names).is_empty() && sig.iter().all(|s| names.iter().any(|n| n == s)) {
            let problems = names::check(&m, sk);
            if problems.is_empty() {
                return Ok((m, vec![]));
            }
            refused.push(format!(
                "the built-in map {} has the names but fails the check: {}",
                m.name,
                problems.join("; ")
            ));
        }
    }
    let hint = "write a mapping file (JSON from the 17 H36M names to joint names) and pass it with --mapping";
    match names::guess(sk) {
        Err(why) => Err(Error::Invalid(format!(
            "{}: no built-in joint map fits this skeleton and the joint names do not give one: {why}{}; {hint} (file joints: {})",
            path.display(),
            refused.iter().map(|r| format!("; {r}")).collect::<String>(),
            names.join(", ")
        ))),
        Ok(m) => {
            let problems = names::check(&m, sk);
            if problems.is_empty() {
                return Ok((m, vec![]));
            }
            Err(Error::Invalid(format!(
                "{}: the joint map guessed from the names fails the skeleton check:\n  - {}\nThe guessed map (save it as map.json, correct it, and pass --mapping map.json):\n{}\nfile joints: {}",
                path.display(),
                problems.join("\n  - "),
                names::to_json(&m),
                names.join(", ")
            )))
        }
    }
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

/// The H36M-17 skeleton itself (for files that store its joints).
fn h36m_skeleton() -> Skeleton {
    let mut parents = vec![None; J];
    for (p, c) in crate::data::skeleton::BONES {
        parents[c] = Some(p);
    }
    Skeleton {
        names: H36M_NAMES.iter().map(|s| s.to_string()).collect(),
        parents,
        rest: vec![DVec3::ZERO; J],
    }
}

fn h36m_map() -> JointMap {
    JointMap {
        name: "h36m".into(),
        sources: H36M_NAMES.iter().map(|n| vec![n.to_string()]).collect(),
    }
}

/// One clip as a reader hands it over: `n` frames of articulated positions
/// (file units; Y up when `y_up`), produced frame by frame.
struct Clip<'a> {
    path: &'a Path,
    sk: &'a Skeleton,
    n: usize,
    fps: f64,
    units: Units,
    y_up: bool,
    reader: &'a str,
}

impl Clip<'_> {
    /// Map, convert to metres and Z up, and resample if asked. `fixed`: a map
    /// decided by the format (the H36M joints themselves), not checked.
    fn finish(
        &self,
        pose: &mut dyn FnMut(usize) -> Vec<DVec3>,
        opts: &LoadOptions,
        fixed: Option<JointMap>,
        mut notes: Vec<String>,
    ) -> Result<Motion3d> {
        let path = self.path;
        if self.n == 0 {
            return Err(Error::Invalid(format!("{}: no frames", path.display())));
        }
        if self.n > MAX_FRAMES {
            return Err(Error::Invalid(format!(
                "{}: {} frames; a clip may have at most {MAX_FRAMES} (split the file)",
                path.display(),
                self.n
            )));
        }
        if !(self.fps.is_finite() && self.fps > 0.0) {
            return Err(Error::Invalid(format!(
                "{}: frame rate {} is not a positive number",
                path.display(),
                self.fps
            )));
        }
        let map = match fixed {
            Some(m) => m,
            None => {
                let (m, n) = choose_map(self.sk, opts.mapping.as_ref(), path)?;
                notes.extend(n);
                m
            }
        };
        let names = &self.sk.names;
        let mut idx: HashMap<&str, usize> = HashMap::new();
        for (i, n) in names.iter().enumerate() {
            idx.entry(n.as_str()).or_insert(i);
        }
        let src: Vec<Vec<usize>> = map
            .sources
            .iter()
            .map(|v| v.iter().map(|s| idx[s.as_str()]).collect())
            .collect();
        let used: HashSet<&str> = map.sources.iter().flatten().map(String::as_str).collect();
        let unmapped: Vec<String> = names
            .iter()
            .filter(|n| !used.contains(n.as_str()))
            .cloned()
            .collect();
        let first = pose(0);
        let up = |p: &DVec3| if self.y_up { p.y } else { p.z };
        let h = first.iter().map(up).fold(f64::MIN, f64::max)
            - first.iter().map(up).fold(f64::MAX, f64::min);
        let mpu = match self.units {
            Units::MetresPer(m) => m,
            Units::Auto => {
                let (m, what) = guess_units(h).ok_or_else(|| Error::Invalid(format!("{}: cannot guess the units from a body height of {h:.3} file units; pass --units", path.display())))?;
                notes.push(format!(
                    "units: {what} (guessed from a body height of {h:.2} file units)"
                ));
                m
            }
        };
        let mut joints = Vec::with_capacity(self.n);
        for f in 0..self.n {
            let fr = if f == 0 { first.clone() } else { pose(f) };
            let mut out = [[0.0f32; 3]; J];
            for (j, s) in src.iter().enumerate() {
                let p = s.iter().map(|&i| fr[i]).sum::<DVec3>() / s.len() as f64;
                let p = if self.y_up { y_up_to_z_up(p) } else { p } * mpu;
                let q = p.as_vec3();
                if !q.is_finite() {
                    return Err(Error::Invalid(format!(
                        "{}: frame {f}, joint {}: position {p} is not finite in f32 metres",
                        path.display(),
                        H36M_NAMES[j]
                    )));
                }
                out[j] = q.to_array();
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
            source: format!("{}, map {}", self.reader, map.name),
            fps: self.fps,
            joints,
            notes,
            unmapped,
            map,
        };
        if let Some(t) = opts.target_fps {
            m = resample(&m, t)?;
        }
        Ok(m)
    }
}

/// Read every clip under the paths (files or folders, recursively): `.bvh`,
/// `.amc` (with its `.asf`), DeepMimic `.txt`, `.safetensors` (joints3d),
/// `.csv`. Folders give `.bvh`, `.amc` and DeepMimic `.txt` files and skip
/// other files; a file named explicitly must be one of these. Each real
/// folder and file is visited once, so symlink loops end.
///
/// # Errors
/// On invalid options, and on the first clip that fails, naming it.
pub fn load_paths(paths: &[PathBuf], opts: &LoadOptions) -> Result<Vec<Motion3d>> {
    opts.validate()?;
    let mut files = BTreeMap::new();
    let mut seen = HashSet::new();
    for p in paths {
        if p.is_dir() {
            collect(p, &mut files, &mut seen)?;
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

/// Files of a folder tree, each real folder once (an explicit stack, not recursion).
fn collect(
    root: &Path,
    out: &mut BTreeMap<PathBuf, ()>,
    seen: &mut HashSet<PathBuf>,
) -> Result<()> {
    let io = |path: &Path, err| Error::Io {
        path: path.to_path_buf(),
        err,
    };
    let mut stack = vec![root.to_path_buf()];
    let mut real_files = HashSet::new();
    while let Some(dir) = stack.pop() {
        let real = std::fs::canonicalize(&dir).map_err(|e| io(&dir, e))?;
        if !seen.insert(real) {
            continue;
        }
        let mut entries = Vec::new();
        for e in std::fs::read_dir(&dir).map_err(|e| io(&dir, e))? {
            entries.push(e.map_err(|e| io(&dir, e))?.path());
        }
        entries.sort();
        for p in entries.into_iter().rev() {
            if p.is_dir() {
                stack.push(p);
                continue;
            }
            let keep = match ext(&p).as_str() {
                "bvh" | "amc" => true,
                "txt" => {
                    let mut head = [0u8; 4096];
                    let n = std::fs::File::open(&p)
                        .and_then(|mut f| std::io::Read::read(&mut f, &mut head))
                        .unwrap_or(0);
                    deepmimic::sniff(&head[..n])
                }
                _ => false,
            };
            if keep && real_files.insert(std::fs::canonicalize(&p).unwrap_or_else(|_| p.clone())) {
                out.insert(p, ());
            }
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
    opts.validate()?;
    match ext(p).as_str() {
        "bvh" => load_bvh(p, opts),
        "amc" => load_amc(p, opts),
        "txt" => load_deepmimic(p, opts),
        "safetensors" => load_safetensors(p, opts),
        "csv" => load_csv(p, opts),
        e => Err(Error::Invalid(format!(
            "{}: unknown motion format `.{e}` (bvh, amc, txt (DeepMimic), safetensors, csv)",
            p.display()
        ))),
    }
}

/// Linear resampling in time to `fps`.
///
/// # Errors
/// When `fps` is not in (0, [`MAX_FPS`]] or the result would have more than
/// [`MAX_FRAMES`] frames.
pub fn resample(m: &Motion3d, fps: f64) -> Result<Motion3d> {
    check_fps("resampling rate", fps)?;
    if (fps - m.fps).abs() < 1e-9 || m.joints.len() < 2 {
        return Ok(m.clone());
    }
    let dur = (m.joints.len() - 1) as f64 / m.fps;
    let n = (dur * fps).floor() + 1.0;
    if n.is_nan() || n > MAX_FRAMES as f64 {
        return Err(Error::Invalid(format!(
            "{}: {dur:.1} s at {fps} Hz is more than {MAX_FRAMES} frames",
            m.path.display()
        )));
    }
    let n = n as usize;
    let joints = (0..n)
        .map(|i| {
            let src = i as f64 * m.fps / fps;
            let a = (src.floor() as usize).min(m.joints.len() - 1);
            let b = (a + 1).min(m.joints.len() - 1);
            let w = (src - a as f64) as f32;
            let (pa, pb) = (&m.joints[a], &m.joints[b]);
            std::array::from_fn(|j| std::array::from_fn(|c| pa[j][c] * (1.0 - w) + pb[j][c] * w))
        })
        .collect();
    let mut r = m.clone();
    r.joints = joints;
    r.fps = fps;
    r.notes
        .push(format!("resampled from {:.3} Hz to {fps} Hz", m.fps));
    Ok(r)
}
