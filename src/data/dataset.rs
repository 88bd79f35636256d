//! Dataset files: windows from the rig, split by clip (or by subject),
//! written as sharded safetensors with a JSON manifest. Every file is written
//! to a temporary name and renamed, and generation is deterministic by seed:
//! the same inputs and seed give byte-identical files.
//!
//! Layout of DATASET/:
//!   dataset.json                  config, clips (name, path, split, frames, notes), shard list
//!   {train,val,test}-NNNNN.safetensors
//! Tensors per shard (N windows): x2d [N,V,T,J,3], x2d_px [N,V,T,J,3], mask [N,V,T],
//! frame_weight [N,T], target [N,T,J,3], target_m [N,T,J,3], cameras [N,V,18],
//! clip [N], start [N] (as f32).

use crate::data::augment::{AugmentConfig, Augmentation};
use crate::data::motion::Motion3d;
use crate::data::rig::{self, RigConfig, Window};
use crate::data::skeleton::J;
use crate::error::{Error, Result};
use crate::io::tensors;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

/// Which part of the data a clip belongs to.
#[derive(
    Clone,
    Copy,
    Debug,
    PartialEq,
    Eq,
    Hash,
    PartialOrd,
    Ord,
    serde::Serialize,
    serde::Deserialize,
    clap::ValueEnum,
)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    Train,
    Val,
    Test,
}

impl Split {
    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Val => "val",
            Split::Test => "test",
        }
    }
}

/// Which clips an evaluation reads: one split, or every clip of the dataset
/// (for a held-out collection that was not meant to be split).
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum,
)]
#[serde(rename_all = "lowercase")]
pub enum SplitChoice {
    Train,
    Val,
    Test,
    /// Every clip, whatever its split (augmented copies excepted: they repeat a clip).
    All,
}

impl SplitChoice {
    /// Whether a clip of `split` is read.
    pub fn includes(self, split: Split) -> bool {
        match self {
            SplitChoice::Train => split == Split::Train,
            SplitChoice::Val => split == Split::Val,
            SplitChoice::Test => split == Split::Test,
            SplitChoice::All => true,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            SplitChoice::All => "all",
            SplitChoice::Train => "train",
            SplitChoice::Val => "val",
            SplitChoice::Test => "test",
        }
    }
}

impl From<Split> for SplitChoice {
    fn from(s: Split) -> SplitChoice {
        match s {
            Split::Train => SplitChoice::Train,
            Split::Val => SplitChoice::Val,
            Split::Test => SplitChoice::Test,
        }
    }
}

/// What a split keeps apart.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum SplitBy {
    /// No subject in two splits (named by `subject_of`): held-out numbers are for people never seen.
    Subject,
    /// Clips shuffled one by one (the paper's split): a subject's other takes may be in training.
    Clip,
}

/// How clips are split.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SplitConfig {
    /// Fraction of clips (or subjects) for test (the paper: 30%).
    pub test: f64,
    /// Fraction of the rest for validation (the paper: 20%).
    pub val: f64,
    /// Split by subject ([`subject_of`]) instead of by clip, so no subject is
    /// seen in training and tested (`synth`'s default; the paper splits by clip).
    pub by_subject: bool,
    pub seed: u64,
}

impl Default for SplitConfig {
    fn default() -> Self {
        SplitConfig {
            test: 0.3,
            val: 0.2,
            by_subject: false,
            seed: 0,
        }
    }
}

/// The subject of a clip, from its name and its reader (`Motion3d::source`):
/// - DeepMimic clips (`source` from the `deepmimic` reader) are one subject,
///   `deepmimic`: every clip is retargeted onto one humanoid, and which
///   CMU/SFU subjects the motion came from is not documented, so no finer
///   split can be shown disjoint;
/// - any other name gives the text before its first `_`: CMU's `02_01`
///   (subject, trial: ASF/AMC and both BVH conversions name takes so) gives
///   `02`, `S1_walking` gives `S1`; a name without `_` is its own subject.
pub fn subject_of(name: &str, source: &str) -> String {
    if source.starts_with("deepmimic") {
        return "deepmimic".into();
    }
    let head = name.split('_').next().unwrap_or(name);
    head.to_string()
}

/// Assign each clip a split by its name alone (subjects by [`subject_of`]
/// with no reader known), deterministically.
pub fn split_clips(names: &[String], cfg: &SplitConfig) -> Vec<Split> {
    let subjects: Vec<String> = names.iter().map(|n| subject_of(n, "")).collect();
    split_keys(names, &subjects, cfg)
}

/// Assign each clip (`names[i]`, of subject `subjects[i]`) a split,
/// deterministically: the clips, or with `cfg.by_subject` the subjects, are
/// shuffled by the seed and the first `test` fraction is test, then `val` of
/// the rest is validation. Clips of one name share a split either way.
pub fn split_keys(names: &[String], subjects: &[String], cfg: &SplitConfig) -> Vec<Split> {
    let keys: Vec<&String> = if cfg.by_subject {
        subjects.iter().collect()
    } else {
        names.iter().collect()
    };
    let mut uniq: Vec<&String> = keys.clone();
    uniq.sort();
    uniq.dedup();
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0x5_9117);
    uniq.shuffle(&mut rng);
    let n = uniq.len();
    let n_test = ((n as f64) * cfg.test).round() as usize;
    let n_val = (((n - n_test) as f64) * cfg.val).round() as usize;
    let of: HashMap<&String, Split> = uniq
        .iter()
        .enumerate()
        .map(|(i, &k)| {
            (
                k,
                if i < n_test {
                    Split::Test
                } else if i < n_test + n_val {
                    Split::Val
                } else {
                    Split::Train
                },
            )
        })
        .collect();
    keys.iter().map(|&k| of[k]).collect()
}

/// How far apart (metres, mean over frames) the pelvis paths of two clips of
/// one name may be for them to count as one take: the ASF/AMC and BVH
/// conversions of a CMU take have the same root channels, so their paths
/// agree to rounding; two different motions are metres apart.
pub const SAME_TAKE_PELVIS_M: f64 = 0.05;

/// Clips that are one take twice (the same name, frame rates within 0.1% (a
/// BVH header's `.0083333` s is 120.0005 Hz), frame counts
/// within 1%, pelvis paths within [`SAME_TAKE_PELVIS_M`]: CMU's subjects 02 and
/// 03 come as ASF/AMC and as MotionBuilder BVH): of each such group the clip in
/// the original format is kept (ASF/AMC, then BVH, then the rest; the first in
/// path order among equals) and the others are dropped, so a take is not
/// weighted twice. Returns the kept clips in their order and one line per
/// dropped clip.
pub fn drop_duplicate_takes(clips: Vec<Motion3d>) -> (Vec<Motion3d>, Vec<String>) {
    let rank = |c: &Motion3d| match c.source.split(',').next().unwrap_or("") {
        "asf/amc" => 0,
        "bvh" => 1,
        _ => 2,
    };
    let same = |a: &Motion3d, b: &Motion3d| {
        let (na, nb) = (a.joints.len(), b.joints.len());
        if a.name != b.name
            || (a.fps - b.fps).abs() > 1e-3 * a.fps
            || na.abs_diff(nb) * 100 > na.max(nb)
        {
            return false;
        }
        let n = na.min(nb).max(1);
        let d: f64 = a
            .joints
            .iter()
            .zip(&b.joints)
            .map(|(p, q)| {
                let (p, q) = (p[0], q[0]);
                (0..3)
                    .map(|k| f64::from(p[k] - q[k]).powi(2))
                    .sum::<f64>()
                    .sqrt()
            })
            .sum();
        d / n as f64 <= SAME_TAKE_PELVIS_M
    };
    let mut drop = vec![false; clips.len()];
    let mut notes = Vec::new();
    for i in 0..clips.len() {
        for k in i + 1..clips.len() {
            if drop[i] || drop[k] || !same(&clips[i], &clips[k]) {
                continue;
            }
            let (keep, gone) = if rank(&clips[k]) < rank(&clips[i]) {
                (k, i)
            } else {
                (i, k)
            };
            drop[gone] = true;
            notes.push(format!(
                "{}: the same take as {}, which is kept",
                clips[gone].path.display(),
                clips[keep].path.display()
            ));
        }
    }
    let kept = clips
        .into_iter()
        .zip(drop)
        .filter_map(|(c, d)| (!d).then_some(c))
        .collect();
    (kept, notes)
}

/// One clip as recorded in the manifest.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct ClipInfo {
    pub name: String,
    pub path: String,
    pub source: String,
    /// [`subject_of`] the clip (empty in manifests written before it was recorded).
    #[serde(default)]
    pub subject: String,
    pub split: Split,
    pub frames: usize,
    pub fps: f64,
    pub windows: usize,
    pub notes: Vec<String>,
    /// For an augmented copy: of which clip, and what was done ([`Augmentation::apply`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub augment: Option<Augmentation>,
}

/// The manifest.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct Manifest {
    pub format: String,
    pub rig: RigConfig,
    pub split: SplitConfig,
    /// How training clips were augmented (none in manifests written before augmentation).
    #[serde(default)]
    pub augment: AugmentConfig,
    /// The clips, then the augmented copies of the training clips.
    pub clips: Vec<ClipInfo>,
    /// Shard file names per split.
    pub shards: BTreeMap<Split, Vec<String>>,
    pub windows: BTreeMap<Split, usize>,
}

/// Windows per shard file.
pub const SHARD: usize = 256;
/// The most memory the windows of one dataset may take while it is written
/// (they are held until the shards are written) or loaded.
pub const MAX_DATASET_BYTES: usize = 8 << 30;

impl SplitConfig {
    /// Fractions in [0, 1].
    ///
    /// # Errors
    /// Naming the fraction.
    pub fn validate(&self) -> Result<()> {
        for (what, v) in [("test", self.test), ("val", self.val)] {
            if !(v.is_finite() && (0.0..=1.0).contains(&v)) {
                return Err(Error::Invalid(format!(
                    "split {what} = {v}: a fraction in [0, 1]"
                )));
            }
        }
        Ok(())
    }
}

/// Generate and write a dataset without augmentation; `progress(done, total)` is called per clip.
///
/// # Errors
/// On rig errors or write failures.
pub fn write(
    out: &Path,
    clips: &[Motion3d],
    rig_cfg: &RigConfig,
    split_cfg: &SplitConfig,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Manifest> {
    write_augmented(
        out,
        clips,
        rig_cfg,
        split_cfg,
        &AugmentConfig::default(),
        progress,
    )
}

/// Generate and write a dataset: the clips, split, then `augment.copies`
/// augmented copies of each training clip (after all the clips, so a clip's
/// windows do not depend on the augmentation); `progress(done, total)` is
/// called per clip or copy.
///
/// # Errors
/// On invalid settings, rig errors or write failures.
pub fn write_augmented(
    out: &Path,
    clips: &[Motion3d],
    rig_cfg: &RigConfig,
    split_cfg: &SplitConfig,
    augment: &AugmentConfig,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Manifest> {
    rig_cfg.validate()?;
    split_cfg.validate()?;
    augment.validate()?;
    std::fs::create_dir_all(out).map_err(|err| Error::Io {
        path: out.to_path_buf(),
        err,
    })?;
    let names: Vec<String> = clips.iter().map(|c| c.name.clone()).collect();
    let subjects: Vec<String> = clips
        .iter()
        .map(|c| subject_of(&c.name, &c.source))
        .collect();
    let splits = split_keys(&names, &subjects, split_cfg);
    let mut per_split: BTreeMap<Split, Vec<Window>> = BTreeMap::new();
    let mut infos = Vec::new();
    let mut held = 0usize;
    // The clips, then the copies of the training clips: (source index, augmentation).
    let copies: Vec<Augmentation> = (0..clips.len())
        .filter(|&i| splits[i] == Split::Train)
        .flat_map(|i| (0..augment.copies).map(move |k| augment.draw(i, k)))
        .collect();
    let total = clips.len() + copies.len();
    let jobs = (0..clips.len())
        .map(|i| (i, None))
        .chain(copies.into_iter().map(|a| (a.of, Some(a))));
    for (i, (src, aug)) in jobs.enumerate() {
        let c = match &aug {
            Some(a) => a.apply(&clips[src])?,
            None => clips[src].clone(),
        };
        let c = crate::data::motion::resample(&c, rig_cfg.fps)?;
        let n_ws = rig::window_starts(c.joints.len(), rig_cfg.window, rig_cfg.stride).len();
        held = held.saturating_add(n_ws.saturating_mul(rig_cfg.window_bytes()));
        if held > MAX_DATASET_BYTES {
            return Err(Error::Invalid(format!(
                "{}: the windows so far need {} MiB (windows of {} bytes, {} views x {} frames); a dataset may hold at most {} MiB: raise --stride, lower --views or --window, or use fewer clips",
                c.name,
                held >> 20,
                rig_cfg.window_bytes(),
                rig_cfg.views,
                rig_cfg.window,
                MAX_DATASET_BYTES >> 20
            )));
        }
        let ws = rig::clip_windows(rig_cfg, &c, i)?;
        infos.push(ClipInfo {
            name: c.name.clone(),
            path: c.path.display().to_string(),
            source: c.source.clone(),
            subject: subjects[src].clone(),
            split: splits[src],
            frames: c.joints.len(),
            fps: c.fps,
            windows: ws.len(),
            notes: c.notes.clone(),
            augment: aug,
        });
        per_split.entry(splits[src]).or_default().extend(ws);
        progress(i + 1, total);
    }
    let mut shards = BTreeMap::new();
    let mut windows = BTreeMap::new();
    for split in [Split::Train, Split::Val, Split::Test] {
        let ws = per_split.remove(&split).unwrap_or_default();
        windows.insert(split, ws.len());
        let mut files = Vec::new();
        for (k, chunk) in ws.chunks(SHARD).enumerate() {
            let name = format!("{}-{k:05}.safetensors", split.name());
            write_shard(&out.join(&name), chunk, rig_cfg)?;
            files.push(name);
        }
        shards.insert(split, files);
    }
    let m = Manifest {
        format: "sta-tfm-dataset-1".into(),
        rig: rig_cfg.clone(),
        split: split_cfg.clone(),
        augment: augment.clone(),
        clips: infos,
        shards,
        windows,
    };
    let json = serde_json::to_string_pretty(&m).map_err(|e| Error::Invalid(e.to_string()))?;
    crate::io::write_atomic(&out.join("dataset.json"), json.as_bytes())?;
    Ok(m)
}

fn write_shard(path: &Path, ws: &[Window], cfg: &RigConfig) -> Result<()> {
    let (n, v, t) = (ws.len(), cfg.views, cfg.window);
    let cat = |f: &dyn Fn(&Window) -> &[f32]| {
        ws.iter()
            .flat_map(|w| f(w).iter().copied())
            .collect::<Vec<f32>>()
    };
    let tensors: Vec<(String, Vec<usize>, Vec<f32>)> = vec![
        ("x2d".into(), vec![n, v, t, J, 3], cat(&|w| &w.x2d)),
        ("x2d_px".into(), vec![n, v, t, J, 3], cat(&|w| &w.x2d_px)),
        ("mask".into(), vec![n, v, t], cat(&|w| &w.mask)),
        ("frame_weight".into(), vec![n, t], cat(&|w| &w.frame_weight)),
        ("target".into(), vec![n, t, J, 3], cat(&|w| &w.target)),
        ("target_m".into(), vec![n, t, J, 3], cat(&|w| &w.target_m)),
        ("cameras".into(), vec![n, v, 18], cat(&|w| &w.cameras)),
        (
            "clip".into(),
            vec![n],
            ws.iter().map(|w| w.clip as f32).collect(),
        ),
        (
            "start".into(),
            vec![n],
            ws.iter().map(|w| w.start as f32).collect(),
        ),
    ];
    let refs: Vec<(String, Vec<usize>, &[f32])> = tensors
        .iter()
        .map(|(a, b, c)| (a.clone(), b.clone(), c.as_slice()))
        .collect();
    let meta = HashMap::from([("format".to_string(), "sta-tfm-dataset-1".to_string())]);
    tensors::write(path, &refs, &meta)
}

/// An opened dataset.
#[derive(Clone, Debug)]
pub struct Dataset {
    pub dir: PathBuf,
    pub manifest: Manifest,
}

impl Dataset {
    /// Open DATASET/dataset.json.
    ///
    /// # Errors
    /// When the manifest is missing or malformed.
    pub fn open(dir: &Path) -> Result<Dataset> {
        let p = dir.join("dataset.json");
        let text = std::fs::read_to_string(&p).map_err(|err| Error::Io {
            path: p.clone(),
            err,
        })?;
        let manifest: Manifest = serde_json::from_str(&text).map_err(|e| Error::Parse {
            path: p.clone(),
            position: format!("line {}", e.line()),
            msg: e.to_string(),
        })?;
        let invalid = |position: &str, e: Error| Error::Parse {
            path: p.clone(),
            position: position.into(),
            msg: e.to_string(),
        };
        manifest.rig.validate().map_err(|e| invalid("rig", e))?;
        manifest.split.validate().map_err(|e| invalid("split", e))?;
        manifest
            .augment
            .validate()
            .map_err(|e| invalid("augment", e))?;
        let n_clips = manifest.clips.len();
        for (i, c) in manifest.clips.iter().enumerate() {
            if let Some(a) = &c.augment {
                if a.of >= n_clips || manifest.clips[a.of].augment.is_some() || a.of == i {
                    return Err(invalid(
                        &format!("clips[{i}].augment"),
                        Error::Invalid(format!(
                            "a copy of clip {}, which is not a clip of the manifest ({n_clips})",
                            a.of
                        )),
                    ));
                }
                if !(a.speed.is_finite() && a.speed > 0.0) {
                    return Err(invalid(
                        &format!("clips[{i}].augment"),
                        Error::Invalid(format!("speed {}: a positive factor", a.speed)),
                    ));
                }
            }
        }
        for name in manifest.shards.values().flatten() {
            let plain = Path::new(name)
                .file_name()
                .is_some_and(|f| f == name.as_str());
            if !plain || !name.ends_with(".safetensors") {
                return Err(invalid(
                    "shards",
                    Error::Invalid(format!(
                        "{name:?} is not a shard file name in the dataset folder"
                    )),
                ));
            }
        }
        Ok(Dataset {
            dir: dir.to_path_buf(),
            manifest,
        })
    }

    /// Every window of a split, in file order.
    ///
    /// # Errors
    /// When a shard is missing or malformed.
    pub fn load(&self, split: Split) -> Result<Vec<Window>> {
        let cfg = &self.manifest.rig;
        let (v, t) = (cfg.views, cfg.window);
        let mut out = Vec::new();
        for name in self.manifest.shards.get(&split).into_iter().flatten() {
            let path = self.dir.join(name);
            let f = tensors::read(&path)?;
            let get = |k: &str, per: usize| -> Result<&[f32]> {
                let tns = f.tensors.get(k).ok_or_else(|| Error::Parse {
                    path: path.clone(),
                    position: "tensors".into(),
                    msg: format!("no tensor `{k}`"),
                })?;
                if per == 0 || tns.data.len() % per != 0 {
                    return Err(Error::Parse {
                        path: path.clone(),
                        position: format!("tensor {k}"),
                        msg: format!(
                            "shape {:?} is not a whole number of windows of {per}",
                            tns.shape
                        ),
                    });
                }
                Ok(&tns.data)
            };
            let sizes = [
                v * t * J * 3,
                v * t * J * 3,
                v * t,
                t,
                t * J * 3,
                t * J * 3,
                v * 18,
                1,
                1,
            ];
            let keys = [
                "x2d",
                "x2d_px",
                "mask",
                "frame_weight",
                "target",
                "target_m",
                "cameras",
                "clip",
                "start",
            ];
            let data: Vec<&[f32]> = keys
                .iter()
                .zip(sizes)
                .map(|(k, s)| get(k, s))
                .collect::<Result<_>>()?;
            let n = data[7].len();
            let held = (out.len() + n).saturating_mul(cfg.window_bytes());
            if held > MAX_DATASET_BYTES {
                return Err(Error::Parse {
                    path: path.clone(),
                    position: "tensors".into(),
                    msg: format!(
                        "the {} split would take {} MiB in memory; at most {} MiB",
                        split.name(),
                        held >> 20,
                        MAX_DATASET_BYTES >> 20
                    ),
                });
            }
            let n_clips = self.manifest.clips.len();
            let whole = |v: f32, below: f64| v >= 0.0 && v.fract() == 0.0 && (v as f64) < below;
            for i in 0..n {
                if !whole(data[7][i], n_clips as f64) || !whole(data[8][i], f64::from(u32::MAX)) {
                    return Err(Error::Parse {
                        path: path.clone(),
                        position: format!("window {i}"),
                        msg: format!(
                            "clip {} / start {}: not a clip of the manifest ({n_clips}) and a frame index",
                            data[7][i], data[8][i]
                        ),
                    });
                }
            }
            for (k, d) in keys.iter().zip(&data) {
                if d.len() / sizes[keys.iter().position(|x| x == k).unwrap()] != n {
                    return Err(Error::Parse {
                        path: path.clone(),
                        position: format!("tensor {k}"),
                        msg: format!("holds a different number of windows than `clip` ({n})"),
                    });
                }
            }
            for i in 0..n {
                let sl = |k: usize| data[k][i * sizes[k]..(i + 1) * sizes[k]].to_vec();
                out.push(Window {
                    x2d: sl(0),
                    x2d_px: sl(1),
                    mask: sl(2),
                    frame_weight: sl(3),
                    target: sl(4),
                    target_m: sl(5),
                    cameras: sl(6),
                    clip: data[7][i] as usize,
                    start: data[8][i] as usize,
                });
            }
        }
        Ok(out)
    }
}
