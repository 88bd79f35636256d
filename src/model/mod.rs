//! Models: MotionBERT's DSTformer backbone, the STA-TFM fusion model and the
//! MPL baseline, behind one interface (`interface::PoseModel`), with presets,
//! batch assembly and self-describing safetensors weights.
//!
//! Adding a model: its file here (its config, declared with
//! `config::metadata_struct!`, the layers, `impl PoseModel`, `impl
//! ModelConfig`), its `pub mod` line below, and one line in
//! `registry::MODELS`.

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
pub mod test_time;

pub use batch::{Batch, Input};
pub use dstformer::{Dstformer, DstformerConfig, DstformerOut, TemporalEmbedding};
pub use file::LoadedModel;
pub use fusion::ViewSlots;
pub use interface::{FrozenBackbone, Kind, ModelConfig, PoseModel, TrainSetup};
pub use mpl::{Mpl, MplConfig};
pub use registry::{default_weights, MODELS};
pub use sta_tfm::{StaTfm, StaTfmConfig};
