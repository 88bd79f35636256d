//! 2D keypoint files as people have them, read into one H36M-17 sequence per
//! camera (pixels, with confidence; `None` for frames with nobody).
//! Formats: OpenPose JSON (a folder of one file per frame, BODY_25 or
//! BODY_25B), MMPose / RTMPose prediction JSON, COCO-style keypoint results
//! JSON, MediaPipe pose landmarks JSON, and CSV.
//!
//! Several people in a frame: the main subject is followed as one track. The
//! first frame picks the person with the largest bounding box weighted by mean
//! confidence; later frames pick the person whose box centre is closest to the
//! previous choice (ties and jumps broken by size and confidence).

use crate::data::skeleton::{Format2d, J};
use crate::error::{Error, Result};
use crate::infer::lift::Frame2d;
use std::path::{Path, PathBuf};

/// One person's raw keypoints (x, y, confidence) in a source format.
pub type Person = Vec<[f32; 3]>;

/// A camera's sequence, mapped to H36M-17.
#[derive(Clone, Debug)]
pub struct ViewSeq {
    pub source: PathBuf,
    pub format: String,
    /// frames: [T] of Option<[J] (x, y, confidence)> in pixels.
    pub frames: Vec<Option<[[f32; 3]; J]>>,
    /// Frames where more than one person was seen (the main one was picked).
    pub multi_person_frames: usize,
    pub notes: Vec<String>,
}

/// The formats `--format` accepts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FileFormat {
    Auto,
    OpenPose,
    MmPose,
    CocoJson,
    MediaPipe,
    Csv,
}

impl FileFormat {
    /// Parse a `--format` value.
    ///
    /// # Errors
    /// For unknown names.
    pub fn parse(s: &str) -> Result<FileFormat> {
        Ok(match s {
            "auto" => FileFormat::Auto,
            "openpose" => FileFormat::OpenPose,
            "mmpose" | "rtmpose" => FileFormat::MmPose,
            "coco-json" | "coco" => FileFormat::CocoJson,
            "mediapipe" => FileFormat::MediaPipe,
            "csv" => FileFormat::Csv,
            o => {
                return Err(Error::Invalid(format!(
                    "--format {o}: auto, openpose, mmpose, coco-json, mediapipe or csv"
                )))
            }
        })
    }
}

fn perr(path: &Path, position: impl Into<String>, msg: impl Into<String>) -> Error {
    Error::Parse {
        path: path.to_path_buf(),
        position: position.into(),
        msg: msg.into(),
    }
}

fn read_json(path: &Path) -> Result<serde_json::Value> {
    let text = std::fs::read_to_string(path).map_err(|err| Error::Io {
        path: path.to_path_buf(),
        err,
    })?;
    if text.trim().is_empty() {
        return Err(perr(path, "line 1", "empty file; expected JSON"));
    }
    serde_json::from_str(&text).map_err(|e| {
        perr(
            path,
            format!("line {}, column {}", e.line(), e.column()),
            format!("malformed JSON: {e}"),
        )
    })
}

fn triples(path: &Path, pos: &str, v: &serde_json::Value) -> Result<Person> {
    let a = v
        .as_array()
        .ok_or_else(|| perr(path, pos, "expected an array of numbers"))?;
    if a.len() % 3 != 0 {
        return Err(perr(
            path,
            pos,
            format!(
                "{} numbers is not a whole number of (x, y, confidence) triples",
                a.len()
            ),
        ));
    }
    let nums: Vec<f32> = a
        .iter()
        .map(|x| x.as_f64().map(|f| f as f32).unwrap_or(f32::NAN))
        .collect();
    Ok(nums
        .chunks(3)
        .map(|c| {
            let bad = !c.iter().all(|v| v.is_finite());
            if bad {
                [0.0, 0.0, 0.0]
            } else {
                [c[0], c[1], c[2]]
            }
        })
        .collect())
}

/// Bounding box (min x, min y, max x, max y) and mean confidence of the visible points.
fn bbox(p: &Person) -> Option<([f32; 4], f32)> {
    let vis: Vec<&[f32; 3]> = p.iter().filter(|k| k[2] > 0.0).collect();
    if vis.is_empty() {
        return None;
    }
    let mut b = [f32::MAX, f32::MAX, f32::MIN, f32::MIN];
    for k in &vis {
        b[0] = b[0].min(k[0]);
        b[1] = b[1].min(k[1]);
        b[2] = b[2].max(k[0]);
        b[3] = b[3].max(k[1]);
    }
    Some((b, vis.iter().map(|k| k[2]).sum::<f32>() / vis.len() as f32))
}

/// Follows the main subject frame by frame: the first frame with anyone picks
/// the largest box weighted by mean confidence, later frames the person whose
/// box centre is nearest the previous pick.
#[derive(Clone, Debug, Default)]
pub struct Tracker {
    prev: Option<[f32; 2]>,
    /// Frames where more than one person was seen.
    pub multi: usize,
}

impl Tracker {
    /// The main subject among one frame's people.
    pub fn pick(&mut self, people: Vec<Person>) -> Option<Person> {
        let cands: Vec<(Person, [f32; 4], f32)> = people
            .into_iter()
            .filter_map(|p| bbox(&p).map(|(b, c)| (p, b, c)))
            .collect();
        if cands.len() > 1 {
            self.multi += 1;
        }
        let score = |b: &[f32; 4], c: f32| (b[2] - b[0]).max(1.0) * (b[3] - b[1]).max(1.0) * c;
        let pick = match self.prev {
            None => cands
                .into_iter()
                .max_by(|a, b| score(&a.1, a.2).total_cmp(&score(&b.1, b.2))),
            Some(pc) => cands.into_iter().min_by(|a, b| {
                let d = |x: &[f32; 4]| {
                    ((x[0] + x[2]) * 0.5 - pc[0]).powi(2) + ((x[1] + x[3]) * 0.5 - pc[1]).powi(2)
                };
                d(&a.1).total_cmp(&d(&b.1))
            }),
        };
        pick.map(|(p, b, _)| {
            self.prev = Some([(b[0] + b[2]) * 0.5, (b[1] + b[3]) * 0.5]);
            p
        })
    }
}

/// Follow the main subject through frames of candidate people; also returns
/// the number of frames with several people.
pub fn track_main_person(frames: Vec<Vec<Person>>) -> (Vec<Option<Person>>, usize) {
    let mut t = Tracker::default();
    let out = frames.into_iter().map(|people| t.pick(people)).collect();
    (out, t.multi)
}

/// Tell BODY_25 from BODY_25B: in BODY_25 point 1 is the neck, the midpoint of the
/// shoulders (points 2 and 5); in BODY_25B points 1 and 2 are the eyes.
pub fn guess_body25_variant(people: &[&Person]) -> Format2d {
    let (mut neck_like, mut n) = (0.0f32, 0);
    for p in people {
        if p.len() != 25 || p[1][2] <= 0.0 || p[2][2] <= 0.0 || p[5][2] <= 0.0 {
            continue;
        }
        let mid = [(p[2][0] + p[5][0]) * 0.5, (p[2][1] + p[5][1]) * 0.5];
        let span = ((p[2][0] - p[5][0]).powi(2) + (p[2][1] - p[5][1]).powi(2))
            .sqrt()
            .max(1.0);
        let d = ((p[1][0] - mid[0]).powi(2) + (p[1][1] - mid[1]).powi(2)).sqrt() / span;
        neck_like += (d < 0.25) as u8 as f32;
        n += 1;
    }
    if n > 0 && neck_like / n as f32 > 0.5 {
        Format2d::Body25
    } else {
        Format2d::Body25B
    }
}

fn map_frames(
    path: &Path,
    fmt: Format2d,
    frames: Vec<Option<Person>>,
) -> Result<Vec<Option<[[f32; 3]; J]>>> {
    frames
        .into_iter()
        .enumerate()
        .map(|(i, p)| match p {
            None => Ok(None),
            Some(p) => fmt
                .to_h36m(&p)
                .map(Some)
                .map_err(|e| perr(path, format!("frame {i}"), e.to_string())),
        })
        .collect()
}

/// The people of one OpenPose frame file.
fn openpose_people(f: &Path) -> Result<Vec<Person>> {
    let v = read_json(f)?;
    let people = v.get("people").and_then(|p| p.as_array()).ok_or_else(|| {
        perr(
            f,
            "top level",
            "no `people` array (is this OpenPose output?)",
        )
    })?;
    let mut ps = Vec::new();
    for (k, p) in people.iter().enumerate() {
        let kp = p
            .get("pose_keypoints_2d")
            .ok_or_else(|| perr(f, format!("people[{k}]"), "no `pose_keypoints_2d`"))?;
        let t = triples(f, &format!("people[{k}].pose_keypoints_2d"), kp)?;
        if t.is_empty() {
            continue;
        }
        if t.len() != 25 {
            return Err(perr(
                f,
                format!("people[{k}].pose_keypoints_2d"),
                format!("{} keypoints; BODY_25 and BODY_25B have 25", t.len()),
            ));
        }
        ps.push(t);
    }
    Ok(ps)
}

/// Frame files an OpenPose layout guess looks at (the first ones).
pub const OPENPOSE_SCAN_FILES: usize = 200;

fn open_openpose(dir: &Path) -> Result<ViewStream> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|err| Error::Io {
            path: dir.to_path_buf(),
            err,
        })?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension()
                .is_some_and(|x| x.eq_ignore_ascii_case("json"))
        })
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(Error::Invalid(format!(
            "{}: no .json files (an OpenPose output folder holds one per frame)",
            dir.display()
        )));
    }
    let scan: Vec<Vec<Person>> = files
        .iter()
        .take(OPENPOSE_SCAN_FILES)
        .map(|f| openpose_people(f))
        .collect::<Result<_>>()?;
    let fmt = guess_body25_variant(&scan.iter().flatten().collect::<Vec<_>>());
    let scanned = if files.len() > OPENPOSE_SCAN_FILES {
        format!(" in the first {OPENPOSE_SCAN_FILES}")
    } else {
        String::new()
    };
    let notes = vec![format!(
        "OpenPose {fmt:?} (detected from the keypoint layout{scanned}), {} frame files",
        files.len()
    )];
    Ok(ViewStream {
        source: dir.to_path_buf(),
        format: format!("openpose {fmt:?}"),
        notes,
        n: files.len(),
        pos: 0,
        parsed_multi: 0,
        inner: Inner::OpenPose {
            files,
            fmt,
            tracker: Tracker::default(),
        },
    })
}

/// Read an OpenPose folder (one JSON per frame, sorted by name).
///
/// # Errors
/// On unreadable or malformed files (file, position and expectation named).
pub fn read_openpose(dir: &Path) -> Result<ViewSeq> {
    open_openpose(dir)?.collect()
}

fn csv_columns() -> Vec<String> {
    use crate::data::skeleton::H36M_NAMES;
    std::iter::once("frame".to_string())
        .chain(
            H36M_NAMES
                .iter()
                .flat_map(|n| ["x", "y", "c"].map(|a| format!("{n}_{a}"))),
        )
        .collect()
}

fn csv_header(path: &Path, line_no: usize, header: &str, want: &[String]) -> Result<()> {
    let cols: Vec<&str> = header.split(',').map(str::trim).collect();
    if cols != want.iter().map(String::as_str).collect::<Vec<_>>() {
        return Err(perr(
            path,
            format!("line {}", line_no + 1),
            format!(
                "header must be {},... (52 columns, H36M order)",
                want[..4].join(",")
            ),
        ));
    }
    Ok(())
}

/// One data row: (frame, keypoints); `i` is the 0-based line number.
fn csv_row(path: &Path, i: usize, l: &str, want: &[String]) -> Result<(usize, [[f32; 3]; J])> {
    let v: Vec<&str> = l.split(',').map(str::trim).collect();
    if v.len() != 52 {
        return Err(perr(
            path,
            format!("line {}", i + 1),
            format!("{} columns; expected 52", v.len()),
        ));
    }
    let f: usize = v[0].parse().map_err(|_| {
        perr(
            path,
            format!("line {}", i + 1),
            format!("frame `{}` is not a whole number", v[0]),
        )
    })?;
    if f > 10_000_000 {
        return Err(perr(
            path,
            format!("line {}", i + 1),
            format!("frame {f} is implausibly large"),
        ));
    }
    let mut kp = [[0.0f32; 3]; J];
    for j in 0..J {
        for c in 0..3 {
            let s = v[1 + 3 * j + c];
            let x: f32 = s.parse().map_err(|_| {
                perr(
                    path,
                    format!("line {}", i + 1),
                    format!("`{s}` in column {} is not a number", want[1 + 3 * j + c]),
                )
            })?;
            kp[j][c] = if x.is_finite() { x } else { 0.0 };
        }
        if kp[j][2] <= 0.0 || !kp[j][0].is_finite() {
            kp[j] = [0.0; 3];
        }
    }
    Ok((f, kp))
}

type CsvLines = std::iter::Enumerate<std::io::Lines<std::io::BufReader<std::fs::File>>>;

fn csv_lines(path: &Path) -> Result<CsvLines> {
    use std::io::BufRead;
    let f = std::fs::File::open(path).map_err(|err| Error::Io {
        path: path.to_path_buf(),
        err,
    })?;
    Ok(std::io::BufReader::new(f).lines().enumerate())
}

/// The next non-blank line, with its 0-based number.
fn next_line(path: &Path, lines: &mut CsvLines) -> Result<Option<(usize, String)>> {
    for (i, l) in lines.by_ref() {
        let l = l.map_err(|err| Error::Io {
            path: path.to_path_buf(),
            err,
        })?;
        if !l.trim().is_empty() {
            return Ok(Some((i, l)));
        }
    }
    Ok(None)
}

fn open_csv(path: &Path) -> Result<ViewStream> {
    let want = csv_columns();
    // A first pass checks the header and that frames ascend, and finds the
    // frame count, in constant memory; rows then stream in the second pass.
    let mut lines = csv_lines(path)?;
    let (hl, header) = next_line(path, &mut lines)?.ok_or_else(|| {
        perr(
            path,
            "line 1",
            "empty file; expected a header frame,pelvis_x,pelvis_y,pelvis_c,...",
        )
    })?;
    csv_header(path, hl, &header, &want)?;
    let (mut last, mut ascending) = (None::<usize>, true);
    while let Some((i, l)) = next_line(path, &mut lines)? {
        let (f, _) = csv_row(path, i, &l, &want)?;
        ascending &= last.is_none_or(|p| f > p);
        last = Some(last.map_or(f, |p| p.max(f)));
    }
    let n = last.map_or(0, |f| f + 1);
    let base = ViewStream {
        source: path.to_path_buf(),
        format: "csv (h36m)".into(),
        notes: vec![],
        n,
        pos: 0,
        parsed_multi: 0,
        inner: Inner::Memory(Vec::new()),
    };
    if !ascending {
        // Rows out of order: place them by frame number in memory (a later duplicate wins).
        let mut frames: Vec<Frame2d> = vec![None; n];
        let mut lines = csv_lines(path)?;
        next_line(path, &mut lines)?;
        while let Some((i, l)) = next_line(path, &mut lines)? {
            let (f, kp) = csv_row(path, i, &l, &want)?;
            frames[f] = Some(kp);
        }
        return Ok(ViewStream {
            notes: vec![
                "rows are not in ascending frame order, so this view was read whole".into(),
            ],
            inner: Inner::Memory(frames),
            ..base
        });
    }
    let mut lines = csv_lines(path)?;
    next_line(path, &mut lines)?;
    Ok(ViewStream {
        inner: Inner::Csv {
            lines,
            want,
            row: None,
        },
        ..base
    })
}

/// Read a CSV: `frame, <17 H36M joints> x y confidence` (52 columns, header
/// `frame,pelvis_x,pelvis_y,pelvis_c,...`); rows for missing frames may be absent.
///
/// # Errors
/// On a wrong header, column counts or numbers (line named).
pub fn read_csv(path: &Path) -> Result<ViewSeq> {
    open_csv(path)?.collect()
}

fn format_for_count(path: &Path, n: usize) -> Result<(Format2d, usize)> {
    // COCO-WholeBody (133) starts with the 17 COCO body points.
    Ok(match n {
        17 => (Format2d::Coco17, 17),
        26 => (Format2d::Halpe26, 26),
        133 => (Format2d::Coco17, 17),
        33 => (Format2d::BlazePose33, 33),
        o => return Err(perr(path, "keypoints", format!("{o} keypoints per person; expected 17 (COCO), 26 (Halpe), 133 (COCO-WholeBody) or 33 (BlazePose)"))),
    })
}

fn finish_json(path: &Path, label: &str, frames: Vec<Vec<Person>>) -> Result<ViewSeq> {
    let n = frames.iter().flatten().map(Vec::len).next().unwrap_or(17);
    let (fmt, keep) = format_for_count(path, n)?;
    for (i, f) in frames.iter().enumerate() {
        if let Some(p) = f.iter().find(|p| p.len() != n) {
            return Err(perr(
                path,
                format!("frame {i}"),
                format!("a person with {} keypoints; earlier ones have {n}", p.len()),
            ));
        }
    }
    let frames: Vec<Vec<Person>> = frames
        .into_iter()
        .map(|f| f.into_iter().map(|p| p[..keep].to_vec()).collect())
        .collect();
    let (tracked, multi) = track_main_person(frames);
    let mut notes = vec![format!("{label}, {fmt:?} layout ({n} keypoints)")];
    if multi > 0 {
        notes.push(format!("{multi} frames had several people; the main subject was followed (largest, most confident, then nearest)"));
    }
    Ok(ViewSeq {
        source: path.to_path_buf(),
        format: format!("{label} {fmt:?}"),
        frames: map_frames(path, fmt, tracked)?,
        multi_person_frames: multi,
        notes,
    })
}

/// One MMPose frame object: (frame_id, or its position `i` without one; people).
fn mmpose_frame(path: &Path, i: usize, f: &serde_json::Value) -> Result<(usize, Vec<Person>)> {
    let id = f
        .get("frame_id")
        .and_then(|x| x.as_u64())
        .map_or(i, |x| x as usize);
    let inst = f
        .get("instances")
        .and_then(|x| x.as_array())
        .ok_or_else(|| perr(path, format!("frame {i}"), "no `instances` list"))?;
    let mut ps = Vec::new();
    for (k, p) in inst.iter().enumerate() {
        let pos = format!("frame {i}, instance {k}");
        let kp = p
            .get("keypoints")
            .and_then(|x| x.as_array())
            .ok_or_else(|| perr(path, &pos, "no `keypoints`"))?;
        let sc = p
            .get("keypoint_scores")
            .and_then(|x| x.as_array())
            .ok_or_else(|| perr(path, &pos, "no `keypoint_scores`"))?;
        if kp.len() != sc.len() {
            return Err(perr(
                path,
                &pos,
                format!("{} keypoints but {} scores", kp.len(), sc.len()),
            ));
        }
        let person: Person = kp
            .iter()
            .zip(sc)
            .map(|(xy, s)| {
                let x = xy.get(0).and_then(|a| a.as_f64()).unwrap_or(f64::NAN) as f32;
                let y = xy.get(1).and_then(|a| a.as_f64()).unwrap_or(f64::NAN) as f32;
                let c = s.as_f64().unwrap_or(0.0) as f32;
                if x.is_finite() && y.is_finite() && c.is_finite() {
                    [x, y, c]
                } else {
                    [0.0; 3]
                }
            })
            .collect();
        ps.push(person);
    }
    Ok((id, ps))
}

/// One COCO detection: (image_id, person).
fn coco_detection(path: &Path, i: usize, d: &serde_json::Value) -> Result<(i64, Person)> {
    let id = d
        .get("image_id")
        .and_then(|x| x.as_i64())
        .ok_or_else(|| perr(path, format!("detection {i}"), "no integer `image_id`"))?;
    let kp = d
        .get("keypoints")
        .ok_or_else(|| perr(path, format!("detection {i}"), "no `keypoints`"))?;
    Ok((id, triples(path, &format!("detection {i}.keypoints"), kp)?))
}

/// One MediaPipe frame (null: nobody), pixel scale (sw, sh).
fn mediapipe_frame(
    path: &Path,
    i: usize,
    f: &serde_json::Value,
    sw: f32,
    sh: f32,
) -> Result<Vec<Person>> {
    if f.is_null() {
        return Ok(vec![]);
    }
    let lm = f.get("landmarks").unwrap_or(f).as_array().ok_or_else(|| {
        perr(
            path,
            format!("frame {i}"),
            "expected a list of 33 landmarks",
        )
    })?;
    let p: Person = lm
        .iter()
        .map(|l| {
            let g = |k: &str| l.get(k).and_then(|x| x.as_f64()).unwrap_or(f64::NAN) as f32;
            let (x, y, c) = (g("x") * sw, g("y") * sh, g("visibility"));
            if x.is_finite() && y.is_finite() && c.is_finite() {
                [x, y, c]
            } else {
                [0.0; 3]
            }
        })
        .collect();
    Ok(vec![p])
}

/// MMPose / RTMPose prediction JSON: a list of `{"frame_id", "instances": [{"keypoints": [[x, y]..],
/// "keypoint_scores": [..]}]}` (or an object whose `instance_info` is that list).
///
/// # Errors
/// On malformed content.
pub fn read_mmpose(path: &Path) -> Result<ViewSeq> {
    let v = read_json(path)?;
    let list = v
        .get("instance_info")
        .unwrap_or(&v)
        .as_array()
        .ok_or_else(|| {
            perr(
                path,
                "top level",
                "expected a list of frames (or an object with `instance_info`)",
            )
        })?;
    let mut frames: Vec<(usize, Vec<Person>)> = Vec::new();
    for (i, f) in list.iter().enumerate() {
        frames.push(mmpose_frame(path, i, f)?);
    }
    frames.sort_by_key(|f| f.0);
    let first = frames.first().map_or(0, |f| f.0);
    let mut dense: Vec<Vec<Person>> = Vec::new();
    for (id, ps) in frames {
        let slot = id - first;
        if slot > 10_000_000 {
            return Err(perr(
                path,
                format!("frame_id {id}"),
                "implausibly large frame number",
            ));
        }
        if dense.len() <= slot {
            dense.resize(slot + 1, Vec::new());
        }
        dense[slot] = ps;
    }
    finish_json(path, "mmpose", dense)
}

/// COCO-style keypoint results JSON: a list of `{"image_id", "keypoints": [x, y, v, ...], "score"}`;
/// frames are the image ids in increasing order.
///
/// # Errors
/// On malformed content.
pub fn read_coco(path: &Path) -> Result<ViewSeq> {
    let v = read_json(path)?;
    let list = v
        .as_array()
        .ok_or_else(|| perr(path, "top level", "expected a list of detections"))?;
    let mut by_image: std::collections::BTreeMap<i64, Vec<Person>> = Default::default();
    for (i, d) in list.iter().enumerate() {
        let (id, p) = coco_detection(path, i, d)?;
        by_image.entry(id).or_default().push(p);
    }
    finish_json(path, "coco", by_image.into_values().collect())
}

/// MediaPipe pose landmarks JSON: `{"image_width": W, "image_height": H, "frames": [[{"x", "y",
/// "visibility"} x 33] or null, ...]}` with x, y normalised to [0, 1] as MediaPipe gives them
/// (converted to pixels with W and H; without them, square images are assumed and noted).
///
/// # Errors
/// On malformed content.
pub fn read_mediapipe(path: &Path) -> Result<ViewSeq> {
    let v = read_json(path)?;
    let (w, h) = (
        v.get("image_width").and_then(|x| x.as_f64()),
        v.get("image_height").and_then(|x| x.as_f64()),
    );
    let frames = v
        .get("frames")
        .and_then(|x| x.as_array())
        .ok_or_else(|| perr(path, "top level", "no `frames` list"))?;
    let (sw, sh) = (w.unwrap_or(1000.0) as f32, h.unwrap_or(1000.0) as f32);
    let mut out: Vec<Vec<Person>> = Vec::new();
    for (i, f) in frames.iter().enumerate() {
        out.push(mediapipe_frame(path, i, f, sw, sh)?);
    }
    let mut s = finish_json(path, "mediapipe", out)?;
    if w.is_none() || h.is_none() {
        s.notes.push(
            "no image_width/image_height: square images assumed (aspect ratio matters for lifting)"
                .into(),
        );
    }
    Ok(s)
}

/// One camera's frames, handed out in order.
pub trait FrameSource {
    /// How many frames this source yields.
    fn frames(&self) -> usize;
    /// The next frame; Ok(None) past the end.
    ///
    /// # Errors
    /// When the underlying file turns out malformed.
    fn next_frame(&mut self) -> Result<Option<Frame2d>>;
}

/// A sequence already in memory as a source.
#[derive(Debug)]
pub struct SliceSource<'a> {
    frames: &'a [Frame2d],
    pos: usize,
}

impl<'a> SliceSource<'a> {
    pub fn new(frames: &'a [Frame2d]) -> Self {
        SliceSource { frames, pos: 0 }
    }
}

impl FrameSource for SliceSource<'_> {
    fn frames(&self) -> usize {
        self.frames.len()
    }
    fn next_frame(&mut self) -> Result<Option<Frame2d>> {
        let f = self.frames.get(self.pos).copied();
        self.pos += 1;
        Ok(f)
    }
}

/// A camera's file opened for reading in order: OpenPose folders (a file per
/// frame) and CSV files stream in constant memory; the single-document JSON
/// formats (MMPose, COCO, MediaPipe) are parsed whole when opened.
#[derive(Debug)]
pub struct ViewStream {
    pub source: PathBuf,
    pub format: String,
    pub notes: Vec<String>,
    n: usize,
    pos: usize,
    /// Multi-person frames found when the file was parsed whole.
    parsed_multi: usize,
    inner: Inner,
}

// One value per open view; boxing the larger variants would buy nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Debug)]
enum Inner {
    Memory(Vec<Frame2d>),
    OpenPose {
        files: Vec<PathBuf>,
        fmt: Format2d,
        tracker: Tracker,
    },
    Csv {
        lines: CsvLines,
        want: Vec<String>,
        row: Option<(usize, [[f32; 3]; J])>,
    },
    /// A single-document JSON file parsed incrementally on a reader thread
    /// that sends (frame index, people) in frame order through a bounded channel.
    Json {
        rx: std::sync::mpsc::Receiver<Result<(usize, Vec<Person>)>>,
        pending: Option<(usize, Vec<Person>)>,
        fmt: Format2d,
        keep: usize,
        tracker: Tracker,
    },
}

impl ViewStream {
    /// A view parsed whole (its notes already count the multi-person frames).
    fn from_seq(s: ViewSeq) -> ViewStream {
        ViewStream {
            source: s.source,
            format: s.format,
            notes: s.notes,
            n: s.frames.len(),
            pos: 0,
            parsed_multi: s.multi_person_frames,
            inner: Inner::Memory(s.frames),
        }
    }

    /// Frames so far where several people were seen (the main one was followed).
    pub fn multi_person_frames(&self) -> usize {
        match &self.inner {
            Inner::OpenPose { tracker, .. } | Inner::Json { tracker, .. } => tracker.multi,
            _ => self.parsed_multi,
        }
    }

    /// Read the rest into a [`ViewSeq`].
    ///
    /// # Errors
    /// As [`FrameSource::next_frame`].
    pub fn collect(mut self) -> Result<ViewSeq> {
        let mut frames = Vec::with_capacity(self.n);
        while let Some(f) = self.next_frame()? {
            frames.push(f);
        }
        let multi = self.multi_person_frames();
        let mut notes = std::mem::take(&mut self.notes);
        if multi > 0 && matches!(self.inner, Inner::OpenPose { .. } | Inner::Json { .. }) {
            notes.push(multi_note(multi));
        }
        Ok(ViewSeq {
            source: self.source,
            format: self.format,
            frames,
            multi_person_frames: multi,
            notes,
        })
    }
}

fn multi_note(multi: usize) -> String {
    format!("{multi} frames had several people; the main subject was followed (largest, most confident, then nearest)")
}

impl FrameSource for ViewStream {
    fn frames(&self) -> usize {
        self.n
    }
    fn next_frame(&mut self) -> Result<Option<Frame2d>> {
        if self.pos >= self.n {
            return Ok(None);
        }
        let t = self.pos;
        self.pos += 1;
        let path = self.source.clone();
        Ok(Some(match &mut self.inner {
            Inner::Memory(frames) => frames.get_mut(t).and_then(Option::take),
            Inner::OpenPose {
                files,
                fmt,
                tracker,
            } => {
                let f = &files[t];
                match tracker.pick(openpose_people(f)?) {
                    None => None,
                    Some(p) => Some(
                        fmt.to_h36m(&p)
                            .map_err(|e| perr(f, "people", e.to_string()))?,
                    ),
                }
            }
            Inner::Json {
                rx,
                pending,
                fmt,
                keep,
                tracker,
            } => {
                if pending.is_none() {
                    // A closed channel means the reader finished: no more frames.
                    if let Ok(msg) = rx.recv() {
                        *pending = Some(msg?);
                    }
                }
                match pending {
                    Some((f, _)) if *f == t => {
                        let (_, people) = pending.take().unwrap();
                        let people = people.into_iter().map(|mut p| {
                            p.truncate(*keep);
                            p
                        });
                        match tracker.pick(people.collect()) {
                            None => None,
                            Some(p) => {
                                Some(fmt.to_h36m(&p).map_err(|e| {
                                    perr(&path, format!("frame {t}"), e.to_string())
                                })?)
                            }
                        }
                    }
                    _ => None,
                }
            }
            Inner::Csv { lines, want, row } => {
                if row.is_none() {
                    if let Some((i, l)) = next_line(&path, lines)? {
                        *row = Some(csv_row(&path, i, &l, want)?);
                    }
                }
                match row {
                    Some((f, kp)) if *f == t => {
                        let kp = *kp;
                        *row = None;
                        Some(kp)
                    }
                    _ => None,
                }
            }
        }))
    }
}

/// Open a view with the given (or detected) format for reading in order.
///
/// # Errors
/// On an unreadable start of input or an undetectable format; later
/// problems surface from [`FrameSource::next_frame`].
pub fn open_view(path: &Path, format: FileFormat) -> Result<ViewStream> {
    let fmt = match format {
        FileFormat::Auto => {
            if path.is_dir() {
                FileFormat::OpenPose
            } else if path
                .extension()
                .is_some_and(|x| x.eq_ignore_ascii_case("csv"))
            {
                FileFormat::Csv
            } else if !path.exists() {
                return Err(Error::Io {
                    path: path.to_path_buf(),
                    err: std::io::Error::new(
                        std::io::ErrorKind::NotFound,
                        "no such file or folder",
                    ),
                });
            } else {
                detect_json(path)?
            }
        }
        f => f,
    };
    match fmt {
        FileFormat::OpenPose => open_openpose(path),
        FileFormat::Csv => open_csv(path),
        FileFormat::MmPose => open_json(path, JsonKind::MmPose),
        FileFormat::CocoJson => open_json(path, JsonKind::Coco),
        FileFormat::MediaPipe => open_json(path, JsonKind::MediaPipe),
        FileFormat::Auto => unreachable!(),
    }
}

/// Read a whole view with the given (or detected) format.
///
/// # Errors
/// On unreadable input or an undetectable format.
pub fn read_view(path: &Path, format: FileFormat) -> Result<ViewSeq> {
    open_view(path, format)?.collect()
}

/// The single-document JSON formats.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum JsonKind {
    MmPose,
    Coco,
    MediaPipe,
}

impl JsonKind {
    /// The top-level key holding the frame list when the top level is an object.
    fn key(self) -> &'static str {
        match self {
            JsonKind::MmPose => "instance_info",
            JsonKind::Coco => "",
            JsonKind::MediaPipe => "frames",
        }
    }
    fn label(self) -> &'static str {
        match self {
            JsonKind::MmPose => "mmpose",
            JsonKind::Coco => "coco",
            JsonKind::MediaPipe => "mediapipe",
        }
    }
}

/// Visit each element of the JSON array at the top of `path`, or under the
/// top-level key `key` when the top is an object, parsing the file as it is
/// read: one element is in memory at a time. Returns the object's other
/// top-level entries (MediaPipe's image size), and whether the list was found.
fn json_elements(
    path: &Path,
    key: &str,
    f: &mut dyn FnMut(usize, serde_json::Value) -> Result<()>,
) -> Result<(serde_json::Map<String, serde_json::Value>, bool)> {
    use serde::de::{self, DeserializeSeed, Deserializer, MapAccess, SeqAccess, Visitor};
    struct Elements<'a> {
        f: &'a mut dyn FnMut(usize, serde_json::Value) -> Result<()>,
        stop: &'a mut Option<Error>,
    }
    impl<'de> Visitor<'de> for Elements<'_> {
        type Value = ();
        fn expecting(&self, fm: &mut std::fmt::Formatter) -> std::fmt::Result {
            fm.write_str("a list")
        }
        fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> std::result::Result<(), A::Error> {
            let mut i = 0;
            while let Some(v) = seq.next_element::<serde_json::Value>()? {
                if let Err(e) = (self.f)(i, v) {
                    *self.stop = Some(e);
                    return Err(de::Error::custom("stopped"));
                }
                i += 1;
            }
            Ok(())
        }
    }
    impl<'de> DeserializeSeed<'de> for Elements<'_> {
        type Value = ();
        fn deserialize<D: Deserializer<'de>>(self, d: D) -> std::result::Result<(), D::Error> {
            d.deserialize_seq(self)
        }
    }
    struct Top<'a> {
        key: &'a str,
        f: &'a mut dyn FnMut(usize, serde_json::Value) -> Result<()>,
        stop: &'a mut Option<Error>,
        others: &'a mut serde_json::Map<String, serde_json::Value>,
        found: &'a mut bool,
    }
    impl<'de> Visitor<'de> for Top<'_> {
        type Value = ();
        fn expecting(&self, fm: &mut std::fmt::Formatter) -> std::fmt::Result {
            fm.write_str("a list of frames, or an object holding one")
        }
        fn visit_seq<A: SeqAccess<'de>>(self, seq: A) -> std::result::Result<(), A::Error> {
            *self.found = true;
            Elements {
                f: self.f,
                stop: self.stop,
            }
            .visit_seq(seq)
        }
        fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> std::result::Result<(), A::Error> {
            while let Some(k) = map.next_key::<String>()? {
                if !self.key.is_empty() && k == self.key && !*self.found {
                    *self.found = true;
                    map.next_value_seed(Elements {
                        f: &mut *self.f,
                        stop: &mut *self.stop,
                    })?;
                } else {
                    let v: serde_json::Value = map.next_value()?;
                    self.others.insert(k, v);
                }
            }
            Ok(())
        }
    }
    let file = std::fs::File::open(path).map_err(|err| Error::Io {
        path: path.to_path_buf(),
        err,
    })?;
    if file.metadata().map(|m| m.len() == 0).unwrap_or(false) {
        return Err(perr(path, "line 1", "empty file; expected JSON"));
    }
    let mut de =
        serde_json::Deserializer::from_reader(std::io::BufReader::with_capacity(1 << 16, file));
    let (mut stop, mut others, mut found) = (None, serde_json::Map::new(), false);
    let r = de
        .deserialize_any(Top {
            key,
            f,
            stop: &mut stop,
            others: &mut others,
            found: &mut found,
        })
        .and_then(|_| de.end());
    if let Some(e) = stop {
        return Err(e);
    }
    r.map_err(|e| {
        perr(
            path,
            format!("line {}, column {}", e.line(), e.column()),
            format!("malformed JSON: {e}"),
        )
    })?;
    Ok((others, found))
}

/// Frames of one JSON element, as the reader thread sends them.
struct JsonWalk {
    kind: JsonKind,
    /// MMPose: the first frame_id; COCO: the current image id and its people.
    first_id: Option<usize>,
    coco: Option<(i64, Vec<Person>)>,
    /// Dense index of the next frame and of the last one sent.
    next: usize,
    last_id: Option<i64>,
    ascending: bool,
    scale: (f32, f32),
    keypoints: Option<usize>,
}

impl JsonWalk {
    fn new(kind: JsonKind, scale: (f32, f32)) -> JsonWalk {
        JsonWalk {
            kind,
            first_id: None,
            coco: None,
            next: 0,
            last_id: None,
            ascending: true,
            scale,
            keypoints: None,
        }
    }

    /// Take element `i`; `out` receives finished (dense index, people).
    fn element(
        &mut self,
        path: &Path,
        i: usize,
        v: &serde_json::Value,
        out: &mut dyn FnMut(usize, Vec<Person>) -> Result<()>,
    ) -> Result<()> {
        let check = |ps: &[Person], kp: &mut Option<usize>, pos: String| -> Result<()> {
            for p in ps {
                let n = *kp.get_or_insert(p.len());
                if p.len() != n {
                    return Err(perr(
                        path,
                        &pos,
                        format!("a person with {} keypoints; earlier ones have {n}", p.len()),
                    ));
                }
            }
            Ok(())
        };
        match self.kind {
            JsonKind::MmPose => {
                let (id, ps) = mmpose_frame(path, i, v)?;
                check(&ps, &mut self.keypoints, format!("frame {i}"))?;
                let first = *self.first_id.get_or_insert(id);
                if self.last_id.is_some_and(|l| id as i64 <= l) || id < first {
                    self.ascending = false;
                    return Ok(());
                }
                self.last_id = Some(id as i64);
                let slot = id - first;
                if slot > 10_000_000 {
                    return Err(perr(
                        path,
                        format!("frame_id {id}"),
                        "implausibly large frame number",
                    ));
                }
                self.next = slot + 1;
                out(slot, ps)
            }
            JsonKind::Coco => {
                let (id, p) = coco_detection(path, i, v)?;
                check(
                    std::slice::from_ref(&p),
                    &mut self.keypoints,
                    format!("detection {i}"),
                )?;
                match &mut self.coco {
                    Some((cur, ps)) if *cur == id => {
                        ps.push(p);
                        Ok(())
                    }
                    _ => {
                        if self.last_id.is_some_and(|l| id < l) {
                            self.ascending = false;
                            return Ok(());
                        }
                        self.last_id = Some(id);
                        let prev = self.coco.replace((id, vec![p]));
                        match prev {
                            Some((_, ps)) => {
                                self.next += 1;
                                out(self.next - 1, ps)
                            }
                            None => Ok(()),
                        }
                    }
                }
            }
            JsonKind::MediaPipe => {
                let ps = mediapipe_frame(path, i, v, self.scale.0, self.scale.1)?;
                check(&ps, &mut self.keypoints, format!("frame {i}"))?;
                self.next = i + 1;
                out(i, ps)
            }
        }
    }

    /// End of the list: COCO's last image.
    fn finish(&mut self, out: &mut dyn FnMut(usize, Vec<Person>) -> Result<()>) -> Result<()> {
        if let Some((_, ps)) = self.coco.take() {
            self.next += 1;
            return out(self.next - 1, ps);
        }
        Ok(())
    }
}

/// Open a single-document JSON view: a first pass validates every element and
/// counts the frames in constant memory; a reader thread then streams them.
/// Files not in frame order are read whole instead (noted).
fn open_json(path: &Path, kind: JsonKind) -> Result<ViewStream> {
    let mut walk = JsonWalk::new(kind, (1.0, 1.0));
    let (others, found) = json_elements(path, kind.key(), &mut |i, v| {
        walk.element(path, i, &v, &mut |_, _| Ok(()))
    })?;
    walk.finish(&mut |_, _| Ok(()))?;
    if !found {
        let want = match kind {
            JsonKind::MmPose => "expected a list of frames (or an object with `instance_info`)",
            JsonKind::Coco => "expected a list of detections",
            JsonKind::MediaPipe => "no `frames` list",
        };
        return Err(perr(path, "top level", want));
    }
    let whole = |note: &str| -> Result<ViewStream> {
        let mut s = match kind {
            JsonKind::MmPose => read_mmpose(path)?,
            JsonKind::Coco => read_coco(path)?,
            JsonKind::MediaPipe => read_mediapipe(path)?,
        };
        s.notes.push(note.into());
        Ok(ViewStream::from_seq(s))
    };
    if !walk.ascending {
        return whole("frames are not in increasing order, so this view was read whole");
    }
    let n_kp = walk.keypoints.unwrap_or(17);
    let (fmt, keep) = format_for_count(path, n_kp)?;
    let (w, h) = (
        others.get("image_width").and_then(|x| x.as_f64()),
        others.get("image_height").and_then(|x| x.as_f64()),
    );
    let scale = (w.unwrap_or(1000.0) as f32, h.unwrap_or(1000.0) as f32);
    let frames = walk.next;
    let mut notes = vec![format!(
        "{}, {fmt:?} layout ({n_kp} keypoints), read as a stream",
        kind.label()
    )];
    if kind == JsonKind::MediaPipe && (w.is_none() || h.is_none()) {
        notes.push(
            "no image_width/image_height: square images assumed (aspect ratio matters for lifting)"
                .into(),
        );
    }
    let (tx, rx) = std::sync::mpsc::sync_channel::<Result<(usize, Vec<Person>)>>(256);
    let p = path.to_path_buf();
    std::thread::spawn(move || {
        let mut walk = JsonWalk::new(kind, scale);
        let send = |tx: &std::sync::mpsc::SyncSender<Result<(usize, Vec<Person>)>>,
                    i: usize,
                    ps: Vec<Person>| {
            tx.send(Ok((i, ps)))
                .map_err(|_| Error::Invalid("reader stopped".into()))
        };
        let r = json_elements(&p, kind.key(), &mut |i, v| {
            walk.element(&p, i, &v, &mut |k, ps| send(&tx, k, ps))
        })
        .and_then(|_| walk.finish(&mut |k, ps| send(&tx, k, ps)));
        if let Err(e) = r {
            let _ = tx.send(Err(e));
        }
    });
    Ok(ViewStream {
        source: path.to_path_buf(),
        format: format!("{} {fmt:?}", kind.label()),
        notes,
        n: frames,
        pos: 0,
        parsed_multi: 0,
        inner: Inner::Json {
            rx,
            pending: None,
            fmt,
            keep,
            tracker: Tracker::default(),
        },
    })
}

/// Tell the JSON formats apart by the first of their keys in the file's first
/// MiB (so a huge file is not parsed to find out), else by parsing it.
fn detect_json(path: &Path) -> Result<FileFormat> {
    use std::io::Read;
    let mut head = Vec::new();
    let f = std::fs::File::open(path).map_err(|err| Error::Io {
        path: path.to_path_buf(),
        err,
    })?;
    f.take(1 << 20)
        .read_to_end(&mut head)
        .map_err(|err| Error::Io {
            path: path.to_path_buf(),
            err,
        })?;
    let text = String::from_utf8_lossy(&head);
    let keys = [
        ("\"instance_info\"", Some(FileFormat::MmPose)),
        ("\"instances\"", Some(FileFormat::MmPose)),
        ("\"image_id\"", Some(FileFormat::CocoJson)),
        ("\"frames\"", Some(FileFormat::MediaPipe)),
        ("\"people\"", None),
    ];
    if let Some((_, k)) = keys
        .iter()
        .filter_map(|(k, f)| text.find(k).map(|at| (at, f)))
        .min_by_key(|(at, _)| *at)
    {
        return match k {
            Some(f) => Ok(*f),
            None => Err(Error::Invalid(format!(
                "{}: an OpenPose frame file; pass the folder of frame files as --view",
                path.display()
            ))),
        };
    }
    detect_json_parsed(path)
}

/// Tell the JSON formats apart by their keys, parsing the file.
fn detect_json_parsed(path: &Path) -> Result<FileFormat> {
    let v = read_json(path)?;
    let first = v
        .get("instance_info")
        .unwrap_or(&v)
        .as_array()
        .and_then(|a| a.first())
        .cloned();
    Ok(if v.get("frames").is_some() {
        FileFormat::MediaPipe
    } else if v.get("people").is_some() {
        return Err(Error::Invalid(format!(
            "{}: an OpenPose frame file; pass the folder of frame files as --view",
            path.display()
        )));
    } else if first.as_ref().is_some_and(|f| f.get("instances").is_some()) {
        FileFormat::MmPose
    } else if first.as_ref().is_some_and(|f| f.get("image_id").is_some()) {
        FileFormat::CocoJson
    } else {
        return Err(Error::Invalid(format!("{}: not a keypoint format this reader knows (OpenPose folder, MMPose, COCO results, MediaPipe, CSV); pass --format", path.display())));
    })
}
