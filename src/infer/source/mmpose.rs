//! MMPose / RTMPose predictions, in the layouts MMPose writes (see its
//! `apis/inferencers/base_mmpose_inferencer.py` and demo scripts):
//! - video: a list of `{"frame_id": n, "instances": [instance, ...]}`, or an
//!   object whose `instance_info` is that list (`meta_info` beside it);
//! - one image: a list of instances (a file per image with `--pred-out-dir`:
//!   a folder of them is a view, frames in natural name order), or
//!   `instance_info` holding that list;
//! - the inferencer's results: `{"predictions": [[instance, ...], ...]}` (one
//!   list of instances per image), or a list of such results.
//!
//! An instance is `{"keypoints": [[x, y], ...], "keypoint_scores": [s, ...]}`
//! (a `bbox` and `bbox_score` beside them are not needed; a `track_id`, when
//! present, is the person's identity).

use crate::error::{Error, Result};
use crate::infer::source::frame::{keypoint, Entries, Entry, FrameKey, Person};
use crate::infer::source::json::{self, perr};
use crate::infer::source::{Format, Layout, Options, Rule};
use serde_json::Value;
use std::path::Path;

pub(super) const FILE: Format = Format {
    name: "mmpose",
    aliases: &["rtmpose"],
    help: "an MMPose / RTMPose prediction file: `frame_id` + `instances` per frame, `instance_info`, `predictions`, or one image's instances",
    rule: Rule::Keys(&["instance_info", "instances", "frame_id", "predictions", "keypoint_scores"]),
    open: open_file,
};

pub(super) const FOLDER: Format = Format {
    name: "mmpose-images",
    aliases: &[],
    help: "a folder of MMPose per-image prediction files (each a list of instances)",
    rule: Rule::Folder(is_image_file),
    open: open_folder,
};

fn is_image_file(v: &Value) -> bool {
    v.as_array()
        .is_some_and(|a| a.first().is_none_or(|i| i.get("keypoint_scores").is_some()))
}

const WANT: &str =
    "expected a list of frames or instances, or an object with `instance_info` or `predictions`";

fn open_file(path: &Path, _: &Options) -> Result<Layout> {
    let path = path.to_path_buf();
    Ok(Layout {
        frames: None,
        fixed: None,
        notes: vec![],
        warnings: vec![],
        read: Box::new(move || {
            // Frames of `predictions` batches are numbered on across elements.
            let mut batch_frames = 0u64;
            let p = path.clone();
            Ok(json::stream(
                &path,
                &["instance_info", "predictions"],
                WANT,
                move |i, v| element(&p, i, &v, &mut batch_frames),
            ))
        }),
    })
}

/// Entries of list element `i` (see the module notes for the shapes).
fn element(path: &Path, i: usize, v: &Value, batch_frames: &mut u64) -> Result<Vec<Entry>> {
    let at = format!("frame {i}");
    if let Some(inst) = v.get("instances") {
        let key = match v.get("frame_id") {
            None => i as u64,
            Some(id) => id
                .as_u64()
                .ok_or_else(|| perr(path, &at, format!("frame_id {id} is not a frame number")))?,
        };
        let people = instances(path, &at, inst)?;
        return Ok(vec![Entry {
            key: FrameKey::Number(key),
            people,
            at,
            file: None,
        }]);
    }
    if let Some(pred) = v.get("predictions") {
        let frames = pred
            .as_array()
            .ok_or_else(|| perr(path, &at, "`predictions` is not a list"))?;
        let mut out = Vec::new();
        for (k, f) in frames.iter().enumerate() {
            let at = format!("result {i}, prediction {k}");
            out.push(Entry {
                key: FrameKey::Number(*batch_frames),
                people: instances(path, &at, f)?,
                at,
                file: None,
            });
            *batch_frames += 1;
        }
        return Ok(out);
    }
    if v.is_array() {
        return Ok(vec![Entry {
            key: FrameKey::Number(i as u64),
            people: instances(path, &at, v)?,
            at,
            file: None,
        }]);
    }
    if v.get("keypoints").is_some() {
        // One image's instances: every element is a person of frame 0.
        let at = format!("instance {i}");
        return Ok(vec![Entry {
            key: FrameKey::Number(0),
            people: vec![instance(path, &at, v)?],
            at,
            file: None,
        }]);
    }
    Err(perr(
        path,
        at,
        "expected {\"frame_id\", \"instances\"}, a list of instances, or an instance with `keypoints`",
    ))
}

fn instances(path: &Path, at: &str, v: &Value) -> Result<Vec<Person>> {
    let list = v
        .as_array()
        .ok_or_else(|| perr(path, at, "expected a list of instances"))?;
    list.iter()
        .enumerate()
        .map(|(k, p)| instance(path, &format!("{at}, instance {k}"), p))
        .collect()
}

fn instance(path: &Path, at: &str, p: &Value) -> Result<Person> {
    let kp = p
        .get("keypoints")
        .and_then(|x| x.as_array())
        .ok_or_else(|| perr(path, at, "no `keypoints`"))?;
    let sc = p
        .get("keypoint_scores")
        .and_then(|x| x.as_array())
        .ok_or_else(|| perr(path, at, "no `keypoint_scores`"))?;
    if kp.len() != sc.len() {
        return Err(perr(
            path,
            at,
            format!("{} keypoints but {} scores", kp.len(), sc.len()),
        ));
    }
    let keypoints = kp
        .iter()
        .zip(sc)
        .enumerate()
        .map(|(j, (xy, s))| {
            let xy = xy
                .as_array()
                .ok_or_else(|| perr(path, at, format!("keypoint {j} is not [x, y]")))?;
            keypoint(j, json::num(xy.first()), json::num(xy.get(1)), s.as_f64())
                .map_err(|m| perr(path, at, m))
        })
        .collect::<Result<_>>()?;
    Ok(Person {
        keypoints,
        id: json::person_id(p.get("track_id")),
    })
}

fn open_folder(dir: &Path, _: &Options) -> Result<Layout> {
    let files = json::frame_files(dir)?;
    if files.is_empty() {
        return Err(Error::Invalid(format!(
            "{}: no .json files (MMPose writes one per image with --pred-out-dir)",
            dir.display()
        )));
    }
    Ok(Layout {
        frames: Some(files.len()),
        fixed: None,
        notes: vec![],
        warnings: vec![],
        read: Box::new(move || -> Result<Entries> {
            let files = files.clone();
            Ok(Box::new(files.into_iter().enumerate().map(|(i, f)| {
                let v = json::read_small(&f)?;
                let people = instances(&f, "top level", &v)?;
                Ok(Entry {
                    key: FrameKey::Number(i as u64),
                    people,
                    at: String::new(),
                    file: Some(f),
                })
            })))
        }),
    })
}
