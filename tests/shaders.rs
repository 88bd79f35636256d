//! Every WGSL file parses and validates with naga (no GPU needed) with its
//! preludes included, every file is a registered kernel's shader or a prelude,
//! and each opens with the documented header.

use sta_tfm::gpu::shaders::PRELUDES;
use sta_tfm::ops::Kernel;

#[test]
fn every_shader_validates_with_naga() {
    for kernel in Kernel::ALL {
        let shader = kernel.shader();
        let (file, src) = (shader.file, shader.source());
        let module = naga::front::wgsl::parse_str(&src)
            .unwrap_or_else(|e| panic!("{file} ({kernel:?}): {}", e.emit_to_string(&src)));
        let mut v = naga::valid::Validator::new(
            naga::valid::ValidationFlags::all(),
            naga::valid::Capabilities::SHADER_FLOAT16,
        );
        v.validate(&module)
            .unwrap_or_else(|e| panic!("{file}: validation failed: {e:?}"));
        assert!(
            module
                .entry_points
                .iter()
                .any(|e| e.name == "main" && e.stage == naga::ShaderStage::Compute),
            "{file}: no compute entry point `main`"
        );
        assert!(
            !src.contains("// #include"),
            "{file}: an include line survived expansion"
        );
    }
}

#[test]
fn every_wgsl_file_is_in_the_table_and_documented() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/shaders");
    let mut files: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .filter(|f| f.ends_with(".wgsl"))
        .collect();
    files.sort();
    let kernels: Vec<_> = Kernel::ALL.iter().map(|k| k.shader()).collect();
    let mut table: Vec<String> = kernels
        .iter()
        .copied()
        .chain(PRELUDES)
        .map(|s| s.file.to_string())
        .collect();
    table.sort();
    assert_eq!(
        files, table,
        "shaders/ and the kernel registry + preludes differ"
    );
    for s in kernels.iter().copied().chain(PRELUDES) {
        let stem = s.file.trim_end_matches(".wgsl");
        assert!(
            s.text.starts_with(&format!("// {stem}:")),
            "{}: header must start with `// {stem}: what it computes`",
            s.file
        );
    }
    for s in &kernels {
        assert!(
            s.text.contains("Dispatch:"),
            "{}: header lacks the dispatch geometry",
            s.file
        );
        assert!(
            s.text.contains("CPU twin:"),
            "{}: header lacks its CPU twin",
            s.file
        );
    }
    // A prelude nobody includes is dead code.
    for p in PRELUDES {
        assert!(
            kernels
                .iter()
                .any(|s| s.includes().iter().any(|i| i.file == p.file)),
            "{} is included by no kernel",
            p.file
        );
        assert!(
            p.includes().is_empty(),
            "{}: preludes include nothing",
            p.file
        );
    }
}
