//! A progress line on stderr for long work: count, rate and time left,
//! redrawn at most 10 times a second (only when stderr is a terminal, else one
//! line per 10%).

use std::io::{IsTerminal, Write};
use std::time::Instant;

/// Progress of `total` steps.
pub struct Progress {
    label: String,
    total: usize,
    start: Instant,
    last: Instant,
    last_decile: usize,
    tty: bool,
    /// Extra text shown after the counts (e.g. the current loss).
    pub info: String,
}

impl Progress {
    /// Start.
    pub fn new(label: &str, total: usize) -> Progress {
        let now = Instant::now();
        Progress {
            label: label.to_string(),
            total,
            start: now,
            last: now,
            last_decile: 0,
            tty: std::io::stderr().is_terminal(),
            info: String::new(),
        }
    }

    /// Report `done` steps.
    pub fn set(&mut self, done: usize) {
        let now = Instant::now();
        let decile = (done * 10).checked_div(self.total).unwrap_or(10);
        let finished = done >= self.total;
        if self.tty {
            if now.duration_since(self.last).as_millis() < 100 && !finished {
                return;
            }
        } else if decile == self.last_decile && !finished {
            return;
        }
        self.last = now;
        self.last_decile = decile;
        let el = now.duration_since(self.start).as_secs_f64();
        let rate = done as f64 / el.max(1e-9);
        let left = if rate > 0.0 {
            (self.total.saturating_sub(done)) as f64 / rate
        } else {
            0.0
        };
        let width = 30;
        let fill = (done * width)
            .checked_div(self.total)
            .map_or(width, |f| f.min(width));
        let bar: String = "#".repeat(fill) + &".".repeat(width - fill);
        let line = format!(
            "{} [{bar}] {done}/{} {rate:.1}/s, {el:.0}s elapsed, ~{left:.0}s left {}",
            self.label, self.total, self.info
        );
        let mut e = std::io::stderr();
        if self.tty {
            let _ = write!(e, "\r\x1b[2K{line}");
            if finished {
                let _ = writeln!(e);
            }
        } else {
            let _ = writeln!(e, "{line}");
        }
        let _ = e.flush();
    }
}
