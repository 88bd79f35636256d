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

/// How clips are split.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SplitConfig {
    /// Fraction of clips (or subjects) for test (the paper: 30%).
    pub test: f64,
    /// Fraction of the rest for validation (the paper: 20%).
    pub val: f64,
    /// Split by subject (the clip name before the first `_`, e.g. `02` of `02_01`) instead of by clip.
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

/// The subject key of a clip name.
pub fn subject_of(name: &str) -> &str {
    name.split('_').next().unwrap_or(name)
}

/// Assign each clip a split, deterministically.
pub fn split_clips(names: &[String], cfg: &SplitConfig) -> Vec<Split> {
    let keys: Vec<String> = names
        .iter()
        .map(|n| {
            if cfg.by_subject {
                subject_of(n).to_string()
            } else {
                n.clone()
            }
        })
        .collect();
    let mut uniq: Vec<String> = keys.clone();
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
        .map(|(i, k)| {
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
    keys.iter().map(|k| of[k]).collect()
}

/// One clip as recorded in the manifest.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct ClipInfo {
    pub name: String,
    pub path: String,
    pub source: String,
    pub split: Split,
    pub frames: usize,
    pub fps: f64,
    pub windows: usize,
    pub notes: Vec<String>,
}

/// The manifest.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct Manifest {
    pub format: String,
    pub rig: RigConfig,
    pub split: SplitConfig,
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

/// Generate and write a dataset; `progress(done, total)` is called per clip.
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
    rig_cfg.validate()?;
    split_cfg.validate()?;
    std::fs::create_dir_all(out).map_err(|err| Error::Io {
        path: out.to_path_buf(),
        err,
    })?;
    let names: Vec<String> = clips.iter().map(|c| c.name.clone()).collect();
    let splits = split_clips(&names, split_cfg);
    let mut per_split: BTreeMap<Split, Vec<Window>> = BTreeMap::new();
    let mut infos = Vec::new();
    let mut held = 0usize;
    for (i, c) in clips.iter().enumerate() {
        let c = crate::data::motion::resample(c, rig_cfg.fps)?;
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
            split: splits[i],
            frames: c.joints.len(),
            fps: c.fps,
            windows: ws.len(),
            notes: c.notes.clone(),
        });
        per_split.entry(splits[i]).or_default().extend(ws);
        progress(i + 1, clips.len());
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
