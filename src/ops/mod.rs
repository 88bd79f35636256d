//! Kernels. Each file pairs a WGSL launcher with its CPU reference (`cpu`
//! submodule, generic over f32/f64, the specification the shader is tested
//! against, forward and backward), its backward, and its selftest cases.
//! Public functions dispatch on the inputs' device.
//!
//! The kernel registry below is the one list of kernels: it declares each
//! kernel file's module and makes the [`Kernel`] enum the launchers
//! dispatch, the shader table, the cases `sta-tfm selftest` runs (under the
//! registry's names) and, through [`for_each_kernel`], one GPU and one
//! CPU-backend test per kernel in `tests/gpu_kernels.rs`.

pub mod check;
pub mod fast;

use crate::gpu::shaders::{wgsl, Shader};
use check::{Checker, Pass};

/// The kernel registry: one line per kernel, grouped by the file in `src/ops/`
/// that holds them (a group declares that module). A line is the kernel's
/// name (the stem its shader files share), the passes its cases check, the
/// function in its file that runs its cases, and its shaders (`Kernel`
/// variant = file in `shaders/`). `for_each_kernel!(m)` hands the list to the
/// macro `m`.
#[macro_export]
macro_rules! for_each_kernel {
    ($then:ident) => {
        $then! {
            matmul {
                matmul [Forward Backward]: selftest {
                    Matmul = "matmul.wgsl",
                    MatmulTiled = "matmul_tiled.wgsl",
                }
                // Mixed precision's matmul: its backward is itself with transposes.
                matmul_f16 [Forward]: selftest_f16 {
                    MatmulF16 = "matmul_f16.wgsl",
                    MatmulF16Tiled = "matmul_f16_tiled.wgsl",
                }
            }
            binary {
                binary [Forward Backward]: selftest { Binary = "binary.wgsl" }
                reduce_broadcast [Forward]: selftest_reduce_broadcast {
                    ReduceBroadcast = "reduce_broadcast.wgsl",
                    ReduceBroadcastTiled = "reduce_broadcast_tiled.wgsl",
                }
            }
            unary {
                unary [Forward Backward]: selftest {
                    UnaryForward = "unary_forward.wgsl",
                    UnaryBackward = "unary_backward.wgsl",
                }
            }
            mix2 {
                mix2 [Forward Backward]: selftest {
                    Mix2Forward = "mix2_forward.wgsl",
                    Mix2Backward = "mix2_backward.wgsl",
                }
            }
            layernorm {
                layernorm [Forward Backward]: selftest {
                    LayernormForward = "layernorm_forward.wgsl",
                    LayernormBackward = "layernorm_backward.wgsl",
                    LayernormBackwardAffine = "layernorm_backward_affine.wgsl",
                    LayernormForwardTiled = "layernorm_forward_tiled.wgsl",
                    LayernormBackwardTiled = "layernorm_backward_tiled.wgsl",
                    LayernormBackwardAffineTiled = "layernorm_backward_affine_tiled.wgsl",
                }
            }
            attention {
                attention [Forward Backward]: selftest {
                    AttentionForward = "attention_forward.wgsl",
                    AttentionBackwardDot = "attention_backward_dot.wgsl",
                    AttentionBackwardQ = "attention_backward_q.wgsl",
                    AttentionBackwardKv = "attention_backward_kv.wgsl",
                    AttentionForwardTiled = "attention_forward_tiled.wgsl",
                    AttentionBackwardQTiled = "attention_backward_q_tiled.wgsl",
                    AttentionBackwardKvTiled = "attention_backward_kv_tiled.wgsl",
                }
            }
            reduce {
                reduce_chunks [Forward]: selftest {
                    ReduceChunks = "reduce_chunks.wgsl",
                    ReduceChunksTiled = "reduce_chunks_tiled.wgsl",
                }
            }
            copy {
                strided_copy [Forward Backward]: selftest { StridedCopy = "strided_copy.wgsl" }
            }
            loss {
                mpjpe [Forward Backward]: selftest_mpjpe {
                    MpjpeForward = "mpjpe_forward.wgsl",
                    MpjpeBackward = "mpjpe_backward.wgsl",
                }
                mpjve [Forward Backward]: selftest_mpjve {
                    MpjveForward = "mpjve_forward.wgsl",
                    MpjveBackward = "mpjve_backward.wgsl",
                }
            }
            adamw {
                adamw [Forward]: selftest { Adamw = "adamw.wgsl" }
            }
        }
    };
}

/// One registered kernel.
#[derive(Debug)]
pub struct KernelEntry {
    /// Its name, as `sta-tfm selftest` prints it and `--kernel` matches it.
    pub name: &'static str,
    /// The passes its cases check.
    pub passes: &'static [Pass],
    /// Runs its cases.
    pub cases: fn(&mut Checker) -> crate::error::Result<()>,
    /// Its shaders.
    pub shaders: &'static [Kernel],
}

macro_rules! define_kernels {
    ($($module:ident {
        $($name:ident [$($pass:ident)*]: $cases:ident {
            $($variant:ident = $file:literal),+ $(,)?
        })+
    })*) => {
        $(pub mod $module;)*

        /// One compute shader (one `.wgsl` file under `shaders/`, entry point `main`).
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
        pub enum Kernel {
            $($($($variant,)+)+)*
        }

        impl Kernel {
            /// Every shader, in registry order.
            pub const ALL: &'static [Kernel] = &[$($($(Kernel::$variant,)+)+)*];

            /// Its WGSL source.
            pub fn shader(self) -> &'static Shader {
                match self {
                    $($($(Kernel::$variant => {
                        const S: Shader = wgsl!($file);
                        &S
                    })+)+)*
                }
            }
        }

        /// The registered kernels, in the order `sta-tfm selftest` runs them.
        pub const KERNELS: &[KernelEntry] = &[$($(KernelEntry {
            name: stringify!($name),
            passes: &[$(Pass::$pass),*],
            cases: $module::$cases,
            shaders: &[$(Kernel::$variant),+],
        },)+)*];
    };
}

for_each_kernel!(define_kernels);

impl From<Kernel> for &'static Shader {
    fn from(k: Kernel) -> Self {
        k.shader()
    }
}
