// layernorm_backward_affine: dgamma[c] = sum_r dy[r, c] * xhat[r, c], dbeta[c] = sum_r dy[r, c]
//   x, dy: [R, C]; mean, rstd: [R]; dgamma, dbeta: [C]
//   Rows are summed in order, so the result is deterministic.
// Dispatch: one invocation per channel, 64 per workgroup, folded over x/y.
// CPU twin: ops::layernorm::cpu::backward (its dgamma, dbeta).

// #include "prelude_index.wgsl"

struct Params { rows: u32, c: u32, _p0: u32, _p1: u32, }

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read> mean: array<f32>;
@group(0) @binding(2) var<storage, read> rstd: array<f32>;
@group(0) @binding(3) var<storage, read> dy: array<f32>;
@group(0) @binding(4) var<storage, read_write> dgamma: array<f32>;
@group(0) @binding(5) var<storage, read_write> dbeta: array<f32>;
@group(0) @binding(6) var<uniform> p: Params;

@compute @workgroup_size(64, 1, 1)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_id) lid: vec3<u32>) {
    let c = group_index(wid, nwg) * 64u + lid.x;
    if (c >= p.c) { return; }
    var sg = 0.0;
    var sb = 0.0;
    for (var r = 0u; r < p.rows; r++) {
        let g = dy[r * p.c + c];
        sg += g * (x[r * p.c + c] - mean[r]) * rstd[r];
        sb += g;
    }
    dgamma[c] = sg;
    dbeta[c] = sb;
}
