//! Zero-phase Butterworth low-pass: a Butterworth of order n designed by the
//! bilinear transform with a prewarped cutoff (as `scipy.signal.butter`), in
//! cascaded second-order sections, run forward and then backward over a
//! signal padded at both ends by odd reflection (as `scipy.signal.filtfilt`,
//! padding 3 (n + 1) samples). The combined response is |H|^2: no phase lag,
//! -6 dB at the cutoff, order 2n.
//!
//! [`filtfilt`] is the definition (one channel, whole signal). [`Streamer`]
//! gives the same result frame by frame with a finite look-ahead: the backward
//! pass over a block starts `lookahead` frames past the block from the
//! filter's steady state for the value there, instead of from the end of the
//! signal. The difference is a free response of the filter, which has decayed
//! below `SETTLE_TOL` (relative to the signal's local variation) after
//! `lookahead` frames; see [`Design::settle`].

use crate::error::{Error, Result};
use std::collections::VecDeque;

/// The backward pass is started this far ahead that a unit state error has
/// decayed below this (1e-9 of a metre-sized signal is far below the 1e-5 m
/// the outputs print).
pub const SETTLE_TOL: f64 = 1e-9;

/// One second-order section, direct form II transposed, a0 = 1:
/// y = b0 x + s0; s0' = b1 x - a1 y + s1; s1' = b2 x - a2 y.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Section {
    b: [f64; 3],
    a: [f64; 2],
}

impl Section {
    fn step(&self, s: &mut [f64; 2], x: f64) -> f64 {
        let y = self.b[0] * x + s[0];
        s[0] = self.b[1] * x - self.a[0] * y + s[1];
        s[1] = self.b[2] * x - self.a[1] * y;
        y
    }

    /// The state in which a constant input `c` gives the output `c` (unit DC gain).
    fn steady(&self, c: f64) -> [f64; 2] {
        [(1.0 - self.b[0]) * c, (self.b[2] - self.a[1]) * c]
    }
}

/// A digital Butterworth low-pass as cascaded sections.
#[derive(Clone, Debug, PartialEq)]
pub struct Design {
    sections: Vec<Section>,
    order: usize,
}

impl Design {
    /// Order `order` (one pass) with its -3 dB point at `cutoff_hz`, for samples at `fs` Hz.
    ///
    /// # Errors
    /// Unless 0 < cutoff < fs / 2 (Nyquist) and 1 <= order <= 16.
    pub fn lowpass(order: usize, cutoff_hz: f64, fs: f64) -> Result<Design> {
        if !(fs.is_finite() && fs > 0.0) {
            return Err(Error::Invalid(format!(
                "butterworth: the frame rate must be positive, not {fs}"
            )));
        }
        if !(cutoff_hz.is_finite() && cutoff_hz > 0.0 && cutoff_hz < fs / 2.0) {
            return Err(Error::Invalid(format!(
                "butterworth: cutoff {cutoff_hz} Hz must be above 0 and below half the frame rate ({} Hz at {fs} fps)",
                fs / 2.0
            )));
        }
        if !(1..=16).contains(&order) {
            return Err(Error::Invalid(format!(
                "butterworth: single-pass order {order} must be 1 to 16"
            )));
        }
        // Prewarped analogue cutoff for a unit sampling interval: K = tan(pi fc / fs).
        let k = (std::f64::consts::PI * cutoff_hz / fs).tan();
        let mut sections = Vec::new();
        // Conjugate pole pairs of the analogue prototype: s^2 + s/q + 1 with
        // 1/q = 2 sin((2i + 1) pi / (2n)); the bilinear transform maps each to a biquad.
        for i in 0..order / 2 {
            let inv_q =
                2.0 * ((2 * i + 1) as f64 * std::f64::consts::PI / (2 * order) as f64).sin();
            let norm = 1.0 / (1.0 + k * inv_q + k * k);
            let b0 = k * k * norm;
            sections.push(Section {
                b: [b0, 2.0 * b0, b0],
                a: [2.0 * (k * k - 1.0) * norm, (1.0 - k * inv_q + k * k) * norm],
            });
        }
        if order % 2 == 1 {
            // The real pole s = -1: (K / (1 + K)) (1 + z^-1) / (1 + (K - 1)/(K + 1) z^-1).
            let b0 = k / (1.0 + k);
            sections.push(Section {
                b: [b0, b0, 0.0],
                a: [(k - 1.0) / (k + 1.0), 0.0],
            });
        }
        Ok(Design { sections, order })
    }

    /// |H(e^{j 2 pi f / fs})| of one pass.
    pub fn gain(&self, f_hz: f64, fs: f64) -> f64 {
        let w = 2.0 * std::f64::consts::PI * f_hz / fs;
        // |sum_k c_k e^{-jwk}| for each polynomial.
        let mag = |c: [f64; 3]| {
            let re: f64 = (0..3).map(|k| c[k] * (w * k as f64).cos()).sum();
            let im: f64 = (0..3).map(|k| c[k] * (w * k as f64).sin()).sum();
            (re * re + im * im).sqrt()
        };
        self.sections
            .iter()
            .map(|s| mag(s.b) / mag([1.0, s.a[0], s.a[1]]))
            .product()
    }

    /// Samples of odd reflection added at each end (scipy's default: 3 (n + 1)).
    pub fn padlen(&self) -> usize {
        3 * (self.order + 1)
    }

    fn steady(&self, c: f64) -> Vec<[f64; 2]> {
        self.sections.iter().map(|s| s.steady(c)).collect()
    }

    fn step(&self, state: &mut [[f64; 2]], x: f64) -> f64 {
        self.sections
            .iter()
            .zip(state.iter_mut())
            .fold(x, |v, (sec, s)| sec.step(s, v))
    }

    /// Steps after which the free response from a unit state error stays below [`SETTLE_TOL`].
    pub fn settle(&self) -> usize {
        let mut state = vec![[1.0, 1.0]; self.sections.len()];
        let mut last = 0;
        let mut k = 0;
        // The response of a stable filter decays geometrically; stop well after it last exceeded.
        while k < 1_000_000 && k <= 2 * last + 1000 {
            if self.step(&mut state, 0.0).abs() > SETTLE_TOL {
                last = k;
            }
            k += 1;
        }
        last + 1
    }
}

/// The zero-phase filtered signal (the definition the streamed filter follows):
/// odd reflection of `min(padlen, n - 1)` samples at both ends, a forward pass
/// from the steady state of the first padded sample, a backward pass from the
/// steady state of the last forward output. Signals of one sample are returned as they are.
pub fn filtfilt(d: &Design, x: &[f64]) -> Vec<f64> {
    let n = x.len();
    let pad = d.padlen().min(n.saturating_sub(1));
    if pad == 0 {
        return x.to_vec();
    }
    let mut ext: Vec<f64> = (1..=pad).rev().map(|k| 2.0 * x[0] - x[k]).collect();
    ext.extend_from_slice(x);
    ext.extend((1..=pad).map(|k| 2.0 * x[n - 1] - x[n - 1 - k]));
    let mut s = d.steady(ext[0]);
    let mut y: Vec<f64> = ext.iter().map(|&v| d.step(&mut s, v)).collect();
    let mut s = d.steady(y[y.len() - 1]);
    for v in y.iter_mut().rev() {
        *v = d.step(&mut s, *v);
    }
    y[pad..pad + n].to_vec()
}

/// The zero-phase filter over rows of `width` channels, one row at a time,
/// for one contiguous run of samples ([`Streamer::end`] closes the run).
/// Holds at most `2 * lookahead + padlen + 1` rows.
#[derive(Debug)]
pub struct Streamer {
    d: Design,
    width: usize,
    pad: usize,
    look: usize,
    /// Raw rows of the run: all of them until the forward pass starts, then the last pad + 1.
    raw: VecDeque<Vec<f64>>,
    /// Rows received in this run.
    n: usize,
    /// Forward state per channel, once started.
    fwd_state: Option<Vec<Vec<[f64; 2]>>>,
    /// Forward outputs of the rows not handed out yet.
    fwd: VecDeque<Vec<f64>>,
}

impl Streamer {
    /// A streamer for rows of `width` channels.
    pub fn new(d: Design, width: usize) -> Streamer {
        let look = d.settle().max(8);
        let pad = d.padlen();
        Streamer {
            d,
            width,
            pad,
            look,
            raw: VecDeque::new(),
            n: 0,
            fwd_state: None,
            fwd: VecDeque::new(),
        }
    }

    /// Rows held back at most before they come out.
    pub fn lookahead(&self) -> usize {
        2 * self.look + self.pad + 1
    }

    /// Add the run's next row; returns the rows that became final, in order.
    pub fn push(&mut self, x: &[f64]) -> Vec<Vec<f64>> {
        debug_assert_eq!(x.len(), self.width);
        self.raw.push_back(x.to_vec());
        self.n += 1;
        match &mut self.fwd_state {
            None if self.n == self.pad + 1 => self.start(),
            None => {}
            Some(st) => {
                let y = (0..self.width)
                    .map(|c| self.d.step(&mut st[c], x[c]))
                    .collect();
                self.fwd.push_back(y);
                while self.raw.len() > self.pad + 1 {
                    self.raw.pop_front();
                }
            }
        }
        let mut out = Vec::new();
        // Blocks of `look` rows, each backward pass started `look` rows past the block.
        while self.fwd.len() >= 2 * self.look {
            let from = self.fwd[2 * self.look - 1].clone();
            let mut st: Vec<Vec<[f64; 2]>> = from.iter().map(|&v| self.d.steady(v)).collect();
            let mut block = vec![vec![0.0; self.width]; self.look];
            for k in (0..2 * self.look).rev() {
                for c in 0..self.width {
                    let y = self.d.step(&mut st[c], self.fwd[k][c]);
                    if k < self.look {
                        block[k][c] = y;
                    }
                }
            }
            self.fwd.drain(..self.look);
            out.extend(block);
        }
        out
    }

    /// The head padding is known once pad + 1 rows have come: run the forward
    /// pass over it and the rows so far.
    fn start(&mut self) {
        let p = self.pad;
        let x0 = self.raw[0].clone();
        let mut st: Vec<Vec<[f64; 2]>> = (0..self.width)
            .map(|c| self.d.steady(2.0 * x0[c] - self.raw[p][c]))
            .collect();
        for k in (1..=p).rev() {
            for c in 0..self.width {
                self.d.step(&mut st[c], 2.0 * x0[c] - self.raw[k][c]);
            }
        }
        for r in &self.raw {
            let y = (0..self.width)
                .map(|c| self.d.step(&mut st[c], r[c]))
                .collect();
            self.fwd.push_back(y);
        }
        self.fwd_state = Some(st);
        while self.raw.len() > self.pad + 1 {
            self.raw.pop_front();
        }
    }

    /// The run ended: the rows not handed out yet, filtered with the tail padding.
    pub fn end(&mut self) -> Vec<Vec<f64>> {
        let out = match self.fwd_state.take() {
            None => {
                // A run shorter than the padding: filter it whole.
                let rows: Vec<Vec<f64>> = self.raw.drain(..).collect();
                let mut out = rows.clone();
                for c in 0..self.width {
                    let col: Vec<f64> = rows.iter().map(|r| r[c]).collect();
                    for (o, v) in out.iter_mut().zip(filtfilt(&self.d, &col)) {
                        o[c] = v;
                    }
                }
                out
            }
            Some(mut st) => {
                let p = self.pad;
                let last = self.raw[p].clone();
                let mut tail = Vec::with_capacity(p);
                for k in 1..=p {
                    let y: Vec<f64> = (0..self.width)
                        .map(|c| self.d.step(&mut st[c], 2.0 * last[c] - self.raw[p - k][c]))
                        .collect();
                    tail.push(y);
                }
                let end = tail.last().cloned().unwrap_or_else(|| last.clone());
                let mut bs: Vec<Vec<[f64; 2]>> = end.iter().map(|&v| self.d.steady(v)).collect();
                for y in tail.iter().rev() {
                    for c in 0..self.width {
                        self.d.step(&mut bs[c], y[c]);
                    }
                }
                let mut out: Vec<Vec<f64>> = self.fwd.drain(..).collect();
                for row in out.iter_mut().rev() {
                    for c in 0..self.width {
                        row[c] = self.d.step(&mut bs[c], row[c]);
                    }
                }
                out
            }
        };
        self.raw.clear();
        self.fwd.clear();
        self.n = 0;
        out
    }
}
