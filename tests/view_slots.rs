//! STA-TFM's `view_slots`: a `shared` model has no per-slot parameters, so it
//! gives the same pose for the views in any order (a missing view included);
//! `per-slot` stays what every file before the option was; training refuses
//! `shared` with an anchored target and a `--view-slots` its `--init` or
//! `--resume` file does not have.

mod common;

use common::{f32s, rand_vec};
use sta_tfm::autograd::Tape;
use sta_tfm::model::fusion::VIEW_SLOTS_KEY;
use sta_tfm::model::{LoadedModel, ModelConfig, StaTfm, StaTfmConfig, ViewSlots};
use sta_tfm::nn::{Builder, Fwd, ParamStore};
use sta_tfm::train::run::{self, view_slots_of, TargetYaw, TrainConfig};
use sta_tfm::{Device, Tensor};
use std::path::Path;

const V: usize = 4;
const T: usize = 9;
const PER_VIEW: usize = T * 17 * 3;

fn tiny(slots: ViewSlots) -> LoadedModel {
    let cfg = StaTfmConfig {
        view_slots: slots,
        ..StaTfmConfig::tiny()
    };
    let mut store = ParamStore::new();
    let model = cfg
        .build(&mut Builder::new(&mut store, &Device::Cpu, 3))
        .unwrap();
    LoadedModel { model, store }
}

/// x: [1, V, T, 17, 3], mask: [1, V, T] -> [1, T, 17, 3].
fn pose(m: &LoadedModel, x: &[f32], mask: &[f32]) -> Vec<f32> {
    let mut tape = Tape::new();
    let mut f = Fwd::new(&mut tape, &m.store);
    let xv = f.tape.leaf(
        Tensor::from_vec(&Device::Cpu, &[1, V, T, 17, 3], x.to_vec()).unwrap(),
        false,
    );
    let y = m
        .get::<StaTfm>()
        .unwrap()
        .forward(&mut f, xv, mask)
        .unwrap();
    f.tape.value(y).to_vec().unwrap()
}

fn permutations(n: usize) -> Vec<Vec<usize>> {
    if n == 0 {
        return vec![vec![]];
    }
    let mut out = Vec::new();
    for p in permutations(n - 1) {
        for k in 0..n {
            let mut q = p.clone();
            q.insert(k, n - 1);
            out.push(q);
        }
    }
    out
}

/// The views handed over in the order `perm` (slot k gets view perm[k]).
fn reorder(x: &[f32], mask: &[f32], perm: &[usize]) -> (Vec<f32>, Vec<f32>) {
    let x = perm
        .iter()
        .flat_map(|&v| x[v * PER_VIEW..(v + 1) * PER_VIEW].to_vec())
        .collect();
    let mask = perm
        .iter()
        .flat_map(|&v| mask[v * T..(v + 1) * T].to_vec())
        .collect();
    (x, mask)
}

/// The largest difference between two poses over all 24 orders, against the given order's.
fn spread_over_orders(m: &LoadedModel, x: &[f32], mask: &[f32]) -> f32 {
    let base = pose(m, x, mask);
    let perms = permutations(V);
    assert_eq!(perms.len(), 24);
    perms
        .iter()
        .map(|p| {
            let (xp, mp) = reorder(x, mask, p);
            pose(m, &xp, &mp)
                .iter()
                .zip(&base)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f32::max)
        })
        .fold(0.0, f32::max)
}

#[test]
fn a_shared_slot_model_gives_the_same_pose_for_the_views_in_any_order() {
    let x = f32s(&rand_vec(11, V * PER_VIEW, -1.0, 1.0));
    // View 1 missing for the whole window, view 3 in frames 2 and 5 (detector flicker).
    let mut mask = vec![1.0f32; V * T];
    mask[T..2 * T].fill(0.0);
    mask[3 * T + 2] = 0.0;
    mask[3 * T + 5] = 0.0;
    let shared = tiny(ViewSlots::Shared);
    let names: Vec<String> = shared.store.iter().map(|(_, p)| p.name.clone()).collect();
    assert!(
        !names
            .iter()
            .any(|n| n == "view_embed" || n == "weighted_mean.weight"),
        "a shared-slot model has a per-slot parameter: {names:?}"
    );
    let y = pose(&shared, &x, &mask);
    let scale = y.iter().fold(0.0f32, |a, b| a.max(b.abs()));
    assert!(
        scale > 1e-3,
        "the pose is ~0 ({scale}), the check would be empty"
    );
    // Permuting the views permutes the fusion's tokens, which every shared-slot stage treats
    // alike, so only the order of the float sums over views (attention's softmax and its
    // weighted sum, the mean) changes: f32 rounding, ~1e-7 relative per operation over a few
    // layers of 4-term sums, far below 1e-5 of the pose's size.
    let spread = spread_over_orders(&shared, &x, &mask);
    assert!(
        spread <= 1e-5 * scale.max(1.0),
        "shared slots: the pose moves by {spread} (pose size {scale}) over the 24 orders"
    );
    // The same views through a per-slot model do depend on the order: the check above has teeth.
    let per_slot = tiny(ViewSlots::PerSlot);
    let spread = spread_over_orders(&per_slot, &x, &mask);
    assert!(
        spread > 1e-4,
        "per-slot: the pose moves only {spread} over the orders"
    );
}

#[test]
fn per_slot_is_the_default_and_reads_as_every_file_before_the_option() {
    for preset in ["paper", "small", "tiny"] {
        assert_eq!(
            StaTfmConfig::preset(preset).unwrap().view_slots,
            ViewSlots::PerSlot
        );
    }
    // Per-slot writes no entry (its files hold what every file before the option did: the
    // shipped model's entries, tests/models.rs), reads back from none, and from an explicit one.
    let mut meta = StaTfmConfig::small().to_metadata();
    assert_eq!(meta.get(VIEW_SLOTS_KEY), None);
    assert_eq!(
        StaTfmConfig::from_metadata(&meta).unwrap(),
        StaTfmConfig::small()
    );
    meta.insert(VIEW_SLOTS_KEY.into(), "per-slot".into());
    assert_eq!(
        StaTfmConfig::from_metadata(&meta).unwrap(),
        StaTfmConfig::small()
    );
    let shared = StaTfmConfig {
        view_slots: ViewSlots::Shared,
        ..StaTfmConfig::small()
    };
    assert_eq!(
        StaTfmConfig::from_metadata(&shared.to_metadata()).unwrap(),
        shared
    );
    meta.insert(VIEW_SLOTS_KEY.into(), "shared".into());
    assert_eq!(
        StaTfmConfig::from_metadata(&meta).unwrap().view_slots,
        ViewSlots::Shared
    );
    meta.insert(VIEW_SLOTS_KEY.into(), "per-view".into());
    let e = StaTfmConfig::from_metadata(&meta).unwrap_err().to_string();
    assert!(
        e.contains("view_slots") && e.contains("per-slot or shared"),
        "{e}"
    );
    // The paper-rig model (written before the option) loads as per-slot with its per-slot tensors.
    let shipped =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("weights/sta-tfm-small-paper-rig.safetensors");
    let m = LoadedModel::load(&shipped, &Device::Cpu).unwrap();
    assert_eq!(view_slots_of(&m).unwrap(), ViewSlots::PerSlot);
    let names: Vec<String> = m.store.iter().map(|(_, p)| p.name.clone()).collect();
    for n in ["view_embed", "weighted_mean.weight", "weighted_mean.bias"] {
        assert!(names.iter().any(|x| x == n), "{n} missing from {names:?}");
    }
    // A serialized TrainConfig from before the option asks for nothing.
    let mut old = serde_json::to_value(TrainConfig::default()).unwrap();
    old.as_object_mut().unwrap().remove("view_slots");
    let old: TrainConfig = serde_json::from_value(old).unwrap();
    assert_eq!(old.view_slots, None);
}

#[test]
fn training_refuses_shared_slots_with_an_anchored_target_and_a_mismatched_file() {
    let dir = std::env::temp_dir().join(format!("sta-view-slots-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let ds = common::tiny_walk_dataset(&dir.join("ds"), T);
    let tiny_run = |slots: Option<ViewSlots>, yaw: TargetYaw| TrainConfig {
        arch: "sta-tfm".into(),
        preset: "tiny".into(),
        epochs: 1,
        batch: 4,
        max_train: Some(4),
        max_val: Some(2),
        view_slots: slots,
        target_yaw: Some(yaw),
        ..Default::default()
    };
    // shared + anchored: refused, saying why.
    let e = run::train(
        &tiny_run(Some(ViewSlots::Shared), TargetYaw::Anchored),
        &ds,
        &dir.join("anchored"),
        &Device::Cpu,
        None,
        None,
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("shared") && e.contains("free") && e.contains("first"),
        "{e}"
    );
    // shared + free trains, and the weights say shared.
    let out = dir.join("shared");
    run::train(
        &tiny_run(Some(ViewSlots::Shared), TargetYaw::Free),
        &ds,
        &out,
        &Device::Cpu,
        None,
        None,
    )
    .unwrap();
    let latest = out.join("latest.safetensors");
    let m = LoadedModel::load(&latest, &Device::Cpu).unwrap();
    assert_eq!(view_slots_of(&m).unwrap(), ViewSlots::Shared);
    // --resume of that run asking for per-slot: refused, naming the file and the option.
    let e = run::train(
        &tiny_run(Some(ViewSlots::PerSlot), TargetYaw::Free),
        &ds,
        &dir.join("resumed"),
        &Device::Cpu,
        Some(&latest),
        None,
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("--view-slots per-slot") && e.contains("--resume") && e.contains("shared"),
        "{e}"
    );
    // --init from it asking for per-slot: refused the same way.
    let e = run::train(
        &TrainConfig {
            init: Some(latest.clone()),
            ..tiny_run(Some(ViewSlots::PerSlot), TargetYaw::Free)
        },
        &ds,
        &dir.join("init"),
        &Device::Cpu,
        None,
        None,
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("--view-slots per-slot") && e.contains("--init"),
        "{e}"
    );
    // --init from it with no target yaw asked: the model's own (free) is kept, so the
    // shared-slot model fine-tunes instead of being refused as anchored.
    let tuned = dir.join("tuned");
    run::train(
        &TrainConfig {
            init: Some(latest.clone()),
            target_yaw: None,
            ..tiny_run(None, TargetYaw::Free)
        },
        &ds,
        &tuned,
        &Device::Cpu,
        None,
        None,
    )
    .unwrap();
    let file = sta_tfm::io::tensors::read(&tuned.join("latest.safetensors")).unwrap();
    assert_eq!(file.metadata["target_yaw"], "free");
    let _ = std::fs::remove_dir_all(&dir);
}
