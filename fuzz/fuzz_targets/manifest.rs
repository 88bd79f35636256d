#![no_main]
// The mutated input is dataset.json of a small real dataset (its shards are
// written once per process from a CMU fixture).
use sta_tfm::data::dataset::{self, Dataset, Split};

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    static READY: std::sync::Once = std::sync::Once::new();
    let ds = sta_tfm_fuzz::dir().join("ds");
    READY.call_once(|| {
        let m = sta_tfm::data::motion::load_file(
            &sta_tfm_fuzz::fixture("mocap_formats/latin1/latin1_01.amc"),
            &Default::default(),
        )
        .unwrap();
        let rig = sta_tfm::data::rig::RigConfig {
            window: 4,
            stride: 4,
            ..Default::default()
        };
        let split = dataset::SplitConfig {
            test: 0.0,
            val: 0.0,
            ..Default::default()
        };
        dataset::write(&ds, &[m], &rig, &split, &mut |_, _| {}).unwrap();
    });
    sta_tfm_fuzz::run("ds/dataset.json", data, |p| {
        let d = Dataset::open(p.parent().unwrap())?;
        for s in [Split::Train, Split::Val, Split::Test] {
            d.load(s)?;
        }
        Ok(())
    });
});
