//! 2D keypoint files as people have them, read in order and in bounded memory
//! into one H36M-17 sequence per camera (pixels, with confidence; `None` for
//! frames with nobody).
//!
//! - `frame`: what a source hands out ([`Frame2d`], [`FrameSource`]) and what a
//!   format parser yields ([`Entry`]: a frame key and the people seen there).
//! - `view`: the one reader behind every format (frame order, bounds on frame
//!   numbers, keypoint counts, buffering of entries out of order).
//! - `keypoints`: the keypoint sets and their mapping to H36M-17.
//! - `track`: following the main subject when several people are seen.
//! - `detect`: telling the formats apart for `--format auto`.
//! - `json`: JSON as the tools write it, parsed as it is read.
//! - one file per format family: `openpose`, `mmpose`, `coco` (COCO results
//!   and AlphaPose), `mediapipe`, `csv`.
//!
//! Adding a format: its file (a [`Format`] constant: name, detection rule, an
//! `open` that returns its entries in file order), and its line in the
//! `formats!` registry below (which declares the module and lists it in
//! [`FORMATS`]).

mod detect;
pub mod frame;
mod json;
pub mod keypoints;
pub mod track;
pub mod view;

pub use frame::{Frame2d, FrameSource, Person, SliceSource};
pub use keypoints::KeypointSet;
pub use view::{View, ViewSeq, SPAN_FACTOR, SPAN_SLACK};

use crate::error::{Error, Result};
use frame::Entries;
use std::path::Path;

/// The format registry: one line per format file, naming the [`Format`]
/// constants it defines. A line declares the file's module and puts its
/// formats in [`FORMATS`].
macro_rules! formats {
    ($($module:ident: [$($format:ident),+])*) => {
        $(mod $module;)*

        /// Every format, in the order `--help` lists them and detection reports them.
        const FORMATS: &[&Format] = &[$($(&$module::$format,)+)*];
    };
}

formats! {
    openpose: [FORMAT]
    mmpose: [FOLDER, FILE]
    coco: [FORMAT]
    mediapipe: [FORMAT]
    csv: [FORMAT]
}

/// One input format.
pub(crate) struct Format {
    /// The `--format` value.
    pub name: &'static str,
    pub aliases: &'static [&'static str],
    /// What it reads, for `--help` and for messages.
    pub help: &'static str,
    /// How `--format auto` recognises it.
    pub rule: Rule,
    /// Look at the file (or folder) and say how to read its entries.
    pub open: fn(&Path, &Options) -> Result<Layout>,
}

/// How detection recognises a format.
pub(crate) enum Rule {
    /// A folder of `.json` frame files, the first of which (in name order) this accepts.
    Folder(fn(&serde_json::Value) -> bool),
    /// A file with this extension.
    Extension(&'static str),
    /// A JSON file in which one of these keys is the first, among every
    /// format's keys, to appear in its first MiB.
    Keys(&'static [&'static str]),
}

/// What a format's `open` says about a file.
pub(crate) struct Layout {
    /// Frames, when the layout gives them (a file per frame): no checking pass
    /// over the entries is needed, and entry i (keyed `Number(i)`) is frame i.
    pub frames: Option<usize>,
    /// The keypoint set the format fixes (CSV columns are H36M joints).
    pub fixed: Option<KeypointSet>,
    pub notes: Vec<String>,
    pub warnings: Vec<String>,
    /// The entries in file order; called for the checking pass and again to read.
    pub read: Box<dyn Fn() -> Result<Entries>>,
}

/// How to read the views (`--format`, `--keypoints`, `--image-size`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Options {
    pub format: FileFormat,
    /// The keypoint set, where sizes collide (25: BODY_25 or BODY_25B) or a guess is wrong.
    pub keypoints: Option<KeypointSet>,
    /// Image size, for formats with normalised coordinates that do not state it (MediaPipe).
    pub image_size: Option<ImageSize>,
}

/// An input format for `--format`: `auto` or one of [`FORMATS`].
#[derive(Clone, Copy, Default)]
pub struct FileFormat(Option<&'static Format>);

impl FileFormat {
    /// Detect the format from the file.
    pub const AUTO: FileFormat = FileFormat(None);

    /// The `--format` value.
    pub fn name(&self) -> &'static str {
        self.0.map_or("auto", |f| f.name)
    }

    /// Parse a `--format` value (names and aliases, any case).
    ///
    /// # Errors
    /// For unknown names, listing the known ones.
    pub fn parse(s: &str) -> Result<FileFormat> {
        <FileFormat as clap::ValueEnum>::from_str(s, true).map_err(|_| {
            let names: Vec<&str> = std::iter::once("auto")
                .chain(FORMATS.iter().map(|f| f.name))
                .collect();
            Error::Invalid(format!("--format {s}: {}", names.join(", ")))
        })
    }
}

impl std::fmt::Debug for FileFormat {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl PartialEq for FileFormat {
    fn eq(&self, other: &Self) -> bool {
        self.name() == other.name()
    }
}

impl clap::ValueEnum for FileFormat {
    fn value_variants<'a>() -> &'a [Self] {
        static ALL: std::sync::LazyLock<Vec<FileFormat>> = std::sync::LazyLock::new(|| {
            std::iter::once(FileFormat::AUTO)
                .chain(FORMATS.iter().map(|f| FileFormat(Some(*f))))
                .collect()
        });
        ALL.as_slice()
    }
    fn to_possible_value(&self) -> Option<clap::builder::PossibleValue> {
        let v = clap::builder::PossibleValue::new(self.name());
        Some(match self.0 {
            None => v.help("tell the format from the file"),
            Some(f) => v.aliases(f.aliases.iter().copied()).help(f.help),
        })
    }
}

/// Image width and height in pixels (`--image-size WxH`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ImageSize {
    pub width: u32,
    pub height: u32,
}

/// Largest image side accepted, in pixels.
pub const MAX_IMAGE_SIDE: u32 = 100_000;

impl std::str::FromStr for ImageSize {
    type Err = Error;
    fn from_str(s: &str) -> Result<ImageSize> {
        let bad = || {
            Error::Invalid(format!("image size {s:?}: expected WIDTHxHEIGHT in pixels, e.g. 1920x1080 (1 to {MAX_IMAGE_SIDE} each)"))
        };
        let (w, h) = s.split_once(['x', 'X']).ok_or_else(bad)?;
        let side = |v: &str| {
            v.trim()
                .parse::<u32>()
                .ok()
                .filter(|v| (1..=MAX_IMAGE_SIDE).contains(v))
        };
        Ok(ImageSize {
            width: side(w).ok_or_else(bad)?,
            height: side(h).ok_or_else(bad)?,
        })
    }
}

/// Open a view with the given (or detected) format for reading in order.
///
/// # Errors
/// On an unreadable start of input, an undetectable format, bad frame numbers
/// or keypoint counts; later problems surface from [`FrameSource::next_frame`].
pub fn open_view(path: &Path, opts: &Options) -> Result<View> {
    let format = match opts.format.0 {
        Some(f) => f,
        None => detect::detect(path, FORMATS)?,
    };
    let layout = (format.open)(path, opts)?;
    view::open(path, format.name, layout, opts)
}

/// Read a whole view with the given (or detected) format.
///
/// # Errors
/// As [`open_view`] and [`FrameSource::next_frame`].
pub fn read_view(path: &Path, opts: &Options) -> Result<ViewSeq> {
    open_view(path, opts)?.collect()
}
