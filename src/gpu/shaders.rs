//! The shader table: every WGSL kernel of the engine, compiled once per
//! device on first use (see `Gpu::pipeline`). Adding a kernel adds one line here.

/// One compute kernel (one `.wgsl` file under `shaders/`, entry point `main`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Kernel {
    Adamw,
    AttentionBackwardDot,
    AttentionBackwardKv,
    AttentionBackwardQ,
    AttentionForward,
    Binary,
    LayernormBackward,
    LayernormBackwardAffine,
    LayernormForward,
    Matmul,
    MatmulF16,
    Mix2Backward,
    Mix2Forward,
    MpjpeBackward,
    MpjpeForward,
    MpjveBackward,
    MpjveForward,
    ReduceBroadcast,
    ReduceChunks,
    StridedCopy,
    UnaryBackward,
    UnaryForward,
}

macro_rules! shader {
    ($f:literal) => {
        (
            $f,
            include_str!(concat!(env!("CARGO_MANIFEST_DIR"), "/shaders/", $f)),
        )
    };
}

/// (kernel, file name, WGSL source) for every kernel.
pub const SHADERS: &[(Kernel, (&str, &str))] = &[
    (Kernel::Adamw, shader!("adamw.wgsl")),
    (
        Kernel::AttentionBackwardDot,
        shader!("attention_backward_dot.wgsl"),
    ),
    (
        Kernel::AttentionBackwardKv,
        shader!("attention_backward_kv.wgsl"),
    ),
    (
        Kernel::AttentionBackwardQ,
        shader!("attention_backward_q.wgsl"),
    ),
    (Kernel::AttentionForward, shader!("attention_forward.wgsl")),
    (Kernel::Binary, shader!("binary.wgsl")),
    (
        Kernel::LayernormBackward,
        shader!("layernorm_backward.wgsl"),
    ),
    (
        Kernel::LayernormBackwardAffine,
        shader!("layernorm_backward_affine.wgsl"),
    ),
    (Kernel::LayernormForward, shader!("layernorm_forward.wgsl")),
    (Kernel::Matmul, shader!("matmul.wgsl")),
    (Kernel::MatmulF16, shader!("matmul_f16.wgsl")),
    (Kernel::Mix2Backward, shader!("mix2_backward.wgsl")),
    (Kernel::Mix2Forward, shader!("mix2_forward.wgsl")),
    (Kernel::MpjpeBackward, shader!("mpjpe_backward.wgsl")),
    (Kernel::MpjpeForward, shader!("mpjpe_forward.wgsl")),
    (Kernel::MpjveBackward, shader!("mpjve_backward.wgsl")),
    (Kernel::MpjveForward, shader!("mpjve_forward.wgsl")),
    (Kernel::ReduceBroadcast, shader!("reduce_broadcast.wgsl")),
    (Kernel::ReduceChunks, shader!("reduce_chunks.wgsl")),
    (Kernel::StridedCopy, shader!("strided_copy.wgsl")),
    (Kernel::UnaryBackward, shader!("unary_backward.wgsl")),
    (Kernel::UnaryForward, shader!("unary_forward.wgsl")),
];

impl Kernel {
    /// The `.wgsl` file name.
    pub fn file(self) -> &'static str {
        SHADERS
            .iter()
            .find(|(k, _)| *k == self)
            .map(|(_, (f, _))| *f)
            .expect("kernel missing from SHADERS")
    }
    /// The WGSL source.
    pub fn source(self) -> &'static str {
        SHADERS
            .iter()
            .find(|(k, _)| *k == self)
            .map(|(_, (_, s))| *s)
            .expect("kernel missing from SHADERS")
    }
}
