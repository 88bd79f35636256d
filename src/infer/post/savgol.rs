//! Savitzky-Golay smoothing streamed over one run of rows: the same result as
//! [`crate::eval::savgol::smooth`] on the whole run (a window of `window`
//! frames centred on each frame, shifted inward near the run's ends; a run
//! shorter than the window uses the longest odd window that fits, and one
//! too short for the polynomial passes through), holding half a window.

use crate::eval::savgol::weights;
use std::collections::{HashMap, VecDeque};

/// The streamer for rows of `width` channels.
#[derive(Debug)]
pub struct Streamer {
    window: usize,
    order: usize,
    width: usize,
    /// Rows of the run from index `base`.
    rows: VecDeque<Vec<f64>>,
    base: usize,
    /// Next row to hand out, and rows received, in this run.
    next: usize,
    n: usize,
    cache: HashMap<(usize, usize), Vec<f64>>,
}

impl Streamer {
    /// `window` odd and above `order` (checked by the filter's parser).
    pub fn new(window: usize, order: usize, width: usize) -> Streamer {
        Streamer {
            window,
            order,
            width,
            rows: VecDeque::new(),
            base: 0,
            next: 0,
            n: 0,
            cache: HashMap::new(),
        }
    }

    /// Rows held back at most.
    pub fn lookahead(&self) -> usize {
        self.window
    }

    fn smooth_row(&mut self, w: usize, start: usize) -> Vec<f64> {
        let pos = self.next - start;
        let (order, width) = (self.order, self.width);
        let wt = self
            .cache
            .entry((w, pos))
            .or_insert_with(|| weights(w, order, pos));
        (0..width)
            .map(|c| {
                // The sum is formed in f64 from f32 inputs, as `smooth` does.
                (0..w)
                    .map(|k| wt[k] * self.rows[start + k - self.base][c])
                    .sum::<f64>()
            })
            .collect()
    }

    /// Add the run's next row; returns the rows that became final.
    pub fn push(&mut self, x: &[f64]) -> Vec<Vec<f64>> {
        self.rows.push_back(x.to_vec());
        self.n += 1;
        let (w, half) = (self.window, self.window / 2);
        let mut out = Vec::new();
        // Row `next` is final once its window, start = next - half (or 0), has all come.
        while self.next.saturating_sub(half) + w <= self.n {
            let start = self.next.saturating_sub(half);
            out.push(self.smooth_row(w, start));
            self.next += 1;
        }
        // Every later window, the shifted ones at the run's end included, lies
        // within the last `window` rows.
        while self.rows.len() > w {
            self.rows.pop_front();
            self.base += 1;
        }
        out
    }

    /// The run ended: the remaining rows.
    pub fn end(&mut self) -> Vec<Vec<f64>> {
        let n = self.n;
        let mut w = self.window.min(n);
        if w % 2 == 0 {
            w = w.saturating_sub(1);
        }
        let mut out = Vec::new();
        while self.next < n {
            if w <= self.order || w < 3 {
                out.push(self.rows[self.next - self.base].clone());
            } else {
                let start = self.next.saturating_sub(w / 2).min(n - w);
                out.push(self.smooth_row(w, start));
            }
            self.next += 1;
        }
        self.rows.clear();
        (self.base, self.next, self.n) = (0, 0, 0);
        out
    }
}
