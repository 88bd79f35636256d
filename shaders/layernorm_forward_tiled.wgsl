// layernorm_forward_tiled: layernorm_forward.wgsl with one workgroup per row
//   and workgroup reductions, for GPUs.
//   y = (x - mean) * rstd * gamma + beta over the last axis
//   x, y: [R, C]; gamma, beta: [C]; mean, rstd: [R] (saved for backward)
//   rstd = 1 / sqrt(var + eps), var the biased variance; two passes over the
//   row (mean, then centred variance), as in the portable kernel.
// Dispatch: one workgroup of 64 invocations per row, folded over x/y; each
//   invocation takes columns lid, lid + 64, ... (consecutive invocations read
//   consecutive addresses); the partial sums meet in a fixed-order tree in
//   workgroup memory (deterministic).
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

var<workgroup> part: array<f32, 64>;

// The sum over the workgroup of each invocation's v (every invocation gets it).
fn workgroup_sum(li: u32, v: f32) -> f32 {
    part[li] = v;
    for (var half = 32u; half > 0u; half >>= 1u) {
        workgroupBarrier();
        if (li < half) { part[li] += part[li + half]; }
    }
    workgroupBarrier();
    let s = part[0];
    workgroupBarrier();
    return s;
}

@compute @workgroup_size(64, 1, 1)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_id) lid: vec3<u32>) {
    let r = group_index(wid, nwg);
    if (r >= p.rows) { return; }
    let base = r * p.c;
    var s = 0.0;
    for (var c = lid.x; c < p.c; c += 64u) { s += x[base + c]; }
    let mu = workgroup_sum(lid.x, s) / f32(p.c);
    var v = 0.0;
    for (var c = lid.x; c < p.c; c += 64u) { let d = x[base + c] - mu; v += d * d; }
    let rs = inverseSqrt(workgroup_sum(lid.x, v) / f32(p.c) + p.eps);
    for (var c = lid.x; c < p.c; c += 64u) {
        y[base + c] = (x[base + c] - mu) * rs * gamma[c] + beta[c];
    }
    if (lid.x == 0u) {
        mean[r] = mu;
        rstd[r] = rs;
    }
}
