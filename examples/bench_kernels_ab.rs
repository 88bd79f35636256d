//! Before/after kernel timings on one GPU adapter: the same cases, built from
//! two commits, run alternately by a script (A B A B ..) so that both see the
//! same machine. It uses only launchers that existed before the kernel sets
//! (issue 14's base, 17c19d2), so this one file builds against both that
//! commit and today's tree; `STA_TFM_KERNELS=portable|tiled` picks today's
//! set (the old tree has only the portable kernels and ignores it).
//!
//! ```sh
//! cargo run --release --example bench_kernels_ab -- --reps 5 --label new-portable
//! ```
//! Prints one JSON line per case: the median and best wall time of `--reps`
//! calls after `--warmup` untimed ones, each call followed by a device sync
//! inside the timed region. Shapes are the models' own (MotionBERT-Lite's
//! channels and heads over the joint and time axes, 36 and 243 frames; the
//! paper's view axis) with fewer tokens, so that a CPU driver such as
//! lavapipe runs every case in well under a second.

use anyhow::{bail, Context, Result};
use sta_tfm::gpu::{DeviceRequest, Gpu};
use sta_tfm::ops::attention::{self, Geometry};
use sta_tfm::ops::binary::{self, BinaryOp};
use sta_tfm::ops::unary::{self, UnaryOp};
use sta_tfm::ops::{layernorm, matmul, reduce};
use sta_tfm::{Device, Tensor};
use std::sync::Arc;
use std::time::Instant;

/// One timed unit of work (it syncs the device itself).
type Work = Box<dyn FnMut() -> Result<()>>;

/// Deterministic values in [-1, 1) (they do not change the work).
fn filled(dev: &Device, shape: &[usize]) -> Result<Tensor> {
    let n: usize = shape.iter().product();
    let data = (0..n)
        .map(|i| ((i * 7919) % 1000) as f32 / 500.0 - 1.0)
        .collect();
    Ok(Tensor::from_vec(dev, shape, data)?)
}

/// `C = A [m, k] x B` with B [k, n], or a Linear weight [n, k] when `linear`.
fn matmul_case(
    dev: &Device,
    m: usize,
    k: usize,
    n: usize,
    linear: bool,
    f16: bool,
) -> Result<Work> {
    let a = filled(dev, &[m, k])?;
    let b_shape = if linear { [n, k] } else { [k, n] };
    let b = filled(dev, &b_shape)?;
    let dev = dev.clone();
    Ok(Box::new(move || {
        let c = if f16 {
            matmul::forward_f16(&a, &b, None, false, linear)?
        } else {
            matmul::forward(&a, &b, None, false, linear)?
        };
        dev.sync()?;
        drop(c);
        Ok(())
    }))
}

/// The backward of a Linear layer x [m, k] x w [n, k]^T: dx and dw.
fn linear_backward_case(dev: &Device, m: usize, k: usize, n: usize) -> Result<Work> {
    let (x, w, dy) = (
        filled(dev, &[m, k])?,
        filled(dev, &[n, k])?,
        filled(dev, &[m, n])?,
    );
    let dev = dev.clone();
    Ok(Box::new(move || {
        let g = matmul::backward(&dy, &x, &w, false, false, true, [true, true, false])?;
        dev.sync()?;
        drop(g);
        Ok(())
    }))
}

fn layernorm_case(dev: &Device, rows: usize, c: usize, backward: bool) -> Result<Work> {
    let (x, gm, bt, dy) = (
        filled(dev, &[rows, c])?,
        filled(dev, &[c])?,
        filled(dev, &[c])?,
        filled(dev, &[rows, c])?,
    );
    let dev = dev.clone();
    Ok(Box::new(move || {
        let (y, saved) = layernorm::forward(&x, &gm, &bt, 1e-5)?;
        if backward {
            let g = layernorm::backward(&dy, &x, &gm, &saved, true, true)?;
            drop(g);
        }
        dev.sync()?;
        drop(y);
        Ok(())
    }))
}

/// Attention over `len` positions (outer x inner sequences) at `heads` x `ch`.
fn attention_case(
    dev: &Device,
    (outer, len, inner): (usize, usize, usize),
    heads: usize,
    ch: usize,
    backward: bool,
) -> Result<Work> {
    let g = Geometry::fused(outer, len, inner, heads, ch)?;
    let qkv = filled(dev, &[g.rows(), 3 * ch])?;
    let d_o = filled(dev, &[g.rows(), ch])?;
    let dev = dev.clone();
    Ok(Box::new(move || {
        let (o, lse) = attention::forward(&qkv, None, &g)?;
        if backward {
            let d = attention::backward(&d_o, &qkv, None, &o, &lse, &g)?;
            drop(d);
        }
        dev.sync()?;
        Ok(())
    }))
}

fn elementwise_case(dev: &Device, what: &str, rows: usize, c: usize) -> Result<Work> {
    let x = filled(dev, &[rows, c])?;
    let bias = filled(dev, &[c])?;
    let what = what.to_string();
    let dev = dev.clone();
    Ok(Box::new(move || {
        let y = match what.as_str() {
            "gelu" => unary::forward(&x, UnaryOp::Gelu)?,
            "add-bias" => binary::forward(&x, &bias, BinaryOp::Add)?,
            "bias-grad" => binary::reduce_broadcast(&x, &[c])?,
            "sum-sq" => reduce::sum_sq(&x)?,
            w => bail!("no elementwise case {w}"),
        };
        dev.sync()?;
        drop(y);
        Ok(())
    }))
}

/// The cases, by name, in the order they run.
fn cases(dev: &Device, f16: bool) -> Result<Vec<(String, Work)>> {
    // 9 frames x 17 joints of MotionBERT-Lite (256 channels, MLP 1024).
    let tok = 153;
    let mut v: Vec<(String, Work)> = vec![
        (
            "matmul 256^3".into(),
            matmul_case(dev, 256, 256, 256, false, false)?,
        ),
        (
            "matmul [65,384]x[1152,384]^T".into(),
            matmul_case(dev, 65, 384, 1152, true, false)?,
        ),
        (
            "linear fwd [153,256]x[1024,256]^T".into(),
            matmul_case(dev, tok, 256, 1024, true, false)?,
        ),
        (
            "linear bwd [153,256]x[1024,256]^T".into(),
            linear_backward_case(dev, tok, 256, 1024)?,
        ),
    ];
    if f16 {
        v.push((
            "matmul f16 256^3".into(),
            matmul_case(dev, 256, 256, 256, false, true)?,
        ));
    }
    // (label, (outer, len, inner), heads, channels, backward too)
    let attention = [
        ("joint fwd+bwd (36 seq x 17)", (36, 17, 1), 8, 256, true),
        ("time fwd (4 seq x 36)", (1, 36, 4), 8, 256, false),
        ("time fwd+bwd (4 seq x 36)", (1, 36, 4), 8, 256, true),
        ("time fwd (1 seq x 243)", (1, 243, 1), 8, 256, false),
        (
            "view fwd+bwd, paper (144 seq x 4)",
            (144, 4, 1),
            4,
            272,
            true,
        ),
    ];
    v.extend([
        (
            "layernorm fwd [2448,256]".to_string(),
            layernorm_case(dev, 2448, 256, false)?,
        ),
        (
            "layernorm fwd+bwd [2448,256]".to_string(),
            layernorm_case(dev, 2448, 256, true)?,
        ),
    ]);
    for (label, seqs, heads, ch, bwd) in attention {
        v.push((
            format!("attention {label}"),
            attention_case(dev, seqs, heads, ch, bwd)?,
        ));
    }
    for (what, label) in [
        ("gelu", "gelu [612,1024]"),
        ("add-bias", "add bias [612,1024]"),
        ("bias-grad", "bias grad [612,1024]->[1024]"),
        ("sum-sq", "sum of squares [612,1024]"),
    ] {
        v.push((label.to_string(), elementwise_case(dev, what, 612, 1024)?));
    }
    Ok(v)
}

fn main() -> Result<()> {
    let mut args = std::env::args().skip(1);
    let (mut reps, mut warmup, mut label) = (5usize, 1usize, String::from("?"));
    let mut only: Option<String> = None;
    while let Some(a) = args.next() {
        let mut value = |name: &str| args.next().with_context(|| format!("{name} needs a value"));
        match a.as_str() {
            "--reps" => reps = value("--reps")?.parse::<usize>()?.max(1),
            "--warmup" => warmup = value("--warmup")?.parse()?,
            "--label" => label = value("--label")?,
            "--only" => only = Some(value("--only")?),
            c => bail!("unknown argument {c:?} (--reps N, --warmup N, --label TEXT, --only TEXT)"),
        }
    }
    let gpu = Gpu::new(&DeviceRequest::Auto).context("opening the GPU adapter")?;
    eprintln!("bench_kernels_ab {label}: {}", gpu.describe());
    let f16 = gpu.has_f16();
    let dev = Device::Gpu(Arc::new(gpu));
    for (name, mut work) in cases(&dev, f16)? {
        if only.as_ref().is_some_and(|o| !name.contains(o.as_str())) {
            continue;
        }
        for _ in 0..warmup {
            work()?;
        }
        let mut ms: Vec<f64> = (0..reps)
            .map(|_| {
                let t = Instant::now();
                work().map(|()| t.elapsed().as_secs_f64() * 1e3)
            })
            .collect::<Result<_>>()?;
        ms.sort_by(f64::total_cmp);
        println!(
            "{{\"label\": \"{label}\", \"case\": \"{name}\", \"median_ms\": {:.3}, \"best_ms\": {:.3}, \"reps\": {reps}}}",
            ms[ms.len() / 2],
            ms[0]
        );
    }
    Ok(())
}
