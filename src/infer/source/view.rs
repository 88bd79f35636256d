//! The one reader behind every format: it learns which frames a file holds
//! (from its folder listing, or from a checking pass over its entries), checks
//! the frame numbers and keypoint counts, decides the keypoint set, then hands
//! out frames in order as the lifting asks for them, each the main subject's
//! keypoints mapped to H36M-17.
//!
//! Entries that arrive out of frame order (a CSV or MMPose file not sorted by
//! frame, detections of one image scattered through a COCO file) are held
//! until their frame is read: memory grows with the disorder, so a sorted
//! file streams in constant memory and a file in reverse order is held whole.

use crate::error::Result;
use crate::infer::source::frame::{
    Entries, Entry, Frame2d, FrameKey, FrameSource, ImageId, Person,
};
use crate::infer::source::json::perr;
use crate::infer::source::keypoints::{self, KeypointSet, SCAN_FRAMES};
use crate::infer::source::track::Tracker;
use crate::infer::source::{Layout, Options};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Frame numbers may run past the number of frames present by at most this
/// factor, plus [`SPAN_SLACK`]: the frames a file lists are lifted with the
/// gaps between them, so a file with one entry numbered 10,000,000 would
/// otherwise lift ten million empty frames. Detections are usually dense (a
/// frame with nobody may be skipped); a tenth of the frames is sparse already.
pub const SPAN_FACTOR: u64 = 10;

/// Frames allowed past [`SPAN_FACTOR`] times the frames present, so short
/// clips may start late in their video (1000 frames: half a minute at 30 fps).
pub const SPAN_SLACK: u64 = 1000;

/// How the entries' keys become frame indices.
#[derive(Debug)]
enum Slots {
    /// Frame numbers, or image names that are frame numbers: the index is the number.
    Numbers,
    /// Image ids in natural order: the index is the rank.
    Images(Vec<ImageId>),
}

/// Which frames a file holds and how many entries make each.
#[derive(Debug)]
struct Index {
    slots: Slots,
    /// Entries per frame; None: one per frame (a folder of frame files).
    counts: Option<Vec<u32>>,
    frames: usize,
}

impl Index {
    fn slot(&self, key: &FrameKey) -> Option<usize> {
        match (&self.slots, key) {
            (Slots::Numbers, FrameKey::Number(n)) => usize::try_from(*n).ok(),
            (Slots::Numbers, FrameKey::Image(id)) => id.frame_number().map(|n| n as usize),
            (Slots::Images(ids), FrameKey::Image(id)) => ids.binary_search(id).ok(),
            _ => None,
        }
    }
    fn count(&self, t: usize) -> u32 {
        self.counts.as_ref().map_or(1, |c| c[t])
    }
}

/// The keypoint count of a view's people: fixed by the first person seen.
#[derive(Debug, Default)]
struct Sizes {
    first: Option<usize>,
}

impl Sizes {
    /// `set`: the keypoint set already known, and who says so.
    fn check(&mut self, e: &Entry, path: &Path, set: Option<(KeypointSet, &str)>) -> Result<()> {
        for (k, p) in e.people.iter().enumerate() {
            let n = p.keypoints.len();
            let want = set.map(|s| s.0.size()).or(self.first);
            match want {
                Some(w) if w != n => {
                    let msg = match set {
                        Some((s, how)) => format!(
                            "a person with {n} keypoints, but {how} {} ({w} keypoints)",
                            s.name()
                        ),
                        None => format!("a person with {n} keypoints; this view's people have {w}"),
                    };
                    return Err(perr(e.file.as_deref().unwrap_or(path), at(e, k), msg));
                }
                _ => self.first = Some(n),
            }
        }
        Ok(())
    }
}

fn at(e: &Entry, person: usize) -> String {
    if e.at.is_empty() {
        format!("people[{person}]")
    } else {
        format!("{}, person {person}", e.at)
    }
}

/// A camera's file opened for reading in order (see the module notes).
pub struct View {
    pub source: PathBuf,
    /// The format and keypoint set, e.g. "openpose BODY_25B".
    pub format: String,
    /// None while no person has been seen (a view empty in its first frames).
    pub keypoints: Option<KeypointSet>,
    pub notes: Vec<String>,
    /// What was assumed and may be wrong (reported as warnings).
    pub warnings: Vec<String>,
    index: Index,
    pos: usize,
    entries: Entries,
    /// Frames whose entries have begun to arrive: (people, entries received).
    pending: BTreeMap<usize, (Vec<Person>, u32)>,
    sizes: Sizes,
    choice: Choice,
    tracker: Tracker,
}

impl std::fmt::Debug for View {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.debug_struct("View")
            .field("source", &self.source)
            .field("format", &self.format)
            .field("frames", &self.index.frames)
            .field("pos", &self.pos)
            .finish_non_exhaustive()
    }
}

/// How the keypoint set is chosen: `--keypoints`, or the set the format
/// fixes, or the size of the people.
#[derive(Clone, Copy, Debug)]
struct Choice {
    given: Option<KeypointSet>,
    fixed: Option<KeypointSet>,
}

impl Choice {
    /// The set fixed before any person is seen, and who fixes it.
    fn known(&self) -> Option<(KeypointSet, &'static str)> {
        match (self.given, self.fixed) {
            (Some(s), _) => Some((s, "--keypoints says")),
            (None, Some(s)) => Some((s, "this format has")),
            (None, None) => None,
        }
    }

    /// The set for people of `n` keypoints (`sample`: people of the first frames).
    fn decide(
        &self,
        n: usize,
        sample: &[&Person],
        path: &Path,
        at: &str,
    ) -> Result<(KeypointSet, String)> {
        if let Some(s) = self.given.or(self.fixed) {
            if s.size() != n {
                let how = if self.given.is_some() {
                    "--keypoints"
                } else {
                    "this format"
                };
                return Err(perr(
                    path,
                    at,
                    format!(
                        "people with {n} keypoints, but {how} says {} ({} keypoints)",
                        s.name(),
                        s.size()
                    ),
                ));
            }
            let how = if self.given.is_some() {
                " (from --keypoints)"
            } else {
                ""
            };
            return Ok((s, format!("{}{how}", s.name())));
        }
        keypoints::identify(n, sample).ok_or_else(|| {
            perr(
                path,
                at,
                format!(
                    "{n} keypoints per person: not a keypoint set this reader knows ({})",
                    KeypointSet::sizes()
                ),
            )
        })
    }
}

/// Open a view: index its frames, decide its keypoint set, ready to read.
pub(crate) fn open(path: &Path, name: &str, layout: Layout, opts: &Options) -> Result<View> {
    let choice = Choice {
        given: opts.keypoints,
        fixed: layout.fixed,
    };
    let mut sizes = Sizes::default();
    let mut sample: Vec<Person> = Vec::new();
    let mut first_at: Option<(PathBuf, String)> = None;
    let mut note =
        |e: &Entry, sizes: &mut Sizes, sample: &mut Vec<Person>, seen: usize| -> Result<()> {
            sizes.check(e, path, choice.known())?;
            if first_at.is_none() && !e.people.is_empty() {
                first_at = Some((
                    e.file.clone().unwrap_or_else(|| path.to_path_buf()),
                    at(e, 0),
                ));
            }
            if seen < SCAN_FRAMES {
                sample.extend(e.people.iter().cloned());
            }
            Ok(())
        };
    let mut notes = layout.notes;
    let index = match layout.frames {
        Some(n) => {
            for (i, e) in (layout.read)()?.take(SCAN_FRAMES).enumerate() {
                note(&e?, &mut sizes, &mut sample, i)?;
            }
            Index {
                slots: Slots::Numbers,
                counts: None,
                frames: n,
            }
        }
        None => {
            let mut scan = Scan::default();
            for (i, e) in (layout.read)()?.enumerate() {
                let e = e?;
                note(&e, &mut sizes, &mut sample, i)?;
                scan.add(&e, path)?;
            }
            let (index, in_order) = scan.finish(path)?;
            if !in_order {
                notes.push(
                    "entries are not in frame order: each is held in memory until its frame is read"
                        .into(),
                );
            }
            index
        }
    };
    let keypoints = match (sizes.first, &first_at) {
        (Some(n), Some((file, pos))) => {
            let refs: Vec<&Person> = sample.iter().collect();
            let (set, how) = choice.decide(n, &refs, file, pos)?;
            notes.insert(0, format!("{name}: {how}"));
            Some(set)
        }
        _ => {
            notes.insert(
                0,
                format!(
                    "{name}: nobody in the first {} frames",
                    SCAN_FRAMES.min(index.frames)
                ),
            );
            choice.given.or(choice.fixed)
        }
    };
    let format = match keypoints {
        Some(s) => format!("{name} {}", s.name()),
        None => name.to_string(),
    };
    Ok(View {
        source: path.to_path_buf(),
        format,
        keypoints,
        notes,
        warnings: layout.warnings,
        index,
        pos: 0,
        entries: (layout.read)()?,
        pending: BTreeMap::new(),
        sizes,
        choice,
        tracker: Tracker::default(),
    })
}

/// The checking pass over a file's entries: which keys it holds, how many
/// entries each, in file order or not.
#[derive(Default)]
struct Scan {
    numbers: BTreeMap<u64, u32>,
    /// The largest frame number and where it is.
    max: Option<(u64, String)>,
    images: BTreeMap<ImageId, u32>,
    last: Option<FrameKey>,
    in_order: bool,
    started: bool,
}

impl Scan {
    fn add(&mut self, e: &Entry, path: &Path) -> Result<()> {
        if !self.started {
            self.started = true;
            self.in_order = true;
        }
        let seen = match &e.key {
            FrameKey::Number(n) => {
                if !self.images.is_empty() {
                    return Err(perr(
                        path,
                        &e.at,
                        "frame numbers after image ids: a file uses one or the other",
                    ));
                }
                if self.max.as_ref().is_none_or(|m| *n > m.0) {
                    self.max = Some((*n, e.at.clone()));
                }
                let c = self.numbers.entry(*n).or_insert(0);
                *c += 1;
                *c > 1
            }
            FrameKey::Image(id) => {
                if !self.numbers.is_empty() {
                    return Err(perr(
                        path,
                        &e.at,
                        "image ids after frame numbers: a file uses one or the other",
                    ));
                }
                let c = self.images.entry(id.clone()).or_insert(0);
                *c += 1;
                *c > 1
            }
        };
        let order = |a: &FrameKey, b: &FrameKey| match (a, b) {
            (FrameKey::Number(x), FrameKey::Number(y)) => x.cmp(y),
            (FrameKey::Image(x), FrameKey::Image(y)) => x.cmp(y),
            _ => std::cmp::Ordering::Equal,
        };
        if let Some(l) = &self.last {
            let o = order(&e.key, l);
            // Ascending, and the entries of one frame side by side.
            if o.is_lt() || (o.is_gt() && seen) {
                self.in_order = false;
            }
        }
        self.last = Some(e.key.clone());
        Ok(())
    }

    fn finish(mut self, path: &Path) -> Result<(Index, bool)> {
        // Image names that are all frame numbers ("0.jpg", "1.jpg", ... as
        // AlphaPose names video frames) keep their frames in place, so frames
        // where nobody was detected (which AlphaPose leaves out) stay empty.
        if !self.images.is_empty() && self.images.keys().all(|id| id.frame_number().is_some()) {
            for (id, c) in std::mem::take(&mut self.images) {
                let n = id.frame_number().unwrap_or(0);
                if self.max.as_ref().is_none_or(|m| n > m.0) {
                    self.max = Some((n, format!("image {id}")));
                }
                if self.numbers.insert(n, c).is_some() {
                    return Err(perr(
                        path,
                        format!("image {id}"),
                        "two image names stand for this frame number",
                    ));
                }
            }
        }
        let index = if !self.images.is_empty() {
            let (ids, counts): (Vec<ImageId>, Vec<u32>) = self.images.into_iter().unzip();
            Index {
                frames: ids.len(),
                slots: Slots::Images(ids),
                counts: Some(counts),
            }
        } else {
            let present = self.numbers.len() as u64;
            let span = match self.max {
                None => 0,
                Some((last, where_)) => {
                    let limit = SPAN_FACTOR
                        .saturating_mul(present)
                        .saturating_add(SPAN_SLACK);
                    if last >= limit {
                        return Err(perr(path, &where_, format!(
                            "frame number {last}, but the file holds {present} frames: frame numbers may reach at most \
                             {SPAN_FACTOR} times the frames present plus {SPAN_SLACK} ({limit} here)"
                        )));
                    }
                    last + 1
                }
            };
            let mut counts = vec![0u32; span as usize];
            for (n, c) in self.numbers {
                counts[n as usize] = c;
            }
            Index {
                frames: counts.len(),
                slots: Slots::Numbers,
                counts: Some(counts),
            }
        };
        Ok((index, self.in_order || !self.started))
    }
}

impl View {
    /// Frames so far where several people were seen (the main one was followed).
    pub fn multi_person_frames(&self) -> usize {
        self.tracker.multi
    }

    /// Read the rest into a [`ViewSeq`].
    ///
    /// # Errors
    /// As [`FrameSource::next_frame`].
    pub fn collect(mut self) -> Result<ViewSeq> {
        let mut frames = Vec::with_capacity(self.index.frames);
        while let Some(f) = self.next_frame()? {
            frames.push(f);
        }
        let multi = self.multi_person_frames();
        if multi > 0 {
            self.notes.push(multi_note(multi));
        }
        Ok(ViewSeq {
            source: self.source,
            format: self.format,
            frames,
            multi_person_frames: multi,
            notes: self.notes,
            warnings: self.warnings,
        })
    }

    /// Take the next entry into the pending frames.
    fn pull(&mut self, t: usize) -> Result<()> {
        let e = match self.entries.next() {
            Some(e) => e?,
            None => {
                return Err(perr(
                    &self.source,
                    format!("frame {t}"),
                    "the file ended before this frame (was it changed while being read?)",
                ))
            }
        };
        let path = e.file.clone().unwrap_or_else(|| self.source.clone());
        let slot = self.index.slot(&e.key).filter(|&s| s >= t).ok_or_else(|| {
            perr(&path, &e.at, "an entry the checking pass did not see here (was the file changed while being read?)")
        })?;
        let known = self.keypoints.map(|k| (k, "this view's keypoint set is"));
        self.sizes
            .check(&e, &self.source, self.choice.known().or(known))?;
        if self.keypoints.is_none() && !e.people.is_empty() {
            let n = e.people[0].keypoints.len();
            let refs: Vec<&Person> = e.people.iter().collect();
            let (set, how) = self.choice.decide(n, &refs, &path, &at(&e, 0))?;
            self.notes.push(format!(
                "keypoints: {how}, from the first frame with someone"
            ));
            self.format = format!("{} {}", self.format, set.name());
            self.keypoints = Some(set);
        }
        let p = self.pending.entry(slot).or_default();
        p.0.extend(e.people);
        p.1 += 1;
        Ok(())
    }
}

impl FrameSource for View {
    fn frames(&self) -> usize {
        self.index.frames
    }
    fn next_frame(&mut self) -> Result<Option<Frame2d>> {
        if self.pos >= self.index.frames {
            return Ok(None);
        }
        let t = self.pos;
        self.pos += 1;
        let need = self.index.count(t);
        if need == 0 {
            return Ok(Some(None));
        }
        while self.pending.get(&t).is_none_or(|p| p.1 < need) {
            self.pull(t)?;
        }
        let (people, _) = self.pending.remove(&t).unwrap_or_default();
        let set = self.keypoints;
        Ok(Some(
            self.tracker
                .pick(people)
                .and_then(|p| set.map(|s| s.to_h36m(&p.keypoints))),
        ))
    }
}

/// A whole view read into memory.
#[derive(Clone, Debug)]
pub struct ViewSeq {
    pub source: PathBuf,
    pub format: String,
    /// frames: [T] of Option<[J] (x, y, confidence)> in pixels.
    pub frames: Vec<Frame2d>,
    /// Frames where more than one person was seen (the main one was picked).
    pub multi_person_frames: usize,
    pub notes: Vec<String>,
    pub warnings: Vec<String>,
}

/// The note for views where several people were seen.
pub fn multi_note(multi: usize) -> String {
    format!("{multi} frames had several people; the main subject was followed (largest, most confident, then nearest)")
}
