//! `sta-tfm bench`: how fast this device runs the engine's kernels and models.
//! Matmul GFLOP/s over square sizes and the models' real shapes, attention
//! per axis at the models' shapes (forward, and forward + backward), and the
//! model cases shared with examples/bench_cpu.rs ([`cases`]): DSTformer and
//! STA-TFM forwards per preset and batch, one training step (forward,
//! MPJPE + MPJVE, backward, AdamW) of `small` and `paper` and of the
//! DSTformer's pretraining. Prints the device,
//! the kernel set it runs and, where the device's peak is known, each
//! figure's fraction of it. Every timing waits for the device (a GPU is
//! synchronised inside the timed region); the best of the repetitions that
//! fit the time budget is kept after one untimed warm-up call.

pub mod cases;

use super::{DeviceArgs, Report};
use crate::error::{Error, Result};
use crate::ops::attention::{self, Geometry};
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
        cases::input(self.dev, shape)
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

    /// Every case of [`cases::MODEL_CASES`], skipping one whose call is
    /// estimated (from the same model's last forward, per frame; a training
    /// step as three forwards) to take longer than `--max-call-seconds`.
    fn models(&mut self) -> Result<()> {
        // Seconds per frame of the last forward timed, by (architecture, preset).
        let mut per_frame: Vec<((&str, &str), f64)> = Vec::new();
        for &(_, case) in cases::MODEL_CASES {
            let label = case.label();
            let frames = case.frames() as f64;
            let known = per_frame
                .iter()
                .find(|(m, _)| *m == case.model())
                .map(|p| p.1);
            if let Some(s) = known {
                let est = s * frames * if case.is_training() { 3.0 } else { 1.0 };
                if est > self.max_call {
                    self.skip(Group::Model, label, est);
                    continue;
                }
            }
            let mut work = case.build(self.dev)?;
            let secs = self.time(Group::Model, label, None, &mut work)?;
            if !case.is_training() {
                per_frame.retain(|(m, _)| *m != case.model());
                per_frame.push((case.model(), secs / frames));
            }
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
