// attention_backward_dot: delta[r, h] = sum_d dO[r, h*hd + d] * O[r, h*hd + d]
//   (the row term of the softmax backward, computed once per query in f32)
//   o, d_o: [rows, heads*hd]; delta: [rows, heads]
// Dispatch: one invocation per (row, head), 64 per workgroup, folded over x/y.
// CPU twin: ops::attention::cpu::backward (its delta).

// #include "prelude_index.wgsl"

struct Params { rows: u32, heads: u32, hd: u32, _p: u32, }

@group(0) @binding(0) var<storage, read> o: array<f32>;
@group(0) @binding(1) var<storage, read> d_o: array<f32>;
@group(0) @binding(2) var<storage, read_write> delta: array<f32>;
@group(0) @binding(3) var<uniform> p: Params;

@compute @workgroup_size(64, 1, 1)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_id) lid: vec3<u32>) {
    let t = group_index(wid, nwg) * 64u + lid.x;
    if (t >= p.rows * p.heads) { return; }
    let base = t * p.hd; // (r * heads + h) * hd
    var s = 0.0;
    for (var d = 0u; d < p.hd; d++) { s += d_o[base + d] * o[base + d]; }
    delta[t] = s;
}
