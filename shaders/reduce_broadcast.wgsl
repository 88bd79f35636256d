// reduce_broadcast: db[j] = sum of dy[i] over every i with bidx(i) = j; the
//   backward of a broadcast operand (bias gradients are the case b = [C]).
//   dy: [d0, d1, d2, d3] contiguous; db: contiguous with dims e (e_k = d_k or 1).
//   Summation order is fixed (row-major over the broadcast dims), so results are
//   deterministic.
// Dispatch: one invocation per element of db, 64 per workgroup, folded over x/y.
// CPU twin: ops::binary::cpu::reduce_broadcast.

// #include "prelude_index.wgsl"

struct Params {
    d: vec4<u32>,
    e: vec4<u32>,
    n_out: u32, _p0: u32, _p1: u32, _p2: u32,
}

@group(0) @binding(0) var<storage, read> dy: array<f32>;
@group(0) @binding(1) var<storage, read_write> db: array<f32>;
@group(0) @binding(2) var<uniform> p: Params;

@compute @workgroup_size(64, 1, 1)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_id) lid: vec3<u32>) {
    let j = group_index(wid, nwg) * 64u + lid.x;
    if (j >= p.n_out) { return; }
    let j3 = j % p.e.w;
    let j2 = (j / p.e.w) % p.e.z;
    let j1 = (j / (p.e.w * p.e.z)) % p.e.y;
    let j0 = j / (p.e.w * p.e.z * p.e.y);
    // Loop counts: the full extent on broadcast dims, 1 on kept dims.
    let c0 = select(1u, p.d.x, p.e.x == 1u);
    let c1 = select(1u, p.d.y, p.e.y == 1u);
    let c2 = select(1u, p.d.z, p.e.z == 1u);
    let c3 = select(1u, p.d.w, p.e.w == 1u);
    var s = 0.0;
    for (var i0 = 0u; i0 < c0; i0++) {
        let x0 = select(j0, i0, p.e.x == 1u);
        for (var i1 = 0u; i1 < c1; i1++) {
            let x1 = select(j1, i1, p.e.y == 1u);
            for (var i2 = 0u; i2 < c2; i2++) {
                let x2 = select(j2, i2, p.e.z == 1u);
                let base = ((x0 * p.d.y + x1) * p.d.z + x2) * p.d.w;
                for (var i3 = 0u; i3 < c3; i3++) {
                    let x3 = select(j3, i3, p.e.w == 1u);
                    s += dy[base + x3];
                }
            }
        }
    }
    db[j] = s;
}
