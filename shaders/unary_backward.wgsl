// unary_backward: dx[i] = dy[i] * f'(.)
//   gelu:  f'(x) = Phi(x) + x * phi(x)      (saved = x)
//   tanh:  f'(x) = 1 - y^2                  (saved = y, the forward output)
//   scale: f'(x) = s                        (saved unused)
//   exp:   f'(x) = y                        (saved = y)
//   dy, saved, dx: [n]
// Dispatch: one invocation per element, 256 per workgroup, folded over x/y.
// CPU twin: ops::unary::cpu::backward.

// #include "prelude_index.wgsl"

struct Params { n: u32, op: u32, s: f32, _p: u32, }

@group(0) @binding(0) var<storage, read> dy: array<f32>;
@group(0) @binding(1) var<storage, read> saved: array<f32>;
@group(0) @binding(2) var<storage, read_write> dx: array<f32>;
@group(0) @binding(3) var<uniform> p: Params;

// #include "prelude_gelu.wgsl"

@compute @workgroup_size(256, 1, 1)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_id) lid: vec3<u32>) {
    let i = group_index(wid, nwg) * 256u + lid.x;
    if (i >= p.n) { return; }
    let g = dy[i];
    var d: f32;
    if (p.op == 0u) {
        let v = saved[i];
        let pdf = 0.39894228040143268 * exp(-0.5 * v * v);
        d = phi_cdf(v) + v * pdf;
    } else if (p.op == 1u) {
        let t = saved[i];
        d = 1.0 - t * t;
    } else if (p.op == 2u) {
        d = p.s;
    } else {
        d = saved[i];
    }
    dx[i] = g * d;
}
