//! Pieces of the CPU backend below the tensor type: the buffer pool that
//! CPU tensors allocate from and return to, and vectorised f32 maths for the
//! fast kernels in `ops::fast`.

pub mod pool;
pub mod vmath;
