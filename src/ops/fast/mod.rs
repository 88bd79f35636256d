//! The CPU backend's fast f32 kernels. Each op's public function calls these
//! for CPU tensors; the plain, generic references in each op's `cpu` module
//! stay the specification: `sta-tfm selftest --device cpu` (and the
//! `cpu_backend` tests of tests/gpu_kernels.rs) check every path here against
//! them, evaluated in f64, within the per-kernel tolerances of src/selftest.rs.

pub mod attention;
pub mod copy;
pub mod elementwise;
pub mod layernorm;
