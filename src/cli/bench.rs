//! `sta-tfm bench`: how fast this device runs the engine's kernels and models.
//! Matmul GFLOP/s over square sizes and the models' real shapes, attention
//! per axis at the models' shapes (forward, and forward + backward), the
//! STA-TFM forward per preset and batch, and one training step (forward,
//! MPJPE + MPJVE, backward, AdamW) of `small` and `paper`. Prints the device,
//! the kernel set it runs and, where the device's peak is known, each
//! figure's fraction of it. Every timing waits for the device (a GPU is
//! synchronised inside the timed region); the best of the repetitions that
//! fit the time budget is kept after one untimed warm-up call.

use super::{DeviceArgs, Report};
use crate::autograd::Tape;
use crate::error::{Error, Result};
use crate::model::{LoadedModel, StaTfm};
use crate::nn::Fwd;
use crate::ops::adamw::AdamWConfig;
use crate::ops::attention::{self, Geometry};
use crate::train::AdamW;
use crate::{Device, Tensor};
use clap::Args;
use std::time::Instant;

#[derive(Args, Debug)]
pub struct BenchArgs {
    #[command(flatten)]
    pub device: DeviceArgs,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Seconds of timed repetitions per case (after one warm-up call; at least one repetition).
    #[arg(long, default_value_t = 1.0, value_parser = positive_seconds)]
    pub seconds: f64,
    /// Skip a case whose one call is expected to take longer than this many seconds
    /// (estimated from the previous size's rate); cases not skipped always finish.
    #[arg(long, default_value_t = 20.0, value_parser = positive_seconds)]
    pub max_call_seconds: f64,
    /// Only the matmul, attention or model cases.
    #[arg(long, value_enum)]
    pub only: Option<Group>,
}

/// A number of seconds, finite and above zero.
fn positive_seconds(s: &str) -> std::result::Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        _ => Err(format!("expected a number of seconds above 0, got {s:?}")),
    }
}

/// A group of cases.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Group {
    Matmul,
    Attention,
    Model,
}

/// One measured (or skipped) case.
#[derive(Debug, serde::Serialize)]
struct Row {
    group: Group,
    case: String,
    /// Best time of one call, milliseconds (None: skipped).
    ms: Option<f64>,
    /// Floating-point work per call, when counted.
    gflop: Option<f64>,
    reps: usize,
    note: Option<String>,
}

/// Published single-precision (non-tensor-core) peaks, GFLOP/s, by a part of
/// the adapter name (NVIDIA's product datasheets; boost clock). Used only to
/// print fractions; nothing here was measured.
const PEAKS: &[(&str, f64)] = &[
    ("H100 PCIe", 51_200.0),
    ("H100", 66_900.0), // SXM5
    ("H200", 66_900.0),
    ("A100", 19_500.0),
    ("V100", 15_700.0),
    ("L40S", 91_600.0),
    ("L4", 30_300.0),
    ("A10", 31_200.0),
    ("T4", 8_100.0),
    ("RTX 4090", 82_600.0),
];

fn peak_of(name: &str) -> Option<f64> {
    PEAKS.iter().find(|(k, _)| name.contains(k)).map(|p| p.1)
}

impl BenchArgs {
    /// Run the benchmark.
    ///
    /// # Errors
    /// When the device cannot be opened or fails.
    pub fn run(self) -> Result<Report> {
        let dev = self.device.open()?;
        let name = dev.name();
        let kernels = dev.gpu().map(|g| g.kernel_set());
        let peak = dev.gpu().and_then(|_| peak_of(&name));
        let mut b = Bench {
            dev: &dev,
            seconds: self.seconds,
            max_call: self.max_call_seconds,
            rows: Vec::new(),
            progress: !self.json,
        };
        let want = |g| self.only.is_none_or(|o| o == g);
        if want(Group::Matmul) {
            b.matmul()?;
        }
        if want(Group::Attention) {
            b.attention()?;
        }
        if want(Group::Model) {
            b.models()?;
        }
        let text = if self.json {
            let obj = serde_json::json!({
                "device": name,
                "kernels": kernels,
                "peak_gflops": peak,
                "results": b.rows,
            });
            serde_json::to_string_pretty(&obj)
                .map_err(|e| Error::Invalid(format!("bench --json: {e}")))?
                + "\n"
        } else {
            table(&name, kernels, peak, &b.rows)
        };
        Ok(text.into())
    }
}

struct Bench<'a> {
    dev: &'a Device,
    seconds: f64,
    max_call: f64,
    rows: Vec<Row>,
    progress: bool,
}

impl Bench<'_> {
    fn sync(&self) -> Result<()> {
        self.dev.gpu().map_or(Ok(()), |g| g.sync())
    }

    /// Time `f` (warm-up, then repetitions within the budget) and record it.
    fn time(
        &mut self,
        group: Group,
        case: String,
        gflop: Option<f64>,
        mut f: impl FnMut() -> Result<()>,
    ) -> Result<f64> {
        if self.progress {
            eprintln!("bench: {case}");
        }
        let t = Instant::now();
        f()?;
        self.sync()?;
        let warm = t.elapsed().as_secs_f64();
        let (mut best, mut reps, t0) = (f64::MAX, 0usize, Instant::now());
        // A call slower than the budget is repeated once, not more.
        while reps == 0 || (t0.elapsed().as_secs_f64() + best < self.seconds && reps < 100) {
            let t = Instant::now();
            f()?;
            self.sync()?;
            best = best.min(t.elapsed().as_secs_f64());
            reps += 1;
            if warm > self.max_call {
                break;
            }
        }
        self.rows.push(Row {
            group,
            case,
            ms: Some(best * 1e3),
            gflop,
            reps,
            note: None,
        });
        Ok(best)
    }

    fn skip(&mut self, group: Group, case: String, estimate: f64) {
        self.rows.push(Row {
            group,
            case,
            ms: None,
            gflop: None,
            reps: 0,
            note: Some(format!(
                "skipped: about {estimate:.0} s a call (--max-call-seconds {})",
                self.max_call
            )),
        });
    }

    fn tensor(&self, shape: &[usize]) -> Result<Tensor> {
        let n: usize = shape.iter().product();
        // Values in [-1, 1): they do not change the work.
        let data = (0..n)
            .map(|i| ((i * 7919) % 1000) as f32 / 500.0 - 1.0)
            .collect();
        Tensor::from_vec(self.dev, shape, data)
    }

    fn matmul(&mut self) -> Result<()> {
        // (M, K, N, label): A [M, K] times a Linear weight [N, K] (or B [K, N] for squares).
        let mut cases: Vec<(usize, usize, usize, String)> = [256, 512, 1024, 2048, 4096]
            .iter()
            .map(|&s| (s, s, s, format!("square {s}")))
            .collect();
        for (m, k, n, what) in [
            (2448, 256, 768, "mb-lite qkv, 4x36"),
            (2448, 256, 1024, "mb-lite fc1, 4x36"),
            (2448, 1024, 256, "mb-lite fc2, 4x36"),
            (4131, 256, 1024, "mb-lite fc1, 1x243"),
            (2448, 512, 1024, "mb fc1, 4x36"),
            (2448, 1024, 512, "mb fc2, 4x36"),
            (576, 1088, 1088, "paper fusion, B=1"),
        ] {
            cases.push((m, k, n, format!("[{m}, {k}] x [{k}, {n}] ({what})")));
        }
        let mut rate: Option<f64> = None; // GFLOP/s of the last case
        for (m, k, n, label) in cases {
            let gflop = 2.0 * (m * n * k) as f64 * 1e-9;
            if let Some(r) = rate {
                let est = gflop / r;
                if est > self.max_call {
                    self.skip(Group::Matmul, format!("matmul {label}"), est);
                    continue;
                }
            }
            let square = label.starts_with("square");
            let a = self.tensor(&[m, k])?;
            let b = if square {
                self.tensor(&[k, n])?
            } else {
                self.tensor(&[n, k])?
            };
            let t = self.time(
                Group::Matmul,
                format!("matmul {label}"),
                Some(gflop),
                || crate::ops::matmul::forward(&a, &b, None, false, !square).map(drop),
            )?;
            rate = Some(gflop / t);
        }
        Ok(())
    }

    fn attention(&mut self) -> Result<()> {
        // (label, outer, len, inner, heads, channels) at the models' shapes.
        let cases = [
            ("joint axis, mb-lite 4x36", 4 * 36, 17, 1, 8, 256),
            ("time axis, mb-lite 4x36", 4, 36, 17, 8, 256),
            ("time axis, mb-lite 1x243", 1, 243, 17, 8, 256),
            ("view axis, paper B=16", 16 * 36, 4, 1, 4, 272),
        ];
        for (label, outer, len, inner, heads, ch) in cases {
            let g = Geometry::fused(outer, len, inner, heads, ch)?;
            let qkv = self.tensor(&[g.rows(), 3 * ch])?;
            let d_o = self.tensor(&[g.rows(), ch])?;
            // Forward: QK^T and PV, 2 products of len keys x hd per query and
            // head; backward: S recomputed, dP, dV, dQ, dK (5 more): 3.5x.
            let gflop = 4.0 * (g.rows() * len * ch) as f64 * 1e-9;
            self.time(
                Group::Attention,
                format!("attention forward, {label}"),
                Some(gflop),
                || attention::forward(&qkv, None, &g).map(drop),
            )?;
            self.time(
                Group::Attention,
                format!("attention forward + backward, {label}"),
                Some(3.5 * gflop),
                || {
                    let (o, lse) = attention::forward(&qkv, None, &g)?;
                    attention::backward(&d_o, &qkv, None, &o, &lse, &g).map(drop)
                },
            )?;
        }
        Ok(())
    }

    fn model(&self, preset: &str) -> Result<LoadedModel> {
        let mut m = LoadedModel::init("sta-tfm", preset, self.dev, 0)?;
        let s = m
            .get_mut::<StaTfm>()
            .ok_or_else(|| Error::Invalid("bench: the sta-tfm preset is not an StaTfm".into()))?;
        s.cfg.frames = 36;
        Ok(m)
    }

    fn models(&mut self) -> Result<()> {
        let (v, t) = (4usize, 36usize);
        for preset in ["small", "paper"] {
            let mut per_window = None;
            for b in [1usize, 16] {
                let case = format!("sta-tfm {preset} forward, B={b} (V={v}, T={t})");
                if let Some(w) = per_window {
                    let est = w * b as f64;
                    if est > self.max_call {
                        self.skip(Group::Model, case, est);
                        continue;
                    }
                }
                let m = self.model(preset)?;
                let s = m.get::<StaTfm>().cloned().ok_or_else(|| {
                    Error::Invalid("bench: the sta-tfm preset is not an StaTfm".into())
                })?;
                let x = self.tensor(&[b, v, t, 17, 3])?;
                let mask = vec![1.0f32; b * v * t];
                let secs = self.time(Group::Model, case, None, || {
                    let mut tape = Tape::new();
                    let mut f = Fwd::new(&mut tape, &m.store);
                    let xv = f.tape.leaf(x.clone(), false);
                    let y = s.forward(&mut f, xv, &mask)?;
                    std::hint::black_box(f.tape.value(y));
                    Ok(())
                })?;
                per_window.get_or_insert(secs);
            }
            // A training step costs about three forwards.
            let b = 16;
            let case =
                format!("sta-tfm {preset} training step, B={b} (forward, loss, backward, AdamW)");
            let est = per_window.unwrap_or(0.0) * b as f64 * 3.0;
            if est > self.max_call {
                self.skip(Group::Model, case, est);
                continue;
            }
            let mut m = self.model(preset)?;
            let s = m.get::<StaTfm>().cloned().ok_or_else(|| {
                Error::Invalid("bench: the sta-tfm preset is not an StaTfm".into())
            })?;
            let mut opt = AdamW::new(AdamWConfig::default(), &m.store);
            let x = self.tensor(&[b, v, t, 17, 3])?;
            let target = self.tensor(&[b, t, 17, 3])?;
            let mask = vec![1.0f32; b * v * t];
            self.time(Group::Model, case, None, || {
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
                Ok(())
            })?;
        }
        Ok(())
    }
}

fn table(
    device: &str,
    kernels: Option<crate::gpu::KernelSet>,
    peak: Option<f64>,
    rows: &[Row],
) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(s, "device: {device}");
    if let Some(k) = kernels {
        let _ = writeln!(s, "kernels: {k} (STA_TFM_KERNELS=portable|tiled overrides)");
    }
    match peak {
        Some(p) => {
            let _ = writeln!(
                s,
                "peak: {p:.0} GFLOP/s f32 (published figure for this part)"
            );
        }
        None => {
            let _ = writeln!(s, "peak: not known for this device (no fractions printed)");
        }
    }
    let _ = writeln!(
        s,
        "{:<78} {:>11} {:>10} {:>8} {:>5}",
        "case", "time", "GFLOP/s", "of peak", "reps"
    );
    for r in rows {
        match r.ms {
            Some(ms) => {
                let rate = r.gflop.map(|g| g / (ms * 1e-3));
                let _ = writeln!(
                    s,
                    "{:<78} {:>8.2} ms {:>10} {:>8} {:>5}",
                    r.case,
                    ms,
                    rate.map_or("-".into(), |v| format!("{v:.1}")),
                    match (rate, peak) {
                        (Some(v), Some(p)) => format!("{:.1}%", 100.0 * v / p),
                        _ => "-".into(),
                    },
                    r.reps
                );
            }
            None => {
                let _ = writeln!(
                    s,
                    "{:<78} {}",
                    r.case,
                    r.note.as_deref().unwrap_or("skipped")
                );
            }
        }
    }
    s
}
