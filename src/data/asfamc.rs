//! Acclaim ASF/AMC reader (CMU's original format, also HDM05's) with forward
//! kinematics. Convention (it reproduces the CMU BVH conversions exactly on
//! the legs, see the tests): for rotation axes listed in order (a1, a2, a3),
//! the rotation is R_a3 R_a2 R_a1; C = that of the ASF `axis` angles,
//! M = that of the AMC dof values, R_bone = R_parent C M C^T, and
//! bone end = bone start + R_bone (direction * length).

use crate::error::{Error, Result};
use glam::{DMat3, DVec3};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// One bone of the skeleton.
#[derive(Clone, Debug)]
pub struct Bone {
    pub name: String,
    pub parent: Option<usize>,
    pub direction: DVec3,
    pub length: f64,
    /// C of the bone's local axes.
    pub axis: DMat3,
    /// Degrees of freedom in file order: 0..3 rotations about x, y, z.
    pub dof: Vec<usize>,
}

/// A parsed ASF file.
#[derive(Clone, Debug)]
pub struct Asf {
    pub path: PathBuf,
    /// Metres per ASF length unit (0.0254 / `length` of `:units`).
    pub metres_per_unit: f64,
    pub degrees: bool,
    /// Root channel order: 0..3 translation x, y, z; 3..6 rotation x, y, z.
    pub root_order: Vec<usize>,
    pub root_axis: DMat3,
    pub root_position: DVec3,
    /// Bones; parents always come before children.
    pub bones: Vec<Bone>,
}

fn perr(path: &Path, line: usize, msg: impl Into<String>) -> Error {
    Error::Parse {
        path: path.to_path_buf(),
        position: format!("line {line}"),
        msg: msg.into(),
    }
}

fn num(path: &Path, line: usize, t: &str, what: &str) -> Result<f64> {
    let v: f64 = t
        .trim_matches(|c| c == '(' || c == ')')
        .parse()
        .map_err(|_| {
            perr(
                path,
                line,
                format!("expected a number for {what}, found `{t}`"),
            )
        })?;
    if !v.is_finite() {
        return Err(perr(path, line, format!("{what}: value {v} is not finite")));
    }
    Ok(v)
}

fn axis_index(c: char) -> Option<usize> {
    match c.to_ascii_lowercase() {
        'x' => Some(0),
        'y' => Some(1),
        'z' => Some(2),
        _ => None,
    }
}

fn rot(axis: usize, angle: f64) -> DMat3 {
    match axis {
        0 => DMat3::from_rotation_x(angle),
        1 => DMat3::from_rotation_y(angle),
        _ => DMat3::from_rotation_z(angle),
    }
}

/// R_a3 R_a2 R_a1 for angles given per axis in `order`.
fn ordered(order: &[usize], angles: &[f64]) -> DMat3 {
    let mut m = DMat3::IDENTITY;
    for (a, v) in order.iter().zip(angles) {
        m = rot(*a, *v) * m;
    }
    m
}

/// Read an ASF skeleton.
///
/// # Errors
/// On I/O failure or malformed content (file and line named).
pub fn read_asf(path: &Path) -> Result<Asf> {
    let text = crate::data::textfile::read_text(path)?;
    parse_asf(path, &text)
}

/// Parse ASF text.
///
/// # Errors
/// On malformed content.
pub fn parse_asf(path: &Path, text: &str) -> Result<Asf> {
    let mut section = String::new();
    let (mut length_mult, mut degrees) = (1.0, true);
    let mut root_order = vec![0, 1, 2, 3, 4, 5];
    let (mut root_axis_order, mut root_orient, mut root_position) =
        (vec![0, 1, 2], [0.0; 3], DVec3::ZERO);
    struct Raw {
        name: String,
        direction: DVec3,
        length: f64,
        axis: [f64; 3],
        axis_order: Vec<usize>,
        dof: Vec<usize>,
    }
    let mut raws: Vec<Raw> = Vec::new();
    let mut cur: Option<Raw> = None;
    let mut children: Vec<(usize, String, Vec<String>)> = Vec::new();
    let mut seen_any = false;
    for (i, line) in text.lines().enumerate() {
        let ln = i + 1;
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        seen_any = true;
        if let Some(s) = line.strip_prefix(':') {
            section = s.split_whitespace().next().unwrap_or("").to_lowercase();
            continue;
        }
        let toks: Vec<&str> = line.split_whitespace().collect();
        match section.as_str() {
            "units" => match toks[0] {
                "length" if toks.len() > 1 => length_mult = num(path, ln, toks[1], "units length")?,
                "angle" if toks.len() > 1 => degrees = toks[1].starts_with("deg"),
                _ => {}
            },
            "root" => match toks[0] {
                "order" => {
                    root_order = toks[1..]
                        .iter()
                        .map(|t| {
                            let t = t.to_lowercase();
                            let a = t.chars().nth(1).and_then(axis_index);
                            match (t.chars().next(), a) {
                                (Some('t'), Some(a)) => Ok(a),
                                (Some('r'), Some(a)) => Ok(3 + a),
                                _ => Err(perr(
                                    path,
                                    ln,
                                    format!("root order: unknown channel `{t}`"),
                                )),
                            }
                        })
                        .collect::<Result<_>>()?
                }
                "axis" if toks.len() > 1 => {
                    root_axis_order = toks[1].chars().filter_map(axis_index).collect()
                }
                "position" if toks.len() > 3 => {
                    root_position = DVec3::new(
                        num(path, ln, toks[1], "root position")?,
                        num(path, ln, toks[2], "root position")?,
                        num(path, ln, toks[3], "root position")?,
                    )
                }
                "orientation" if toks.len() > 3 => {
                    for k in 0..3 {
                        root_orient[k] = num(path, ln, toks[k + 1], "root orientation")?;
                    }
                }
                _ => {}
            },
            "bonedata" => match toks[0] {
                "begin" => {
                    cur = Some(Raw {
                        name: String::new(),
                        direction: DVec3::ZERO,
                        length: 0.0,
                        axis: [0.0; 3],
                        axis_order: vec![0, 1, 2],
                        dof: vec![],
                    })
                }
                "end" => {
                    let b = cur
                        .take()
                        .ok_or_else(|| perr(path, ln, "`end` without `begin`"))?;
                    if b.name.is_empty() {
                        return Err(perr(path, ln, "bone without a name"));
                    }
                    raws.push(b);
                }
                key => {
                    let b = cur.as_mut().ok_or_else(|| {
                        perr(path, ln, format!("`{key}` outside a begin/end block"))
                    })?;
                    match key {
                        "name" if toks.len() > 1 => b.name = toks[1].to_string(),
                        "direction" if toks.len() > 3 => {
                            b.direction = DVec3::new(
                                num(path, ln, toks[1], "direction")?,
                                num(path, ln, toks[2], "direction")?,
                                num(path, ln, toks[3], "direction")?,
                            )
                        }
                        "length" if toks.len() > 1 => b.length = num(path, ln, toks[1], "length")?,
                        "axis" if toks.len() > 4 => {
                            for k in 0..3 {
                                b.axis[k] = num(path, ln, toks[k + 1], "axis")?;
                            }
                            b.axis_order = toks[4].chars().filter_map(axis_index).collect();
                        }
                        "dof" => {
                            b.dof = toks[1..]
                                .iter()
                                .map(|t| match t.to_lowercase().as_str() {
                                    "rx" => Ok(0),
                                    "ry" => Ok(1),
                                    "rz" => Ok(2),
                                    o => Err(perr(
                                        path,
                                        ln,
                                        format!(
                                            "bone {}: unsupported dof `{o}` (rx, ry, rz)",
                                            b.name
                                        ),
                                    )),
                                })
                                .collect::<Result<_>>()?
                        }
                        _ => {}
                    }
                }
            },
            "hierarchy" if toks[0] != "begin" && toks[0] != "end" => {
                children.push((
                    ln,
                    toks[0].to_string(),
                    toks[1..].iter().map(|s| s.to_string()).collect(),
                ));
            }
            _ => {}
        }
    }
    if !seen_any {
        return Err(perr(
            path,
            1,
            "empty file; an ASF skeleton starts with :version / :units / :root",
        ));
    }
    if raws.is_empty() {
        return Err(perr(path, 1, "no :bonedata bones found"));
    }
    let ang = |v: f64| if degrees { v.to_radians() } else { v };
    let index: HashMap<String, usize> = raws
        .iter()
        .enumerate()
        .map(|(i, b)| (b.name.clone(), i))
        .collect();
    let mut parent: Vec<Option<Option<usize>>> = vec![None; raws.len()];
    for (ln, p, cs) in &children {
        let pi =
            if p == "root" {
                None
            } else {
                Some(*index.get(p).ok_or_else(|| {
                    perr(path, *ln, format!("hierarchy names unknown bone `{p}`"))
                })?)
            };
        for c in cs {
            let ci = *index
                .get(c)
                .ok_or_else(|| perr(path, *ln, format!("hierarchy names unknown bone `{c}`")))?;
            parent[ci] = Some(pi);
        }
    }
    // Order bones so parents come first (breadth first from the root's children).
    let mut kids: Vec<Vec<usize>> = vec![Vec::new(); raws.len()];
    let mut order: Vec<usize> = Vec::new();
    for (i, p) in parent.iter().enumerate() {
        match p {
            None => {
                return Err(perr(
                    path,
                    1,
                    format!("bone {} is not in the :hierarchy", raws[i].name),
                ))
            }
            Some(None) => order.push(i),
            Some(Some(p)) => kids[*p].push(i),
        }
    }
    let mut k = 0;
    while k < order.len() {
        order.extend_from_slice(&kids[order[k]]);
        k += 1;
    }
    if order.len() < raws.len() {
        return Err(perr(path, 1, "the :hierarchy has a cycle"));
    }
    if root_order.len() > 6 || (0..6).any(|c| root_order.iter().filter(|&&x| x == c).count() > 1) {
        return Err(perr(
            path,
            1,
            "the root `order` must list each of TX TY TZ RX RY RZ at most once",
        ));
    }
    let new_index: HashMap<usize, usize> = order.iter().enumerate().map(|(n, &o)| (o, n)).collect();
    let bones = order
        .iter()
        .map(|&o| {
            let r = &raws[o];
            Bone {
                name: r.name.clone(),
                parent: parent[o].unwrap().map(|p| new_index[&p]),
                direction: r.direction,
                length: r.length,
                axis: ordered(&r.axis_order, &r.axis.map(ang)),
                dof: r.dof.clone(),
            }
        })
        .collect();
    Ok(Asf {
        path: path.to_path_buf(),
        metres_per_unit: 0.0254 / length_mult,
        degrees,
        root_order,
        root_axis: ordered(&root_axis_order, &root_orient.map(ang)),
        root_position,
        bones,
    })
}

/// AMC motion: per frame the root channels (in the skeleton's root order),
/// then each bone's dof values in bone order, in one flat array.
#[derive(Clone, Debug)]
pub struct Amc {
    /// [frames][stride] values.
    pub values: Vec<f64>,
    /// Values per frame: root channels plus every bone's dof.
    pub stride: usize,
    /// What the reader decided (a cut last frame dropped).
    pub notes: Vec<String>,
}

impl Amc {
    pub fn frames(&self) -> usize {
        self.values.len().checked_div(self.stride).unwrap_or(0)
    }
}

/// Read an AMC file (UTF-8, else latin-1) against its skeleton.
///
/// # Errors
/// On I/O failure, malformed lines, unknown bones or wrong value counts.
pub fn read_amc(path: &Path, asf: &Asf) -> Result<Amc> {
    let text = crate::data::textfile::read_text(path)?;
    parse_amc(path, &text, asf)
}

/// Parse AMC text. Every frame must give the root and each bone that has
/// degrees of freedom exactly once, and frame numbers must count up by one;
/// a last frame cut short (a truncated file) is dropped with a note.
///
/// # Errors
/// As [`read_amc`], and for an incomplete frame before the last.
pub fn parse_amc(path: &Path, text: &str, asf: &Asf) -> Result<Amc> {
    let index: HashMap<&str, usize> = asf
        .bones
        .iter()
        .enumerate()
        .map(|(i, b)| (b.name.as_str(), i))
        .collect();
    let nr = asf.root_order.len();
    let mut offset = Vec::with_capacity(asf.bones.len());
    let mut stride = nr;
    for b in &asf.bones {
        offset.push(stride);
        stride += b.dof.len();
    }
    let mut values: Vec<f64> = Vec::new();
    let mut notes = Vec::new();
    // The open frame: (its number, its first line, which of root + bones were given).
    let mut open: Option<(u64, usize, Vec<bool>)> = None;
    let missing = |seen: &[bool]| -> String {
        std::iter::once("root")
            .chain(asf.bones.iter().map(|b| b.name.as_str()))
            .zip(seen)
            .enumerate()
            .filter(|(k, (_, s))| !**s && (*k == 0 || !asf.bones[*k - 1].dof.is_empty()))
            .map(|(_, (n, _))| n)
            .take(8)
            .collect::<Vec<_>>()
            .join(", ")
    };
    let complete = |seen: &[bool]| {
        seen[0]
            && asf
                .bones
                .iter()
                .zip(&seen[1..])
                .all(|(b, &s)| s || b.dof.is_empty())
    };
    for (i, line) in text.lines().enumerate() {
        let ln = i + 1;
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') || line.starts_with(':') {
            continue;
        }
        let toks: Vec<&str> = line.split_whitespace().collect();
        if toks.len() == 1 && toks[0].bytes().all(|c| c.is_ascii_digit()) {
            let num: u64 = toks[0]
                .parse()
                .map_err(|_| perr(path, ln, format!("frame number `{}` is too large", toks[0])))?;
            if let Some((prev, first, seen)) = open.take() {
                if !complete(&seen) {
                    return Err(perr(
                        path,
                        first,
                        format!("frame {prev} lacks {}", missing(&seen)),
                    ));
                }
                if num != prev + 1 {
                    return Err(perr(
                        path,
                        ln,
                        format!(
                            "frame number {num} follows frame {prev}; frames must count up by one"
                        ),
                    ));
                }
            }
            values.resize(values.len() + stride, 0.0);
            open = Some((num, ln, vec![false; 1 + asf.bones.len()]));
            continue;
        }
        let Some((fnum, _, seen)) = open.as_mut() else {
            return Err(perr(
                path,
                ln,
                format!("expected a frame number before `{}`", toks[0]),
            ));
        };
        let (slot, at, n) = if toks[0] == "root" {
            (0, 0, nr)
        } else {
            let b = *index.get(toks[0]).ok_or_else(|| {
                perr(
                    path,
                    ln,
                    format!("bone `{}` is not in {}", toks[0], asf.path.display()),
                )
            })?;
            (1 + b, offset[b], asf.bones[b].dof.len())
        };
        if toks.len() - 1 != n {
            let what = if slot == 0 {
                format!(
                    "root has {} values; the skeleton's root order has {n}",
                    toks.len() - 1
                )
            } else {
                format!(
                    "bone {} has {} values; its dof in the skeleton has {n}",
                    toks[0],
                    toks.len() - 1
                )
            };
            return Err(perr(path, ln, what));
        }
        if std::mem::replace(&mut seen[slot], true) {
            return Err(perr(
                path,
                ln,
                format!("`{}` given twice in frame {fnum}", toks[0]),
            ));
        }
        let base = values.len() - stride + at;
        for (k, t) in toks[1..].iter().enumerate() {
            values[base + k] = num(path, ln, t, toks[0])?;
        }
    }
    match open {
        None => {
            return Err(perr(
                path,
                1,
                "no frames (an AMC file lists a frame number, then one line per bone)",
            ))
        }
        Some((num, first, seen)) if !complete(&seen) => {
            values.truncate(values.len() - stride);
            if values.is_empty() {
                return Err(perr(
                    path,
                    first,
                    format!("frame {num} lacks {}", missing(&seen)),
                ));
            }
            notes.push(format!(
                "dropped the last frame ({num}, line {first}): it lacks {} (file cut short?)",
                missing(&seen)
            ));
        }
        Some(_) => {}
    }
    Ok(Amc {
        values,
        stride,
        notes,
    })
}

impl Asf {
    /// The joints as pivots: `root`, then each bone's start point by bone
    /// name (`lfemur` is the hip), then `<bone>_end` at the end of each bone
    /// without children (`head_end`), parents first.
    pub fn skeleton(&self) -> (Vec<String>, Vec<Option<usize>>) {
        let mut names = vec!["root".to_string()];
        let mut parents = vec![None];
        for b in &self.bones {
            names.push(b.name.clone());
            parents.push(Some(b.parent.map_or(0, |p| 1 + p)));
        }
        let mut has_child = vec![false; self.bones.len()];
        for b in &self.bones {
            if let Some(p) = b.parent {
                has_child[p] = true;
            }
        }
        for (i, b) in self.bones.iter().enumerate() {
            if !has_child[i] {
                names.push(format!("{}_end", b.name));
                parents.push(Some(1 + i));
            }
        }
        (names, parents)
    }

    /// Pivot positions (see [`Asf::skeleton`]) of one frame's values
    /// (`None`: the rest pose), in ASF units and axes.
    pub fn pose(&self, vals: Option<&[f64]>) -> Vec<DVec3> {
        let ang = |v: f64| if self.degrees { v.to_radians() } else { v };
        let (mut t, mut r) = (self.root_position, [0.0; 3]);
        if let Some(v) = vals {
            for (k, &ch) in self.root_order.iter().enumerate() {
                if ch < 3 {
                    t[ch] = v[k];
                } else {
                    r[ch - 3] = ang(v[k]);
                }
            }
        }
        let c = self.root_axis;
        let r_root = c * ordered(&[0, 1, 2], &r) * c.transpose();
        let mut rots = vec![DMat3::IDENTITY; self.bones.len()];
        let mut ends = vec![DVec3::ZERO; self.bones.len()];
        let mut starts = Vec::with_capacity(self.bones.len());
        let mut at = self.root_order.len();
        let mut has_child = vec![false; self.bones.len()];
        for (i, b) in self.bones.iter().enumerate() {
            let (pr, start) = match b.parent {
                None => (r_root, t),
                Some(p) => {
                    has_child[p] = true;
                    (rots[p], ends[p])
                }
            };
            let m = match vals {
                Some(v) => {
                    let a: Vec<f64> = v[at..at + b.dof.len()].iter().map(|&x| ang(x)).collect();
                    ordered(&b.dof, &a)
                }
                None => DMat3::IDENTITY,
            };
            at += b.dof.len();
            rots[i] = pr * b.axis * m * b.axis.transpose();
            ends[i] = start + rots[i] * (b.direction * b.length);
            starts.push(start);
        }
        let leaf_ends = (0..self.bones.len())
            .filter(|&i| !has_child[i])
            .map(|i| ends[i]);
        std::iter::once(t).chain(starts).chain(leaf_ends).collect()
    }

    /// Pivot positions per frame.
    pub fn positions(&self, amc: &Amc) -> Vec<Vec<DVec3>> {
        amc.values
            .chunks_exact(amc.stride.max(1))
            .map(|v| self.pose(Some(v)))
            .collect()
    }
}

/// The `.asf` for an `.amc`: the `.asf` in the same folder whose name is the
/// longest prefix of the `.amc` file's name (`02.asf` for `02_01.amc`,
/// `HDM_dg.asf` for `HDM_dg_01-03_01_120.amc`).
///
/// # Errors
/// When the folder cannot be read or no `.asf` matches.
pub fn find_asf(amc: &Path) -> Result<PathBuf> {
    let dir = amc
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let stem = amc.file_stem().and_then(|s| s.to_str()).unwrap_or("");
    let mut best: Option<(usize, PathBuf)> = None;
    let mut found = Vec::new();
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
        if p.extension()
            .and_then(|x| x.to_str())
            .is_some_and(|x| x.eq_ignore_ascii_case("asf"))
        {
            let s = p
                .file_stem()
                .and_then(|s| s.to_str())
                .unwrap_or("")
                .to_string();
            found.push(s.clone());
            if stem.starts_with(&s) && best.as_ref().is_none_or(|(n, _)| s.len() > *n) {
                best = Some((s.len(), p));
            }
        }
    }
    best.map(|b| b.1).ok_or_else(|| Error::Invalid(format!("{}: no .asf skeleton in {} whose name is a prefix of `{stem}` (found: [{}]); name one with --asf", amc.display(), dir.display(), found.join(", "))))
}
