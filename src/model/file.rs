//! Any of the three models with its parameters, created from a preset or
//! loaded from a self-describing safetensors file (`arch` plus the config in
//! the metadata), and saved the same way (atomically).

use crate::error::{Error, Result};
use crate::io::tensors::{self, TensorFile};
use crate::model::config::{DstformerConfig, MplConfig, StaTfmConfig};
use crate::model::{Dstformer, Mpl, StaTfm};
use crate::nn::{Builder, ParamStore};
use crate::tensor::Device;
use std::collections::HashMap;
use std::path::Path;

/// One of the models.
// One value per loaded model; boxing the larger variants would buy nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug)]
pub enum AnyModel {
    Dstformer(Dstformer),
    StaTfm(StaTfm),
    Mpl(Mpl),
}

/// A model and its parameters.
#[derive(Clone, Debug)]
pub struct LoadedModel {
    pub model: AnyModel,
    pub store: ParamStore,
}

/// The architectures.
pub const ARCHS: &[&str] = &["dstformer", "sta-tfm", "mpl"];

impl LoadedModel {
    /// A freshly initialised model (initialisation as in the source models).
    ///
    /// # Errors
    /// For an unknown arch or preset.
    pub fn init(arch: &str, preset: &str, device: &Device, seed: u64) -> Result<Self> {
        let mut store = ParamStore::new();
        let mut b = Builder::new(&mut store, device, seed);
        let model = match arch {
            "dstformer" => AnyModel::Dstformer(Dstformer::new(
                &mut b,
                "",
                &DstformerConfig::preset(preset)?,
            )?),
            "sta-tfm" => AnyModel::StaTfm(StaTfm::new(&mut b, &StaTfmConfig::preset(preset)?)?),
            "mpl" => AnyModel::Mpl(Mpl::new(&mut b, &MplConfig::preset(preset)?)?),
            _ => {
                return Err(Error::Invalid(format!(
                    "unknown arch {arch:?} (one of {})",
                    ARCHS.join(", ")
                )))
            }
        };
        Ok(LoadedModel { model, store })
    }

    /// Load a weights file.
    ///
    /// # Errors
    /// When the file cannot be read or parsed, its `arch` is unknown, or its
    /// tensors do not match the config (all mismatches are listed).
    pub fn load(path: &Path, device: &Device) -> Result<Self> {
        let file = tensors::read(path)?;
        Self::from_file(&file, path, device)
    }

    /// Load from bytes already in memory (`name` is used in messages).
    ///
    /// # Errors
    /// As [`LoadedModel::load`].
    pub fn from_bytes(bytes: &[u8], name: &str, device: &Device) -> Result<Self> {
        let path = Path::new(name);
        let file = tensors::parse(path, bytes)?;
        Self::from_file(&file, path, device)
    }

    fn from_file(file: &TensorFile, path: &Path, device: &Device) -> Result<Self> {
        let arch = file.metadata.get("arch").map(String::as_str).unwrap_or("");
        let mut store = ParamStore::new();
        let mut b = Builder::for_loading(&mut store, device);
        let meta_err = |e: Error| Error::Parse {
            path: path.to_path_buf(),
            position: "metadata".into(),
            msg: e.to_string(),
        };
        let model = match arch {
            "dstformer" => AnyModel::Dstformer(Dstformer::new(&mut b, "", &DstformerConfig::from_metadata(&file.metadata, "").map_err(meta_err)?)?),
            "sta-tfm" => AnyModel::StaTfm(StaTfm::new(&mut b, &StaTfmConfig::from_metadata(&file.metadata).map_err(meta_err)?)?),
            "mpl" => AnyModel::Mpl(Mpl::new(&mut b, &MplConfig::from_metadata(&file.metadata).map_err(meta_err)?)?),
            "" => {
                return Err(Error::Parse {
                    path: path.to_path_buf(),
                    position: "metadata".into(),
                    msg: format!("no `arch` entry; expected one of {} (a converted MotionBERT checkpoint needs arch=dstformer, see tools/convert_motionbert.py)", ARCHS.join(", ")),
                })
            }
            other => return Err(Error::Parse { path: path.to_path_buf(), position: "metadata".into(), msg: format!("arch {other:?}; expected one of {}", ARCHS.join(", ")) }),
        };
        if file.metadata.get("checkpoint").map(String::as_str) == Some("true") {
            // A training checkpoint: the optimizer's moments ride along under `optim.`.
            let mut model_only = file.clone();
            model_only.tensors.retain(|k, _| !k.starts_with("optim."));
            store.load(&model_only, path)?;
        } else {
            store.load(file, path)?;
        }
        if let AnyModel::StaTfm(m) = &model {
            m.apply_freezing(&mut store);
        }
        Ok(LoadedModel { model, store })
    }

    /// The architecture name.
    pub fn arch(&self) -> &'static str {
        match self.model {
            AnyModel::Dstformer(_) => "dstformer",
            AnyModel::StaTfm(_) => "sta-tfm",
            AnyModel::Mpl(_) => "mpl",
        }
    }

    /// The metadata written with the weights (arch and config).
    pub fn metadata(&self) -> HashMap<String, String> {
        match &self.model {
            AnyModel::Dstformer(m) => m.cfg.to_metadata(),
            AnyModel::StaTfm(m) => m.cfg.to_metadata(),
            AnyModel::Mpl(m) => m.cfg.to_metadata(),
        }
    }

    /// Save as safetensors (temporary file, then rename), with `extra` metadata added.
    ///
    /// # Errors
    /// When a readback or the write fails.
    pub fn save(&self, path: &Path, extra: &HashMap<String, String>) -> Result<()> {
        let tensors = self.store.export()?;
        let refs: Vec<(String, Vec<usize>, &[f32])> = tensors
            .iter()
            .map(|(n, s, d)| (n.clone(), s.clone(), d.as_slice()))
            .collect();
        let mut meta = self.metadata();
        meta.extend(extra.iter().map(|(k, v)| (k.clone(), v.clone())));
        tensors::write(path, &refs, &meta)
    }
}
