// layernorm_backward: dx for y = xhat * gamma + beta, xhat = (x - mean) * rstd
//   g = dy * gamma; dx = rstd * (g - mean_c(g) - xhat * mean_c(g * xhat))
//   x, dy, dx: [R, C]; gamma: [C]; mean, rstd: [R] (from the forward)
// Dispatch: one invocation per row, 64 per workgroup, folded over x/y.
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

@compute @workgroup_size(64, 1, 1)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_id) lid: vec3<u32>) {
    let r = group_index(wid, nwg) * 64u + lid.x;
    if (r >= p.rows) { return; }
    let base = r * p.c;
    let mu = mean[r];
    let rs = rstd[r];
    var sg = 0.0;
    var sgx = 0.0;
    for (var c = 0u; c < p.c; c++) {
        let g = dy[base + c] * gamma[c];
        sg += g;
        sgx += g * (x[base + c] - mu) * rs;
    }
    let inv_c = 1.0 / f32(p.c);
    sg *= inv_c;
    sgx *= inv_c;
    for (var c = 0u; c < p.c; c++) {
        let g = dy[base + c] * gamma[c];
        let xh = (x[base + c] - mu) * rs;
        dx[base + c] = rs * (g - sg - xh * sgx);
    }
}
