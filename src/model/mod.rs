//! Models: MotionBERT's DSTformer backbone, the STA-TFM fusion model and the
//! MPL baseline, behind one interface (`interface::PoseModel`), with presets,
//! batch assembly and self-describing safetensors weights.
//!
//! Adding a model: its file here (the layers, `impl PoseModel`, `impl
//! ModelConfig`), its config in `config.rs`, and one line in
//! `registry::MODELS` (plus its `pub mod` line below).

pub mod batch;
pub mod config;
pub mod dstformer;
pub mod file;
pub mod fusion;
pub mod interface;
pub mod mpl;
pub mod registry;
pub mod run;
pub mod sta_tfm;

pub use batch::{Batch, Input};
pub use config::{DstformerConfig, MplConfig, StaTfmConfig, TemporalEmbedding};
pub use dstformer::{Dstformer, DstformerOut};
pub use file::LoadedModel;
pub use interface::{FrozenBackbone, Kind, ModelConfig, PoseModel, TrainSetup};
pub use mpl::Mpl;
pub use registry::{default_weights, MODELS};
pub use sta_tfm::StaTfm;
