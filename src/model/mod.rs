//! Models: MotionBERT's DSTformer backbone, the STA-TFM fusion model and the
//! MPL baseline, with presets and self-describing safetensors weights.

pub mod config;
pub mod dstformer;
pub mod file;
pub mod fusion;
pub mod mpl;
pub mod run;
pub mod sta_tfm;

pub use config::{DstformerConfig, MplConfig, StaTfmConfig, TemporalEmbedding};
pub use dstformer::{Dstformer, DstformerOut};
pub use file::{AnyModel, LoadedModel};
pub use mpl::Mpl;
pub use sta_tfm::StaTfm;
