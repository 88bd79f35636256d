//! Every WGSL file parses and validates with naga (no GPU needed), every file
//! is in the shader table, and each opens with the documented header.

use sta_tfm::gpu::shaders::SHADERS;

#[test]
fn every_shader_validates_with_naga() {
    for (kernel, (file, src)) in SHADERS {
        let module = naga::front::wgsl::parse_str(src)
            .unwrap_or_else(|e| panic!("{file} ({kernel:?}): {}", e.emit_to_string(src)));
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
    let mut table: Vec<String> = SHADERS.iter().map(|(_, (f, _))| f.to_string()).collect();
    table.sort();
    assert_eq!(files, table, "shaders/ and the shader table differ");
    for (_, (file, src)) in SHADERS {
        let stem = file.trim_end_matches(".wgsl");
        assert!(
            src.starts_with(&format!("// {stem}:")),
            "{file}: header must start with `// {stem}: what it computes`"
        );
        assert!(
            src.contains("Dispatch:"),
            "{file}: header lacks the dispatch geometry"
        );
        assert!(
            src.contains("CPU twin:"),
            "{file}: header lacks its CPU twin"
        );
    }
}
