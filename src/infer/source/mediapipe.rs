//! MediaPipe pose landmarks saved as JSON. MediaPipe writes no file of its
//! own; people save what its APIs return:
//! - the legacy Pose solution, one person per frame: a frame is a list of 33
//!   landmarks `{"x", "y", "z", "visibility"}` (or `{"landmark": [...]}`, as
//!   protobuf's MessageToDict writes it), or null when nobody was found;
//! - the Tasks PoseLandmarker, several people per frame: a frame is a list of
//!   people, each a list of landmarks (`visibility`, `presence`), or
//!   `{"pose_landmarks": [...]}` as the result object dumps.
//!
//! The frames are the top-level list, or `frames` of an object that may give
//! `image_width` and `image_height`. Coordinates are normalised to the image
//! ([0, 1]), so pixels need the image size: the file's, else `--image-size`,
//! else square 1000 x 1000 images are assumed, with a warning (the aspect
//! ratio matters to the lifting). A landmark's confidence is its
//! `visibility`, else its `presence`.

use crate::error::Result;
use crate::infer::source::frame::{keypoint, Entry, FrameKey, Person};
use crate::infer::source::json::{self, perr};
use crate::infer::source::{Format, Layout, Options, Rule};
use serde_json::Value;
use std::path::Path;

pub(super) const FORMAT: Format = Format {
    name: "mediapipe",
    aliases: &["blazepose"],
    help: "MediaPipe pose landmarks: a list of frames (or `frames`), each null, 33 landmarks, or a list of people (Tasks); --image-size if the file has no image_width/image_height",
    rule: Rule::Keys(&["frames", "pose_landmarks", "landmarks", "landmark", "visibility", "presence", "x"]),
    open,
};

/// The image size assumed when neither the file nor `--image-size` gives one.
const ASSUMED: f64 = 1000.0;

fn open(path: &Path, opts: &Options) -> Result<Layout> {
    let top = json::top_level(path, &["frames"])?;
    let dim = |k: &str| {
        json::num(top.get(k))
            .filter(|v| *v >= 1.0 && *v <= crate::infer::source::MAX_IMAGE_SIDE as f64)
    };
    let (mut notes, mut warnings) = (vec![], vec![]);
    let size = match (opts.image_size, dim("image_width").zip(dim("image_height"))) {
        (Some(s), file) => {
            let (w, h) = (s.width as f64, s.height as f64);
            if let Some(f) = file.filter(|f| *f != (w, h)) {
                notes.push(format!(
                    "--image-size {w}x{h} used; the file says {}x{}",
                    f.0, f.1
                ));
            }
            (w, h)
        }
        (None, Some(f)) => f,
        (None, None) => {
            warnings.push(format!(
                "{}: no image size in the file and no --image-size: square {ASSUMED}x{ASSUMED} images assumed; pass --image-size WxH (the aspect ratio matters to the lifting)",
                path.display()
            ));
            (ASSUMED, ASSUMED)
        }
    };
    notes.push(format!(
        "normalised landmarks scaled to {}x{} pixels",
        size.0, size.1
    ));
    let path = path.to_path_buf();
    Ok(Layout {
        frames: None,
        fixed: None,
        notes,
        warnings,
        read: Box::new(move || {
            let p = path.clone();
            Ok(json::stream(
                &path,
                &["frames"],
                "no list of frames (a list, or an object with `frames`)",
                move |i, v| {
                    let at = format!("frame {i}");
                    let people = people(&p, &at, &v, size)?;
                    Ok(vec![Entry {
                        key: FrameKey::Number(i as u64),
                        people,
                        at,
                        file: None,
                    }])
                },
            ))
        }),
    })
}

/// The people of one frame (see the module notes for the shapes).
fn people(path: &Path, at: &str, v: &Value, size: (f64, f64)) -> Result<Vec<Person>> {
    if let Some(inner) = ["pose_landmarks", "landmarks", "landmark"]
        .iter()
        .find_map(|k| v.get(k))
    {
        return people(path, at, inner, size);
    }
    match v {
        Value::Null => Ok(vec![]),
        Value::Array(a) => match a.first() {
            None => Ok(vec![]),
            Some(f) if f.get("x").is_some() => Ok(vec![landmarks(path, at, a, size)?]),
            Some(_) => {
                let mut out = Vec::new();
                for (k, p) in a.iter().enumerate() {
                    let at = format!("{at}, person {k}");
                    out.extend(people(path, &at, p, size)?);
                }
                Ok(out)
            }
        },
        _ => Err(perr(
            path,
            at,
            "expected null, a list of landmarks {x, y, visibility}, or a list of people",
        )),
    }
}

fn landmarks(path: &Path, at: &str, a: &[Value], size: (f64, f64)) -> Result<Person> {
    let keypoints = a
        .iter()
        .enumerate()
        .map(|(j, l)| {
            let c = l.get("visibility").or_else(|| l.get("presence"));
            if c.is_none() {
                return Err(perr(
                    path,
                    at,
                    format!("landmark {j} has no `visibility` or `presence`"),
                ));
            }
            let g = |k: &str| json::num(l.get(k));
            keypoint(
                j,
                g("x").map(|x| x * size.0),
                g("y").map(|y| y * size.1),
                json::num(c),
            )
            .map_err(|m| perr(path, at, m))
        })
        .collect::<Result<_>>()?;
    Ok(Person {
        keypoints,
        id: None,
    })
}
