//! WGSL sources. A [`Shader`] is one file under `shaders/`, embedded at build
//! time (`include_str!` anchored on `CARGO_MANIFEST_DIR`) and compiled once per
//! device on first use (`Gpu::pipeline`). A line `// #include "prelude_x.wgsl"`
//! is replaced by that prelude (shared `Params` blocks and helpers, listed in
//! [`PRELUDES`]) when the source is loaded. Which kernels exist is the kernel
//! registry's business (`ops/mod.rs`); this floor compiles any of them.

use std::borrow::Cow;

/// One WGSL file.
#[derive(Debug)]
pub struct Shader {
    /// Its file name under `shaders/`.
    pub file: &'static str,
    /// Its text as written, include lines unexpanded.
    pub text: &'static str,
}

/// A [`Shader`] from a file name under `shaders/`.
macro_rules! wgsl {
    ($f:literal) => {
        $crate::gpu::shaders::Shader {
            file: $f,
            text: include_str!(concat!(env!("CARGO_MANIFEST_DIR"), "/shaders/", $f)),
        }
    };
}
pub(crate) use wgsl;

/// The shared preludes a kernel may include (they include nothing themselves).
pub const PRELUDES: &[Shader] = &[
    wgsl!("prelude_attention.wgsl"),
    wgsl!("prelude_attention_tiled.wgsl"),
    wgsl!("prelude_attention_tiled_kv.wgsl"),
    wgsl!("prelude_gelu.wgsl"),
    wgsl!("prelude_index.wgsl"),
    wgsl!("prelude_matmul.wgsl"),
    wgsl!("prelude_matmul_tiled.wgsl"),
];

const INCLUDE: &str = "// #include \"";

impl Shader {
    /// The preludes this file includes, in order.
    ///
    /// # Panics
    /// When it names a file that is not in [`PRELUDES`] (a programming error,
    /// caught by the shader tests).
    pub fn includes(&self) -> Vec<&'static Shader> {
        self.text
            .lines()
            .filter_map(|l| l.trim().strip_prefix(INCLUDE)?.strip_suffix('"'))
            .map(|name| {
                PRELUDES
                    .iter()
                    .find(|p| p.file == name)
                    .unwrap_or_else(|| panic!("{}: includes {name}, not in PRELUDES", self.file))
            })
            .collect()
    }

    /// The source to compile: the text with every include line replaced by its prelude.
    pub fn source(&self) -> Cow<'static, str> {
        if !self.text.contains(INCLUDE) {
            return Cow::Borrowed(self.text);
        }
        let mut includes = self.includes().into_iter();
        let mut out = String::with_capacity(self.text.len() + 2048);
        for line in self.text.lines() {
            if line.trim().starts_with(INCLUDE) {
                out.push_str(includes.next().expect("counted above").text);
            } else {
                out.push_str(line);
            }
            out.push('\n');
        }
        Cow::Owned(out)
    }
}
