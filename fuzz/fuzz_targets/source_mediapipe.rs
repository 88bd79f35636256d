#![no_main]
// The mutated input is a whole 2D file, read with --format auto.
libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    sta_tfm_fuzz::run("mediapipe.json", data, sta_tfm_fuzz::view);
});
