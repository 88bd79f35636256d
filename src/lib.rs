//! sta-tfm: calibration-free multi-view 3D human pose lifting (STA-TFM) on a
//! hand-written WGSL compute engine, with a plain-Rust CPU twin of every kernel.
//!
//! Data path: `shaders/` -> [`gpu`] -> [`ops`] -> [`autograd`] -> [`nn`].
//! Dimension letters used throughout: B batch, V views, T frames, J joints,
//! C channels, H heads, hd head dim, N/M/K matrix sizes, R rows.

pub mod autograd;
pub mod calib;
pub mod cli;
pub mod cpu;
pub mod data;
pub mod error;
pub mod eval;
pub mod gpu;
pub mod infer;
pub mod io;
pub mod linalg;
pub mod model;
pub mod nn;
pub mod ops;
pub mod progress;
pub mod real;
pub mod selftest;
pub mod tensor;
pub mod train;
pub mod viz;

pub use error::{Error, ErrorClass, Result};
pub use tensor::{Device, Tensor};
