//! A progress bar on stderr for long work: a bar, the count in its unit, the
//! rate, the time spent and the time left, redrawn at most 10 times a second.
//! On a terminal the bar is redrawn in place. When stderr is a log or a pipe
//! (a run under `nohup`, CI), long work still reports: one plain line a minute
//! ([`LOG_EVERY`]), and a last line at the end when any was written, so a log
//! of a multi-hour run says how far it got; work shorter than a minute writes
//! nothing there (the commands print their results either way).
//!
//! Rates are shown once there is something to measure (a second of work and
//! one finished step): before that a rate of a few microseconds' work says
//! nothing. Below one step a second the rate is written as seconds per step.

use std::io::{IsTerminal, Write};
use std::time::{Duration, Instant};

/// Progress of `total` steps of one unit (frames, windows, clips, ...).
#[derive(Debug)]
pub struct Progress {
    label: String,
    unit: &'static str,
    total: usize,
    start: Instant,
    last: Option<Instant>,
    done: usize,
    /// Steps done before this count started (a resumed run's): shown, not in the rate.
    base: usize,
    tty: bool,
    /// Extra text shown after the counts (e.g. the current loss).
    pub info: String,
}

/// The least work measured before a rate and a time left are shown.
const MIN_MEASURED: Duration = Duration::from_secs(1);
/// How often progress is written as a plain line when stderr is not a terminal.
pub const LOG_EVERY: Duration = Duration::from_secs(60);

impl Progress {
    /// Start counting `total` steps of `unit` (a plural noun: "frames").
    pub fn new(label: &str, total: usize, unit: &'static str) -> Progress {
        Progress {
            label: label.to_string(),
            unit,
            total,
            start: Instant::now(),
            last: None,
            done: 0,
            base: 0,
            tty: std::io::stderr().is_terminal(),
            info: String::new(),
        }
    }

    /// The same count with `done` steps already done before it started (resumed
    /// work): they show in the count, and the rate and time left come from the rest.
    pub fn starting_at(mut self, done: usize) -> Progress {
        self.base = done.min(self.total);
        self.done = self.base;
        self
    }

    /// Report `done` steps (the bar ends its line when `done` reaches the total).
    pub fn set(&mut self, done: usize) {
        self.done = done;
        let now = Instant::now();
        let finished = done >= self.total;
        if !self.tty {
            if log_line_due(self.start, self.last, now, finished) {
                self.last = Some(now);
                let _ = writeln!(
                    std::io::stderr(),
                    "{}",
                    self.line(now.duration_since(self.start))
                );
            }
            return;
        }
        if self
            .last
            .is_some_and(|l| now.duration_since(l) < Duration::from_millis(100))
            && !finished
        {
            return;
        }
        self.last = Some(now);
        let line = self.line(now.duration_since(self.start));
        let mut e = std::io::stderr();
        let _ = write!(e, "\r\x1b[2K{line}");
        if finished {
            let _ = writeln!(e);
        }
        let _ = e.flush();
    }

    /// The text of the bar after `elapsed`.
    pub fn line(&self, elapsed: Duration) -> String {
        let (done, total) = (self.done.min(self.total), self.total);
        let width = 20;
        let fill = (done * width).checked_div(total).unwrap_or(width);
        let bar = "#".repeat(fill) + &".".repeat(width - fill);
        let mut s = format!("{} [{bar}] {done}/{total} {}", self.label, self.unit);
        let secs = elapsed.as_secs_f64();
        let measured = done.saturating_sub(self.base);
        if elapsed >= MIN_MEASURED && measured > 0 {
            let rate = measured as f64 / secs;
            let one = self.unit.strip_suffix('s').unwrap_or(self.unit);
            if rate >= 100.0 {
                s += &format!(", {rate:.0} {}/s", self.unit);
            } else if rate >= 1.0 {
                s += &format!(", {rate:.1} {}/s", self.unit);
            } else {
                s += &format!(", {:.1} s/{one}", 1.0 / rate);
            }
            s += &format!(", {} elapsed", clock(secs));
            if done < total {
                s += &format!(", {} left", clock((total - done) as f64 / rate));
            }
        } else if done >= total {
            s += &format!(", {} elapsed", clock(secs));
        }
        if !self.info.is_empty() {
            s += "  ";
            s += &self.info;
        }
        s
    }
}

/// Whether a log (not a terminal) gets a line now: a minute after the start or
/// the last line, and at the end when an earlier line was written.
fn log_line_due(start: Instant, last: Option<Instant>, now: Instant, finished: bool) -> bool {
    let since = now.duration_since(last.unwrap_or(start));
    since >= LOG_EVERY || (finished && last.is_some())
}

/// `m:ss`, or `h:mm:ss` from an hour.
fn clock(secs: f64) -> String {
    let t = secs.max(0.0).round() as u64;
    let (h, m, s) = (t / 3600, t / 60 % 60, t % 60);
    if h > 0 {
        format!("{h}:{m:02}:{s:02}")
    } else {
        format!("{m}:{s:02}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(done: usize, total: usize, unit: &'static str) -> Progress {
        let mut p = Progress::new("lift", total, unit);
        p.done = done;
        p
    }

    #[test]
    fn logs_get_a_line_a_minute_and_a_last_one_only_after_another() {
        let t0 = Instant::now();
        let s = |secs: u64| t0 + Duration::from_secs(secs);
        // Short work: nothing, not even at the end.
        assert!(!log_line_due(t0, None, s(5), false));
        assert!(!log_line_due(t0, None, s(59), true));
        // A minute in, a line; the next a minute after that one.
        assert!(log_line_due(t0, None, s(60), false));
        assert!(!log_line_due(t0, Some(s(61)), s(100), false));
        assert!(log_line_due(t0, Some(s(61)), s(121), false));
        // The end of work that has written lines gets its final line at once.
        assert!(log_line_due(t0, Some(s(61)), s(62), true));
    }

    #[test]
    fn rates_have_units_and_wait_for_something_to_measure() {
        // 5 of 5 windows in 5.5 microseconds: no rate, just the count and the time.
        let l = at(5, 5, "windows").line(Duration::from_micros(5));
        assert_eq!(l, "lift [####################] 5/5 windows, 0:00 elapsed");
        // Half way after 2 s: 50 frames/s, 2 s more.
        let l = at(100, 200, "frames").line(Duration::from_secs(2));
        assert!(
            l.ends_with("100/200 frames, 50.0 frames/s, 0:02 elapsed, 0:02 left"),
            "{l}"
        );
        assert!(l.contains("[##########..........]"), "{l}");
        // Slow steps read as seconds per step.
        let l = at(2, 10, "epochs").line(Duration::from_secs(150));
        assert!(
            l.ends_with("2/10 epochs, 75.0 s/epoch, 2:30 elapsed, 10:00 left"),
            "{l}"
        );
        assert_eq!(clock(3725.0), "1:02:05");
    }

    #[test]
    fn resumed_work_is_counted_but_not_in_the_rate() {
        // 100 of 200 done before a resume, 50 more in 10 s: 5 steps/s, so 50 left take 0:10.
        let mut p = Progress::new("epoch 1/1", 200, "steps").starting_at(100);
        p.done = 150;
        let l = p.line(Duration::from_secs(10));
        assert!(
            l.ends_with("150/200 steps, 5.0 steps/s, 0:10 elapsed, 0:10 left"),
            "{l}"
        );
        // Nothing new measured yet: no rate (not 100 steps in no time).
        let p = Progress::new("epoch 1/1", 200, "steps").starting_at(100);
        assert_eq!(
            p.line(Duration::from_secs(3)),
            "epoch 1/1 [##########..........] 100/200 steps"
        );
    }
}
