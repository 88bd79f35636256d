//! `sta-tfm batch CONFIG.toml`: many trials lifted with one model load, each
//! into its own folder, and a summary table at the end. A trial that fails is
//! reported and the others still run.
//!
//! The file (every key but `views` optional; paths relative to the file's folder;
//! the format is documented with an example in `examples/batch.toml`):
//!
//! ```toml
//! out = "batch-out"            # the folder of the trial folders (default: NAME-out beside the file)
//! weights = "my.safetensors"   # the model (default: the shipped one)
//!
//! [defaults]                   # options of every trial, the names of `infer`'s flags
//! fps = 60
//! height = 1.75
//! output = "poses.trc"         # the pose file in each trial folder (default: poses.trc)
//!
//! [[trial]]
//! name = "walk"                # the trial's folder under `out` (default: trial-N)
//! views = ["walk/cam01", "walk/cam02"]
//! height = 1.82                # any option of [defaults], for this trial only
//! ```

use crate::error::{Error, Result};
use crate::infer::source::{FileFormat, ImageSize, KeypointSet};
use crate::infer::{output, post, source, InferReport, InferRequest, Model};
use std::fmt::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// One `[[trial]]` or the `[defaults]` table: `infer`'s options by their flag
/// names (`fill_gaps` for `--fill-gaps`), each optional.
#[derive(Clone, Debug, Default, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrialEntry {
    /// The trial's folder name under `out` (trials only).
    pub name: Option<String>,
    /// One 2D keypoint source per camera, in their order around the subject (trials only).
    pub views: Option<Vec<PathBuf>>,
    /// The pose file's name inside the trial folder (its extension picks the format).
    pub output: Option<String>,
    pub format: Option<String>,
    pub keypoints: Option<String>,
    pub image_size: Option<String>,
    pub fps: Option<f64>,
    pub height: Option<f32>,
    pub angles: Option<bool>,
    pub markers: Option<String>,
    pub filter: Option<String>,
    pub fill_gaps: Option<usize>,
    /// A picture's file name inside the trial folder (.gif or .png).
    pub render: Option<String>,
}

/// The whole file.
#[derive(Clone, Debug, Default, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BatchFile {
    pub out: Option<PathBuf>,
    pub weights: Option<PathBuf>,
    #[serde(default)]
    pub defaults: TrialEntry,
    #[serde(default, rename = "trial")]
    pub trials: Vec<TrialEntry>,
}

/// A checked batch: every trial's request, paths resolved.
#[derive(Clone, Debug)]
pub struct Batch {
    /// The folder of the trial folders.
    pub out: PathBuf,
    pub weights: Option<PathBuf>,
    /// (name, request) per trial, in the file's order.
    pub trials: Vec<(String, InferRequest)>,
}

/// The pose file of a trial when none is named.
pub const DEFAULT_OUTPUT: &str = "poses.trc";

impl Batch {
    /// Read and check a batch file: every trial's options are parsed here, so a
    /// typo fails before any trial runs.
    ///
    /// # Errors
    /// When the file cannot be read, is not valid TOML, has unknown keys, or a
    /// value is invalid; the message names the file, the trial and the key.
    pub fn read(path: &Path) -> Result<Batch> {
        let text = std::fs::read_to_string(path).map_err(|err| Error::Io {
            path: path.to_path_buf(),
            err,
        })?;
        Self::parse(&text, path)
    }

    /// [`Batch::read`] on text already read from `path`.
    ///
    /// # Errors
    /// As [`Batch::read`].
    pub fn parse(text: &str, path: &Path) -> Result<Batch> {
        let file: BatchFile = toml::from_str(text).map_err(|e| {
            let position = e
                .span()
                .map(|s| {
                    let line = text[..s.start.min(text.len())].matches('\n').count() + 1;
                    format!("line {line}")
                })
                .unwrap_or_else(|| "file".into());
            Error::Parse {
                path: path.to_path_buf(),
                position,
                msg: e.message().to_string(),
            }
        })?;
        let base = path.parent().unwrap_or(Path::new("."));
        let bad = |position: String, msg: String| Error::Parse {
            path: path.to_path_buf(),
            position,
            msg,
        };
        if file.defaults.name.is_some() || file.defaults.views.is_some() {
            return Err(bad(
                "[defaults]".into(),
                "`name` and `views` belong to a [[trial]], not to [defaults]".into(),
            ));
        }
        if file.trials.is_empty() {
            return Err(bad(
                "file".into(),
                "no [[trial]] tables: each trial needs at least `views = [...]`".into(),
            ));
        }
        let out = match &file.out {
            Some(o) => base.join(o),
            None => {
                let stem = path.file_stem().and_then(|s| s.to_str()).unwrap_or("batch");
                base.join(format!("{stem}-out"))
            }
        };
        let mut trials: Vec<(String, InferRequest)> = Vec::new();
        for (i, t) in file.trials.iter().enumerate() {
            let name = t.name.clone().unwrap_or_else(|| format!("trial-{}", i + 1));
            let at = format!("[[trial]] {} ({name})", i + 1);
            if name.is_empty()
                || name == "."
                || name == ".."
                || name.contains(['/', '\\'])
                || name.chars().any(char::is_control)
            {
                return Err(bad(
                    at,
                    format!("name {name:?}: a folder name (no slashes, not . or ..)"),
                ));
            }
            if trials.iter().any(|(n, _)| *n == name) {
                return Err(bad(
                    at,
                    format!("name {name:?} is used by an earlier trial"),
                ));
            }
            if t.views.as_ref().is_none_or(|v| v.is_empty()) {
                return Err(bad(at, "`views = [...]` is missing or empty".into()));
            }
            let req =
                merge(&file.defaults, t, base, &out.join(&name)).map_err(|msg| bad(at, msg))?;
            trials.push((name, req));
        }
        Ok(Batch {
            out,
            weights: file.weights.map(|w| base.join(w)),
            trials,
        })
    }

    /// Load the model once and run every trial; a failing trial is recorded
    /// and the rest still run. `on_trial(i, name, result)` is called as each ends.
    ///
    /// # Errors
    /// When the model cannot be loaded or the output folder not created
    /// (failures of single trials are in the results instead).
    pub fn run(
        &self,
        model: &Model,
        on_trial: &mut dyn FnMut(usize, &TrialResult),
    ) -> Result<Vec<TrialResult>> {
        std::fs::create_dir_all(&self.out).map_err(|err| Error::Io {
            path: self.out.clone(),
            err,
        })?;
        let mut results = Vec::new();
        for (i, (name, req)) in self.trials.iter().enumerate() {
            let start = Instant::now();
            let outcome = std::fs::create_dir_all(req.out.parent().unwrap_or(&self.out))
                .map_err(|err| Error::Io {
                    path: req.out.clone(),
                    err,
                })
                .and_then(|()| {
                    // A panic in one trial is that trial's failure, not the batch's.
                    std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                        crate::infer::run_with(req, model)
                    }))
                    .unwrap_or_else(|p| {
                        let what = p
                            .downcast_ref::<String>()
                            .cloned()
                            .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                            .unwrap_or_default();
                        Err(Error::Shape {
                            op: "batch",
                            msg: format!("internal error (panic): {what}"),
                        })
                    })
                });
            let r = TrialResult {
                name: name.clone(),
                out: req.out.clone(),
                seconds: start.elapsed().as_secs_f64(),
                outcome,
            };
            on_trial(i, &r);
            results.push(r);
        }
        Ok(results)
    }
}

/// `defaults` overridden by `trial`, as an `infer` request writing into `dir`.
fn merge(
    d: &TrialEntry,
    t: &TrialEntry,
    base: &Path,
    dir: &Path,
) -> std::result::Result<InferRequest, String> {
    fn pick<T: Clone>(t: &Option<T>, d: &Option<T>) -> Option<T> {
        t.clone().or_else(|| d.clone())
    }
    fn choice<T: clap::ValueEnum>(
        key: &str,
        v: Option<String>,
    ) -> std::result::Result<Option<T>, String> {
        v.map(|s| {
            T::from_str(&s, true).map_err(|_| {
                let names: Vec<String> = T::value_variants()
                    .iter()
                    .filter_map(|x| x.to_possible_value().map(|p| p.get_name().to_string()))
                    .collect();
                format!("{key} = {s:?}: one of {}", names.join(", "))
            })
        })
        .transpose()
    }
    let file_name = |key: &str, v: String| -> std::result::Result<PathBuf, String> {
        let p = Path::new(&v);
        if p.components().count() != 1 || p.file_name().is_none() {
            return Err(format!(
                "{key} = {v:?}: a file name inside the trial folder"
            ));
        }
        Ok(dir.join(p))
    };
    let views: Vec<PathBuf> = t.views.iter().flatten().map(|v| base.join(v)).collect();
    let out = file_name(
        "output",
        pick(&t.output, &d.output).unwrap_or(DEFAULT_OUTPUT.into()),
    )?;
    output::OutFormat::choose(None, &out).map_err(|e| e.to_string())?;
    let format: Option<FileFormat> = choice("format", pick(&t.format, &d.format))?;
    let keypoints: Option<KeypointSet> = choice("keypoints", pick(&t.keypoints, &d.keypoints))?;
    let image_size = pick(&t.image_size, &d.image_size)
        .map(|s| s.parse::<ImageSize>().map_err(|e| e.to_string()))
        .transpose()?;
    let markers: Option<output::Markers> = choice("markers", pick(&t.markers, &d.markers))?;
    let filter = pick(&t.filter, &d.filter)
        .map(|s| s.parse::<post::Filter>().map_err(|e| e.to_string()))
        .transpose()?
        .unwrap_or_default();
    let fps = pick(&t.fps, &d.fps);
    if let Some(f) = fps {
        if !(f.is_finite() && f > 0.0) {
            return Err(format!("fps = {f}: a positive number of frames per second"));
        }
    }
    let height = pick(&t.height, &d.height);
    if let Some(h) = height {
        if !output::HEIGHT_RANGE_M.contains(&h) {
            return Err(format!(
                "height = {h}: a subject height in metres ({} to {})",
                output::HEIGHT_RANGE_M.start(),
                output::HEIGHT_RANGE_M.end()
            ));
        }
    }
    let render = pick(&t.render, &d.render)
        .map(|r| file_name("render", r))
        .transpose()?;
    Ok(InferRequest {
        source: source::Options {
            format: format.unwrap_or(FileFormat::AUTO),
            keypoints,
            image_size,
        },
        height,
        angles: pick(&t.angles, &d.angles).unwrap_or(false),
        render,
        fps,
        markers,
        filter,
        fill_gaps: pick(&t.fill_gaps, &d.fill_gaps).unwrap_or(0),
        ..InferRequest::new(views, out)
    })
}

/// How one trial went.
#[derive(Debug)]
pub struct TrialResult {
    pub name: String,
    /// Its pose file.
    pub out: PathBuf,
    /// Wall time, reading to writing.
    pub seconds: f64,
    pub outcome: Result<InferReport>,
}

impl TrialResult {
    pub fn ok(&self) -> bool {
        self.outcome.is_ok()
    }
}

/// The summary table: trial, frames, views, time, status, output path; then a count.
pub fn summary(results: &[TrialResult]) -> String {
    let rows: Vec<[String; 6]> = results
        .iter()
        .map(|r| {
            let (frames, views, status) = match &r.outcome {
                Ok(rep) => (
                    rep.frames.to_string(),
                    rep.views.to_string(),
                    if rep.warnings.is_empty() {
                        "ok".to_string()
                    } else {
                        format!("ok, {} warnings", rep.warnings.len())
                    },
                ),
                Err(_) => ("-".into(), "-".into(), "FAILED".into()),
            };
            [
                r.name.clone(),
                frames,
                views,
                format!("{:.1} s", r.seconds),
                status,
                r.out.display().to_string(),
            ]
        })
        .collect();
    let head = ["trial", "frames", "views", "time", "status", "output"];
    let mut width = head.map(str::len);
    for row in &rows {
        for (w, c) in width.iter_mut().zip(row) {
            *w = (*w).max(c.chars().count());
        }
    }
    let line = |cells: [&str; 6]| {
        let mut s = String::new();
        for (k, (c, w)) in cells.iter().zip(width).enumerate() {
            // Numbers right-aligned, text left-aligned; the last column unpadded.
            match k {
                1..=3 => {
                    let _ = write!(s, "{c:>w$}  ");
                }
                5 => s.push_str(c),
                _ => {
                    let _ = write!(s, "{c:<w$}  ");
                }
            }
        }
        s.trim_end().to_string() + "\n"
    };
    let mut s = line(head);
    for row in &rows {
        s += &line(row.each_ref().map(String::as_str));
    }
    for r in results {
        if let Err(e) = &r.outcome {
            let _ = writeln!(s, "{}: {e}", r.name);
        }
    }
    let failed = results.iter().filter(|r| !r.ok()).count();
    let _ = writeln!(
        s,
        "{} of {} trials lifted, {failed} failed",
        results.len() - failed,
        results.len()
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Batch> {
        Batch::parse(text, Path::new("/data/session/trials.toml"))
    }

    #[test]
    fn trials_take_the_defaults_and_override_them() {
        let b = parse(
            r#"
            weights = "m.safetensors"
            [defaults]
            fps = 60
            height = 1.7
            angles = true
            filter = "butterworth:6:4"
            [[trial]]
            name = "walk"
            views = ["walk/c1", "walk/c2"]
            [[trial]]
            views = ["/abs/c1"]
            height = 1.9
            output = "p.json"
            markers = "h36m"
            "#,
        )
        .unwrap();
        assert_eq!(b.out, Path::new("/data/session/trials-out"));
        assert_eq!(
            b.weights.as_deref(),
            Some(Path::new("/data/session/m.safetensors"))
        );
        let (n0, r0) = &b.trials[0];
        assert_eq!(n0, "walk");
        assert_eq!(r0.views[0], Path::new("/data/session/walk/c1"));
        assert_eq!(r0.out, Path::new("/data/session/trials-out/walk/poses.trc"));
        assert_eq!(
            (r0.fps, r0.height, r0.angles),
            (Some(60.0), Some(1.7), true)
        );
        assert_eq!(
            r0.filter,
            post::Filter::Butterworth {
                cutoff_hz: 6.0,
                order: 4
            }
        );
        let (n1, r1) = &b.trials[1];
        assert_eq!(n1, "trial-2");
        assert_eq!(r1.views[0], Path::new("/abs/c1"));
        assert_eq!(r1.height, Some(1.9));
        assert_eq!(r1.out, Path::new("/data/session/trials-out/trial-2/p.json"));
        assert_eq!(r1.markers, Some(output::Markers::H36m));
    }

    #[test]
    fn mistakes_are_named_before_anything_runs() {
        for (text, needle) in [
            ("[[trial]]\nviews = [\"a\"]\nheigth = 1.7\n", "heigth"),
            ("[[trial]]\nname = \"a\"\n", "views"),
            ("[defaults]\nfps = 60\n", "no [[trial]]"),
            ("[[trial]]\nviews = [\"a\"]\nmarkers = \"opensim\"\n", "one of pose2sim, h36m"),
            ("[[trial]]\nviews = [\"a\"]\nfps = 0\n", "fps = 0"),
            ("[[trial]]\nviews = [\"a\"]\nheight = 17\n", "height = 17"),
            ("[[trial]]\nviews = [\"a\"]\noutput = \"x/p.trc\"\n", "inside the trial folder"),
            ("[[trial]]\nviews = [\"a\"]\noutput = \"p.txt\"\n", "output format"),
            ("[[trial]]\nname = \"../up\"\nviews = [\"a\"]\n", "folder name"),
            ("[[trial]]\nname = \"a\"\nviews = [\"a\"]\n[[trial]]\nname = \"a\"\nviews = [\"b\"]\n", "earlier trial"),
            ("[[trial]]\nviews = [\"a\"]\nfilter = \"kalman\"\n", "--filter kalman"),
            ("[defaults]\nviews = [\"a\"]\n[[trial]]\nviews = [\"a\"]\n", "[defaults]"),
            ("[[trial]\n", "line 1"),
        ] {
            let e = parse(text).unwrap_err().to_string();
            assert!(
                e.contains("trials.toml") && e.contains(needle),
                "{text:?}: {e}"
            );
        }
    }

    #[test]
    fn the_summary_lines_up_and_counts_failures() {
        let ok = TrialResult {
            name: "walk".into(),
            out: "o/walk/poses.trc".into(),
            seconds: 1.25,
            outcome: Ok(InferReport {
                frames: 100,
                views: 4,
                ..Default::default()
            }),
        };
        let bad = TrialResult {
            name: "a-long-name".into(),
            out: "o/a-long-name/poses.trc".into(),
            seconds: 0.0,
            outcome: Err(Error::Invalid("no frames".into())),
        };
        let s = summary(&[ok, bad]);
        let lines: Vec<&str> = s.lines().collect();
        assert_eq!(
            lines[0].split_whitespace().collect::<Vec<_>>(),
            ["trial", "frames", "views", "time", "status", "output"]
        );
        assert!(
            lines[1].starts_with("walk ")
                && lines[1].contains(" 100 ")
                && lines[1].ends_with("o/walk/poses.trc"),
            "{s}"
        );
        assert!(lines[2].contains("FAILED"), "{s}");
        // Columns line up: the output path starts at the same place in every row.
        let col = |l: &str| l.find("o/").unwrap();
        assert_eq!(col(lines[1]), col(lines[2]));
        assert_eq!(lines[3], "a-long-name: invalid argument: no frames");
        assert_eq!(lines[4], "1 of 2 trials lifted, 1 failed");
    }
}
