//! The sta-tfm side of `tools/bench_torch.py`: times the CPU backend on the
//! model's real shapes, one JSON line per case, so the script can alternate it
//! with PyTorch on the same network and print both and their ratio.
//!
//! ```sh
//! cargo run --release --example bench_cpu -- --threads 2 --reps 5 dst-mb-lite-4x36 small-train-b16
//! cargo run --release --example bench_cpu -- --export DIR   # weights, inputs and outputs to check PyTorch against
//! ```
//! Cases (`--list`): DSTformer forward (rep + head) of mb-lite / mb at
//! 4 sequences x 36 frames and 1 x 243; the `paper` STA-TFM forward at B = 1
//! and 16 (V = 4, T = 36); one training step of `small` (forward, backward,
//! AdamW; frozen backbone run every step, B = 16); one training step of the
//! `small` DSTformer as backbone pretraining takes it (16 windows x 4 views
//! as 64 sequences of 36 frames; forward, MPJPE + MPJVE, backward through
//! every layer, AdamW). Each case runs `--warmup`
//! untimed calls, then `--reps` timed ones; it prints the best and the median
//! wall time, and the least process CPU time (all threads) of a call, which
//! other load on the machine disturbs far less than the wall time.

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use anyhow::{bail, Context, Result};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sta_tfm::autograd::Tape;
use sta_tfm::model::{Dstformer, LoadedModel, StaTfm};
use sta_tfm::nn::Fwd;
use sta_tfm::ops::adamw::AdamWConfig;
use sta_tfm::train::AdamW;
use sta_tfm::{Device, Tensor};
use std::collections::HashMap;
use std::path::Path;
use std::time::Instant;

const CASES: &[&str] = &[
    "dst-mb-lite-4x36",
    "dst-mb-lite-1x243",
    "dst-mb-4x36",
    "dst-mb-1x243",
    "paper-fwd-b1",
    "paper-fwd-b16",
    "small-train-b16",
    "dst-small-train-b16",
];

/// Deterministic inputs in [-1, 1) (keypoints and confidences alike; the values do not change the work).
fn input(shape: &[usize]) -> Result<Tensor> {
    let n: usize = shape.iter().product();
    let data = (0..n)
        .map(|i| ((i * 7919) % 1000) as f32 / 500.0 - 1.0)
        .collect();
    Ok(Tensor::from_vec(&Device::Cpu, shape, data)?)
}

/// CPU time used by this process so far (every thread), in seconds.
#[cfg(unix)]
fn process_cpu_seconds() -> Option<f64> {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec through a valid pointer.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    (rc == 0).then_some(ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9)
}

#[cfg(not(unix))]
fn process_cpu_seconds() -> Option<f64> {
    None
}

/// One timed unit of work.
type Work = Box<dyn FnMut() -> Result<()>>;

fn dstformer_case(preset: &str, b: usize, t: usize) -> Result<Work> {
    let m = LoadedModel::init("dstformer", preset, &Device::Cpu, 0)?;
    let d = m.get::<Dstformer>().context("a dstformer")?.clone();
    let x = input(&[b, t, 17, 3])?;
    Ok(Box::new(move || {
        let mut tape = Tape::new();
        let mut f = Fwd::new(&mut tape, &m.store);
        let xv = f.tape.leaf(x.clone(), false);
        let o = d.forward(&mut f, xv)?;
        std::hint::black_box(f.tape.value(o.out));
        Ok(())
    }))
}

fn sta_tfm_model(preset: &str) -> Result<LoadedModel> {
    let mut m = LoadedModel::init("sta-tfm", preset, &Device::Cpu, 0)?;
    m.get_mut::<StaTfm>()
        .context("an sta-tfm model")?
        .cfg
        .frames = 36;
    Ok(m)
}

fn paper_forward_case(b: usize) -> Result<Work> {
    let m = sta_tfm_model("paper")?;
    let s = m.get::<StaTfm>().context("an sta-tfm model")?.clone();
    let x = input(&[b, 4, 36, 17, 3])?;
    let mask = vec![1.0f32; b * 4 * 36];
    Ok(Box::new(move || {
        let mut tape = Tape::new();
        let mut f = Fwd::new(&mut tape, &m.store);
        let xv = f.tape.leaf(x.clone(), false);
        let y = s.forward(&mut f, xv, &mask)?;
        std::hint::black_box(f.tape.value(y));
        Ok(())
    }))
}

/// One step of `small` as `train` takes it without the backbone cache:
/// forward (frozen backbone included), MPJPE + MPJVE, backward, AdamW.
fn small_train_case(b: usize) -> Result<Work> {
    let mut m = sta_tfm_model("small")?;
    // The layers hold parameter ids only; a copy leaves the store free to borrow mutably.
    let s = m.get::<StaTfm>().context("an sta-tfm model")?.clone();
    let mut opt = AdamW::new(AdamWConfig::default(), &m.store);
    let x = input(&[b, 4, 36, 17, 3])?;
    let target = input(&[b, 36, 17, 3])?;
    let mask = vec![1.0f32; b * 4 * 36];
    Ok(Box::new(move || {
        let mut tape = Tape::new();
        let mut f = Fwd::new(&mut tape, &m.store);
        let xv = f.tape.leaf(x.clone(), false);
        let y = s.forward(&mut f, xv, &mask)?;
        let tg = f.tape.leaf(target.clone(), false);
        let l1 = f.tape.mpjpe(y, tg, None)?;
        let l2 = f.tape.mpjve(y, tg, None)?;
        let l = f.tape.add(l1, l2)?;
        let vars = f.param_vars().to_vec();
        let grads = tape.backward(l)?;
        opt.step(&mut m.store, &vars, &grads)?;
        std::hint::black_box(tape.value(l).to_vec()?);
        Ok(())
    }))
}

/// One step of `train --arch dstformer --preset small` (monocular pretraining):
/// 16 windows x 4 views as 64 rows of 36 frames, every parameter trained.
fn dstformer_train_case(windows: usize) -> Result<Work> {
    let mut m = LoadedModel::init("dstformer", "small", &Device::Cpu, 0)?;
    let d = m.get::<Dstformer>().context("a dstformer")?.clone();
    let mut opt = AdamW::new(AdamWConfig::default(), &m.store);
    let rows = windows * 4;
    let x = input(&[rows, 36, 17, 3])?;
    let target = input(&[rows, 36, 17, 3])?;
    Ok(Box::new(move || {
        let mut tape = Tape::new();
        let mut f = Fwd::new(&mut tape, &m.store);
        let xv = f.tape.leaf(x.clone(), false);
        let y = d.forward(&mut f, xv)?.out;
        let tg = f.tape.leaf(target.clone(), false);
        let l1 = f.tape.mpjpe(y, tg, None)?;
        let l2 = f.tape.mpjve(y, tg, None)?;
        let l = f.tape.add(l1, l2)?;
        let vars = f.param_vars().to_vec();
        let grads = tape.backward(l)?;
        opt.step(&mut m.store, &vars, &grads)?;
        std::hint::black_box(tape.value(l).to_vec()?);
        Ok(())
    }))
}

fn make(case: &str) -> Result<Work> {
    match case {
        "dst-mb-lite-4x36" => dstformer_case("mb-lite", 4, 36),
        "dst-mb-lite-1x243" => dstformer_case("mb-lite", 1, 243),
        "dst-mb-4x36" => dstformer_case("mb", 4, 36),
        "dst-mb-1x243" => dstformer_case("mb", 1, 243),
        "paper-fwd-b1" => paper_forward_case(1),
        "paper-fwd-b16" => paper_forward_case(16),
        "small-train-b16" => small_train_case(16),
        "dst-small-train-b16" => dstformer_train_case(16),
        _ => bail!("unknown case {case:?}; cases: {}", CASES.join(", ")),
    }
}

/// Every parameter of `m` plus noise (so zero-initialised biases and the
/// mixing weights are exercised by the check too).
fn perturb(m: &mut LoadedModel, rng: &mut ChaCha8Rng) -> Result<()> {
    let ids: Vec<_> = m.store.iter().map(|(id, _)| id).collect();
    for id in ids {
        let p = m.store.get_mut(id);
        let shape = p.value.shape().to_vec();
        let data: Vec<f32> = p
            .value
            .to_vec()?
            .into_iter()
            .map(|v| v + rng.random_range(-0.05..0.05))
            .collect();
        p.value = Tensor::from_vec(&Device::Cpu, &shape, data)?;
    }
    Ok(())
}

/// `small` STA-TFM weights, an input with missing views, and our outputs, for
/// the PyTorch side to reproduce: `sta_tfm_small.safetensors` (the model file)
/// and `sta_tfm_small_io.safetensors` (`input`, `mask`, `target`, `pose3d`, `loss`).
fn export(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    let mut m = sta_tfm_model("small")?;
    perturb(&mut m, &mut rng)?;
    m.save(&dir.join("sta_tfm_small.safetensors"), &HashMap::new())?;
    let (b, v, t) = (2usize, 4usize, 36usize);
    let xs: Vec<f32> = (0..b * v * t * 17 * 3)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    // Some views missing in some frames, one frame with no valid view at all.
    let mut mask: Vec<f32> = (0..b * v * t)
        .map(|_| if rng.random_bool(0.25) { 0.0 } else { 1.0 })
        .collect();
    for vi in 0..v {
        mask[vi * t + 5] = 0.0;
    }
    let target: Vec<f32> = (0..b * t * 17 * 3)
        .map(|_| rng.random_range(-1.0..1.0))
        .collect();
    let s = m.get::<StaTfm>().context("an sta-tfm model")?;
    let mut tape = Tape::new();
    let mut f = Fwd::new(&mut tape, &m.store);
    let xv = f.tape.leaf(
        Tensor::from_vec(&Device::Cpu, &[b, v, t, 17, 3], xs.clone())?,
        false,
    );
    let y = s.forward(&mut f, xv, &mask)?;
    let tg = f.tape.leaf(
        Tensor::from_vec(&Device::Cpu, &[b, t, 17, 3], target.clone())?,
        false,
    );
    let l1 = f.tape.mpjpe(y, tg, None)?;
    let l2 = f.tape.mpjve(y, tg, None)?;
    let l = f.tape.add(l1, l2)?;
    let pose = f.tape.value(y).to_vec()?;
    let loss = f.tape.value(l).to_vec()?;
    sta_tfm::io::tensors::write(
        &dir.join("sta_tfm_small_io.safetensors"),
        &[
            ("input".into(), vec![b, v, t, 17, 3], &xs[..]),
            ("mask".into(), vec![b, v, t], &mask[..]),
            ("target".into(), vec![b, t, 17, 3], &target[..]),
            ("pose3d".into(), vec![b, t, 17, 3], &pose[..]),
            ("loss".into(), vec![1], &loss[..]),
        ],
        &HashMap::new(),
    )?;
    Ok(())
}

fn main() -> Result<()> {
    let mut args = std::env::args().skip(1);
    let (mut reps, mut warmup, mut threads) = (5usize, 1usize, 2usize);
    let mut cases = Vec::new();
    while let Some(a) = args.next() {
        let mut num = |name: &str| -> Result<usize> {
            let v = args
                .next()
                .with_context(|| format!("{name} needs a value"))?;
            v.parse()
                .with_context(|| format!("{name} {v:?}: expected a whole number"))
        };
        match a.as_str() {
            "--reps" => reps = num("--reps")?.max(1),
            "--warmup" => warmup = num("--warmup")?,
            "--threads" => threads = num("--threads")?.max(1),
            "--list" => {
                println!("{}", CASES.join("\n"));
                return Ok(());
            }
            "--export" => {
                let dir = args.next().context("--export needs a folder")?;
                return export(Path::new(&dir));
            }
            c if c.starts_with("--") => bail!("unknown flag {c:?}"),
            c => cases.push(c.to_string()),
        }
    }
    if cases.is_empty() {
        cases = CASES.iter().map(|c| c.to_string()).collect();
    }
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build_global()
        .context("rayon pool")?;
    for case in &cases {
        let mut work = make(case)?;
        for _ in 0..warmup {
            work()?;
        }
        let mut ms = Vec::with_capacity(reps);
        let mut cpu_ms = f64::INFINITY;
        for _ in 0..reps {
            let (t0, c0) = (Instant::now(), process_cpu_seconds());
            work()?;
            ms.push(t0.elapsed().as_secs_f64() * 1e3);
            if let (Some(c0), Some(c1)) = (c0, process_cpu_seconds()) {
                cpu_ms = cpu_ms.min((c1 - c0) * 1e3);
            }
        }
        ms.sort_by(f64::total_cmp);
        let cpu = if cpu_ms.is_finite() {
            format!("{cpu_ms:.2}")
        } else {
            "null".into()
        };
        println!(
            "{{\"case\": \"{case}\", \"best_ms\": {:.2}, \"median_ms\": {:.2}, \"cpu_ms\": {cpu}, \"reps\": {reps}, \"threads\": {threads}}}",
            ms[0],
            ms[ms.len() / 2]
        );
    }
    Ok(())
}
