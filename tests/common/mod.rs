//! Shared test helpers.
#![allow(dead_code)]

pub mod calib;

use sta_tfm::gpu::{DeviceRequest, Gpu};
use sta_tfm::Device;
use std::sync::{Arc, OnceLock};

/// The GPU for this test binary, shared by all its tests. Without an adapter
/// the test fails when STA_TFM_REQUIRE_GPU=1 and is skipped (with a notice) otherwise.
pub fn gpu() -> Option<Device> {
    static GPU: OnceLock<Option<Arc<Gpu>>> = OnceLock::new();
    let g = GPU.get_or_init(|| match Gpu::new(&DeviceRequest::Auto) {
        Ok(g) => {
            eprintln!("GPU tests on: {}", g.describe());
            Some(Arc::new(g))
        }
        Err(e) => {
            if std::env::var("STA_TFM_REQUIRE_GPU").as_deref() == Ok("1") {
                panic!("STA_TFM_REQUIRE_GPU=1 but no GPU adapter: {e}");
            }
            eprintln!("SKIPPING GPU test: no GPU adapter ({e}); set STA_TFM_REQUIRE_GPU=1 to make this a failure");
            None
        }
    });
    g.clone().map(Device::Gpu)
}

/// Deterministic uniform values in [lo, hi).
pub fn rand_vec(seed: u64, n: usize, lo: f64, hi: f64) -> Vec<f64> {
    use rand::{Rng, SeedableRng};
    let mut r = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| r.random_range(lo..hi) as f32 as f64)
        .collect()
}

pub fn f32s(v: &[f64]) -> Vec<f32> {
    v.iter().map(|&x| x as f32).collect()
}

/// Assert |got - want| <= atol + rtol |want| elementwise, printing the first mismatches.
#[track_caller]
pub fn assert_close(what: &str, got: &[f64], want: &[f64], atol: f64, rtol: f64) {
    assert_eq!(got.len(), want.len(), "{what}: lengths differ");
    let mut bad = Vec::new();
    for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
        let allowed = atol + rtol * w.abs();
        // NaN compares false, so a NaN difference fails too.
        let within = (g - w).abs() <= allowed;
        if !within {
            bad.push(format!(
                "[{i}] got {g:.10e} want {w:.10e} diff {:.3e} > {allowed:.3e}",
                (g - w).abs()
            ));
        }
    }
    assert!(
        bad.is_empty(),
        "{what}: {} of {} mismatch:\n  {}",
        bad.len(),
        got.len(),
        bad.iter().take(8).cloned().collect::<Vec<_>>().join("\n  ")
    );
}

/// Serialises the GPU tests of one binary (lavapipe habit from wgpu's CI, and
/// required by tests that count submissions). Hold the guard for the whole test.
pub fn serial() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|e| e.into_inner())
}

/// `count` clips of `len` frames cut from the bundled CMU walk (tests/fixtures/mocap/02_01.amc),
/// clip i starting at frame i * `step` and named `w_00`, `w_01`, ...
pub fn walk_clips(count: usize, step: usize, len: usize) -> Vec<sta_tfm::data::motion::Motion3d> {
    use sta_tfm::data::motion::{self, LoadOptions};
    let fx =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/mocap/02_01.amc");
    let base = motion::load_file(&fx, &LoadOptions::default()).unwrap();
    (0..count)
        .map(|i| {
            let mut c = base.clone();
            c.name = format!("w_{i:02}");
            c.joints = c.joints[i * step..i * step + len].to_vec();
            c
        })
        .collect()
}

/// A tiny dataset at `dir` for training tests: three 45-frame walk clips through the
/// wide rig in windows of `window` frames, a third of them for validation, no test split.
pub fn tiny_walk_dataset(dir: &std::path::Path, window: usize) -> sta_tfm::data::dataset::Dataset {
    use sta_tfm::data::dataset::{self, Dataset, SplitConfig};
    use sta_tfm::data::rig::RigConfig;
    let rig = RigConfig {
        window,
        stride: window,
        ..RigConfig::wide()
    };
    let split = SplitConfig {
        test: 0.0,
        val: 0.34,
        ..Default::default()
    };
    dataset::write(dir, &walk_clips(3, 30, 45), &rig, &split, &mut |_, _| {}).unwrap();
    Dataset::open(dir).unwrap()
}
