// layernorm_backward_tiled: layernorm_backward.wgsl with one workgroup per
//   row and workgroup reductions, for GPUs.
//   g = dy * gamma; dx = rstd * (g - mean_c(g) - xhat * mean_c(g * xhat))
//   x, dy, dx: [R, C]; gamma: [C]; mean, rstd: [R] (from the forward)
// Dispatch: one workgroup of 64 invocations per row, folded over x/y;
//   columns strided by 64 per invocation, both sums reduced together in a
//   fixed-order tree in workgroup memory.
// CPU twin: ops::layernorm::cpu::backward.

// #include "prelude_index.wgsl"

struct Params { rows: u32, c: u32, _p0: u32, _p1: u32, }

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read> gamma: array<f32>;
@group(0) @binding(2) var<storage, read> mean: array<f32>;
@group(0) @binding(3) var<storage, read> rstd: array<f32>;
@group(0) @binding(4) var<storage, read> dy: array<f32>;
@group(0) @binding(5) var<storage, read_write> dx: array<f32>;
@group(0) @binding(6) var<uniform> p: Params;

var<workgroup> part: array<vec2<f32>, 64>;

@compute @workgroup_size(64, 1, 1)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_id) lid: vec3<u32>) {
    let r = group_index(wid, nwg);
    if (r >= p.rows) { return; }
    let base = r * p.c;
    let mu = mean[r];
    let rs = rstd[r];
    var acc = vec2<f32>(0.0, 0.0); // (sum g, sum g * xhat)
    for (var c = lid.x; c < p.c; c += 64u) {
        let g = dy[base + c] * gamma[c];
        acc += vec2<f32>(g, g * (x[base + c] - mu) * rs);
    }
    part[lid.x] = acc;
    for (var half = 32u; half > 0u; half >>= 1u) {
        workgroupBarrier();
        if (lid.x < half) { part[lid.x] += part[lid.x + half]; }
    }
    workgroupBarrier();
    let inv_c = 1.0 / f32(p.c);
    let sg = part[0].x * inv_c;
    let sgx = part[0].y * inv_c;
    for (var c = lid.x; c < p.c; c += 64u) {
        let g = dy[base + c] * gamma[c];
        let xh = (x[base + c] - mu) * rs;
        dx[base + c] = rs * (g - sg - xh * sgx);
    }
}
