#![no_main]
// The mutated input is the first frame file of a Pose2Sim HALPE_26 folder
// (the other frames are the fixture's); the view is the folder.
libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let d = sta_tfm_fuzz::frame_folder("openpose", "2d/pose2sim_halpe26/cam01_json");
    sta_tfm_fuzz::run("openpose/cam01_000000.json", data, |p| {
        sta_tfm_fuzz::view(p.parent().unwrap_or(&d))
    });
});
