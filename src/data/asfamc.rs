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
    let text = std::fs::read_to_string(path).map_err(|err| Error::Io {
        path: path.to_path_buf(),
        err,
    })?;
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
    // Order bones so parents come first.
    let mut order: Vec<usize> = Vec::new();
    let mut placed = vec![false; raws.len()];
    while order.len() < raws.len() {
        let before = order.len();
        for i in 0..raws.len() {
            if placed[i] {
                continue;
            }
            match parent[i] {
                None => {
                    return Err(perr(
                        path,
                        1,
                        format!("bone {} is not in the :hierarchy", raws[i].name),
                    ))
                }
                Some(None) => {}
                Some(Some(p)) if placed[p] => {}
                Some(Some(_)) => continue,
            }
            placed[i] = true;
            order.push(i);
        }
        if order.len() == before {
            return Err(perr(path, 1, "the :hierarchy has a cycle"));
        }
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

/// AMC motion: per frame the root channels and each bone's dof values.
#[derive(Clone, Debug)]
pub struct Amc {
    /// root: [frames][6] in `root_order`; bones: [frames][bone] dof values.
    pub root: Vec<Vec<f64>>,
    pub bones: Vec<Vec<Vec<f64>>>,
}

/// Read an AMC file against its skeleton.
///
/// # Errors
/// On I/O failure, malformed lines, unknown bones or wrong value counts.
pub fn read_amc(path: &Path, asf: &Asf) -> Result<Amc> {
    let text = std::fs::read_to_string(path).map_err(|err| Error::Io {
        path: path.to_path_buf(),
        err,
    })?;
    parse_amc(path, &text, asf)
}

/// Parse AMC text.
///
/// # Errors
/// As [`read_amc`].
pub fn parse_amc(path: &Path, text: &str, asf: &Asf) -> Result<Amc> {
    let index: HashMap<&str, usize> = asf
        .bones
        .iter()
        .enumerate()
        .map(|(i, b)| (b.name.as_str(), i))
        .collect();
    let (mut root, mut bones): (Vec<Vec<f64>>, Vec<Vec<Vec<f64>>>) = (Vec::new(), Vec::new());
    let mut in_frame = false;
    for (i, line) in text.lines().enumerate() {
        let ln = i + 1;
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') || line.starts_with(':') {
            continue;
        }
        let toks: Vec<&str> = line.split_whitespace().collect();
        if toks.len() == 1 && toks[0].parse::<usize>().is_ok() {
            root.push(vec![0.0; 6]);
            bones.push(asf.bones.iter().map(|b| vec![0.0; b.dof.len()]).collect());
            in_frame = true;
            continue;
        }
        if !in_frame {
            return Err(perr(
                path,
                ln,
                format!("expected a frame number before `{}`", toks[0]),
            ));
        }
        let vals: Vec<f64> = toks[1..]
            .iter()
            .map(|t| num(path, ln, t, toks[0]))
            .collect::<Result<_>>()?;
        if toks[0] == "root" {
            if vals.len() != asf.root_order.len() {
                return Err(perr(
                    path,
                    ln,
                    format!(
                        "root has {} values; the skeleton's root order has {}",
                        vals.len(),
                        asf.root_order.len()
                    ),
                ));
            }
            *root.last_mut().unwrap() = vals;
        } else {
            let b = *index.get(toks[0]).ok_or_else(|| {
                perr(
                    path,
                    ln,
                    format!("bone `{}` is not in {}", toks[0], asf.path.display()),
                )
            })?;
            if vals.len() != asf.bones[b].dof.len() {
                return Err(perr(
                    path,
                    ln,
                    format!(
                        "bone {} has {} values; its dof in the skeleton has {}",
                        toks[0],
                        vals.len(),
                        asf.bones[b].dof.len()
                    ),
                ));
            }
            bones.last_mut().unwrap()[b] = vals;
        }
    }
    if root.is_empty() {
        return Err(perr(
            path,
            1,
            "no frames (an AMC file lists a frame number, then one line per bone)",
        ));
    }
    Ok(Amc { root, bones })
}

impl Asf {
    /// Joint names: `root`, then each bone's end point by bone name.
    pub fn names(&self) -> Vec<String> {
        std::iter::once("root".to_string())
            .chain(self.bones.iter().map(|b| b.name.clone()))
            .collect()
    }

    /// World positions per frame: [root, bone ends...] in ASF units and axes.
    pub fn positions(&self, amc: &Amc) -> Vec<Vec<DVec3>> {
        let ang = |v: f64| if self.degrees { v.to_radians() } else { v };
        (0..amc.root.len())
            .map(|f| {
                let (mut t, mut r) = (self.root_position, [0.0; 3]);
                for (k, &ch) in self.root_order.iter().enumerate() {
                    let v = amc.root[f][k];
                    if ch < 3 {
                        t[ch] = v;
                    } else {
                        r[ch - 3] = ang(v);
                    }
                }
                let c = self.root_axis;
                let r_root = c * ordered(&[0, 1, 2], &r) * c.transpose();
                let mut rots = vec![DMat3::IDENTITY; self.bones.len()];
                let mut ends = vec![DVec3::ZERO; self.bones.len()];
                for (i, b) in self.bones.iter().enumerate() {
                    let (pr, start) = match b.parent {
                        None => (r_root, t),
                        Some(p) => (rots[p], ends[p]),
                    };
                    let vals: Vec<f64> = amc.bones[f][i].iter().map(|&v| ang(v)).collect();
                    let m = ordered(&b.dof, &vals);
                    rots[i] = pr * b.axis * m * b.axis.transpose();
                    ends[i] = start + rots[i] * (b.direction * b.length);
                }
                std::iter::once(t).chain(ends).collect()
            })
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
