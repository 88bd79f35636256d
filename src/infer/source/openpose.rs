//! OpenPose-layout folders: one JSON file per frame, `{"people": [{"person_id":
//! [-1], "pose_keypoints_2d": [x, y, c, ...]}, ...]}`, frames in natural name
//! order. OpenPose writes BODY_25 or BODY_25B this way; Pose2Sim's rtmlib
//! pipeline writes HALPE_26 (its default), COCO_17 or COCO_133 the same way,
//! named `<video>_<frame:06>.json`, with NaN for keypoints of frames where
//! nobody was found. The keypoint set is told by its size (see `keypoints`).

use crate::error::{Error, Result};
use crate::infer::source::frame::{Entries, Entry, FrameKey, Person};
use crate::infer::source::json::{self, perr};
use crate::infer::source::{Format, Layout, Options, Rule};
use std::path::{Path, PathBuf};

pub(super) const FORMAT: Format = Format {
    name: "openpose",
    aliases: &["pose2sim"],
    help: "a folder of OpenPose-layout frame files, `people[].pose_keypoints_2d` (OpenPose, Pose2Sim / rtmlib; any keypoint set)",
    rule: Rule::Folder(|v| v.get("people").is_some()),
    open,
};

fn open(dir: &Path, _: &Options) -> Result<Layout> {
    let files = json::frame_files(dir)?;
    if files.is_empty() {
        return Err(Error::Invalid(format!(
            "{}: no .json files (an OpenPose output folder holds one per frame)",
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
            Ok(Box::new(
                files.into_iter().enumerate().map(|(i, f)| frame(i, f)),
            ))
        }),
    })
}

/// The people of frame file `i`.
fn frame(i: usize, f: PathBuf) -> Result<Entry> {
    let v = json::read_small(&f)?;
    let people = v.get("people").and_then(|p| p.as_array()).ok_or_else(|| {
        perr(
            &f,
            "top level",
            "no `people` array (is this OpenPose output?)",
        )
    })?;
    let mut out = Vec::new();
    for (k, p) in people.iter().enumerate() {
        let kp = p
            .get("pose_keypoints_2d")
            .ok_or_else(|| perr(&f, format!("people[{k}]"), "no `pose_keypoints_2d`"))?;
        let t = json::triples(&f, &format!("people[{k}].pose_keypoints_2d"), kp)?;
        if !t.is_empty() {
            out.push(Person {
                keypoints: t,
                id: json::person_id(p.get("person_id")),
            });
        }
    }
    Ok(Entry {
        key: FrameKey::Number(i as u64),
        people: out,
        at: String::new(),
        file: Some(f),
    })
}
