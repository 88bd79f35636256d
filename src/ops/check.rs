//! The kernel checker: runs a kernel's cases on a device and compares each
//! result with the CPU reference evaluated in f64 (llm.c's validate_result).
//! Each `ops/<op>.rs` writes its cases against it (`selftest`, named in the
//! kernel registry, `ops/mod.rs`); `sta-tfm selftest` and `tests/gpu_kernels.rs`
//! run them through [`crate::selftest::run`]. Tolerances shared by several
//! kernels are here, each with its reason; a kernel's own is beside its cases.

use crate::error::Result;
use crate::gpu::{with_kernel_set, KernelSet};
use crate::tensor::{Device, Tensor};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Forward or backward.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Pass {
    Forward,
    Backward,
}

/// `|got - want| <= atol + rtol * |want|`, elementwise.
#[derive(Clone, Copy, Debug)]
pub struct Tolerance {
    pub atol: f64,
    pub rtol: f64,
}

/// One checked case.
#[derive(Clone, Debug, serde::Serialize)]
pub struct CaseResult {
    pub kernel: &'static str,
    pub pass: Pass,
    pub shape: String,
    pub max_abs_err: f64,
    pub max_rel_err: f64,
    pub ok: bool,
    /// The first mismatches (index, got, want, allowed), empty when ok.
    #[serde(skip)]
    pub mismatches: Vec<String>,
}

/// Compare `got` with `want` (llm.c's validate_result): max errors and the first mismatches.
pub fn compare(got: &[f32], want: &[f64], tol: Tolerance) -> (f64, f64, bool, Vec<String>) {
    let (mut max_abs, mut max_rel, mut ok, mut bad) =
        (0.0f64, 0.0f64, got.len() == want.len(), Vec::new());
    if got.len() != want.len() {
        bad.push(format!("length {} != {}", got.len(), want.len()));
    }
    for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
        let g = g as f64;
        let err = (g - w).abs();
        let allowed = tol.atol + tol.rtol * w.abs();
        // NaN compares false, so a NaN error fails too.
        let within = err <= allowed;
        if !within {
            ok = false;
            if bad.len() < 5 {
                bad.push(format!(
                    "[{i}] got {g:.8e} want {w:.8e} (|diff| {err:.3e} > {allowed:.3e})"
                ));
            }
        }
        if err.is_finite() {
            max_abs = max_abs.max(err);
            max_rel = max_rel.max(err / w.abs().max(1e-12));
        } else {
            max_abs = f64::INFINITY;
            max_rel = f64::INFINITY;
        }
    }
    (max_abs, max_rel, ok, bad)
}

/// What a kernel's cases draw their inputs from and report to: the device,
/// a random stream seeded from the kernel's name (so a kernel's inputs do not
/// depend on which other kernels run) and the results so far.
pub struct Checker<'a> {
    dev: &'a Device,
    kernel: &'static str,
    rng: ChaCha8Rng,
    out: Vec<CaseResult>,
    /// Prefix of the case labels: the kernel set under test when not the portable one.
    prefix: &'static str,
}

impl<'a> Checker<'a> {
    /// A checker for the cases of `kernel` on `dev`.
    pub fn new(dev: &'a Device, kernel: &'static str) -> Self {
        // FNV-1a of the name: a seed per kernel that never changes between runs.
        let seed = kernel.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
            (h ^ b as u64).wrapping_mul(0x100_0000_01b3)
        });
        Checker {
            dev,
            kernel,
            rng: ChaCha8Rng::seed_from_u64(seed),
            out: Vec::new(),
            prefix: "",
        }
    }
    /// The device the cases run on.
    pub fn dev(&self) -> &'a Device {
        self.dev
    }
    /// Run `cases` once under each kernel set the device has variants for
    /// (both sets on a GPU, the one CPU implementation on the CPU backend);
    /// the tiled set's cases are labelled `tiled ...`.
    ///
    /// # Errors
    /// The first device error of `cases`.
    pub fn each_kernel_set(
        &mut self,
        mut cases: impl FnMut(&mut Self) -> Result<()>,
    ) -> Result<()> {
        let sets: &[KernelSet] = if self.dev.gpu().is_some() {
            &KernelSet::ALL
        } else {
            &[KernelSet::Portable]
        };
        for &set in sets {
            self.prefix = match set {
                KernelSet::Portable => "",
                KernelSet::Tiled => "tiled ",
            };
            let r = with_kernel_set(set, || cases(self));
            self.prefix = "";
            r?;
        }
        Ok(())
    }
    /// The random stream (masks, drop-outs).
    pub fn rng(&mut self) -> &mut ChaCha8Rng {
        &mut self.rng
    }
    /// `n` values uniform in [lo, hi), rounded to f32 so the f64 reference sees
    /// exactly what the device sees.
    pub fn rand(&mut self, n: usize, lo: f64, hi: f64) -> Vec<f64> {
        (0..n)
            .map(|_| self.rng.random_range(lo..hi) as f32 as f64)
            .collect()
    }
    /// A tensor on the device from f64 values (rounded to f32).
    ///
    /// # Errors
    /// When the device fails.
    pub fn t(&self, shape: &[usize], d: &[f64]) -> Result<Tensor> {
        Tensor::from_vec(self.dev, shape, d.iter().map(|&v| v as f32).collect())
    }
    /// Read `got` back and record its comparison with `want` as one case.
    ///
    /// # Errors
    /// When the readback fails (a wrong value is a failed case, not an error).
    pub fn check(
        &mut self,
        pass: Pass,
        shape: String,
        got: &Tensor,
        want: &[f64],
        tol: Tolerance,
    ) -> Result<()> {
        let g = got.to_vec()?;
        let (max_abs_err, max_rel_err, ok, mismatches) = compare(&g, want, tol);
        self.out.push(CaseResult {
            kernel: self.kernel,
            pass,
            shape: format!("{}{shape}", self.prefix),
            max_abs_err,
            max_rel_err,
            ok,
            mismatches,
        });
        Ok(())
    }
    /// The results, in the order the cases ran.
    pub fn into_results(self) -> Vec<CaseResult> {
        self.out
    }
}

/// Values rounded to f32 and back, for a reference computed from a device result.
pub fn r32(v: &[f64]) -> Vec<f64> {
    v.iter().map(|&x| x as f32 as f64).collect()
}

// f32 sums of K products of O(1) values carry about sqrt(K) * 2^-24 relative
// error per output; 1e-4 relative with a 1e-5 floor leaves a wide margin for
// K <= 243 and still catches any indexing or tiling bug (errors of O(1)).
pub const TOL_MATMUL: Tolerance = Tolerance {
    atol: 1e-5,
    rtol: 1e-4,
};
// One rounding per element.
pub const TOL_ELEMENTWISE: Tolerance = Tolerance {
    atol: 1e-6,
    rtol: 1e-6,
};
// The WGSL erfc fit has 1.2e-7 fractional error; exp and tanh are within a few ulp.
pub const TOL_TRANSCENDENTAL: Tolerance = Tolerance {
    atol: 1e-6,
    rtol: 1e-5,
};
// Row reductions of up to 512 values, then a division by a standard deviation.
pub const TOL_LAYERNORM: Tolerance = Tolerance {
    atol: 1e-5,
    rtol: 1e-4,
};
// Dot products of hd values, exp, and sums over up to 243 keys.
pub const TOL_ATTENTION: Tolerance = Tolerance {
    atol: 1e-5,
    rtol: 1e-4,
};
// Long sums (up to 1e5 terms in chunks of 256).
pub const TOL_REDUCE: Tolerance = Tolerance {
    atol: 1e-4,
    rtol: 1e-5,
};
