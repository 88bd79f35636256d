// unary_backward: dx[i] = dy[i] * f'(.)
//   gelu:  f'(x) = Phi(x) + x * phi(x)      (saved = x)
//   tanh:  f'(x) = 1 - y^2                  (saved = y, the forward output)
//   scale: f'(x) = s                        (saved unused)
//   exp:   f'(x) = y                        (saved = y)
//   dy, saved, dx: [n]
// Dispatch: one invocation per element, 256 per workgroup, folded over x/y.
// CPU twin: ops::unary::cpu::backward.

struct Params { n: u32, op: u32, s: f32, _p: u32, }

@group(0) @binding(0) var<storage, read> dy: array<f32>;
@group(0) @binding(1) var<storage, read> saved: array<f32>;
@group(0) @binding(2) var<storage, read_write> dx: array<f32>;
@group(0) @binding(3) var<uniform> p: Params;

fn erfc_pos(z: f32) -> f32 {
    let t = 1.0 / (1.0 + 0.5 * z);
    let r = -z * z - 1.26551223 + t * (1.00002368 + t * (0.37409196 + t * (0.09678418 +
        t * (-0.18628806 + t * (0.27886807 + t * (-1.13520398 + t * (1.48851587 +
        t * (-0.82215223 + t * 0.17087277))))))));
    return t * exp(r);
}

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
