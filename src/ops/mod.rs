//! Kernels. Each file pairs a WGSL launcher with its CPU reference (`cpu`
//! submodule, generic over f32/f64, the specification the shader is tested
//! against) and its backward. Public functions dispatch on the inputs' device.

pub mod adamw;
pub mod attention;
pub mod binary;
pub mod copy;
pub mod fast;
pub mod layernorm;
pub mod loss;
pub mod matmul;
pub mod mix2;
pub mod reduce;
pub mod unary;
