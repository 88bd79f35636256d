// prelude_gelu: the standard normal CDF Phi for the exact (erf form) GELU,
//   from erfc by the Chebyshev fit of Numerical Recipes (erfcc, fractional
//   error < 1.2e-7 everywhere), which keeps relative accuracy in the far
//   negative tail where 1 + erf(x) cancels. CPU twin: ops::unary::cpu::gelu.

// erfc(z) for z >= 0.
fn erfc_pos(z: f32) -> f32 {
    let t = 1.0 / (1.0 + 0.5 * z);
    let r = -z * z - 1.26551223 + t * (1.00002368 + t * (0.37409196 + t * (0.09678418 +
        t * (-0.18628806 + t * (0.27886807 + t * (-1.13520398 + t * (1.48851587 +
        t * (-0.82215223 + t * 0.17087277))))))));
    return t * exp(r);
}

// Standard normal CDF.
fn phi_cdf(x: f32) -> f32 {
    let z = abs(x) * 0.70710678118654752;
    let half_tail = 0.5 * erfc_pos(z);
    return select(half_tail, 1.0 - half_tail, x >= 0.0);
}
