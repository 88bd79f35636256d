//! Training's view order: the permutations drawn, what a permutation moves, and
//! that a run records its order.

mod common;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sta_tfm::data::dataset::{self, Dataset, Split, SplitConfig};
use sta_tfm::data::motion::{self, LoadOptions};
use sta_tfm::data::rig::{self, order::permute_blocks, RigConfig, ViewOrder};
use sta_tfm::data::skeleton::J;
use sta_tfm::tensor::Device;
use sta_tfm::train::run::{self, TrainConfig};
use std::collections::BTreeMap;
use std::path::Path;

#[test]
fn view_orders_draw_the_permutations_they_promise() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    assert_eq!(ViewOrder::Given.draw(4, &mut rng), vec![0, 1, 2, 3]);
    let count = |o: ViewOrder, rng: &mut ChaCha8Rng| {
        let mut seen: BTreeMap<Vec<usize>, usize> = BTreeMap::new();
        for _ in 0..4800 {
            *seen.entry(o.draw(4, rng)).or_default() += 1;
        }
        seen
    };
    // Shuffle: all 24 orders of 4 views, uniformly (200 expected each, sd ~14; allow 4 sd).
    let s = count(ViewOrder::Shuffle, &mut rng);
    assert_eq!(s.len(), 24);
    for (p, n) in &s {
        assert!((n.abs_diff(200)) < 56, "{p:?} drawn {n} times of 4800");
    }
    // Ring: 4 starts x 2 directions, neighbours around the rig stay neighbours (600 each, sd ~23).
    let r = count(ViewOrder::Ring, &mut rng);
    assert_eq!(r.len(), 8, "{r:?}");
    for (p, n) in &r {
        assert!((n.abs_diff(600)) < 92, "{p:?} drawn {n} times of 4800");
        let step = (p[1] + 4 - p[0]) % 4;
        assert!(step == 1 || step == 3, "{p:?}");
        assert!(
            (0..4).all(|k| (p[(k + 1) % 4] + 4 - p[k]) % 4 == step),
            "{p:?}"
        );
    }
}

#[test]
fn a_permutation_moves_every_view_indexed_tensor_together() {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/mocap/02_01.amc");
    let m = motion::resample(
        &motion::load_file(&p, &LoadOptions::default()).unwrap(),
        30.0,
    )
    .unwrap();
    let cfg = RigConfig {
        view_drop: 0.5,
        ..RigConfig::wide()
    };
    let w = rig::clip_windows(&cfg, &m, 0).unwrap().remove(0);
    let perm = vec![2, 0, 3, 1];
    let q = w.with_view_order(&perm);
    let (t, per) = (cfg.window, cfg.window * J * 3);
    for (k, &v) in perm.iter().enumerate() {
        assert_eq!(q.x2d[k * per..(k + 1) * per], w.x2d[v * per..(v + 1) * per]);
        assert_eq!(
            q.x2d_px[k * per..(k + 1) * per],
            w.x2d_px[v * per..(v + 1) * per]
        );
        assert_eq!(q.mask[k * t..(k + 1) * t], w.mask[v * t..(v + 1) * t]);
        assert_eq!(
            q.cameras[k * 18..(k + 1) * 18],
            w.cameras[v * 18..(v + 1) * 18]
        );
    }
    // What has no view axis stays.
    assert_eq!(
        (&q.target, &q.target_m, &q.frame_weight),
        (&w.target, &w.target_m, &w.frame_weight)
    );
    // A cached representation [V, T, J, R] moves by view blocks the same way.
    let rep: Vec<f32> = (0..4 * 6).map(|x| x as f32).collect();
    assert_eq!(
        permute_blocks(&rep, &perm),
        [
            12., 13., 14., 15., 16., 17., 0., 1., 2., 3., 4., 5., 18., 19., 20., 21., 22., 23., 6.,
            7., 8., 9., 10., 11.
        ]
    );
}

#[test]
fn a_run_records_its_view_order_and_shuffling_changes_what_it_sees() {
    let dir = std::env::temp_dir().join(format!("sta-view-order-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let clips = common::walk_clips(6, 30, 60);
    let rig = RigConfig {
        window: 9,
        stride: 9,
        ..RigConfig::wide()
    };
    let split = SplitConfig {
        test: 0.0,
        val: 0.2,
        ..Default::default()
    };
    dataset::write(&dir.join("ds"), &clips, &rig, &split, &mut |_, _| {}).unwrap();
    let ds = Dataset::open(&dir.join("ds")).unwrap();
    assert!(!ds.load(Split::Train).unwrap().is_empty());
    // New runs shuffle; checkpoints from before the choice read as the paper's given order.
    assert_eq!(TrainConfig::default().view_order, ViewOrder::Shuffle);
    let mut old = serde_json::to_value(TrainConfig::default()).unwrap();
    old.as_object_mut().unwrap().remove("view_order");
    let old: TrainConfig = serde_json::from_value(old).unwrap();
    assert_eq!(old.view_order, ViewOrder::Given);
    let mut losses = Vec::new();
    for order in [ViewOrder::Given, ViewOrder::Shuffle] {
        let cfg = TrainConfig {
            arch: "sta-tfm".into(),
            preset: "tiny".into(),
            epochs: 1,
            batch: 4,
            view_order: order,
            ..Default::default()
        };
        let out = dir.join(format!("{order:?}"));
        run::train(&cfg, &ds, &out, &Device::Cpu, None, None).unwrap();
        let ck = sta_tfm::train::checkpoint::load_checkpoint(
            &out.join("latest.safetensors"),
            &Device::Cpu,
        )
        .unwrap();
        assert_eq!(ck.cfg.view_order, order);
        losses.push(std::fs::read_to_string(out.join("steps.csv")).unwrap());
    }
    // STA-TFM's view embeddings tie each slot to its position, so the order changes the loss.
    assert_ne!(
        losses[0], losses[1],
        "shuffled views trained like the given order"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
