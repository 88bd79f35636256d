//! `--format auto`: tell the formats apart by their rules (see
//! [`super::Rule`]). A folder is judged by its first frame file; a file by its
//! extension, else by which format's keys come first in its first MiB (so a
//! huge file is not parsed to find out). When nothing fits, the error says
//! what was seen and which formats were tried.

use crate::error::{Error, Result};
use crate::infer::source::json;
use crate::infer::source::{Format, Rule};
use std::path::Path;

/// Bytes of a file looked at.
const HEAD: u64 = 1 << 20;

/// The format of `path`.
///
/// # Errors
/// When the path does not exist, cannot be read, or fits no format.
pub fn detect(path: &Path, formats: &[&'static Format]) -> Result<&'static Format> {
    if path.is_dir() {
        return folder(path, formats);
    }
    if !path.exists() {
        return Err(Error::Io {
            path: path.to_path_buf(),
            err: std::io::Error::new(std::io::ErrorKind::NotFound, "no such file or folder"),
        });
    }
    let ext = path.extension().map(|e| e.to_string_lossy().to_lowercase());
    for f in formats {
        if let Rule::Extension(x) = f.rule {
            if ext.as_deref() == Some(x) {
                return Ok(f);
            }
        }
    }
    let text = json::head(path, HEAD)?;
    let first = |keys: &[&str]| keys.iter().filter_map(|k| find_key(&text, k)).min();
    let best = formats
        .iter()
        .filter_map(|f| match f.rule {
            Rule::Keys(keys) => first(keys).map(|at| (at, *f)),
            _ => None,
        })
        .min_by_key(|(at, _)| *at);
    // A frame file of a folder format, given alone.
    let frame_file = find_key(&text, "people");
    match (best, frame_file) {
        (Some((at, f)), p) if p.is_none_or(|p| at < p) => Ok(f),
        (_, Some(_)) => Err(Error::Invalid(format!(
            "{}: one OpenPose-layout frame file; pass the folder of frame files as the view",
            path.display()
        ))),
        _ => Err(Error::Invalid(format!(
            "{}: not a 2D keypoint format this reader knows: {}; tried {}; pass --format",
            path.display(),
            seen(&text),
            tried(formats)
        ))),
    }
}

fn folder(dir: &Path, formats: &[&'static Format]) -> Result<&'static Format> {
    let files = json::frame_files(dir)?;
    let Some(first) = files.first() else {
        return Err(Error::Invalid(format!(
            "{}: no .json files (a folder view holds one JSON file per frame, as OpenPose, Pose2Sim and MMPose write them)",
            dir.display()
        )));
    };
    let v = json::read_small(first)?;
    for f in formats {
        if let Rule::Folder(accepts) = f.rule {
            if accepts(&v) {
                return Ok(f);
            }
        }
    }
    let hint = if v.get("instance_info").is_some()
        || v.as_array()
            .and_then(|a| a.first())
            .is_some_and(|e| e.get("frame_id").is_some())
    {
        " (it looks like a whole MMPose video file: pass that file as the view)"
    } else {
        ""
    };
    Err(Error::Invalid(format!(
        "{}: the frame files are not a 2D keypoint layout this reader knows: {} is {}{hint}; tried {}; pass --format",
        dir.display(),
        first.display(),
        describe(&v),
        tried(formats)
    )))
}

/// Where `"key"` followed by a colon first appears in `text`.
fn find_key(text: &str, key: &str) -> Option<usize> {
    let pat = format!("\"{key}\"");
    let mut from = 0;
    while let Some(i) = text[from..].find(&pat) {
        let at = from + i;
        let rest = text[at + pat.len()..].trim_start();
        if rest.starts_with(':') {
            return Some(at);
        }
        from = at + pat.len();
    }
    None
}

fn tried(formats: &[&'static Format]) -> String {
    formats
        .iter()
        .map(|f| format!("{} ({})", f.name, f.help))
        .collect::<Vec<_>>()
        .join("; ")
}

/// What the start of a file looks like.
fn seen(text: &str) -> String {
    let t = text.trim_start();
    let mut keys: Vec<&str> = Vec::new();
    let mut rest = t;
    while let Some(i) = rest.find('"') {
        let after = &rest[i + 1..];
        let Some(j) = after.find('"') else { break };
        let k = &after[..j];
        let tail = after[j + 1..].trim_start();
        if tail.starts_with(':') && !keys.contains(&k) {
            keys.push(k);
            if keys.len() == 6 {
                break;
            }
        }
        rest = &after[j + 1..];
    }
    let shape = match t.chars().next() {
        Some('[') => "a JSON list",
        Some('{') => "a JSON object",
        None => return "an empty file".into(),
        _ => {
            return format!(
                "not JSON (starts {:?})",
                t.chars().take(20).collect::<String>()
            )
        }
    };
    if keys.is_empty() {
        format!("{shape} without keys in its first MiB")
    } else {
        format!("{shape} with keys {}", keys.join(", "))
    }
}

/// What a parsed frame file holds.
fn describe(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::Object(m) => {
            let keys: Vec<&str> = m.keys().take(6).map(String::as_str).collect();
            format!("an object with keys {}", keys.join(", "))
        }
        serde_json::Value::Array(a) => match a.first() {
            Some(serde_json::Value::Object(m)) => {
                let keys: Vec<&str> = m.keys().take(6).map(String::as_str).collect();
                format!("a list of objects with keys {}", keys.join(", "))
            }
            Some(_) => "a list of non-objects".into(),
            None => "an empty list".into(),
        },
        other => format!(
            "a JSON {}",
            match other {
                serde_json::Value::Null => "null",
                serde_json::Value::Bool(_) => "boolean",
                serde_json::Value::Number(_) => "number",
                _ => "string",
            }
        ),
    }
}
