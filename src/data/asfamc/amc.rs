//! The AMC motion: one block of dof values per frame, checked against the ASF.

use super::{num, perr, Asf};
use crate::error::Result;
use std::collections::HashMap;
use std::path::Path;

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
