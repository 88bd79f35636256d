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
