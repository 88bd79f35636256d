//! The model interface: what train, eval, infer and the CLI ask of a model,
//! whatever its architecture. Each model implements [`PoseModel`] in its own
//! file, and its config implements [`ModelConfig`]; one line in
//! `model::registry::MODELS` makes it known by name. Callers hold a
//! `Box<dyn PoseModel>` (inside `LoadedModel`) and never match on the kind.
//!
//! A trait rather than an enum with methods: with an enum every method is a
//! match that each new model must extend (the per-caller matches this
//! replaces, moved into one file); with a trait a model's behaviour lives
//! beside its layers, and adding one touches no shared code but the registry.
//! Legend: N rows, V views, T frames, J joints, R representation width.

use crate::autograd::Var;
use crate::data::rig::Window;
use crate::error::Result;
use crate::model::batch::{Batch, Input};
pub use crate::model::config::Meta;
use crate::model::config::MetaValue;
use crate::nn::{Builder, Fwd, ParamStore};
use crate::tensor::Device;
use std::any::Any;

/// What a model takes and gives.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// One camera's 2D sequence in, 3D in that camera's frame out (the DSTformer backbone).
    Monocular,
    /// Every view of one frame in, one world-frame pose out (MPL).
    MultiViewFrame { views: usize },
    /// Every view of a window of `frames` frames in, a world-frame pose per
    /// frame out (STA-TFM): the kind `infer` lifts sequences with.
    MultiViewWindow { views: usize, frames: usize },
}

impl Kind {
    /// View slots of a multi-view model (None: monocular).
    pub fn views(self) -> Option<usize> {
        match self {
            Kind::Monocular => None,
            Kind::MultiViewFrame { views } | Kind::MultiViewWindow { views, .. } => Some(views),
        }
    }

    /// Whether it lifts one camera's view at a time.
    pub fn is_monocular(self) -> bool {
        self == Kind::Monocular
    }
}

/// How a model is about to be trained.
#[derive(Clone, Copy, Debug)]
pub struct TrainSetup {
    /// Views and window length of the dataset.
    pub views: usize,
    pub frames: usize,
    /// Train a backbone the config would freeze.
    pub finetune_backbone: bool,
    /// Fresh from a preset (false: started from a trained model's file).
    pub fresh: bool,
}

/// A model's behaviour. Parameters live in a `ParamStore` beside it (see
/// `LoadedModel`); forward passes read them through `Fwd`.
pub trait PoseModel: std::fmt::Debug + Send + Sync + AsAny + CloneModel {
    /// The registered architecture name (`arch` in weights metadata).
    fn arch(&self) -> &'static str;

    /// The config as metadata, `arch` included.
    fn metadata(&self) -> Meta;

    /// What it takes and gives.
    fn kind(&self) -> Kind;

    /// Set each parameter's requires_grad from the config (after loading weights).
    fn apply_freezing(&self, _store: &mut ParamStore) {}

    /// Adapt to the training run before the optimizer is made (window length,
    /// which parameters train).
    ///
    /// # Errors
    /// When the model cannot be trained this way.
    fn prepare_training(&mut self, _store: &mut ParamStore, _setup: &TrainSetup) -> Result<()> {
        Ok(())
    }

    /// Rebuilt around a pretrained backbone (`train --backbone`): Some(model
    /// and store) for a model that has a backbone, None for one that has not
    /// (the flag is then ignored).
    ///
    /// # Errors
    /// When `backbone` does not fit.
    fn with_backbone(
        &self,
        _backbone: &dyn PoseModel,
        _backbone_store: &ParamStore,
        _device: &Device,
        _seed: u64,
    ) -> Result<Option<(Box<dyn PoseModel>, ParamStore)>> {
        Ok(None)
    }

    /// Inputs and targets of one training step from dataset windows.
    fn batch(&self, ws: &[&Window], views: usize, frames: usize) -> Batch {
        Batch::windows(ws, views, frames)
    }

    /// Predict from `input` on `dev`: multi-view models give [N, T, J, 3] in
    /// the world frame; a monocular model lifts every view on its own and
    /// gives [N*V, T, J, 3], each in its camera's frame.
    ///
    /// # Errors
    /// On shape mismatch or kernel errors.
    fn predict(&self, f: &mut Fwd, input: &Input, dev: &Device) -> Result<Var>;

    /// `sta-tfm forward`: run on a raw input tensor `x` (the model's own
    /// layout) with an optional `mask`, giving named outputs.
    ///
    /// # Errors
    /// On shape mismatch.
    fn forward_outputs(
        &self,
        f: &mut Fwd,
        x: Var,
        mask: Option<&[f32]>,
    ) -> Result<Vec<(&'static str, Var)>>;

    /// The layout `forward_outputs` takes and gives, for messages and help.
    fn raw_layout(&self) -> &'static str;

    /// A frozen first stage whose output may be computed once per window and
    /// cached for training (None: no such stage, or it trains).
    fn frozen_backbone(&self) -> Option<&dyn FrozenBackbone> {
        None
    }
}

/// A frozen per-view first stage: its output for a window never changes
/// during training, so it can be computed once.
pub trait FrozenBackbone {
    /// Floats of one window's representation ([V, T, J, R]).
    fn rep_len(&self, views: usize, frames: usize) -> usize;

    /// input -> representation [N*V, T, J, R].
    ///
    /// # Errors
    /// On shape mismatch or kernel errors.
    fn representation(&self, f: &mut Fwd, input: &Input, dev: &Device) -> Result<Var>;

    /// The rest of `predict` from the representations `rep` of the input's
    /// windows (in order, concatenated): [N, T, J, 3].
    ///
    /// # Errors
    /// On shape mismatch or kernel errors.
    fn predict_from_rep(
        &self,
        f: &mut Fwd,
        rep: Vec<f32>,
        input: &Input,
        dev: &Device,
    ) -> Result<Var>;
}

/// A model's config: how it is named, made from a preset or from metadata,
/// and built.
pub trait ModelConfig: MetaValue + Sized + 'static {
    /// The architecture name.
    const ARCH: &'static str;
    /// Preset names.
    const PRESETS: &'static [&'static str];
    /// The shipped weights file under `weights/`, if there is one.
    const SHIPPED: Option<&'static str> = None;

    /// A preset by name.
    ///
    /// # Errors
    /// For an unknown name.
    fn preset(name: &str) -> Result<Self>;

    /// Read from weights metadata (fields a file leaves out take the
    /// model's documented defaults).
    ///
    /// # Errors
    /// On a value that does not parse.
    fn from_metadata(m: &Meta) -> Result<Self>;

    /// Its weights metadata: `arch` and every field (`config::MetaValue`).
    fn to_metadata(&self) -> Meta {
        let mut m = Meta::new();
        m.insert("arch".into(), Self::ARCH.into());
        self.write("", &mut m);
        m
    }

    /// Check every size against the documented limits (`config::limits`)
    /// and the widths against the heads, before anything is built.
    ///
    /// # Errors
    /// Listing every size out of range.
    fn validate(&self) -> Result<()>;

    /// Register the parameters and give the model.
    ///
    /// # Errors
    /// When the config is inconsistent or a name is taken.
    fn build(&self, b: &mut Builder) -> Result<Box<dyn PoseModel>>;
}

/// Downcasting, for code that needs one model's own fields (tests, benches).
pub trait AsAny {
    fn as_any(&self) -> &dyn Any;
    fn as_any_mut(&mut self) -> &mut dyn Any;
}

impl<T: Any> AsAny for T {
    fn as_any(&self) -> &dyn Any {
        self
    }
    fn as_any_mut(&mut self) -> &mut dyn Any {
        self
    }
}

/// Cloning behind the box.
pub trait CloneModel {
    fn clone_box(&self) -> Box<dyn PoseModel>;
}

impl<T: PoseModel + Clone + 'static> CloneModel for T {
    fn clone_box(&self) -> Box<dyn PoseModel> {
        Box::new(self.clone())
    }
}

impl Clone for Box<dyn PoseModel> {
    fn clone(&self) -> Self {
        self.clone_box()
    }
}
