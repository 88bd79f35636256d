//! Models: MotionBERT's DSTformer backbone (and, in later issues, the STA-TFM
//! fusion model and the MPL baseline), with presets and self-describing weights.

pub mod config;
pub mod dstformer;

pub use config::{DstformerConfig, TemporalEmbedding};
pub use dstformer::{Dstformer, DstformerOut};
