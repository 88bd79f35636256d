//! File I/O at the bottom of the crate, used by nn, data, viz, train and
//! infer: safetensors tensors files and atomically written files.

pub mod atomic;
pub mod tensors;

pub use atomic::{write_atomic, AtomicFile};
pub use tensors::{RawTensor, TensorFile};
