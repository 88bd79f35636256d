//! A model with its parameters, created from a preset or loaded from a
//! self-describing safetensors file (`arch` plus the config in the metadata),
//! and saved the same way (atomically).

use crate::error::{Error, Result};
use crate::io::tensors::{self, TensorFile};
use crate::model::config::{max_params, MAX_PARAMS_ENV};
use crate::model::interface::{Kind, Meta, PoseModel, TrainSetup};
use crate::model::registry::{self, archs};
use crate::nn::params::check_shapes;
use crate::nn::{Builder, ParamStore};
use crate::tensor::Device;
use std::collections::HashMap;
use std::path::Path;

/// A model and its parameters.
#[derive(Clone, Debug)]
pub struct LoadedModel {
    pub model: Box<dyn PoseModel>,
    pub store: ParamStore,
}

/// Metadata key under which a file that carries more than a model (a training
/// checkpoint) names the prefix of the tensors that are not the model's.
pub const STATE_PREFIX_KEY: &str = "state_prefix";

impl LoadedModel {
    /// A freshly initialised model (initialisation as in the source models).
    ///
    /// # Errors
    /// For an unknown arch or preset.
    pub fn init(arch: &str, preset: &str, device: &Device, seed: u64) -> Result<Self> {
        let reg = registry::find(arch)?;
        let mut store = ParamStore::new();
        let model = (reg.init)(preset, &mut Builder::new(&mut store, device, seed))?;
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

    /// The default model's shipped weights (see `registry::default_weights`).
    ///
    /// # Errors
    /// When there are none, or as [`LoadedModel::load`].
    pub fn load_default(device: &Device) -> Result<Self> {
        Self::load(&registry::require_default_weights()?, device)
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

    /// Build from a parsed file (`path` is used in messages). Tensors under the
    /// file's declared state prefix (see [`STATE_PREFIX_KEY`]) are left out.
    ///
    /// # Errors
    /// As [`LoadedModel::load`].
    pub fn from_file(file: &TensorFile, path: &Path, device: &Device) -> Result<Self> {
        let meta_err = |msg: String| Error::Parse {
            path: path.to_path_buf(),
            position: "metadata".into(),
            msg,
        };
        let reg = match file.metadata.get("arch").map(String::as_str) {
            None | Some("") => return Err(meta_err(format!("no `arch` entry; expected one of {} (a converted MotionBERT checkpoint needs arch=dstformer, see tools/convert_motionbert.py)", archs()))),
            Some(a) => registry::MODELS.iter().find(|r| r.arch == a).ok_or_else(|| meta_err(format!("arch {a:?}; expected one of {}", archs())))?,
        };
        let as_meta = |e| match e {
            Error::Invalid(msg) => meta_err(msg),
            e => e,
        };
        // The config is validated and its parameters sized, then checked
        // against the file's tensors, before any parameter is allocated.
        let planned = (reg.plan)(&file.metadata).map_err(as_meta)?;
        let count = planned.iter().fold(0u64, |n, (_, s)| {
            n.saturating_add(s.iter().fold(1u64, |p, &d| p.saturating_mul(d as u64)))
        });
        let cap = max_params()?;
        if count > cap {
            return Err(meta_err(format!(
                "the {} config has {count} parameters, more than the cap of {cap} (set {MAX_PARAMS_ENV} to allow more)",
                reg.arch
            )));
        }
        let names: std::collections::HashSet<&str> =
            planned.iter().map(|(n, _)| n.as_str()).collect();
        // A checkpoint's training state rides beside the model; the file says
        // under which prefix. Checkpoints from before that declaration are
        // marked `checkpoint=true`: there every tensor the model does not
        // define is training state.
        let prefix = file.metadata.get(STATE_PREFIX_KEY);
        let legacy =
            prefix.is_none() && file.metadata.get("checkpoint").map(String::as_str) == Some("true");
        let model_only;
        let file = if prefix.is_some() || legacy {
            let is_model = |k: &str| match prefix {
                Some(p) => !k.starts_with(p.as_str()),
                None => names.contains(k.strip_prefix("module.").unwrap_or(k)),
            };
            model_only = TensorFile {
                tensors: file
                    .tensors
                    .iter()
                    .filter(|(k, _)| is_model(k))
                    .map(|(k, t)| (k.clone(), t.clone()))
                    .collect(),
                metadata: file.metadata.clone(),
            };
            &model_only
        } else {
            file
        };
        let expected: Vec<(&str, &[usize])> = planned
            .iter()
            .map(|(n, s)| (n.as_str(), s.as_slice()))
            .collect();
        check_shapes(&expected, file, path)?;
        let mut store = ParamStore::new();
        let model = (reg.load)(
            &file.metadata,
            &mut Builder::for_loading(&mut store, device),
        )
        .map_err(as_meta)?;
        store.load(file, path)?;
        model.apply_freezing(&mut store);
        Ok(LoadedModel { model, store })
    }

    /// The architecture name.
    pub fn arch(&self) -> &'static str {
        self.model.arch()
    }

    /// What the model takes and gives.
    pub fn kind(&self) -> Kind {
        self.model.kind()
    }

    /// The metadata written with the weights (arch and config).
    pub fn metadata(&self) -> Meta {
        self.model.metadata()
    }

    /// The device the parameters live on.
    pub fn device(&self) -> Device {
        self.store
            .iter()
            .next()
            .map(|(_, p)| p.value.device())
            .unwrap_or(Device::Cpu)
    }

    /// The model as its own type (e.g. `m.get::<StaTfm>()`), if it is one.
    pub fn get<T: PoseModel + 'static>(&self) -> Option<&T> {
        <dyn PoseModel as crate::model::interface::AsAny>::as_any(&*self.model).downcast_ref()
    }

    /// As [`LoadedModel::get`], mutable.
    pub fn get_mut<T: PoseModel + 'static>(&mut self) -> Option<&mut T> {
        <dyn PoseModel as crate::model::interface::AsAny>::as_any_mut(&mut *self.model)
            .downcast_mut()
    }

    /// Adapt to a training run (see `PoseModel::prepare_training`).
    ///
    /// # Errors
    /// As the model's `prepare_training`.
    pub fn prepare_training(&mut self, setup: &TrainSetup) -> Result<()> {
        self.model.prepare_training(&mut self.store, setup)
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
