//! What STA-TFM's fusion reads. `input_confidence`: a `visible` model reads
//! only whether each keypoint was seen (every path in: `predict`, the backbone
//! cache's `representation`, the raw `forward` outputs), an `as-given` one the
//! confidences themselves, as every file before the option. `skip_2d`: a
//! `linear` model adds a map of the 2D input to its fusion tokens, on the cached
//! path as on the whole one. Both are recorded in the weights and kept by training.

mod common;

use common::rand_vec;
use sta_tfm::autograd::Tape;
use sta_tfm::model::batch::Input;
use sta_tfm::model::config::MetaValue;
use sta_tfm::model::interface::Meta;
use sta_tfm::model::sta_tfm::{InputConfidence, Skip2d, StaTfm, INPUT_CONFIDENCE_KEY, SKIP_2D_KEY};
use sta_tfm::model::{LoadedModel, ModelConfig, StaTfmConfig};
use sta_tfm::nn::{Builder, Fwd, ParamStore};
use sta_tfm::train::run::{self, TargetYaw, TrainConfig};
use sta_tfm::Device;
use sta_tfm::Tensor;

const V: usize = 4;
const T: usize = 9;

fn tiny(c: InputConfidence) -> LoadedModel {
    tiny_with(c, Skip2d::Off)
}

fn tiny_with(c: InputConfidence, skip: Skip2d) -> LoadedModel {
    let cfg = StaTfmConfig {
        input_confidence: c,
        skip_2d: skip,
        ..StaTfmConfig::tiny()
    };
    let mut store = ParamStore::new();
    let model = cfg
        .build(&mut Builder::new(&mut store, &Device::Cpu, 3))
        .unwrap();
    LoadedModel { model, store }
}

/// One window of 2D (x, y, confidence) with confidences in [0.3, 1] and a few
/// keypoints missing (confidence 0).
fn window(seed: u64) -> Vec<f32> {
    let mut x: Vec<f32> = rand_vec(seed, V * T * 17 * 3, -1.0, 1.0)
        .into_iter()
        .map(|v| v as f32)
        .collect();
    for (i, c) in x.iter_mut().skip(2).step_by(3).enumerate() {
        *c = if i % 13 == 0 { 0.0 } else { 0.65 + 0.35 * *c };
    }
    x
}

fn input(x: &[f32]) -> Input {
    Input {
        n: 1,
        views: V,
        frames: T,
        x: x.to_vec(),
        mask: vec![1.0; V * T],
    }
}

fn predict(m: &LoadedModel, x: &[f32]) -> Vec<f32> {
    let mut tape = Tape::new();
    let mut f = Fwd::new(&mut tape, &m.store);
    let y = m.model.predict(&mut f, &input(x), &Device::Cpu).unwrap();
    f.tape.value(y).to_vec().unwrap()
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(p, q)| (p - q).abs())
        .fold(0.0, f32::max)
}

#[test]
fn a_visible_model_reads_only_whether_each_keypoint_was_seen() {
    let x = window(1);
    // The same keypoints with every seen confidence changed (0.3-1 -> 0.5-0.9),
    // and a third with one more keypoint missing.
    let mut y = x.clone();
    for c in y.iter_mut().skip(2).step_by(3).filter(|c| **c > 0.0) {
        *c = 0.5 + 0.4 * (*c - 0.3) / 0.7;
    }
    let mut z = x.clone();
    z[3 * 5 + 2] = 0.0;
    assert!(x[3 * 5 + 2] > 0.0);

    let vis = tiny(InputConfidence::Visible);
    let (px, py, pz) = (predict(&vis, &x), predict(&vis, &y), predict(&vis, &z));
    assert_eq!(px, py, "a visible model saw the confidences' values");
    assert!(
        max_diff(&px, &pz) > 1e-6,
        "a visible model ignored a missing keypoint"
    );
    // Through the frozen backbone's cache path, the same input gives the same pose.
    let fb = vis.model.frozen_backbone().unwrap();
    let mut tape = Tape::new();
    let mut f = Fwd::new(&mut tape, &vis.store);
    let rep = fb.representation(&mut f, &input(&y), &Device::Cpu).unwrap();
    let rep = f.tape.value(rep).to_vec().unwrap();
    let out = fb
        .predict_from_rep(&mut f, rep, &input(&y), &Device::Cpu)
        .unwrap();
    assert!(max_diff(&f.tape.value(out).to_vec().unwrap(), &px) <= 1e-6);

    // The same weights reading the confidences as given: they matter, and the
    // visible model's pose is that model's on confidences set to 1.
    let mut given = tiny(InputConfidence::AsGiven);
    given.store = vis.store.clone();
    assert!(max_diff(&predict(&given, &x), &predict(&given, &y)) > 1e-6);
    let ones: Vec<f32> = x
        .iter()
        .enumerate()
        .map(|(i, &v)| if i % 3 == 2 && v > 0.0 { 1.0 } else { v })
        .collect();
    assert!(max_diff(&predict(&given, &ones), &px) <= 1e-6);
}

#[test]
fn input_confidence_is_recorded_in_the_weights_and_kept_by_training() {
    // In metadata: `visible` written, `as-given` left out (as files before the option).
    let mut m = Meta::new();
    InputConfidence::AsGiven.write(INPUT_CONFIDENCE_KEY, &mut m);
    assert!(m.is_empty());
    InputConfidence::Visible.write(INPUT_CONFIDENCE_KEY, &mut m);
    assert_eq!(m[INPUT_CONFIDENCE_KEY], "visible");
    let read = |m: &Meta| InputConfidence::read(m, INPUT_CONFIDENCE_KEY, InputConfidence::AsGiven);
    assert_eq!(read(&m).unwrap(), InputConfidence::Visible);
    assert_eq!(read(&Meta::new()).unwrap(), InputConfidence::AsGiven);
    m.insert(INPUT_CONFIDENCE_KEY.into(), "binary".into());
    let e = read(&m).unwrap_err().to_string();
    assert!(
        e.contains("binary") && e.contains("as-given or visible"),
        "{e}"
    );

    // Training a fresh model with it records it; resuming asking otherwise is refused.
    let dir = std::env::temp_dir().join(format!("sta-input-conf-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let ds = common::tiny_walk_dataset(&dir.join("ds"), T);
    let tiny_run = |c: Option<InputConfidence>| TrainConfig {
        arch: "sta-tfm".into(),
        preset: "tiny".into(),
        epochs: 1,
        batch: 4,
        max_train: Some(4),
        max_val: Some(2),
        input_confidence: c,
        target_yaw: Some(TargetYaw::Anchored),
        ..Default::default()
    };
    let out = dir.join("visible");
    run::train(
        &tiny_run(Some(InputConfidence::Visible)),
        &ds,
        &out,
        &Device::Cpu,
        None,
        None,
    )
    .unwrap();
    let latest = out.join("latest.safetensors");
    let m = LoadedModel::load(&latest, &Device::Cpu).unwrap();
    let cfg = StaTfmConfig::from_metadata(&m.model.metadata()).unwrap();
    assert_eq!(cfg.input_confidence, InputConfidence::Visible);
    let e = run::train(
        &tiny_run(Some(InputConfidence::AsGiven)),
        &ds,
        &dir.join("resumed"),
        &Device::Cpu,
        Some(&latest),
        None,
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("--input-confidence as-given")
            && e.contains("--resume")
            && e.contains("visible"),
        "{e}"
    );
    // Another arch has no such option.
    let e = run::train(
        &TrainConfig {
            arch: "mpl".into(),
            ..tiny_run(Some(InputConfidence::Visible))
        },
        &ds,
        &dir.join("mpl"),
        &Device::Cpu,
        None,
        None,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("--input-confidence") && e.contains("mpl"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_skip_2d_model_reads_the_2d_beside_the_representation() {
    let m = tiny_with(InputConfidence::AsGiven, Skip2d::Linear);
    let s = m.get::<StaTfm>().unwrap();
    assert!(m.store.id("skip_2d.weight").is_some() && m.store.id("skip_2d.bias").is_some());
    let (x, y) = (window(1), window(2));
    // The cached path (representation, then the rest) is the whole path.
    let fb = m.model.frozen_backbone().unwrap();
    let mut tape = Tape::new();
    let mut f = Fwd::new(&mut tape, &m.store);
    let rep = fb.representation(&mut f, &input(&x), &Device::Cpu).unwrap();
    let rep = f.tape.value(rep).to_vec().unwrap();
    let cached = fb
        .predict_from_rep(&mut f, rep.clone(), &input(&x), &Device::Cpu)
        .unwrap();
    let cached = f.tape.value(cached).to_vec().unwrap();
    assert!(max_diff(&cached, &predict(&m, &x)) <= 1e-6);
    // With the representation held, other 2D gives another pose: the skip is live.
    let other = fb
        .predict_from_rep(&mut f, rep.clone(), &input(&y), &Device::Cpu)
        .unwrap();
    assert!(max_diff(&f.tape.value(other).to_vec().unwrap(), &cached) > 1e-6);
    // Without the 2D it refuses, saying what it needs.
    let r = f.tape.leaf(
        Tensor::from_vec(&Device::Cpu, &[V, T, 17, s.cfg.backbone.dim_rep], rep).unwrap(),
        false,
    );
    let e = s
        .forward_from_rep(&mut f, r, &[1.0; V * T], 1)
        .unwrap_err()
        .to_string();
    assert!(e.contains("skip_2d") && e.contains("2D"), "{e}");
    // A model without it has no such tensors and the cached path ignores the 2D there.
    let plain = tiny(InputConfidence::AsGiven);
    assert!(plain.store.id("skip_2d.weight").is_none());
    // Metadata: `linear` written, `off` left out.
    let mut meta = Meta::new();
    Skip2d::Off.write(SKIP_2D_KEY, &mut meta);
    assert!(meta.is_empty());
    let cfg = StaTfmConfig::from_metadata(&m.model.metadata()).unwrap();
    assert_eq!(cfg.skip_2d, Skip2d::Linear);
}
