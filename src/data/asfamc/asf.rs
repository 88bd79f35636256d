//! The ASF skeleton: units, root, bones with their axes and degrees of freedom.

use super::{axis_index, num, ordered, perr, Asf, Bone};
use crate::error::{Error, Result};
use glam::DVec3;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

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
