#![no_main]
// The mutated input is the first per-image file of an MMPose --pred-out-dir
// folder (the other images are the fixture's); the view is the folder.
libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let d = sta_tfm_fuzz::frame_folder("mmpose_images", "2d/mmpose_images");
    sta_tfm_fuzz::run("mmpose_images/frame_0.json", data, |p| {
        sta_tfm_fuzz::view(p.parent().unwrap_or(&d))
    });
});
