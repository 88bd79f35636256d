//! Layers and the parameter store.

pub mod params;

pub use params::{ParamId, ParamStore};
