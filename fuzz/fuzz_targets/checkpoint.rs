#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    sta_tfm_fuzz::run("latest.safetensors", data, |p| {
        sta_tfm::train::checkpoint::load_checkpoint(p, &sta_tfm::Device::Cpu).map(|_| ())
    });
});
