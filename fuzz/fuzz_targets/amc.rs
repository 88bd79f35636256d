#![no_main]
// The mutated input is the motion; the skeleton is CMU's real 02.asf.
libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let asf = sta_tfm_fuzz::fixture("mocap/02.asf");
    sta_tfm_fuzz::run("walk.amc", data, |p| {
        let opts = sta_tfm::data::motion::LoadOptions {
            asf: Some(asf.clone()),
            ..Default::default()
        };
        sta_tfm::data::motion::load_file(p, &opts).map(|_| ())
    });
});
