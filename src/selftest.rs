//! Kernel self-test: every registered kernel (`ops/mod.rs`), forward and
//! backward, on a device, against the CPU reference evaluated in f64, over
//! the cases each `ops/<op>.rs` lists: awkward sizes (1, 3, 17, 65, 243), tiles
//! that do not divide, dispatches past 65535 workgroups and fully masked
//! attention rows. Used by `sta-tfm selftest` and by `tests/gpu_kernels.rs`,
//! so the two never drift. The checker and the shared tolerances are in
//! `ops/check.rs`.

use crate::error::Result;
use crate::ops::check::Checker;
use crate::ops::KERNELS;
use crate::tensor::Device;

pub use crate::ops::check::{compare, CaseResult, Pass, Tolerance};

/// Kernel names in the order `run` checks them.
pub fn kernel_names() -> impl Iterator<Item = &'static str> {
    KERNELS.iter().map(|k| k.name)
}

/// Run every case of the kernels whose names pass `filter` on `dev`.
///
/// # Errors
/// When the device fails (a wrong value is a failed case, not an error).
pub fn run(dev: &Device, filter: &dyn Fn(&str) -> bool) -> Result<Vec<CaseResult>> {
    let mut out = Vec::new();
    for k in KERNELS.iter().filter(|k| filter(k.name)) {
        let mut c = Checker::new(dev, k.name);
        (k.cases)(&mut c)?;
        out.extend(c.into_results());
    }
    Ok(out)
}

/// The results as a table: one row per case (kernel, pass, shape, errors,
/// PASS/FAIL) with the first mismatches under a failed case, and a summary line.
pub fn table(device: &str, results: &[CaseResult]) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(s, "device: {device}");
    let _ = writeln!(
        s,
        "{:<16} {:<9} {:<52} {:>11} {:>11}  result",
        "kernel", "pass", "shape", "max abs err", "max rel err"
    );
    for r in results {
        let pass = match r.pass {
            Pass::Forward => "forward",
            Pass::Backward => "backward",
        };
        let _ = writeln!(
            s,
            "{:<16} {:<9} {:<52} {:>11.3e} {:>11.3e}  {}",
            r.kernel,
            pass,
            r.shape,
            r.max_abs_err,
            r.max_rel_err,
            if r.ok { "PASS" } else { "FAIL" }
        );
        for m in &r.mismatches {
            let _ = writeln!(s, "    {m}");
        }
    }
    let failed = results.iter().filter(|r| !r.ok).count();
    let _ = writeln!(s, "{} passed, {} failed", results.len() - failed, failed);
    s
}
