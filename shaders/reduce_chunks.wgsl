// reduce_chunks: out[out_off + i] = sum_{j in chunk i} f(x[j]), f(x) = x or x^2
//   x: [n]; chunk i covers [i*chunk, min((i+1)*chunk, n)); out: [out_off + max(ceil(n/chunk), 1)]
//   Applied repeatedly (n -> n/chunk -> ... -> 1) this gives a global sum or sum
//   of squares (gradient-norm clipping) with a fixed, deterministic order.
// Dispatch: one invocation per chunk, 64 per workgroup, folded over x/y.
// CPU twin: ops::reduce::cpu::sum / sum_sq.

// #include "prelude_index.wgsl"

struct Params { n: u32, chunk: u32, square: u32, out_off: u32, }

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read_write> out: array<f32>;
@group(0) @binding(2) var<uniform> p: Params;

@compute @workgroup_size(64, 1, 1)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_id) lid: vec3<u32>) {
    let i = group_index(wid, nwg) * 64u + lid.x;
    // At least one chunk: an empty input (n = 0) writes its sum, 0, to out[out_off].
    let chunks = max((p.n + p.chunk - 1u) / p.chunk, 1u);
    if (i >= chunks) { return; }
    let start = i * p.chunk;
    let end = min(start + p.chunk, p.n);
    var s = 0.0;
    for (var j = start; j < end; j++) {
        let v = x[j];
        s += select(v, v * v, p.square != 0u);
    }
    out[p.out_off + i] = s;
}
