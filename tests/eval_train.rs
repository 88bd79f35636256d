//! Metrics with known answers, the optimizer and schedule, checkpoint resume
//! bit for bit, and short training runs that lower validation P-MPJPE.

mod common;

use glam::{DMat3, DVec3};
use sta_tfm::data::dataset::{self, Dataset, SplitConfig};
use sta_tfm::data::rig::RigConfig;
use sta_tfm::data::skeleton::J;
use sta_tfm::eval::metrics::Accumulator;
use sta_tfm::eval::{procrustes, savgol};
use sta_tfm::ops::adamw::{self, AdamWConfig};
use sta_tfm::train::cache::CachePrecision;
use sta_tfm::train::run::{self, TrainConfig};
use sta_tfm::train::schedule::Cosine;
use sta_tfm::{Device, Tensor};
use std::path::{Path, PathBuf};

fn pose(seed: u64) -> Vec<DVec3> {
    let v = common::rand_vec(seed, J * 3, -0.5, 0.5);
    let mut p: Vec<DVec3> = v.chunks(3).map(|c| DVec3::new(c[0], c[1], c[2])).collect();
    let r = p[0];
    for q in p.iter_mut() {
        *q -= r;
    }
    p
}

fn flat(p: &[DVec3]) -> Vec<f32> {
    p.iter()
        .flat_map(|q| [q.x as f32, q.y as f32, q.z as f32])
        .collect()
}

#[test]
fn a_rotated_scaled_shifted_copy_has_zero_p_mpjpe() {
    let g = pose(1);
    let r = DMat3::from_euler(glam::EulerRot::ZYX, 0.7, -0.3, 1.1);
    let p: Vec<DVec3> = g
        .iter()
        .map(|q| 2.5 * (r * *q) + DVec3::new(0.3, -1.0, 2.0))
        .collect();
    let a = procrustes::align(&p, &g);
    let err = a
        .iter()
        .zip(&g)
        .map(|(x, y)| (*x - *y).length())
        .fold(0.0, f64::max);
    assert!(err < 1e-9, "{err}");
    let mut acc = Accumulator::default();
    acc.add(0, &flat(&p), &flat(&g), &[1.0]);
    // The accumulator reads f32 coordinates: 1e-3 mm (a micrometre) covers their rounding.
    assert!(
        acc.summary().p_mpjpe.mean < 1e-3,
        "{}",
        acc.summary().p_mpjpe.mean
    );
    assert_eq!(acc.summary().map.mean, 100.0);
}

#[test]
fn a_known_offset_gives_a_known_mpjpe() {
    // Ground truth g_j = (0, 0, 0.1 j) m; the prediction moves every non-root joint 10 mm
    // along x (orthogonal to g). MPJPE first applies the least-squares scale
    // s = sum p.g / sum p.p = G / (G + 16 * 0.01^2), G = sum |g_j|^2 = 0.01 * sum j^2,
    // so joint j is off by sqrt(((s - 1) 0.1 j)^2 + (0.01 s)^2) for j > 0.
    let g: Vec<DVec3> = (0..J)
        .map(|j| DVec3::new(0.0, 0.0, 0.1 * j as f64))
        .collect();
    let p: Vec<DVec3> = g
        .iter()
        .enumerate()
        .map(|(j, q)| {
            if j == 0 {
                *q
            } else {
                *q + DVec3::new(0.010, 0.0, 0.0)
            }
        })
        .collect();
    let big_g: f64 = (0..J).map(|j| (0.1 * j as f64).powi(2)).sum();
    let s = big_g / (big_g + 16.0 * 1e-4);
    let want = 1000.0
        * (1..J)
            .map(|j| (((s - 1.0) * 0.1 * j as f64).powi(2) + (0.01 * s).powi(2)).sqrt())
            .sum::<f64>()
        / J as f64;
    assert!((want - 10.0 * 16.0 / 17.0).abs() < 0.01); // about 9.41 mm
    let mut acc = Accumulator::default();
    acc.add(0, &flat(&p), &flat(&g), &[1.0]);
    let got = acc.summary().mpjpe.mean;
    // f32 coordinates: 1e-3 mm.
    assert!((got - want).abs() < 1e-3, "{got} vs {want}");
}

#[test]
fn a_mirrored_pose_is_not_aligned_away() {
    let g = pose(2);
    let p: Vec<DVec3> = g.iter().map(|q| DVec3::new(-q.x, q.y, q.z)).collect();
    let a = procrustes::align(&p, &g);
    let err = a
        .iter()
        .zip(&g)
        .map(|(x, y)| (*x - *y).length())
        .sum::<f64>()
        / J as f64;
    assert!(err > 0.05, "a reflection was used: residual {err}");
}

#[test]
fn velocity_error_of_a_constant_offset_is_zero() {
    let (g0, g1) = (pose(3), pose(4));
    let off = DVec3::new(0.0, 0.02, 0.0);
    let pred: Vec<f32> = [&g0, &g1]
        .iter()
        .flat_map(|g| flat(&g.iter().map(|q| *q + off).collect::<Vec<_>>()))
        .collect();
    let gt: Vec<f32> = [&g0, &g1].iter().flat_map(|g| flat(g)).collect();
    let mut acc = Accumulator::default();
    acc.add(0, &pred, &gt, &[1.0, 1.0]);
    assert!(
        acc.summary().p_mpjve.mean < 1e-3,
        "{}",
        acc.summary().p_mpjve.mean
    );
}

#[test]
fn savitzky_golay_keeps_polynomials_of_its_order() {
    // A quadratic in time is reproduced exactly by an order-2 filter, ends included.
    let x: Vec<f32> = (0..20)
        .map(|t| (0.5 * t as f32 * t as f32 - 3.0 * t as f32 + 1.0) / 100.0)
        .collect();
    let y = savgol::smooth(&x, 20, 1, 7, 2);
    for (a, b) in x.iter().zip(&y) {
        assert!((a - b).abs() < 1e-5, "{a} vs {b}");
    }
    // And it reduces white noise.
    let noise = common::rand_vec(5, 200, -1.0, 1.0);
    let n: Vec<f32> = noise.iter().map(|&v| v as f32).collect();
    let s = savgol::smooth(&n, 200, 1, 9, 2);
    let var = |v: &[f32]| v.iter().map(|a| a * a).sum::<f32>() / v.len() as f32;
    assert!(var(&s) < 0.5 * var(&n));
}

#[test]
fn adamw_step_equals_a_hand_computed_step() {
    // One step from m = v = 0 at step 1: m = 0.1 g, v = 0.001 g^2, bias-corrected m/bc1 = g,
    // v/bc2 = g^2, so p' = p (1 - lr wd) - lr g / (|g| + eps).
    let cfg = AdamWConfig {
        lr: 0.1,
        weight_decay: 0.5,
        max_grad_norm: None,
        ..Default::default()
    };
    let (p0, g) = (2.0f32, -4.0f32);
    let mut p = Tensor::from_vec(&Device::Cpu, &[1], vec![p0]).unwrap();
    let gt = Tensor::from_vec(&Device::Cpu, &[1], vec![g]).unwrap();
    let (mut m, mut v) = (
        Tensor::zeros(&Device::Cpu, &[1]),
        Tensor::zeros(&Device::Cpu, &[1]),
    );
    adamw::step(
        &mut p,
        &gt,
        &mut m,
        &mut v,
        &Tensor::zeros(&Device::Cpu, &[1]),
        1,
        &cfg,
    )
    .unwrap();
    let want = p0 * (1.0 - 0.1 * 0.5) - 0.1 * g / (g.abs() + 1e-8);
    assert!(
        (p.to_vec().unwrap()[0] - want).abs() < 1e-6,
        "{} vs {want}",
        p.to_vec().unwrap()[0]
    );
}

#[test]
fn clipping_caps_the_gradient_norm() {
    // |g| = 10 with max norm 1: the clipped gradient is g / 10 (up to PyTorch's 1e-6).
    let c: f64 = adamw::cpu::clip_factor(100.0f64, Some(1.0));
    assert!((c - 1.0 / (10.0 + 1e-6)).abs() < 1e-12);
    assert_eq!(adamw::cpu::clip_factor(0.25f64, Some(1.0)), 1.0);
    assert_eq!(adamw::cpu::clip_factor(1e9f64, None), 1.0);
}

#[test]
fn the_cosine_schedule_hits_its_endpoints() {
    let s = Cosine {
        lr: 1e-3,
        min_lr: 1e-5,
        total_steps: 101,
    };
    assert_eq!(s.at(0), 1e-3);
    assert!((s.at(100) - 1e-5).abs() < 1e-12);
    assert!((s.at(50) - (1e-5 + 0.5 * (1e-3 - 1e-5))).abs() < 1e-9);
    assert!(s.at(200) == s.at(100));
}

fn tiny_dataset() -> PathBuf {
    let dir = std::env::temp_dir().join(format!("sta-train-ds-{}", std::process::id()));
    if dir.join("dataset.json").exists() {
        return dir;
    }
    // Ten short clips cut from the walk, so each split has some.
    let clips = common::walk_clips(10, 30, 60);
    let rig = RigConfig {
        window: 9,
        stride: 9,
        seed: 3,
        ..Default::default()
    };
    dataset::write(
        &dir,
        &clips,
        &rig,
        &SplitConfig {
            test: 0.2,
            val: 0.25,
            ..Default::default()
        },
        &mut |_, _| {},
    )
    .unwrap();
    dir
}

fn quick_cfg(arch: &str) -> TrainConfig {
    TrainConfig {
        arch: arch.into(),
        preset: "tiny".into(),
        epochs: 2,
        batch: 4,
        lr: 3e-3,
        finetune_backbone: true,
        ..Default::default()
    }
}

#[test]
fn resuming_continues_bit_for_bit() {
    resume_case(quick_cfg("sta-tfm"), "live", true);
    // A frozen backbone trains from its cached output: the cache is rebuilt on resume, identically.
    resume_case(
        TrainConfig {
            finetune_backbone: false,
            ..quick_cfg("sta-tfm")
        },
        "cached",
        false,
    );
}

/// Train straight, and in two runs resumed from the first's checkpoint: the
/// loss curves and weights agree bit for bit. With `rerun`, the second epoch
/// is then run once more from the epoch-1 checkpoint, as after a crash that
/// came after steps.csv rows were written but before the next checkpoint:
/// steps.csv must not repeat those steps.
fn resume_case(cfg: TrainConfig, tag: &str, rerun: bool) {
    let _serial = common::serial();
    let ds = Dataset::open(&tiny_dataset()).unwrap();
    let base = std::env::temp_dir().join(format!("sta-resume-{tag}-{}", std::process::id()));
    let (a, b) = (base.join("straight"), base.join("resumed"));
    run::train(&cfg, &ds, &a, &Device::Cpu, None, None).unwrap();
    run::train(&cfg, &ds, &b, &Device::Cpu, None, Some(1)).unwrap();
    let epoch1 = base.join("epoch1.safetensors");
    std::fs::copy(b.join("latest.safetensors"), &epoch1).unwrap();
    run::train(&cfg, &ds, &b, &Device::Cpu, Some(&epoch1), None).unwrap();
    let steps = |d: &Path| std::fs::read_to_string(d.join("steps.csv")).unwrap();
    assert_eq!(
        steps(&a),
        steps(&b),
        "the loss curve after resuming differs"
    );
    let (wa, wb) = (
        sta_tfm::io::tensors::read(&a.join("latest.safetensors")).unwrap(),
        sta_tfm::io::tensors::read(&b.join("latest.safetensors")).unwrap(),
    );
    for (k, t) in &wa.tensors {
        assert_eq!(t.data, wb.tensors[k].data, "{k} differs");
    }
    if rerun {
        run::train(&cfg, &ds, &b, &Device::Cpu, Some(&epoch1), None).unwrap();
        assert_eq!(
            steps(&a),
            steps(&b),
            "resuming again from the epoch-1 checkpoint repeated steps.csv rows"
        );
        let epochs = std::fs::read_to_string(b.join("log.jsonl")).unwrap();
        assert_eq!(epochs.lines().count(), 2, "log.jsonl: {epochs}");
    }
    let _ = std::fs::remove_dir_all(&base);
}

/// A run stopped inside an epoch (`stop_after`, as a kill between mid-epoch
/// checkpoints leaves it: the last checkpoint is mid-epoch) and resumed gives the
/// straight run's loss curve, epoch log and weights bit for bit; so does one stopped
/// inside the second epoch, after checkpoints every 2 steps.
#[test]
fn resuming_inside_an_epoch_continues_bit_for_bit() {
    use sta_tfm::train::checkpoint::load_checkpoint;
    use sta_tfm::train::run::{MidEpoch, RunBudget};
    let _serial = common::serial();
    let ds = Dataset::open(&tiny_dataset()).unwrap();
    // One window a batch, so an epoch has steps enough to stop between.
    let cfg = TrainConfig {
        mid_epoch: MidEpoch::Never,
        batch: 1,
        ..quick_cfg("sta-tfm")
    };
    let per_epoch = ds
        .load(dataset::Split::Train)
        .unwrap()
        .len()
        .div_ceil(cfg.batch) as u64;
    assert!(
        per_epoch >= 4,
        "{per_epoch} steps an epoch: too few to stop inside one"
    );
    let base = std::env::temp_dir().join(format!("sta-resume-mid-{}", std::process::id()));
    let straight = base.join("straight");
    run::train(&cfg, &ds, &straight, &Device::Cpu, None, None).unwrap();
    let read = |d: &Path, f: &str| std::fs::read_to_string(d.join(f)).unwrap();
    for (tag, stop, every) in [
        ("first", per_epoch / 2, MidEpoch::Never),
        ("second", per_epoch + per_epoch / 2 + 1, MidEpoch::Steps(2)),
    ] {
        let dir = base.join(tag);
        let stopped = TrainConfig {
            stop_after: Some(RunBudget::Steps(stop)),
            mid_epoch: every,
            ..cfg.clone()
        };
        let r = run::train(&stopped, &ds, &dir, &Device::Cpu, None, None).unwrap();
        let ck = load_checkpoint(&r.latest, &Device::Cpu).unwrap();
        assert_eq!(ck.opt.step, stop, "{tag}: the checkpoint's step");
        let w = ck.within.expect("a checkpoint inside the epoch");
        assert_eq!(
            (ck.epoch as u64, w.batches as u64),
            (stop / per_epoch, stop % per_epoch),
            "{tag}: where the checkpoint is"
        );
        assert!(w.seen > 0 && w.loss_sum > 0.0, "{tag}: {w:?}");
        // A garbled position is refused by name, not read as the epoch's start.
        let mut f = sta_tfm::io::tensors::read(&r.latest).unwrap();
        f.metadata.insert("epoch_progress".into(), "7 x".into());
        let refs: Vec<(String, Vec<usize>, &[f32])> = f
            .tensors
            .iter()
            .map(|(k, t)| (k.clone(), t.shape.clone(), t.data.as_slice()))
            .collect();
        let bad = base.join(format!("{tag}-garbled.safetensors"));
        sta_tfm::io::tensors::write(&bad, &refs, &f.metadata).unwrap();
        let e = load_checkpoint(&bad, &Device::Cpu).unwrap_err().to_string();
        assert!(
            e.contains("garbled.safetensors") && e.contains("epoch_progress") && e.contains("7 x"),
            "{e}"
        );
        assert_eq!(
            read(&dir, "steps.csv").lines().count(),
            stop as usize + 1,
            "{tag}: steps.csv rows (a header, then a step per row)"
        );
        run::train(&cfg, &ds, &dir, &Device::Cpu, Some(&r.latest), None).unwrap();
        assert_eq!(
            read(&straight, "steps.csv"),
            read(&dir, "steps.csv"),
            "{tag}: the loss curve after resuming differs"
        );
        // The epoch log's train loss and validation match (its seconds do not).
        let fields = |d: &Path| -> Vec<(f64, f64, f64)> {
            read(d, "log.jsonl")
                .lines()
                .map(|l| {
                    let v: serde_json::Value = serde_json::from_str(l).unwrap();
                    let f = |k: &str| v[k].as_f64().unwrap();
                    (f("train_loss"), f("val_loss"), f("val_p_mpjpe_mm"))
                })
                .collect()
        };
        assert_eq!(fields(&straight), fields(&dir), "{tag}: log.jsonl");
        let (wa, wb) = (
            sta_tfm::io::tensors::read(&straight.join("latest.safetensors")).unwrap(),
            sta_tfm::io::tensors::read(&dir.join("latest.safetensors")).unwrap(),
        );
        for (k, t) in &wa.tensors {
            assert_eq!(t.data, wb.tensors[k].data, "{tag}: {k} differs");
        }
        assert!(
            !wb.metadata.contains_key("epoch_progress"),
            "{tag}: the finished run's checkpoint is still marked mid-epoch"
        );
    }
    let _ = std::fs::remove_dir_all(&base);
}

/// A run records its CPU time: each epoch's in log.jsonl and epochs.csv, the
/// run's total in every checkpoint and in the model exported from one. A resumed
/// run adds its own to its checkpoint's; one resumed from a checkpoint that
/// records none records none, rather than a total that leaves part of the run
/// out. Readings of the process's CPU clock around each call bound the figures
/// from above (other tests' threads can only add to those readings).
#[cfg(unix)]
#[test]
fn a_runs_cpu_time_is_recorded_and_carried_over_resumes() {
    use sta_tfm::train::checkpoint::{export_model, load_checkpoint, CPU_SECONDS_KEY};
    use sta_tfm::train::log::process_cpu_seconds;
    let _serial = common::serial();
    let ds = Dataset::open(&tiny_dataset()).unwrap();
    let cfg = quick_cfg("sta-tfm");
    let base = std::env::temp_dir().join(format!("sta-cpu-time-{}", std::process::id()));
    let clock = || process_cpu_seconds().expect("getrusage on unix");
    // The checkpoint holds the total to the millisecond.
    let ms = 1e-3;

    let a0 = clock();
    let fresh = base.join("fresh");
    let r = run::train(&cfg, &ds, &fresh, &Device::Cpu, None, Some(1)).unwrap();
    let a1 = clock();
    let total = r.cpu_seconds.expect("a fresh run records its CPU time");
    assert!(
        total > 0.0 && total <= a1 - a0,
        "{total} CPU-s, the clock moved {}",
        a1 - a0
    );
    let epoch = r.log[0].cpu_seconds.expect("the epoch's CPU time");
    assert!(epoch > 0.0 && epoch <= total, "epoch {epoch}, run {total}");
    let ck = load_checkpoint(&r.latest, &Device::Cpu).unwrap();
    let saved = ck.cpu_seconds.expect("the checkpoint's cpu_seconds");
    // Written after the epoch, before the run's last logs and plots.
    assert!(
        saved >= epoch - ms && saved <= total + ms,
        "checkpoint {saved}, epoch {epoch}, run {total}"
    );
    let csv = std::fs::read_to_string(fresh.join("epochs.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = header
        .iter()
        .position(|h| *h == "cpu_seconds")
        .expect("a cpu_seconds column");
    let cell: f64 = csv
        .lines()
        .nth(1)
        .unwrap()
        .split(',')
        .nth(col)
        .unwrap()
        .parse()
        .unwrap();
    assert_eq!(cell, epoch, "epochs.csv against log.jsonl");
    let model = base.join("model.safetensors");
    let ex = export_model(&r.latest, &model, &[]).unwrap();
    assert_eq!(ex.cpu_seconds, Some(saved), "export's report");
    let exported = sta_tfm::io::tensors::read(&model).unwrap();
    assert_eq!(
        exported.metadata[CPU_SECONDS_KEY].parse::<f64>().unwrap(),
        saved,
        "the exported model keeps the training record's CPU time"
    );

    // A checkpoint said to hold a million CPU-seconds: the resumed run adds its own.
    let rewrite = |name: &str, cpu: Option<&str>| {
        let mut f = sta_tfm::io::tensors::read(&r.latest).unwrap();
        match cpu {
            Some(v) => f.metadata.insert(CPU_SECONDS_KEY.into(), v.into()),
            None => f.metadata.remove(CPU_SECONDS_KEY),
        };
        let refs: Vec<(String, Vec<usize>, &[f32])> = f
            .tensors
            .iter()
            .map(|(k, t)| (k.clone(), t.shape.clone(), t.data.as_slice()))
            .collect();
        let p = base.join(name);
        sta_tfm::io::tensors::write(&p, &refs, &f.metadata).unwrap();
        p
    };
    let million = rewrite("million.safetensors", Some("1000000"));
    let b0 = clock();
    let r2 = run::train(
        &cfg,
        &ds,
        &base.join("million"),
        &Device::Cpu,
        Some(&million),
        None,
    )
    .unwrap();
    let b1 = clock();
    let total2 = r2
        .cpu_seconds
        .expect("a run resumed from a recorded total records one");
    assert!(
        total2 > 1e6 && total2 - 1e6 <= b1 - b0,
        "{total2} CPU-s after resuming from 1e6; the clock moved {}",
        b1 - b0
    );
    let second = r2
        .log
        .last()
        .and_then(|l| l.cpu_seconds)
        .expect("epoch 2's CPU time");
    assert!(
        second > 0.0 && second <= total2 - 1e6,
        "epoch 2 {second}, run {total2}"
    );
    let ck2 = load_checkpoint(&r2.latest, &Device::Cpu).unwrap();
    let saved2 = ck2.cpu_seconds.unwrap();
    assert!(
        saved2 >= 1e6 + second - ms && saved2 <= total2 + ms,
        "checkpoint {saved2}, epoch 2 {second}, run {total2}"
    );

    // No total recorded (a checkpoint from before): none is made up.
    let unknown = rewrite("unknown.safetensors", None);
    let r3 = run::train(
        &cfg,
        &ds,
        &base.join("unknown"),
        &Device::Cpu,
        Some(&unknown),
        None,
    )
    .unwrap();
    assert_eq!(
        r3.cpu_seconds, None,
        "a total without the checkpoint's part"
    );
    let ck3 = sta_tfm::io::tensors::read(&r3.latest).unwrap();
    assert!(!ck3.metadata.contains_key(CPU_SECONDS_KEY));
    assert!(
        r3.log.last().unwrap().cpu_seconds.is_some(),
        "the epoch's own is still measured"
    );

    // A malformed total is refused by name.
    let bad = rewrite("bad.safetensors", Some("-3"));
    let e = load_checkpoint(&bad, &Device::Cpu).unwrap_err().to_string();
    assert!(
        e.contains("bad.safetensors") && e.contains(CPU_SECONDS_KEY) && e.contains("-3"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&base);
}

/// `--epochs` with `--resume` lengthens a run: a finished 1-epoch run resumed
/// for 2 goes on for one more epoch on the cosine over two epochs' steps (each
/// step's rate in steps.csv is that schedule's, the first epoch's rows are kept),
/// and its checkpoints hold the new length. A length shorter than the epochs a
/// checkpoint has begun is refused by name; without one, the checkpoint's rules.
#[test]
fn epochs_with_resume_lengthens_the_run_on_the_new_schedule() {
    use sta_tfm::train::checkpoint::load_checkpoint;
    use sta_tfm::train::run::RunBudget;
    let _serial = common::serial();
    let ds = Dataset::open(&tiny_dataset()).unwrap();
    let one = TrainConfig {
        epochs: 1,
        ..quick_cfg("sta-tfm")
    };
    let base = std::env::temp_dir().join(format!("sta-lengthen-{}", std::process::id()));
    let dir = base.join("run");
    let r = run::train(&one, &ds, &dir, &Device::Cpu, None, None).unwrap();
    let per_epoch = load_checkpoint(&r.latest, &Device::Cpu).unwrap().opt.step;
    let done = base.join("epoch1.safetensors");
    std::fs::copy(&r.latest, &done).unwrap();
    let rows = |d: &Path| -> Vec<(u64, usize, f32)> {
        std::fs::read_to_string(d.join("steps.csv"))
            .unwrap()
            .lines()
            .skip(1)
            .map(|l| {
                let f: Vec<&str> = l.split(',').collect();
                (
                    f[0].parse().unwrap(),
                    f[1].parse().unwrap(),
                    f[3].parse().unwrap(),
                )
            })
            .collect()
    };
    let first = rows(&dir);

    // Without --epochs a finished run stays finished.
    let same = run::train(&one, &ds, &dir, &Device::Cpu, Some(&done), None).unwrap();
    assert_eq!(same.log.len(), 1, "no epoch added without --epochs");

    let longer = TrainConfig {
        resume_epochs: Some(2),
        ..one.clone()
    };
    let r2 = run::train(&longer, &ds, &dir, &Device::Cpu, Some(&done), None).unwrap();
    assert_eq!(r2.log.len(), 2, "one more epoch");
    let ck = load_checkpoint(&r2.latest, &Device::Cpu).unwrap();
    assert_eq!(
        (ck.cfg.epochs, ck.epoch, ck.opt.step),
        (2, 2, 2 * per_epoch)
    );
    let all = rows(&dir);
    assert_eq!(all.len() as u64, 2 * per_epoch);
    assert_eq!(
        &all[..first.len()],
        &first[..],
        "the first epoch's rows are kept"
    );
    let sched = Cosine {
        lr: one.lr,
        min_lr: one.min_lr,
        total_steps: 2 * per_epoch,
    };
    for &(step, epoch, lr) in &all[first.len()..] {
        // Row `step` is written after the step, taken at the rate of step - 1.
        assert_eq!(epoch, 2);
        assert_eq!(lr, sched.at(step - 1), "the rate of step {step}");
    }
    // The first of them is above where the 1-epoch schedule had ended (0).
    assert!(all[first.len()].2 > 0.0);

    // Shorter than begun: refused, by file and numbers. A checkpoint inside epoch 2 of 3:
    let three = TrainConfig {
        epochs: 3,
        stop_after: Some(RunBudget::Steps(per_epoch + 1)),
        ..one.clone()
    };
    let inside = run::train(&three, &ds, &base.join("inside"), &Device::Cpu, None, None).unwrap();
    let short = TrainConfig {
        resume_epochs: Some(1),
        ..one.clone()
    };
    let e = run::train(
        &short,
        &ds,
        &base.join("inside"),
        &Device::Cpu,
        Some(&inside.latest),
        None,
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("--epochs 1")
            && e.contains("latest.safetensors")
            && e.contains("done 1 of its 3 epochs and part of the next")
            && e.contains("at least 2"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&base);
}

/// `export` writes a checkpoint's model as a weights file: the model's tensors
/// bit for bit, no optimizer state or resume-only metadata, the notes added;
/// and refuses a file that is no checkpoint, a note on the model's config and
/// writing over the checkpoint, each by name, leaving the files as they were.
#[test]
fn export_writes_the_model_of_a_checkpoint_without_its_training_state() {
    use sta_tfm::model::LoadedModel;
    use sta_tfm::train::checkpoint::{export_model, load_checkpoint};
    let _serial = common::serial();
    let ds = Dataset::open(&tiny_dataset()).unwrap();
    let dir = std::env::temp_dir().join(format!("sta-export-{}", std::process::id()));
    let cfg = TrainConfig {
        epochs: 1,
        ..quick_cfg("sta-tfm")
    };
    run::train(&cfg, &ds, &dir, &Device::Cpu, None, None).unwrap();
    let ckpt = dir.join("latest.safetensors");
    let out = dir.join("model.safetensors");
    let notes = vec![("trained_on".to_string(), "ten walk clips".to_string())];
    let e = export_model(&ckpt, &out, &notes).unwrap();
    let (src, dst) = (
        sta_tfm::io::tensors::read(&ckpt).unwrap(),
        sta_tfm::io::tensors::read(&out).unwrap(),
    );
    let model_names: Vec<&String> = src
        .tensors
        .keys()
        .filter(|k| !k.starts_with("optim."))
        .collect();
    assert!(
        e.dropped > 0 && e.dropped + e.tensors == src.tensors.len(),
        "{e:?}"
    );
    assert_eq!(dst.tensors.keys().collect::<Vec<_>>(), model_names);
    for (k, t) in &dst.tensors {
        assert_eq!(t.shape, src.tensors[k].shape, "{k}");
        assert!(
            t.data
                .iter()
                .zip(&src.tensors[k].data)
                .all(|(a, b)| a.to_bits() == b.to_bits()),
            "{k} differs from the checkpoint's"
        );
    }
    for k in ["checkpoint", "state_prefix", "adamw", "loss_scale"] {
        assert!(
            src.metadata.contains_key(k) && !dst.metadata.contains_key(k),
            "{k}"
        );
    }
    for k in ["arch", "train_config", "epoch", "step", "bottleneck"] {
        assert_eq!(dst.metadata.get(k), src.metadata.get(k), "{k}");
    }
    assert_eq!(dst.metadata["trained_on"], "ten walk clips");
    assert_eq!((e.epoch, e.within), (Some(1), None));
    // It loads as a model, the same one the checkpoint holds.
    let (m, c) = (
        LoadedModel::load(&out, &Device::Cpu).unwrap(),
        load_checkpoint(&ckpt, &Device::Cpu).unwrap(),
    );
    assert_eq!(m.store.export().unwrap(), c.model.store.export().unwrap());

    let before = std::fs::read(&ckpt).unwrap();
    let refused = |from: &Path, to: &Path, notes: &[(String, String)], want: &[&str]| {
        let err = export_model(from, to, notes).unwrap_err().to_string();
        for w in want {
            assert!(err.contains(w), "{err:?} lacks {w:?}");
        }
    };
    refused(
        &out,
        &dir.join("again.safetensors"),
        &[],
        &["model.safetensors", "not a training checkpoint"],
    );
    let config_note = [("bottleneck".to_string(), "8".to_string())];
    refused(
        &ckpt,
        &dir.join("noted.safetensors"),
        &config_note,
        &["bottleneck", "configuration"],
    );
    refused(
        &ckpt,
        &ckpt,
        &[],
        &["latest.safetensors", "checkpoint itself"],
    );
    assert!(!dir.join("again.safetensors").exists() && !dir.join("noted.safetensors").exists());
    assert_eq!(
        std::fs::read(&ckpt).unwrap(),
        before,
        "a refused export changed the checkpoint"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_checkpoint_or_config_with_batch_0_is_refused_with_a_clear_error() {
    use sta_tfm::model::LoadedModel;
    use sta_tfm::ops::adamw::AdamWConfig;
    use sta_tfm::train::checkpoint::{load_checkpoint, save_checkpoint};
    use sta_tfm::train::precision::LossScaler;
    use sta_tfm::train::AdamW;
    let _serial = common::serial();
    let dir = std::env::temp_dir().join(format!("sta-batch0-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("batch0.safetensors");
    let m = LoadedModel::init("mpl", "tiny", &Device::Cpu, 0).unwrap();
    let opt = AdamW::new(AdamWConfig::default(), &m.store);
    let cfg = TrainConfig {
        batch: 0,
        ..Default::default()
    };
    save_checkpoint(&p, &m, &opt, 1, &cfg, &LossScaler::new(1.0)).unwrap();
    let e = load_checkpoint(&p, &Device::Cpu).unwrap_err().to_string();
    assert!(
        e.contains("batch0.safetensors") && e.contains("train_config") && e.contains("batch 0"),
        "{e}"
    );
    let ds = Dataset::open(&tiny_dataset()).unwrap();
    let e = run::train(&cfg, &ds, &dir.join("run"), &Device::Cpu, None, None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("batch 0"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn short_training_lowers_validation_p_mpjpe_on_every_device() {
    let _serial = common::serial();
    let ds = Dataset::open(&tiny_dataset()).unwrap();
    let mut devs = vec![Device::Cpu];
    devs.extend(common::gpu());
    for dev in devs {
        for arch in ["sta-tfm", "mpl"] {
            let out = std::env::temp_dir().join(format!(
                "sta-short-{}-{arch}-{}",
                std::process::id(),
                dev.gpu().is_some()
            ));
            let cfg = TrainConfig {
                epochs: 4,
                ..quick_cfg(arch)
            };
            let m0 = sta_tfm::model::LoadedModel::init(arch, "tiny", &dev, cfg.seed).unwrap();
            let val = ds.load(sta_tfm::data::dataset::Split::Val).unwrap();
            let vr: Vec<_> = val.iter().collect();
            let (_, before) = run::validate(&m0, &vr, None, 4, 9, 4, 1.0).unwrap();
            let r = run::train(&cfg, &ds, &out, &dev, None, None).unwrap();
            let after = r.log.last().unwrap().val_p_mpjpe_mm;
            eprintln!(
                "{arch} on {}: val P-MPJPE {:.1} -> {after:.1} mm",
                dev.name(),
                before.p_mpjpe.mean
            );
            assert!(
                after < before.p_mpjpe.mean,
                "{arch} on {}: {} -> {after}",
                dev.name(),
                before.p_mpjpe.mean
            );
            assert!(out.join("loss_curve.png").exists() && out.join("best.safetensors").exists());
        }
    }
}

#[test]
fn a_cached_frozen_backbone_trains_like_a_live_one() {
    let _serial = common::serial();
    let ds = Dataset::open(&tiny_dataset()).unwrap();
    let base = std::env::temp_dir().join(format!("sta-cache-{}", std::process::id()));
    let (a, h, b) = (
        base.join("cached"),
        base.join("cached-f16"),
        base.join("live"),
    );
    let cfg = TrainConfig {
        finetune_backbone: false,
        cache_precision: CachePrecision::F32,
        ..quick_cfg("sta-tfm")
    };
    let half = TrainConfig {
        cache_precision: CachePrecision::F16,
        ..cfg.clone()
    };
    let live = TrainConfig {
        cache_backbone_gib: 0.0,
        ..cfg.clone()
    };
    for (c, out) in [(&cfg, &a), (&half, &h), (&live, &b)] {
        run::train(c, &ds, out, &Device::Cpu, None, None).unwrap();
    }
    let losses = |d: &Path| -> Vec<f64> {
        std::fs::read_to_string(d.join("steps.csv"))
            .unwrap()
            .lines()
            .skip(1)
            .map(|l| l.split(',').nth(2).unwrap().parse().unwrap())
            .collect()
    };
    let (la, lh, lb) = (losses(&a), losses(&h), losses(&b));
    assert_eq!(la.len(), lb.len());
    assert_eq!(lh.len(), lb.len());
    assert!(la.len() >= 4, "too few steps to compare: {}", la.len());
    // The representation is the same function of the same input either way; only
    // the batch it was computed in differs, which may change f32 rounding in the
    // gemm (~1e-7 relative), amplified over a few optimizer steps: 1e-4 relative.
    // The f16 cache rounds each representation value (a tanh output) by up to
    // 2^-12, about 5e-4 of a typical value of 0.5: the loss may move by that
    // order, so 1e-3 relative; and it must move, or the cache was not f16.
    let mut moved = false;
    for (i, ((x, y), z)) in la.iter().zip(&lb).zip(&lh).enumerate() {
        assert!(
            (x - y).abs() <= 1e-4 * y.abs(),
            "step {i}: cached loss {x} vs live {y}"
        );
        assert!(
            (z - y).abs() <= 1e-3 * y.abs(),
            "step {i}: f16-cached loss {z} vs live {y}"
        );
        moved |= z != x;
        eprintln!("step {i}: live {y}, f32 cache {x}, f16 cache {z}");
    }
    assert!(moved, "the f16 cache gave the f32 cache's losses exactly");
}

#[test]
fn mixed_precision_training_learns_and_recovers_from_overflow() {
    let _serial = common::serial();
    let ds = Dataset::open(&tiny_dataset()).unwrap();
    let cfg = TrainConfig {
        epochs: 4,
        precision: run::Precision::Mixed,
        ..quick_cfg("sta-tfm")
    };
    let e = run::train(
        &cfg,
        &ds,
        &std::env::temp_dir().join(format!("sta-mixed-cpu-{}", std::process::id())),
        &Device::Cpu,
        None,
        None,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("GPU"), "{e}");
    let Some(dev) = common::gpu() else { return };
    if !dev.gpu().unwrap().has_f16() {
        eprintln!("SKIPPING mixed-precision training: the adapter has no SHADER_F16");
        return;
    }
    let val = ds.load(sta_tfm::data::dataset::Split::Val).unwrap();
    let vr: Vec<_> = val.iter().collect();
    let m0 = sta_tfm::model::LoadedModel::init("sta-tfm", "tiny", &dev, cfg.seed).unwrap();
    let (_, before) = run::validate(&m0, &vr, None, 4, 9, 4, 1.0).unwrap();
    // Started at 2^24, the scaled gradients overflow f16 (max 65504): those steps are
    // skipped and the scale halves until they fit; training then proceeds.
    let out = std::env::temp_dir().join(format!("sta-mixed-{}", std::process::id()));
    let r = run::train(
        &TrainConfig {
            loss_scale: 16_777_216.0,
            ..cfg.clone()
        },
        &ds,
        &out,
        &dev,
        None,
        None,
    )
    .unwrap();
    assert!(
        !dev.gpu().unwrap().mixed_precision(),
        "training must switch mixed precision off again"
    );
    let after = r.log.last().unwrap().val_p_mpjpe_mm;
    eprintln!(
        "mixed precision on {}: val P-MPJPE {:.1} -> {after:.1} mm",
        dev.name(),
        before.p_mpjpe.mean
    );
    assert!(
        after < before.p_mpjpe.mean,
        "{} -> {after}",
        before.p_mpjpe.mean
    );
    let ck = sta_tfm::io::tensors::read(&r.latest).unwrap();
    let f: Vec<f64> = ck.metadata["loss_scale"]
        .split(' ')
        .map(|x| x.parse().unwrap())
        .collect();
    let (scale, skipped, step): (f64, f64, f64) =
        (f[0], f[2], ck.metadata["step"].parse().unwrap());
    let batches = std::fs::read_to_string(out.join("steps.csv"))
        .unwrap()
        .lines()
        .count()
        - 1;
    assert!(
        skipped >= 1.0 && scale < 16_777_216.0,
        "no overflow was seen: scale {scale}, skipped {skipped}"
    );
    assert_eq!(
        step + skipped,
        batches as f64,
        "applied + skipped steps must equal the batches run"
    );
}

#[test]
fn eval_scores_a_model_and_triangulation_and_draws_them() {
    use sta_tfm::eval::run::{evaluate_with, to_json, Condition, EvalRequest};
    let _serial = common::serial();
    let ds = Dataset::open(&tiny_dataset()).unwrap();
    let w = std::env::temp_dir().join(format!("sta-eval-{}", std::process::id()));
    std::fs::create_dir_all(&w).unwrap();
    let weights = w.join("tiny.safetensors");
    let m = sta_tfm::model::LoadedModel::init("sta-tfm", "tiny", &Device::Cpu, 0).unwrap();
    m.save(&weights, &Default::default()).unwrap();
    let png = w.join("cmp.png");
    let req = EvalRequest {
        weights: Some(weights),
        mpl_weights: None,
        baselines: vec![sta_tfm::eval::run::Baseline::Triangulation],
        condition: Condition::default(),
        split: sta_tfm::data::dataset::SplitChoice::Test,
        test_time: sta_tfm::model::test_time::TestTime::Flip,
    };
    let rows = evaluate_with(&ds, &req, &Device::Cpu, Some(&png)).unwrap();
    assert_eq!(
        rows.iter().map(|r| r.model.as_str()).collect::<Vec<_>>(),
        ["sta-tfm", "triangulation"]
    );
    // With the true cameras and 1% noise, triangulation is accurate; an untrained model is not.
    let (model, tri) = (rows[0].summary.p_mpjpe.mean, rows[1].summary.p_mpjpe.mean);
    assert!(
        tri < 40.0 && model > 2.0 * tri,
        "untrained {model} mm vs triangulation {tri} mm"
    );
    let j = to_json(&rows);
    for k in [
        "mpjpe", "p_mpjpe", "pck", "p_pck", "mpjve", "p_mpjve", "map",
    ] {
        assert!(
            j["rows"][0][k]["mean"].is_f64() && j["rows"][0][k]["std"].is_f64(),
            "{k}: {}",
            j["rows"][0]
        );
    }
    // The views in a shuffled order per window: the same windows with their views permuted
    // (each camera's mask and 2D moving together), and triangulation, which does not care about
    // the order, scores the same up to summation order (the anchored frame turns its output and
    // the ground truth alike; MPJPE is within 1e-6 mm of itself reordered).
    let shuffled = Condition {
        view_order: sta_tfm::data::rig::ViewOrder::Shuffle,
        ..Condition::default()
    };
    let (_, given_ws) = sta_tfm::eval::run::windows(&ds, req.split, &Condition::default()).unwrap();
    let (_, shuf_ws) = sta_tfm::eval::run::windows(&ds, req.split, &shuffled).unwrap();
    assert_eq!(given_ws.len(), shuf_ws.len());
    let moved = given_ws
        .iter()
        .zip(&shuf_ws)
        .filter(|(a, b)| a.cameras != b.cameras)
        .count();
    assert!(moved > 0, "no window's views were reordered");
    for (a, b) in given_ws.iter().zip(&shuf_ws) {
        let mut ca: Vec<Vec<u32>> = a
            .cameras
            .chunks(18)
            .map(|c| c.iter().map(|x| x.to_bits()).collect())
            .collect();
        let mut cb: Vec<Vec<u32>> = b
            .cameras
            .chunks(18)
            .map(|c| c.iter().map(|x| x.to_bits()).collect())
            .collect();
        ca.sort();
        cb.sort();
        assert_eq!(ca, cb, "a shuffled window holds other cameras");
        assert_eq!(a.target_m, b.target_m);
    }
    let tri_req = EvalRequest {
        weights: None,
        mpl_weights: None,
        baselines: vec![sta_tfm::eval::run::Baseline::Triangulation],
        condition: shuffled,
        split: sta_tfm::data::dataset::SplitChoice::Test,
        test_time: sta_tfm::model::test_time::TestTime::Flip,
    };
    let tri_rows = evaluate_with(&ds, &tri_req, &Device::Cpu, None).unwrap();
    let (given_tri, shuf_tri) = (&rows[1].summary, &tri_rows[0].summary);
    assert!(
        (given_tri.mpjpe.mean - shuf_tri.mpjpe.mean).abs()
            < 1e-6 * given_tri.mpjpe.mean.max(1.0) + 1e-6,
        "{} vs {}",
        given_tri.mpjpe.mean,
        shuf_tri.mpjpe.mean
    );
    assert!(
        (given_tri.p_mpjpe.mean - shuf_tri.p_mpjpe.mean).abs()
            < 1e-6 * given_tri.p_mpjpe.mean.max(1.0) + 1e-6
    );
    // The picture: ground truth plus one column per method, two 200 px rows per sample window.
    let d = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&png).unwrap()))
        .read_info()
        .unwrap();
    assert_eq!(d.info().width, 200 * 3);
    assert!(d.info().height > 400);
    // Unknown baselines cannot be asked for: `Baseline` is a type, and `--baselines oracle`
    // is refused by the parser (tests/cli.rs).
}

#[test]
fn init_starts_from_a_trained_model() {
    let _serial = common::serial();
    let ds = Dataset::open(&tiny_dataset()).unwrap();
    let base = std::env::temp_dir().join(format!("sta-init-{}", std::process::id()));
    let cfg = quick_cfg("sta-tfm");
    let a = run::train(&cfg, &ds, &base.join("a"), &Device::Cpu, None, None).unwrap();
    let best_val = a
        .log
        .iter()
        .map(|l| l.val_p_mpjpe_mm)
        .fold(f64::INFINITY, f64::min);
    // A vanishing learning rate: the first validation must be the trained model's own.
    let again = TrainConfig {
        epochs: 1,
        lr: 1e-12,
        init: Some(a.best.clone()),
        ..cfg.clone()
    };
    let b = run::train(&again, &ds, &base.join("b"), &Device::Cpu, None, None).unwrap();
    let v = b.log[0].val_p_mpjpe_mm;
    assert!(
        (v - best_val).abs() < 1e-3 * best_val,
        "started at {v} mm, the trained model scored {best_val} mm"
    );
    let wrong = TrainConfig {
        arch: "mpl".into(),
        ..again
    };
    let e = run::train(&wrong, &ds, &base.join("c"), &Device::Cpu, None, None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("--init holds a sta-tfm model"), "{e}");
}

#[test]
fn a_yaw_free_run_records_its_target_yaw_and_is_scored_after_each_windows_yaw() {
    use sta_tfm::eval::run::{evaluate, score_yaw, Condition, EvalRequest};
    use sta_tfm::model::batch::TargetYaw;
    let _serial = common::serial();
    let ds = Dataset::open(&tiny_dataset()).unwrap();
    let out = std::env::temp_dir().join(format!("sta-yawfree-{}", std::process::id()));
    let cfg = TrainConfig {
        epochs: 1,
        finetune_backbone: false,
        target_yaw: Some(TargetYaw::Free),
        ..quick_cfg("sta-tfm")
    };
    let r = run::train(&cfg, &ds, &out, &Device::Cpu, None, None).unwrap();
    assert!(r.log[0].train_loss.is_finite() && r.log[0].val_p_mpjpe_mm.is_finite());
    // Recorded in the checkpoint (its own key and the config) and in log.jsonl.
    let file = sta_tfm::io::tensors::read(&r.best).unwrap();
    assert_eq!(file.metadata["target_yaw"], "free");
    assert!(file.metadata["train_config"].contains(r#""target_yaw":"free""#));
    let log = std::fs::read_to_string(out.join("log.jsonl")).unwrap();
    assert!(log.contains(r#""target_yaw":"free""#), "{log}");
    // eval reads it and names the row; the P- metrics do not depend on the yaw scored
    // in: the same predictions scored both ways agree to rounding (1e-6 mm).
    let req = EvalRequest {
        weights: Some(r.best.clone()),
        mpl_weights: None,
        baselines: vec![],
        condition: Condition::default(),
        split: sta_tfm::data::dataset::SplitChoice::Test,
        test_time: sta_tfm::model::test_time::TestTime::Flip,
    };
    let rows = evaluate(&ds, &req, &Device::Cpu).unwrap();
    assert_eq!(rows[0].model, "sta-tfm (yaw-free)");
    let (_, ws) = sta_tfm::eval::run::windows(&ds, req.split, &req.condition).unwrap();
    let refs: Vec<_> = ws.iter().collect();
    let m = sta_tfm::model::LoadedModel::load(&r.best, &Device::Cpu).unwrap();
    let rig = &ds.manifest.rig;
    let preds = sta_tfm::eval::predict::predict(
        &m,
        &refs,
        rig.views,
        rig.window,
        16,
        0,
        TargetYaw::Free,
        req.test_time,
    )
    .unwrap();
    let (free, anchored) = (
        score_yaw(TargetYaw::Free, &refs, &preds),
        score_yaw(TargetYaw::Anchored, &refs, &preds),
    );
    assert!(
        (free.p_mpjpe.mean - anchored.p_mpjpe.mean).abs() < 1e-6
            && (free.p_mpjve.mean - anchored.p_mpjve.mean).abs() < 1e-6,
        "P-MPJPE {} vs {}, P-MPJVE {} vs {}",
        free.p_mpjpe.mean,
        anchored.p_mpjpe.mean,
        free.p_mpjve.mean,
        anchored.p_mpjve.mean
    );
    assert_eq!(free.p_mpjpe.mean, rows[0].summary.p_mpjpe.mean);
    // A monocular model has a stated yaw (its camera's frame): refused, saying why.
    let e = run::train(
        &TrainConfig {
            target_yaw: Some(TargetYaw::Free),
            ..quick_cfg("dstformer")
        },
        &ds,
        &out.join("mono"),
        &Device::Cpu,
        None,
        None,
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("--target-yaw free") && e.contains("monocular"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&out);
}
