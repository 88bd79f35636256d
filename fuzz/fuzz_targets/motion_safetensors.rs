#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    sta_tfm_fuzz::run("joints.safetensors", data, sta_tfm_fuzz::load);
});
