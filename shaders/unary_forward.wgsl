// unary_forward: y[i] = f(x[i]) for f in {gelu (exact, erf form), tanh, scale, exp}
//   x, y: [n] (any shape, flattened)
//   GELU(x) = x * Phi(x), Phi from erfc (prelude_gelu.wgsl).
// Dispatch: one invocation per element, 256 per workgroup, folded over x/y.
// CPU twin: ops::unary::cpu::forward.

// #include "prelude_index.wgsl"

struct Params { n: u32, op: u32, s: f32, _p: u32, } // op: 0 gelu, 1 tanh, 2 scale, 3 exp

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read_write> y: array<f32>;
@group(0) @binding(2) var<uniform> p: Params;

// #include "prelude_gelu.wgsl"

@compute @workgroup_size(256, 1, 1)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_id) lid: vec3<u32>) {
    let i = group_index(wid, nwg) * 256u + lid.x;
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
