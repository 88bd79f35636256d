//! Vectorised f32 maths for the CPU backend's fast paths: exp, erfc, GELU and
//! its derivative, tanh, and lane-parallel sums. Each element function is plain
//! branch-free arithmetic, so the slice loops below vectorise; the loops are
//! compiled three times (AVX-512, AVX2 + FMA, the baseline) and the widest
//! one the CPU has is chosen at run time. The element functions take their
//! multiply-adds from an [`Madd`]: fused (one rounding, one instruction) in
//! the AVX2 and AVX-512 copies, a separate multiply and add in the baseline
//! (where a fused one would be a slow library call).
//!
//! Accuracy (checked against f64 in the tests below): exp within 2e-7
//! relative on [-87, 88]; erfc by the Numerical Recipes Chebyshev fit
//! (erfcc, fractional error < 1.2e-7, the same fit as unary_forward.wgsl),
//! which keeps relative accuracy in GELU's negative tail; tanh within 4e-7
//! absolute.

const LOG2E: f32 = std::f32::consts::LOG2_E;
// ln 2 split so that n * LN2_HI is exact for |n| < 2^11 (Cody and Waite's reduction).
const LN2_HI: f32 = 0.693_145_75;
const LN2_LO: f32 = 1.428_606_8e-6;
/// 1.5 * 2^23: adding it rounds an f32 of magnitude < 2^22 to an integer, kept in the low mantissa bits.
const ROUND: f32 = 12_582_912.0;

/// How an element function computes `a * b + c`.
pub trait Madd {
    fn madd(a: f32, b: f32, c: f32) -> f32;
}

/// A fused multiply-add (for code compiled with FMA enabled).
pub struct Fused;
impl Madd for Fused {
    #[inline(always)]
    fn madd(a: f32, b: f32, c: f32) -> f32 {
        a.mul_add(b, c)
    }
}

/// A multiply, then an add.
pub struct Plain;
impl Madd for Plain {
    #[inline(always)]
    fn madd(a: f32, b: f32, c: f32) -> f32 {
        a * b + c
    }
}

/// e^x for x in [-87, 88] (clamped outside: about 1.6e-38 below, 1.65e38 above).
#[inline(always)]
pub fn exp<M: Madd>(x: f32) -> f32 {
    // Comparisons rather than f32::max/min, so that a NaN stays NaN.
    let x = if x < -87.0 { -87.0 } else { x };
    let x = if x > 88.0 { 88.0 } else { x };
    let t = M::madd(x, LOG2E, ROUND);
    let n = t - ROUND; // round(x / ln 2)
    let r = M::madd(-n, LN2_LO, M::madd(-n, LN2_HI, x)); // |r| <= ln2 / 2
                                                         // Taylor series of e^r to degree 7 (remainder < 5e-9 relative on |r| <= 0.347), by Horner.
    let mut p = 1.0 / 5040.0;
    for c in [
        1.0 / 720.0,
        1.0 / 120.0,
        1.0 / 24.0,
        1.0 / 6.0,
        0.5,
        1.0,
        1.0,
    ] {
        p = M::madd(p, r, c);
    }
    let ni = t.to_bits() as i32 - ROUND.to_bits() as i32;
    p * f32::from_bits(((ni + 127) << 23) as u32)
}

/// erfc(z) for z >= 0 (Numerical Recipes' erfcc).
#[inline(always)]
pub fn erfc_pos<M: Madd>(z: f32) -> f32 {
    let t = 1.0 / M::madd(0.5, z, 1.0);
    let mut p = 0.170_872_77;
    for c in [
        -0.822_152_23,
        1.488_515_9,
        -1.135_204,
        0.278_868_07,
        -0.186_288_06,
        0.096_784_18,
        0.374_091_96,
        1.000_023_7,
        -1.265_512_2,
    ] {
        p = M::madd(p, t, c);
    }
    t * exp::<M>(M::madd(-z, z, p))
}

/// The standard normal CDF.
#[inline(always)]
pub fn phi<M: Madd>(x: f32) -> f32 {
    let half_tail = 0.5 * erfc_pos::<M>(x.abs() * std::f32::consts::FRAC_1_SQRT_2);
    if x >= 0.0 {
        1.0 - half_tail
    } else {
        half_tail
    }
}

/// Exact GELU, x Phi(x).
#[inline(always)]
pub fn gelu<M: Madd>(x: f32) -> f32 {
    x * phi::<M>(x)
}

/// d GELU / dx = Phi(x) + x phi(x).
#[inline(always)]
pub fn gelu_grad<M: Madd>(x: f32) -> f32 {
    M::madd(x * 0.398_942_3, exp::<M>(-0.5 * x * x), phi::<M>(x))
}

/// tanh(x) = sign(x) (1 - e) / (1 + e), e = e^(-2|x|) (no overflow; about
/// 2e-7 absolute error, from e's relative error, near 0).
#[inline(always)]
pub fn tanh<M: Madd>(x: f32) -> f32 {
    let e = exp::<M>(-2.0 * x.abs());
    let t = (1.0 - e) / (1.0 + e);
    if x < 0.0 {
        -t
    } else {
        t
    }
}

/// Compiles `$body` (a function of the listed slices) once per instruction set
/// and calls the widest the CPU supports.
macro_rules! multiversion {
    ($(#[$m:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),*) $(-> $ret:ty)? $body:block) => {
        $(#[$m])*
        $vis fn $name($($arg: $ty),*) $(-> $ret)? {
            #[inline(always)]
            fn base($($arg: $ty),*) $(-> $ret)? $body
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx2,fma")]
                unsafe fn v4($($arg: $ty),*) $(-> $ret)? {
                    base($($arg),*)
                }
                #[target_feature(enable = "avx2,fma")]
                unsafe fn v3($($arg: $ty),*) $(-> $ret)? {
                    base($($arg),*)
                }
                if crate::cpu::vmath::has_avx512() {
                    // SAFETY: the CPU has the features v4 was compiled for.
                    return unsafe { v4($($arg),*) };
                }
                if crate::cpu::vmath::has_avx2_fma() {
                    // SAFETY: as above, for v3.
                    return unsafe { v3($($arg),*) };
                }
            }
            base($($arg),*)
        }
    };
}
pub(crate) use multiversion;

/// As [`multiversion`], for a body generic over `M: Madd`: the AVX-512 and
/// AVX2 copies use [`Fused`], the baseline [`Plain`].
macro_rules! multiversion_madd {
    ($(#[$m:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),*) $(-> $ret:ty)? $body:block) => {
        $(#[$m])*
        $vis fn $name($($arg: $ty),*) $(-> $ret)? {
            #[inline(always)]
            fn base<M: $crate::cpu::vmath::Madd>($($arg: $ty),*) $(-> $ret)? $body
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx2,fma")]
                unsafe fn v4($($arg: $ty),*) $(-> $ret)? {
                    base::<$crate::cpu::vmath::Fused>($($arg),*)
                }
                #[target_feature(enable = "avx2,fma")]
                unsafe fn v3($($arg: $ty),*) $(-> $ret)? {
                    base::<$crate::cpu::vmath::Fused>($($arg),*)
                }
                if crate::cpu::vmath::has_avx512() {
                    // SAFETY: the CPU has the features v4 was compiled for.
                    return unsafe { v4($($arg),*) };
                }
                if crate::cpu::vmath::has_avx2_fma() {
                    // SAFETY: as above, for v3.
                    return unsafe { v3($($arg),*) };
                }
            }
            base::<$crate::cpu::vmath::Plain>($($arg),*)
        }
    };
}

/// AVX-512 (F, BW, DQ, VL) is available.
#[cfg(target_arch = "x86_64")]
pub fn has_avx512() -> bool {
    std::arch::is_x86_feature_detected!("avx512f")
        && std::arch::is_x86_feature_detected!("avx512bw")
        && std::arch::is_x86_feature_detected!("avx512dq")
        && std::arch::is_x86_feature_detected!("avx512vl")
}

/// AVX2 and FMA are available.
#[cfg(target_arch = "x86_64")]
pub fn has_avx2_fma() -> bool {
    std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
}

multiversion_madd! {
    /// y = GELU(x).
    pub fn gelu_slice(x: &[f32], y: &mut [f32]) {
        for (o, &v) in y.iter_mut().zip(x) {
            *o = gelu::<M>(v);
        }
    }
}

multiversion_madd! {
    /// dx = dy * GELU'(x).
    pub fn gelu_backward_slice(dy: &[f32], x: &[f32], dx: &mut [f32]) {
        for ((o, &g), &v) in dx.iter_mut().zip(dy).zip(x) {
            *o = g * gelu_grad::<M>(v);
        }
    }
}

multiversion_madd! {
    /// y = tanh(x).
    pub fn tanh_slice(x: &[f32], y: &mut [f32]) {
        for (o, &v) in y.iter_mut().zip(x) {
            *o = tanh::<M>(v);
        }
    }
}

multiversion_madd! {
    /// y = e^x.
    pub fn exp_slice(x: &[f32], y: &mut [f32]) {
        for (o, &v) in y.iter_mut().zip(x) {
            *o = exp::<M>(v);
        }
    }
}

multiversion_madd! {
    /// x <- e^(s * x - m) in place; returns the sum of the new values.
    pub fn exp_scaled_sub_sum(x: &mut [f32], s: f32, m: f32) -> f32 {
        let mut acc = [0.0f32; 16];
        let mut chunks = x.chunks_exact_mut(16);
        for c in &mut chunks {
            for (a, v) in acc.iter_mut().zip(c.iter_mut()) {
                *v = exp::<M>(M::madd(s, *v, -m));
                *a += *v;
            }
        }
        let mut tail = 0.0f32;
        for v in chunks.into_remainder() {
            *v = exp::<M>(M::madd(s, *v, -m));
            tail += *v;
        }
        acc.iter().sum::<f32>() + tail
    }
}

multiversion! {
    /// The largest value (-inf for an empty slice).
    pub fn max(x: &[f32]) -> f32 {
        let mut acc = [f32::NEG_INFINITY; 16];
        let mut chunks = x.chunks_exact(16);
        for c in &mut chunks {
            for (a, &v) in acc.iter_mut().zip(c) {
                *a = a.max(v);
            }
        }
        let mut m = chunks.remainder().iter().fold(f32::NEG_INFINITY, |m, &v| m.max(v));
        for a in acc {
            m = m.max(a);
        }
        m
    }
}

multiversion! {
    /// The sum, in 16 interleaved partial sums.
    pub fn sum(x: &[f32]) -> f32 {
        let mut acc = [0.0f32; 16];
        let mut chunks = x.chunks_exact(16);
        for c in &mut chunks {
            for (a, &v) in acc.iter_mut().zip(c) {
                *a += v;
            }
        }
        acc.iter().sum::<f32>() + chunks.remainder().iter().sum::<f32>()
    }
}

multiversion! {
    /// The dot product, in 16 interleaved partial sums.
    pub fn dot(x: &[f32], y: &[f32]) -> f32 {
        let mut acc = [0.0f32; 16];
        let mut cx = x.chunks_exact(16);
        let mut cy = y.chunks_exact(16);
        for (a16, b16) in (&mut cx).zip(&mut cy) {
            for ((a, &u), &v) in acc.iter_mut().zip(a16).zip(b16) {
                *a += u * v;
            }
        }
        let tail: f32 = cx.remainder().iter().zip(cy.remainder()).map(|(&u, &v)| u * v).sum();
        acc.iter().sum::<f32>() + tail
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(lo: f64, hi: f64, n: usize) -> Vec<f32> {
        (0..n)
            .map(|i| (lo + (hi - lo) * i as f64 / (n - 1) as f64) as f32)
            .collect()
    }

    #[test]
    fn exp_is_within_2e7_relative_of_f64() {
        let x = grid(-87.0, 88.0, 200_001);
        let mut y = vec![0.0; x.len()];
        exp_slice(&x, &mut y);
        for (&a, &b) in x.iter().zip(&y) {
            let want = (a as f64).exp();
            assert!(
                ((b as f64) - want).abs() <= 2e-7 * want,
                "exp({a}) = {b}, want {want}"
            );
        }
    }

    #[test]
    fn gelu_and_its_derivative_match_the_f64_formulas() {
        let x = grid(-12.0, 12.0, 100_001);
        let (mut y, mut d) = (vec![0.0; x.len()], vec![0.0; x.len()]);
        gelu_slice(&x, &mut y);
        gelu_backward_slice(&vec![1.0; x.len()], &x, &mut d);
        for i in 0..x.len() {
            let v = x[i] as f64;
            let cdf = 0.5 * (1.0 + libm::erf(v / std::f64::consts::SQRT_2));
            let (gy, gd) = (
                v * cdf,
                cdf + v * (-0.5 * v * v).exp() / (2.0 * std::f64::consts::PI).sqrt(),
            );
            // The selftest's GELU tolerance (TOL_TRANSCENDENTAL): 1e-6 + 1e-5 |want|.
            assert!(
                (y[i] as f64 - gy).abs() <= 1e-6 + 1e-5 * gy.abs(),
                "gelu({v}) = {}, want {gy}",
                y[i]
            );
            assert!(
                (d[i] as f64 - gd).abs() <= 1e-6 + 1e-5 * gd.abs(),
                "gelu'({v}) = {}, want {gd}",
                d[i]
            );
        }
    }

    #[test]
    fn tanh_is_within_4e7_of_f64() {
        let x = grid(-20.0, 20.0, 200_001);
        let mut y = vec![0.0; x.len()];
        tanh_slice(&x, &mut y);
        for (&a, &b) in x.iter().zip(&y) {
            let want = (a as f64).tanh();
            // About 2e-7 from e^(-2|x|)'s relative error, plus the f32 roundings of (1 - e) / (1 + e).
            assert!(
                ((b as f64) - want).abs() <= 4e-7,
                "tanh({a}) = {b}, want {want}"
            );
        }
    }

    #[test]
    fn fused_and_plain_element_functions_agree() {
        for x in grid(-12.0, 12.0, 20_001) {
            let (f, p) = (gelu::<Fused>(x), gelu::<Plain>(x));
            assert!(
                (f - p).abs() <= 1e-6 + 2e-6 * p.abs(),
                "gelu({x}): {f} vs {p}"
            );
            let (f, p) = (exp::<Fused>(x), exp::<Plain>(x));
            assert!((f - p).abs() <= 4e-7 * p, "exp({x}): {f} vs {p}");
        }
    }

    #[test]
    fn reductions_agree_with_f64_sums() {
        let x: Vec<f32> = (0..1037)
            .map(|i| ((i * 37 % 101) as f32 - 50.0) / 7.0)
            .collect();
        let want: f64 = x.iter().map(|&v| v as f64).sum();
        assert!((sum(&x) as f64 - want).abs() < 1e-3);
        let wd: f64 = x.iter().map(|&v| (v as f64) * (v as f64)).sum();
        assert!((dot(&x, &x) as f64 - wd).abs() < 1e-6 * wd);
        assert_eq!(max(&x), x.iter().cloned().fold(f32::MIN, f32::max));
        assert_eq!(max(&[]), f32::NEG_INFINITY);
        let mut e = x[..40].to_vec();
        let s = exp_scaled_sub_sum(&mut e, 0.5, 1.0);
        let ws: f64 = x[..40].iter().map(|&v| (0.5 * v as f64 - 1.0).exp()).sum();
        assert!((s as f64 - ws).abs() < 1e-5 * ws);
    }
}
