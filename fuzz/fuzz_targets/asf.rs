#![no_main]
// The mutated input is the skeleton; the motion is a fixed real AMC.
libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let amc = sta_tfm_fuzz::fixture("mocap_formats/latin1/latin1_01.amc");
    sta_tfm_fuzz::run("skel.asf", data, |p| {
        let opts = sta_tfm::data::motion::LoadOptions {
            asf: Some(p.to_path_buf()),
            ..Default::default()
        };
        sta_tfm::data::motion::load_file(&amc, &opts).map(|_| ())
    });
});
