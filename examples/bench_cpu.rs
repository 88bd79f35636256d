//! The sta-tfm side of `tools/bench_torch.py`: times the CPU backend on the
//! model's real shapes, one JSON line per case, so the script can alternate it
//! with PyTorch on the same network and print both and their ratio.
//!
//! ```sh
//! cargo run --release --example bench_cpu -- --threads 2 --reps 5 dst-mb-lite-4x36 small-train-b16
//! cargo run --release --example bench_cpu -- --export DIR   # weights, inputs and outputs to check PyTorch against
//! ```
//! Cases (`--list`): the model cases `sta-tfm bench` also times, defined
//! once in `sta_tfm::cli::bench::cases` (DSTformer forwards of mb-lite / mb
//! at 4 sequences x 36 frames and 1 x 243, the STA-TFM forward of `small` and
//! `paper` at B = 1 and 16 (V = 4, T = 36), training steps of `small` and
//! `paper` (forward with the frozen backbone, backward, AdamW; B = 16) and of
//! the `small` DSTformer as backbone pretraining takes it (16 windows x 4
//! views as 64 sequences of 36 frames, every layer trained)). Each case runs
//! `--warmup`
//! untimed calls, then `--reps` timed ones; it prints the best and the median
//! wall time, and the least process CPU time (all threads) of a call, which
//! other load on the machine disturbs far less than the wall time.

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use anyhow::{bail, Context, Result};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sta_tfm::autograd::Tape;
use sta_tfm::cli::bench::cases;
use sta_tfm::model::{LoadedModel, StaTfm};
use sta_tfm::nn::Fwd;
use sta_tfm::{Device, Tensor};
use std::collections::HashMap;
use std::path::Path;
use std::time::Instant;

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

fn sta_tfm_model(preset: &str) -> Result<LoadedModel> {
    let mut m = LoadedModel::init("sta-tfm", preset, &Device::Cpu, 0)?;
    m.get_mut::<StaTfm>()
        .context("an sta-tfm model")?
        .cfg
        .frames = cases::FRAMES;
    Ok(m)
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
    let mut names = Vec::new();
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
                for (name, case) in cases::MODEL_CASES {
                    println!("{name}\t{}", case.label());
                }
                return Ok(());
            }
            "--export" => {
                let dir = args.next().context("--export needs a folder")?;
                return export(Path::new(&dir));
            }
            c if c.starts_with("--") => bail!("unknown flag {c:?}"),
            c => names.push(c.to_string()),
        }
    }
    if names.is_empty() {
        names = cases::MODEL_CASES.iter().map(|c| c.0.to_string()).collect();
    }
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build_global()
        .context("rayon pool")?;
    for case in &names {
        let mut work = cases::find(case)?.build(&Device::Cpu)?;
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
