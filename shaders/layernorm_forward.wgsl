// layernorm_forward: y = (x - mean) * rstd * gamma + beta over the last axis
//   x, y: [R, C]; gamma, beta: [C]; mean, rstd: [R] (saved for backward)
//   rstd = 1 / sqrt(var + eps), var the biased variance (as PyTorch).
//   Two passes over the row (mean, then centred variance) for accuracy.
// Dispatch: one invocation per row, 64 per workgroup, folded over x/y.
// CPU twin: ops::layernorm::cpu::forward.

// #include "prelude_index.wgsl"

struct Params { rows: u32, c: u32, eps: f32, _p: u32, }

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read> gamma: array<f32>;
@group(0) @binding(2) var<storage, read> beta: array<f32>;
@group(0) @binding(3) var<storage, read_write> y: array<f32>;
@group(0) @binding(4) var<storage, read_write> mean: array<f32>;
@group(0) @binding(5) var<storage, read_write> rstd: array<f32>;
@group(0) @binding(6) var<uniform> p: Params;

@compute @workgroup_size(64, 1, 1)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_id) lid: vec3<u32>) {
    let r = group_index(wid, nwg) * 64u + lid.x;
    if (r >= p.rows) { return; }
    let base = r * p.c;
    var s = 0.0;
    for (var c = 0u; c < p.c; c++) { s += x[base + c]; }
    let mu = s / f32(p.c);
    var v = 0.0;
    for (var c = 0u; c < p.c; c++) { let d = x[base + c] - mu; v += d * d; }
    let rs = inverseSqrt(v / f32(p.c) + p.eps);
    for (var c = 0u; c < p.c; c++) {
        y[base + c] = (x[base + c] - mu) * rs * gamma[c] + beta[c];
    }
    mean[r] = mu;
    rstd[r] = rs;
}
