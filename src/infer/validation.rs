//! A real-data signal for training (`train --real-val`): calibrated multi-view
//! samples of real 2D keypoints, each triangulated once with its calibration
//! when opened; after every epoch the current model lifts the same 2D and the
//! median over frames of the Procrustes-aligned mean joint distance to the
//! triangulation is logged (the number `compare-triangulation` reports, from
//! the same code in compare.rs). Cost per epoch and sample: one lift of at
//! most `max_frames` frames (the first ones: the lift needs them contiguous)
//! and one alignment per frame; the bundled sample's 100 frames take well
//! under a second on the CPU backend with the small model.
//! Legend: V views, T frames, J = 17 joints.

use crate::data::camera::Camera;
use crate::error::{Error, Result};
use crate::infer::compare::{self, Triangulated};
use crate::infer::lift::{Frame2d, Model};
use crate::infer::source;
use crate::model::batch::TargetYaw;
use crate::model::test_time::TestTime;
use crate::model::{Kind, LoadedModel};
use crate::train::select::EpochCheck;
use std::path::{Path, PathBuf};

/// Frames of a sample lifted per epoch unless told otherwise.
pub const DEFAULT_MAX_FRAMES: usize = 300;

/// Where a sample is: `DIR` (one 2D keypoint folder or file per camera, and
/// the calibration) or `DIR:CALIB` (the calibration named).
#[derive(Clone, Debug, PartialEq)]
pub struct SampleSpec {
    pub dir: PathBuf,
    pub calib: Option<PathBuf>,
}

impl std::str::FromStr for SampleSpec {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<SampleSpec, String> {
        if s.is_empty() {
            return Err("an empty path: DIR or DIR:CALIB".into());
        }
        // A path that exists as given is the folder, colons and all.
        if Path::new(s).exists() {
            return Ok(SampleSpec {
                dir: s.into(),
                calib: None,
            });
        }
        match s.rsplit_once(':') {
            Some((d, c)) if !d.is_empty() && !c.is_empty() => Ok(SampleSpec {
                dir: d.into(),
                calib: Some(c.into()),
            }),
            _ => Ok(SampleSpec {
                dir: s.into(),
                calib: None,
            }),
        }
    }
}

/// One real sample: its 2D per camera and their triangulation.
#[derive(Debug)]
pub struct RealSample {
    /// The folder's name (for logs and the `epochs.csv` column).
    pub name: String,
    /// views: [V][T] the 2D of each camera, the first `max_frames` frames.
    pub views: Vec<Vec<Frame2d>>,
    /// Calibrated triangulation of `views` (all cameras).
    pub triangulated: Triangulated,
    /// The yaw of the models it measures (told by the training run).
    pub target_yaw: TargetYaw,
}

fn io_err(path: &Path, err: std::io::Error) -> Error {
    Error::Io {
        path: path.to_path_buf(),
        err,
    }
}

fn is_calibration(p: &Path) -> bool {
    let n = p
        .file_name()
        .and_then(|n| n.to_str())
        .unwrap_or("")
        .to_lowercase();
    n.ends_with(".qca.txt") || n.ends_with(".toml")
}

/// The calibration of a sample folder: `Calib.toml`, else the one `.toml` or `.qca.txt` in it.
fn find_calibration(dir: &Path, entries: &[PathBuf]) -> Result<PathBuf> {
    let toml = dir.join("Calib.toml");
    if toml.is_file() {
        return Ok(toml);
    }
    let found: Vec<&PathBuf> = entries
        .iter()
        .filter(|p| p.is_file() && is_calibration(p))
        .collect();
    match found.as_slice() {
        [one] => Ok((*one).clone()),
        _ => Err(Error::Invalid(format!(
            "{}: {} calibration files (Calib.toml, *.toml, *.qca.txt) in the folder; name one with {}:CALIB",
            dir.display(),
            found.len(),
            dir.display()
        ))),
    }
}

impl RealSample {
    /// Open a sample: its views are the folder's subfolders and `.json` /
    /// `.csv` files (the calibration aside), in natural order of their names,
    /// which must be the calibration's camera order; each is read as `infer
    /// --view` reads it (`--format auto`), and the first `max_frames` frames
    /// are triangulated with the calibration.
    ///
    /// # Errors
    /// When the folder, a view or the calibration cannot be read, the number of
    /// views differs from the calibration's cameras, or no frame can be
    /// triangulated.
    pub fn open(spec: &SampleSpec, max_frames: usize) -> Result<RealSample> {
        let dir = &spec.dir;
        let mut entries: Vec<PathBuf> = Vec::new();
        for e in std::fs::read_dir(dir).map_err(|e| io_err(dir, e))? {
            entries.push(e.map_err(|e| io_err(dir, e))?.path());
        }
        let calib = match &spec.calib {
            Some(c) => c.clone(),
            None => find_calibration(dir, &entries)?,
        };
        let mut view_paths: Vec<PathBuf> = entries
            .into_iter()
            .filter(|p| {
                let ext = p
                    .extension()
                    .and_then(|e| e.to_str())
                    .unwrap_or("")
                    .to_lowercase();
                p.is_dir() || (p.is_file() && (ext == "json" || ext == "csv") && !is_calibration(p))
            })
            .collect();
        let key = |p: &PathBuf| {
            p.file_name()
                .and_then(|n| n.to_str())
                .unwrap_or("")
                .to_string()
        };
        view_paths.sort_by(|a, b| source::frame::natural_cmp(&key(a), &key(b)));
        let cams: Vec<Camera> = compare::read_calibration(&calib)?;
        if cams.len() != view_paths.len() {
            return Err(Error::Invalid(format!(
                "{}: {} cameras in {} but {} views in the folder ({}); pass DIR:CALIB or a folder of one view per camera",
                dir.display(),
                cams.len(),
                calib.display(),
                view_paths.len(),
                view_paths.iter().map(key).collect::<Vec<_>>().join(", ")
            )));
        }
        let mut views = Vec::with_capacity(view_paths.len());
        for p in &view_paths {
            let mut frames = source::read_view(p, &source::Options::default())?.frames;
            frames.truncate(max_frames.max(1));
            views.push(frames);
        }
        let n = views.iter().map(Vec::len).max().unwrap_or(0);
        let triangulated = compare::triangulate_clip(&cams, &views, n);
        if triangulated.frames.is_empty() {
            return Err(Error::Invalid(format!(
                "{}: no frame of the first {n} has every joint seen by two cameras: nothing to validate against",
                dir.display()
            )));
        }
        let name = dir
            .canonicalize()
            .unwrap_or_else(|_| dir.clone())
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or("real")
            .chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                    c
                } else {
                    '_'
                }
            })
            .collect();
        Ok(RealSample {
            name,
            views,
            triangulated,
            target_yaw: TargetYaw::Anchored,
        })
    }

    /// The bundled sample (examples/data/pose2sim with its Calib.toml), when it is beside the sources.
    ///
    /// # Errors
    /// As [`RealSample::open`].
    pub fn bundled(max_frames: usize) -> Option<Result<RealSample>> {
        let dir = crate::infer::demo_data()?;
        Some(RealSample::open(
            &SampleSpec {
                dir: dir.clone(),
                calib: Some(dir.join("Calib.toml")),
            },
            max_frames,
        ))
    }

    /// The model's median error against the triangulation (mm): the lift of
    /// the first views the model has slots for, against the triangulation
    /// from every camera.
    ///
    /// # Errors
    /// On model errors.
    pub fn median_error_mm(&self, model: &Model) -> Result<f64> {
        let v = self.views.len().min(model.views);
        let lifted = model.lift(&self.views[..v])?;
        Ok(compare::median(compare::aligned_errors_mm(
            &self.triangulated,
            &lifted.poses,
        )))
    }
}

impl EpochCheck for RealSample {
    fn name(&self) -> &str {
        &self.name
    }

    fn set_target_yaw(&mut self, yaw: TargetYaw) {
        self.target_yaw = yaw;
    }

    fn measure(&mut self, model: LoadedModel) -> (LoadedModel, Result<Option<f64>>) {
        // Only models that lift sequences are lifted (not the monocular
        // backbone, not the per-frame MPL).
        let Kind::MultiViewWindow { views, frames } = model.kind() else {
            return (model, Ok(None));
        };
        let m = Model {
            inner: model,
            views,
            window: frames,
            target_yaw: self.target_yaw,
            // Plain, as the synthetic validation beside it.
            test_time: TestTime::Plain,
        };
        let r = self.median_error_mm(&m).map(Some);
        (m.inner, r)
    }
}
