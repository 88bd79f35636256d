//! What every 2D source hands out: one H36M-17 frame per camera and time step
//! ([`Frame2d`], through [`FrameSource`]), and what every format parser hands
//! to the shared reader: entries in file order, each a key (which frame) and
//! the people seen there, their keypoints checked for sane values.

use crate::data::skeleton::J;
use crate::error::Result;
use std::cmp::Ordering;
use std::path::PathBuf;

/// One view-frame: (x, y, confidence) per H36M joint in pixels, or None where
/// nobody was seen.
pub type Frame2d = Option<[[f32; 3]; J]>;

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

/// Largest |x| or |y| accepted, in pixels (or normalised units times the image
/// size). Real images are below 2e4 pixels a side; values beyond this are
/// garbage (3e38 from an uninitialised buffer, say) and would overflow the
/// per-frame normalisation, so they are refused rather than lifted.
pub const MAX_COORD: f64 = 1e6;

/// Largest keypoint confidence accepted. Tools give scores in [0, 1] (COCO
/// ground truth uses visibility flags up to 2; heatmap maxima can exceed 1 a
/// little); the confidence is a model input, so absurd ones are refused.
pub const MAX_CONFIDENCE: f64 = 1e3;

/// One keypoint from a file. `None` for any value (JSON null, NaN, a missing
/// field) or a confidence of 0 or less marks a keypoint as not detected, which
/// is how the tools write one; an infinite or absurd value is an error, with
/// what was wrong (the caller adds file and position).
///
/// # Errors
/// As above.
pub fn keypoint(
    j: usize,
    x: Option<f64>,
    y: Option<f64>,
    c: Option<f64>,
) -> std::result::Result<[f32; 3], String> {
    let (Some(x), Some(y), Some(c)) = (x, y, c) else {
        return Ok([0.0; 3]);
    };
    if x.is_nan() || y.is_nan() || c.is_nan() {
        return Ok([0.0; 3]);
    }
    if c.is_infinite() || c > MAX_CONFIDENCE {
        return Err(format!(
            "keypoint {j}: confidence {} is not a score (0 to {MAX_CONFIDENCE} expected)",
            show(c)
        ));
    }
    if c <= 0.0 {
        return Ok([0.0; 3]);
    }
    for (name, v) in [("x", x), ("y", y)] {
        if v.abs() > MAX_COORD {
            return Err(format!(
                "keypoint {j}: {name} = {} is not an image coordinate (|{name}| <= {MAX_COORD:e} pixels expected)",
                show(v)
            ));
        }
    }
    Ok([x as f32, y as f32, c as f32])
}

/// A value for a message: huge ones as 3e38, not 39 digits.
fn show(v: f64) -> String {
    if v.abs() >= 1e6 {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// One person's raw keypoints (x, y, confidence) in a source's keypoint set.
#[derive(Clone, Debug, PartialEq)]
pub struct Person {
    pub keypoints: Vec<[f32; 3]>,
    /// An identity the tool tracked across frames (AlphaPose `idx`, OpenPose
    /// `person_id`, MMPose `track_id`), when it gives one.
    pub id: Option<i64>,
}

/// Which frame an entry belongs to.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum FrameKey {
    /// A frame number: the n-th frame of the video, counted from 0 (frames the
    /// file does not list are frames with nobody).
    Number(u64),
    /// An image identifier; frames are the distinct identifiers in order.
    Image(ImageId),
}

/// An image identifier as the tools write them: COCO's integer ids or
/// AlphaPose's file names ("12.jpg"), ordered naturally (numbers inside names
/// compare by value, so "9.jpg" comes before "10.jpg").
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ImageId {
    Int(i64),
    Name(String),
}

impl ImageId {
    /// The frame number a name stands for: a name whose stem is a number
    /// (AlphaPose names the frames of a video "0.jpg", "1.jpg", ...).
    pub fn frame_number(&self) -> Option<u64> {
        match self {
            ImageId::Int(_) => None,
            ImageId::Name(n) => {
                let stem = n.rsplit_once('.').map_or(n.as_str(), |(s, _)| s);
                (!stem.is_empty() && stem.len() <= 18 && stem.bytes().all(|b| b.is_ascii_digit()))
                    .then(|| stem.parse().ok())
                    .flatten()
            }
        }
    }
}

impl std::fmt::Display for ImageId {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        match self {
            ImageId::Int(i) => write!(f, "{i}"),
            ImageId::Name(n) => write!(f, "{n:?}"),
        }
    }
}

impl Ord for ImageId {
    fn cmp(&self, other: &Self) -> Ordering {
        match (self, other) {
            (ImageId::Int(a), ImageId::Int(b)) => a.cmp(b),
            (ImageId::Int(_), ImageId::Name(_)) => Ordering::Less,
            (ImageId::Name(_), ImageId::Int(_)) => Ordering::Greater,
            (ImageId::Name(a), ImageId::Name(b)) => natural_cmp(a, b),
        }
    }
}

impl PartialOrd for ImageId {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// Natural order: runs of digits compare by value ("f9" < "f10"), the rest by
/// character; ties (leading zeros) fall back to plain order, so the order is total.
pub fn natural_cmp(a: &str, b: &str) -> Ordering {
    let (mut x, mut y) = (a.as_bytes(), b.as_bytes());
    while let (Some(&p), Some(&q)) = (x.first(), y.first()) {
        if p.is_ascii_digit() && q.is_ascii_digit() {
            let run = |s: &[u8]| s.iter().take_while(|c| c.is_ascii_digit()).count();
            let (m, n) = (run(x), run(y));
            let trim = |s: &[u8]| -> usize { s.iter().take_while(|&&c| c == b'0').count() };
            let (dx, dy) = (&x[trim(&x[..m]).min(m)..m], &y[trim(&y[..n]).min(n)..n]);
            let o = dx.len().cmp(&dy.len()).then_with(|| dx.cmp(dy));
            if o != Ordering::Equal {
                return o;
            }
            x = &x[m..];
            y = &y[n..];
        } else {
            if p != q {
                return p.cmp(&q);
            }
            x = &x[1..];
            y = &y[1..];
        }
    }
    x.len().cmp(&y.len()).then_with(|| a.cmp(b))
}

/// What a format parser yields, in file order: the people seen at one key.
/// A format may give one entry per frame (OpenPose, MMPose, MediaPipe) or one
/// per detection (COCO, AlphaPose: entries with the same key are one frame).
#[derive(Clone, Debug)]
pub struct Entry {
    pub key: FrameKey,
    pub people: Vec<Person>,
    /// Where the entry is, for messages ("frame 12", "detection 40", "line 7").
    pub at: String,
    /// The file it came from when the view is a folder of frame files.
    pub file: Option<PathBuf>,
}

/// A format's entries in file order.
pub type Entries = Box<dyn Iterator<Item = Result<Entry>>>;
