#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    sta_tfm_fuzz::run("joints.csv", data, |p| {
        let opts = sta_tfm::data::motion::LoadOptions {
            fps: Some(30.0),
            ..Default::default()
        };
        sta_tfm::data::motion::load_file(p, &opts).map(|_| ())
    });
});
