//! Layers and the parameter store.

pub mod layers;
pub mod params;

pub use layers::{
    Attention, AttnAxis, Builder, Fwd, Init, LayerNorm, Linear, Mlp, TransformerBlock,
};
pub use params::{ParamId, ParamStore};
