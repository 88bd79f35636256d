//! Model benchmarks: forward of each STA-TFM preset at T = 36, V = 4 (B = 1
//! and B = 16) and forward + backward + AdamW step of `small`, on the CPU
//! backend and the GPU. Times are per call; criterion's throughput line gives
//! instances (windows of 36 frames x 4 cameras) per second.
//! On lavapipe (a CPU driver) only `tiny` and `small` at B = 1 run.
//!
//! Run: cargo bench --bench model

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use sta_tfm::autograd::Tape;
use sta_tfm::gpu::{DeviceRequest, Gpu};
use sta_tfm::model::{LoadedModel, StaTfm};
use sta_tfm::nn::Fwd;
use sta_tfm::ops::adamw::AdamWConfig;
use sta_tfm::train::AdamW;
use sta_tfm::{Device, Tensor};
use std::sync::Arc;
use std::time::Duration;

fn devices() -> Vec<(String, Device)> {
    let mut d = vec![("cpu".to_string(), Device::Cpu)];
    if let Ok(g) = Gpu::new(&DeviceRequest::Auto) {
        eprintln!("bench GPU: {}", g.describe());
        d.push(("gpu".to_string(), Device::Gpu(Arc::new(g))));
    }
    d
}

fn input(dev: &Device, b: usize) -> Tensor {
    let n = b * 4 * 36 * 17 * 3;
    Tensor::from_vec(
        dev,
        &[b, 4, 36, 17, 3],
        (0..n)
            .map(|i| ((i * 7919) % 1000) as f32 / 500.0 - 1.0)
            .collect(),
    )
    .unwrap()
}

fn forward(m: &LoadedModel, x: &Tensor, mask: &[f32]) -> Tensor {
    let s = m.get::<StaTfm>().expect("an sta-tfm model");
    let mut tape = Tape::new();
    let mut f = Fwd::new(&mut tape, &m.store);
    let xv = f.tape.leaf(x.clone(), false);
    let y = s.forward(&mut f, xv, mask).unwrap();
    f.tape.value(y).clone()
}

fn bench_forward(c: &mut Criterion) {
    let mut group = c.benchmark_group("sta-tfm forward");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(5))
        .warm_up_time(Duration::from_secs(1));
    for (name, dev) in devices() {
        let slow = dev.gpu().is_some_and(|g| g.is_cpu_adapter());
        for preset in ["tiny", "small", "paper"] {
            let mut m = LoadedModel::init("sta-tfm", preset, &dev, 0).unwrap();
            if let Some(s) = m.get_mut::<StaTfm>() {
                s.cfg.frames = 36;
            }
            for b in [1usize, 16] {
                if (slow && (preset == "paper" || b > 1))
                    || (name == "cpu" && preset == "paper" && b > 1)
                {
                    continue;
                }
                let x = input(&dev, b);
                let mask = vec![1.0f32; b * 4 * 36];
                group.throughput(Throughput::Elements(b as u64));
                group.bench_function(
                    BenchmarkId::new(format!("{name} {preset}"), format!("B={b} V=4 T=36")),
                    |bch| {
                        bch.iter(|| {
                            let y = forward(&m, &x, &mask);
                            dev.sync().unwrap();
                            y
                        })
                    },
                );
            }
        }
    }
    group.finish();
}

fn bench_train_step(c: &mut Criterion) {
    let mut group = c.benchmark_group("sta-tfm train step");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(5))
        .warm_up_time(Duration::from_secs(1));
    for (name, dev) in devices() {
        let slow = dev.gpu().is_some_and(|g| g.is_cpu_adapter());
        let b = if slow { 1 } else { 16 };
        let mut m = LoadedModel::init("sta-tfm", "small", &dev, 0).unwrap();
        let mut opt = AdamW::new(AdamWConfig::default(), &m.store);
        // The layers hold parameter ids only; a copy leaves the store free to borrow mutably.
        let s = m.get::<StaTfm>().expect("an sta-tfm model").clone();
        let x = input(&dev, b);
        let target = Tensor::zeros(&dev, &[b, 36, 17, 3]);
        let mask = vec![1.0f32; b * 4 * 36];
        group.throughput(Throughput::Elements(b as u64));
        group.bench_function(
            BenchmarkId::new(
                format!("{name} small fwd+bwd+step"),
                format!("B={b} V=4 T=36"),
            ),
            |bch| {
                bch.iter(|| {
                    let mut tape = Tape::new();
                    let mut f = Fwd::new(&mut tape, &m.store);
                    let xv = f.tape.leaf(x.clone(), false);
                    let y = s.forward(&mut f, xv, &mask).unwrap();
                    let tg = f.tape.leaf(target.clone(), false);
                    let l1 = f.tape.mpjpe(y, tg, None).unwrap();
                    let l2 = f.tape.mpjve(y, tg, None).unwrap();
                    let l = f.tape.add(l1, l2).unwrap();
                    let vars = f.param_vars().to_vec();
                    let grads = tape.backward(l).unwrap();
                    opt.step(&mut m.store, &vars, &grads).unwrap();
                    let v = tape.value(l).to_vec().unwrap(); // the one readback per step: the loss
                    v
                })
            },
        );
    }
    group.finish();
}

criterion_group!(benches, bench_forward, bench_train_step);
criterion_main!(benches);
