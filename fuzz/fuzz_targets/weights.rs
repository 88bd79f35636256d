#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    sta_tfm_fuzz::run("model.safetensors", data, |p| {
        sta_tfm::model::LoadedModel::load(p, &sta_tfm::Device::Cpu).map(|_| ())
    });
});
