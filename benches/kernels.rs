//! Kernel benchmarks: matmul (FLOP/s), layernorm and attention over each axis,
//! forward and backward, on the CPU backend and on the GPU (when one is found).
//! Every GPU iteration waits for the device (submit + poll) inside the timed
//! loop. Sizes are kept moderate so the suite also runs on lavapipe; on a real
//! GPU raise them with STA_TFM_BENCH_SCALE=4.
//!
//! Run: cargo bench --bench kernels  [-- matmul]

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use sta_tfm::gpu::{DeviceRequest, Gpu};
use sta_tfm::ops::attention::{self, Geometry};
use sta_tfm::ops::{layernorm, matmul};
use sta_tfm::{Device, Tensor};
use std::sync::Arc;
use std::time::Duration;

fn devices() -> Vec<(String, Device)> {
    let mut d = vec![("cpu".to_string(), Device::Cpu)];
    match Gpu::new(&DeviceRequest::Auto) {
        Ok(g) => {
            eprintln!("bench GPU: {}", g.describe());
            d.push(("gpu".to_string(), Device::Gpu(Arc::new(g))));
        }
        Err(e) => eprintln!("no GPU for benchmarks: {e}"),
    }
    d
}

fn scale() -> usize {
    std::env::var("STA_TFM_BENCH_SCALE")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1)
}

fn filled(dev: &Device, shape: &[usize]) -> Tensor {
    let n: usize = shape.iter().product();
    Tensor::from_vec(
        dev,
        shape,
        (0..n)
            .map(|i| ((i * 7919) % 1000) as f32 / 1000.0 - 0.5)
            .collect(),
    )
    .unwrap()
}

fn is_lavapipe(dev: &Device) -> bool {
    dev.gpu().is_some_and(|g| g.is_cpu_adapter())
}

fn bench_matmul(c: &mut Criterion) {
    let mut group = c.benchmark_group("matmul");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(3))
        .warm_up_time(Duration::from_millis(500));
    for (name, dev) in devices() {
        for &n in &[128usize, 256, 512, 1024] {
            if is_lavapipe(&dev) && n > 512 {
                continue;
            }
            let (a, b) = (filled(&dev, &[n, n]), filled(&dev, &[n, n]));
            group.throughput(Throughput::Elements((2 * n * n * n) as u64)); // elements = FLOP
            group.bench_with_input(
                BenchmarkId::new(format!("{name} forward FLOP"), format!("{n}x{n}x{n}")),
                &n,
                |bch, _| {
                    bch.iter(|| {
                        let c = matmul::forward(&a, &b, None, false, false).unwrap();
                        dev.sync().unwrap();
                        c
                    })
                },
            );
        }
        // Mixed precision's kernel (f16 products, f32 accumulation), GPUs with SHADER_F16 only.
        if dev.gpu().is_some_and(|g| g.has_f16()) {
            let n = if is_lavapipe(&dev) { 256 } else { 1024 };
            let (a, b) = (filled(&dev, &[n, n]), filled(&dev, &[n, n]));
            group.throughput(Throughput::Elements((2 * n * n * n) as u64));
            group.bench_with_input(
                BenchmarkId::new(format!("{name} forward f16 FLOP"), format!("{n}x{n}x{n}")),
                &n,
                |bch, _| {
                    bch.iter(|| {
                        let c = matmul::forward_f16(&a, &b, None, false, false).unwrap();
                        dev.sync().unwrap();
                        c
                    })
                },
            );
        }
        // A Linear layer of MotionBERT-Lite: [4*36*17 rows, 256] x [1024, 256]^T, forward and backward.
        let rows = 4 * 36 * 17 * scale();
        let (x, w) = (filled(&dev, &[rows, 256]), filled(&dev, &[1024, 256]));
        let dy = filled(&dev, &[rows, 1024]);
        group.throughput(Throughput::Elements((2 * rows * 256 * 1024) as u64));
        group.bench_function(
            BenchmarkId::new(
                format!("{name} linear forward FLOP"),
                format!("[{rows},256]x[1024,256]^T"),
            ),
            |bch| {
                bch.iter(|| {
                    let y = matmul::forward(&x, &w, None, false, true).unwrap();
                    dev.sync().unwrap();
                    y
                })
            },
        );
        group.throughput(Throughput::Elements((4 * rows * 256 * 1024) as u64));
        group.bench_function(
            BenchmarkId::new(
                format!("{name} linear backward FLOP"),
                format!("[{rows},256]x[1024,256]^T"),
            ),
            |bch| {
                bch.iter(|| {
                    let g = matmul::backward(&dy, &x, &w, false, false, true, [true, true, false])
                        .unwrap();
                    dev.sync().unwrap();
                    g
                })
            },
        );
    }
    group.finish();
}

fn bench_layernorm(c: &mut Criterion) {
    let mut group = c.benchmark_group("layernorm");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(2))
        .warm_up_time(Duration::from_millis(300));
    for (name, dev) in devices() {
        let (rows, ch) = (4 * 36 * 17 * scale(), 256);
        let (x, gm, bt, dy) = (
            filled(&dev, &[rows, ch]),
            filled(&dev, &[ch]),
            filled(&dev, &[ch]),
            filled(&dev, &[rows, ch]),
        );
        group.throughput(Throughput::Bytes((rows * ch * 4 * 2) as u64));
        group.bench_function(
            BenchmarkId::new(format!("{name} forward"), format!("[{rows},{ch}]")),
            |b| {
                b.iter(|| {
                    let r = layernorm::forward(&x, &gm, &bt, 1e-6).unwrap();
                    dev.sync().unwrap();
                    r
                })
            },
        );
        let (_, saved) = layernorm::forward(&x, &gm, &bt, 1e-6).unwrap();
        group.bench_function(
            BenchmarkId::new(format!("{name} backward"), format!("[{rows},{ch}]")),
            |b| {
                b.iter(|| {
                    let r = layernorm::backward(&dy, &x, &gm, &saved, true, true).unwrap();
                    dev.sync().unwrap();
                    r
                })
            },
        );
    }
    group.finish();
}

fn bench_attention(c: &mut Criterion) {
    let mut group = c.benchmark_group("attention");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(2))
        .warm_up_time(Duration::from_millis(300));
    let s = scale();
    // (axis, outer, len, inner, heads, channels): MotionBERT-Lite spatial/temporal at V*B = 4, T = 36;
    // fusion over 4 views with tokens of 17*32.
    let cases = [
        ("joint", 4 * 36 * s, 17, 1, 8, 256),
        ("time", 4 * s, 36, 17, 8, 256),
        ("view", 36 * s, 4, 1, 8, 17 * 32),
    ];
    for (name, dev) in devices() {
        for &(axis, outer, len, inner, heads, ch) in &cases {
            let g = Geometry::fused(outer, len, inner, heads, ch).unwrap();
            let rows = g.rows();
            let qkv = filled(&dev, &[rows, 3 * ch]);
            let d_o = filled(&dev, &[rows, ch]);
            let flops = 4 * outer * inner * len * len * ch; // QK^T and PV
            group.throughput(Throughput::Elements(flops as u64));
            let label = format!("[{outer},{len},{inner}] H={heads} C={ch}");
            group.bench_function(
                BenchmarkId::new(format!("{name} {axis} forward FLOP"), &label),
                |b| {
                    b.iter(|| {
                        let r = attention::forward(&qkv, None, &g).unwrap();
                        dev.sync().unwrap();
                        r
                    })
                },
            );
            let (o, lse) = attention::forward(&qkv, None, &g).unwrap();
            group.throughput(Throughput::Elements(2 * flops as u64));
            group.bench_function(
                BenchmarkId::new(format!("{name} {axis} backward FLOP"), &label),
                |b| {
                    b.iter(|| {
                        let r = attention::backward(&d_o, &qkv, None, &o, &lse, &g).unwrap();
                        dev.sync().unwrap();
                        r
                    })
                },
            );
        }
    }
    group.finish();
}

criterion_group!(benches, bench_matmul, bench_layernorm, bench_attention);
criterion_main!(benches);
