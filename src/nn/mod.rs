//! Layers, the parameter store and weights files.

pub mod layers;
pub mod params;
pub mod weights;

pub use layers::{
    Attention, AttnAxis, Builder, Fwd, Init, LayerNorm, Linear, Mlp, TransformerBlock,
};
pub use params::{ParamId, ParamStore};
