// reduce_broadcast_tiled: reduce_broadcast.wgsl for GPUs, the sum behind each
//   output split across a workgroup.
//   db[j] = sum of dy[i] over every i with bidx(i) = j (bias gradients: [R, C] -> [C])
//   dy: [d0, d1, d2, d3] contiguous; db: contiguous with dims e (e_k = d_k or 1).
//   The terms of db[j] are numbered t = 0 .. count-1 row-major over the
//   broadcast dims (the portable kernel's order); lane y adds terms y, y + 16,
//   ... in turn, and the 16 lane sums meet in a fixed tree in workgroup memory
//   (halves 8, 4, 2, 1): deterministic, and equal to the portable kernel's sum
//   up to rounding (TOL_REDUCE).
// Dispatch: one workgroup of 16 x 16 invocations per 16 consecutive outputs,
//   folded over x/y: lid.x picks the output (for bias gradients, consecutive
//   invocations read consecutive addresses of a row), lid.y the lane.
// CPU twin: ops::binary::cpu::reduce_broadcast (the same sums, added in t order).

// #include "prelude_index.wgsl"

struct Params {
    d: vec4<u32>,
    e: vec4<u32>,
    n_out: u32, _p0: u32, _p1: u32, _p2: u32,
}

@group(0) @binding(0) var<storage, read> dy: array<f32>;
@group(0) @binding(1) var<storage, read_write> db: array<f32>;
@group(0) @binding(2) var<uniform> p: Params;

var<workgroup> part: array<f32, 256>; // [lane, output]: part[lid.y * 16 + lid.x]

@compute @workgroup_size(16, 16, 1)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_id) lid: vec3<u32>) {
    let g = group_index(wid, nwg);
    // Uniform over the workgroup: every lane returns or none does.
    if (g * 16u >= p.n_out) { return; }
    // Lanes past the last output repeat it (never stored), keeping the barriers uniform.
    let j = min(g * 16u + lid.x, p.n_out - 1u);
    let j3 = j % p.e.w;
    let j2 = (j / p.e.w) % p.e.z;
    let j1 = (j / (p.e.w * p.e.z)) % p.e.y;
    let j0 = j / (p.e.w * p.e.z * p.e.y);
    // Term counts: the full extent on broadcast dims, 1 on kept dims.
    let c0 = select(1u, p.d.x, p.e.x == 1u);
    let c1 = select(1u, p.d.y, p.e.y == 1u);
    let c2 = select(1u, p.d.z, p.e.z == 1u);
    let c3 = select(1u, p.d.w, p.e.w == 1u);
    let count = c0 * c1 * c2 * c3;
    var s = 0.0;
    for (var t = lid.y; t < count; t += 16u) {
        let i3 = t % c3;
        let i2 = (t / c3) % c2;
        let i1 = (t / (c3 * c2)) % c1;
        let i0 = t / (c3 * c2 * c1);
        let x0 = select(j0, i0, p.e.x == 1u);
        let x1 = select(j1, i1, p.e.y == 1u);
        let x2 = select(j2, i2, p.e.z == 1u);
        let x3 = select(j3, i3, p.e.w == 1u);
        s += dy[((x0 * p.d.y + x1) * p.d.z + x2) * p.d.w + x3];
    }
    part[lid.y * 16u + lid.x] = s;
    for (var half = 8u; half > 0u; half >>= 1u) {
        workgroupBarrier();
        if (lid.y < half) { part[lid.y * 16u + lid.x] += part[(lid.y + half) * 16u + lid.x]; }
    }
    if (lid.y == 0u && g * 16u + lid.x < p.n_out) { db[j] = part[lid.x]; }
}
