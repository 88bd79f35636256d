// reduce_chunks_tiled: reduce_chunks.wgsl for GPUs, one workgroup per chunk.
//   out[out_off + i] = sum_{j in chunk i} f(x[j]), f(x) = x or x^2
//   x: [n]; chunk i covers [i*chunk, min((i+1)*chunk, n)); out: [out_off + ceil(n/chunk)]
//   The same passes as the portable kernel (n -> n/chunk -> ... -> 1), so the
//   result stays on the device; within a chunk the order is fixed too: lane l
//   adds x[start + l], x[start + l + 64], ... in turn (consecutive lanes read
//   consecutive addresses), then the 64 lane sums meet in a tree in workgroup
//   memory (halves 32, 16, .., 1). Deterministic; not the portable kernel's
//   left-to-right order, so the two agree to rounding (TOL_REDUCE).
// Dispatch: one workgroup of 64 invocations per chunk, folded over x/y.
// CPU twin: ops::reduce::cpu::sum / sum_sq (the same sums, added left to right).

// #include "prelude_index.wgsl"

struct Params { n: u32, chunk: u32, square: u32, out_off: u32, }

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read_write> out: array<f32>;
@group(0) @binding(2) var<uniform> p: Params;

var<workgroup> part: array<f32, 64>; // one partial sum per lane

@compute @workgroup_size(64, 1, 1)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_id) lid: vec3<u32>) {
    let i = group_index(wid, nwg);
    let chunks = (p.n + p.chunk - 1u) / p.chunk;
    // Uniform over the workgroup: every lane returns or none does.
    if (i >= chunks) { return; }
    let start = i * p.chunk;
    let end = min(start + p.chunk, p.n);
    var s = 0.0;
    for (var j = start + lid.x; j < end; j += 64u) {
        let v = x[j];
        s += select(v, v * v, p.square != 0u);
    }
    part[lid.x] = s;
    for (var half = 32u; half > 0u; half >>= 1u) {
        workgroupBarrier();
        if (lid.x < half) { part[lid.x] += part[lid.x + half]; }
    }
    if (lid.x == 0u) { out[p.out_off + i] = part[0]; }
}
