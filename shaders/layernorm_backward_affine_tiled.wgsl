// layernorm_backward_affine_tiled: layernorm_backward_affine.wgsl with the
//   sum over rows split across a workgroup, for GPUs.
//   dgamma[c] = sum_r dy[r, c] * xhat[r, c], dbeta[c] = sum_r dy[r, c]
//   x, dy: [R, C]; mean, rstd: [R]; dgamma, dbeta: [C]
// Dispatch: one workgroup of 16 x 16 invocations per 16 channels, folded over
//   x/y: lid.x picks the channel (consecutive invocations read consecutive
//   addresses of a row), lid.y the rows r = lid.y, lid.y + 16, ...; the 16
//   partial sums per channel meet in a fixed-order tree in workgroup memory,
//   so the result is deterministic.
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

var<workgroup> part: array<vec2<f32>, 256>; // [row lane, channel]: part[lid.y * 16 + lid.x]

@compute @workgroup_size(16, 16, 1)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_id) lid: vec3<u32>) {
    let g = group_index(wid, nwg);
    if (g * 16u >= p.c) { return; }
    let c = min(g * 16u + lid.x, p.c - 1u);
    var acc = vec2<f32>(0.0, 0.0); // (dgamma, dbeta) partial sums
    for (var r = lid.y; r < p.rows; r += 16u) {
        let d = dy[r * p.c + c];
        acc += vec2<f32>(d * (x[r * p.c + c] - mean[r]) * rstd[r], d);
    }
    part[lid.y * 16u + lid.x] = acc;
    for (var half = 8u; half > 0u; half >>= 1u) {
        workgroupBarrier();
        if (lid.y < half) { part[lid.y * 16u + lid.x] += part[(lid.y + half) * 16u + lid.x]; }
    }
    if (lid.y == 0u && g * 16u + lid.x < p.c) {
        dgamma[c] = part[lid.x].x;
        dbeta[c] = part[lid.x].y;
    }
}
