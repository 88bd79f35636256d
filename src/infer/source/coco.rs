//! Keypoint detection results as COCO defines them and AlphaPose writes them
//! (`alphapose-results.json`): a list with one entry per detected person,
//! `{"image_id", "category_id", "keypoints": [x, y, c, ...], "score"}`.
//! COCO's image ids are integers; AlphaPose's are image names ("0.jpg", in
//! natural order, and a name that is a number is that frame's number), with
//! `box` and `idx` beside them (`idx` is a tracked person id with
//! `--pose_track`, else the detection's index as a list, e.g. `[0.0]`).

use crate::error::Result;
use crate::infer::source::frame::{Entry, FrameKey, ImageId, Person};
use crate::infer::source::json::{self, perr};
use crate::infer::source::{Format, Layout, Options, Rule};
use serde_json::Value;
use std::path::Path;

pub(super) const FORMAT: Format = Format {
    name: "coco",
    aliases: &["coco-json", "alphapose"],
    help: "COCO keypoint results or AlphaPose's alphapose-results.json: one `image_id` + `keypoints` entry per person",
    rule: Rule::Keys(&["image_id"]),
    open,
};

fn open(path: &Path, _: &Options) -> Result<Layout> {
    let path = path.to_path_buf();
    Ok(Layout {
        frames: None,
        fixed: None,
        notes: vec![],
        warnings: vec![],
        read: Box::new(move || {
            let p = path.clone();
            Ok(json::stream(
                &path,
                &[],
                "expected a list of detections",
                move |i, v| detection(&p, i, &v).map(|e| vec![e]),
            ))
        }),
    })
}

/// Detection `i`: one person of one image.
fn detection(path: &Path, i: usize, d: &Value) -> Result<Entry> {
    let at = format!("detection {i}");
    let id = match d.get("image_id") {
        Some(Value::Number(n)) if n.as_i64().is_some() => ImageId::Int(n.as_i64().unwrap_or(0)),
        Some(Value::String(s)) => ImageId::Name(s.clone()),
        Some(o) => {
            return Err(perr(
                path,
                &at,
                format!("image_id {o} is neither an integer nor an image name"),
            ))
        }
        None => {
            return Err(perr(
                path,
                &at,
                "no `image_id` (an integer or an image name)",
            ))
        }
    };
    let kp = d
        .get("keypoints")
        .ok_or_else(|| perr(path, &at, "no `keypoints`"))?;
    let keypoints = json::triples(path, &format!("{at}.keypoints"), kp)?;
    Ok(Entry {
        key: FrameKey::Image(id),
        people: if keypoints.is_empty() {
            vec![]
        } else {
            vec![Person {
                keypoints,
                id: json::person_id(d.get("idx")),
            }]
        },
        at,
        file: None,
    })
}
