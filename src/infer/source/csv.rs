//! CSV of H36M-17 keypoints: a header `frame,pelvis_x,pelvis_y,pelvis_c,...`
//! (52 columns, H36M order), then one row per frame, `frame` counted from 0;
//! rows for frames with nobody may be absent, and rows need not be sorted.

use crate::data::skeleton::{H36M_NAMES, J};
use crate::error::{Error, Result};
use crate::infer::source::frame::{keypoint, Entries, Entry, FrameKey, Person};
use crate::infer::source::json::perr;
use crate::infer::source::{Format, KeypointSet, Layout, Options, Rule};
use std::io::BufRead;
use std::path::{Path, PathBuf};

pub(super) const FORMAT: Format = Format {
    name: "csv",
    aliases: &[],
    help: "a .csv of H36M-17 keypoints: frame,pelvis_x,pelvis_y,pelvis_c,... (52 columns)",
    rule: Rule::Extension("csv"),
    open,
};

fn columns() -> Vec<String> {
    std::iter::once("frame".to_string())
        .chain(
            H36M_NAMES
                .iter()
                .flat_map(|n| ["x", "y", "c"].map(|a| format!("{n}_{a}"))),
        )
        .collect()
}

/// A file's non-blank lines with their 0-based numbers, the header first.
struct Lines {
    path: PathBuf,
    lines: std::iter::Enumerate<std::io::Lines<std::io::BufReader<std::fs::File>>>,
}

impl Lines {
    fn open(path: &Path) -> Result<Lines> {
        let f = std::fs::File::open(path).map_err(|err| Error::Io {
            path: path.to_path_buf(),
            err,
        })?;
        Ok(Lines {
            path: path.to_path_buf(),
            lines: std::io::BufReader::new(f).lines().enumerate(),
        })
    }
    fn next_line(&mut self) -> Result<Option<(usize, String)>> {
        for (i, l) in self.lines.by_ref() {
            let l = l.map_err(|err| Error::Io {
                path: self.path.clone(),
                err,
            })?;
            if !l.trim().is_empty() {
                return Ok(Some((i, l)));
            }
        }
        Ok(None)
    }
}

fn open(path: &Path, _: &Options) -> Result<Layout> {
    let want = columns();
    let mut lines = Lines::open(path)?;
    let (hl, header) = lines.next_line()?.ok_or_else(|| {
        perr(
            path,
            "line 1",
            "empty file; expected a header frame,pelvis_x,pelvis_y,pelvis_c,...",
        )
    })?;
    let cols: Vec<&str> = header.split(',').map(str::trim).collect();
    if cols != want.iter().map(String::as_str).collect::<Vec<_>>() {
        return Err(perr(
            path,
            format!("line {}", hl + 1),
            format!(
                "header must be {},... (52 columns, H36M order)",
                want[..4].join(",")
            ),
        ));
    }
    let path = path.to_path_buf();
    Ok(Layout {
        frames: None,
        fixed: Some(KeypointSet::H36m17),
        notes: vec![],
        warnings: vec![],
        read: Box::new(move || -> Result<Entries> {
            let mut lines = Lines::open(&path)?;
            lines.next_line()?;
            let want = want.clone();
            Ok(Box::new(std::iter::from_fn(move || {
                match lines.next_line() {
                    Err(e) => Some(Err(e)),
                    Ok(None) => None,
                    Ok(Some((i, l))) => Some(row(&lines.path, i, &l, &want)),
                }
            })))
        }),
    })
}

/// One data row; `i` is its 0-based line number.
fn row(path: &Path, i: usize, l: &str, want: &[String]) -> Result<Entry> {
    let at = format!("line {}", i + 1);
    let v: Vec<&str> = l.split(',').map(str::trim).collect();
    if v.len() != 52 {
        return Err(perr(path, &at, format!("{} columns; expected 52", v.len())));
    }
    let f: u64 = v[0]
        .parse()
        .map_err(|_| perr(path, &at, format!("frame `{}` is not a whole number", v[0])))?;
    let mut keypoints = Vec::with_capacity(J);
    for j in 0..J {
        let mut xyc = [None; 3];
        for (c, slot) in xyc.iter_mut().enumerate() {
            let s = v[1 + 3 * j + c];
            let x: f64 = s.parse().map_err(|_| {
                perr(
                    path,
                    &at,
                    format!("`{s}` in column {} is not a number", want[1 + 3 * j + c]),
                )
            })?;
            *slot = Some(x);
        }
        keypoints.push(
            keypoint(j, xyc[0], xyc[1], xyc[2])
                .map_err(|m| perr(path, &at, format!("{m} (column {})", want[1 + 3 * j])))?,
        );
    }
    Ok(Entry {
        key: FrameKey::Number(f),
        people: vec![Person {
            keypoints,
            id: None,
        }],
        at,
        file: None,
    })
}
