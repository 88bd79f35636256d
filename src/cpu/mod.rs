//! Pieces of the CPU backend below the tensor type: the buffer pool that
//! CPU tensors allocate from and return to.

pub mod pool;
