// unary_forward: y[i] = f(x[i]) for f in {gelu (exact, erf form), tanh, scale, exp}
//   x, y: [n] (any shape, flattened)
//   GELU(x) = x * Phi(x) with Phi computed from erfc by the Chebyshev fit of
//   Numerical Recipes (erfcc, fractional error < 1.2e-7 everywhere), which keeps
//   relative accuracy in the far negative tail where 1 + erf(x) cancels.
// Dispatch: one invocation per element, 256 per workgroup, folded over x/y.
// CPU twin: ops::unary::cpu::forward.

struct Params { n: u32, op: u32, s: f32, _p: u32, } // op: 0 gelu, 1 tanh, 2 scale, 3 exp

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read_write> y: array<f32>;
@group(0) @binding(2) var<uniform> p: Params;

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

@compute @workgroup_size(256, 1, 1)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_id) lid: vec3<u32>) {
    let i = (wid.x + wid.y * nwg.x) * 256u + lid.x;
    if (i >= p.n) { return; }
    let v = x[i];
    var r: f32;
    if (p.op == 0u) {
        r = v * phi_cdf(v);
    } else if (p.op == 1u) {
        // tanh saturates to +-1 in f32 past |x| = 9; clamping avoids exp overflow in drivers.
        r = tanh(clamp(v, -15.0, 15.0));
    } else if (p.op == 2u) {
        r = p.s * v;
    } else {
        r = exp(v);
    }
    y[i] = r;
}
