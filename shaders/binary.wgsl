// binary: y[i] = a[i] (op) b[bidx(i)], op in {add, sub, mul, div}, with b broadcast
//   a, y: [d0, d1, d2, d3] contiguous (any rank, merged/padded to 4 dims)
//   b: read through strides bs (0 on a broadcast dim), so b may be [d3], [1, d1, 1, d3], ...
//   `a_scale`/`b_scale` scale the operands (residual add with scale, add-scaled).
// Dispatch: one invocation per element of y, 256 per workgroup, folded over x/y.
// CPU twin: ops::binary::cpu::binary.

// #include "prelude_index.wgsl"

struct Params {
    d: vec4<u32>,
    bs: vec4<u32>,
    n: u32, op: u32, a_scale: f32, b_scale: f32, // op: 0 add, 1 sub, 2 mul, 3 div
}

@group(0) @binding(0) var<storage, read> a: array<f32>;
@group(0) @binding(1) var<storage, read> b: array<f32>;
@group(0) @binding(2) var<storage, read_write> y: array<f32>;
@group(0) @binding(3) var<uniform> p: Params;

@compute @workgroup_size(256, 1, 1)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_id) lid: vec3<u32>) {
    let i = group_index(wid, nwg) * 256u + lid.x;
    if (i >= p.n) { return; }
    let i3 = i % p.d.w;
    let r2 = i / p.d.w;
    let i2 = r2 % p.d.z;
    let r1 = r2 / p.d.z;
    let i1 = r1 % p.d.y;
    let i0 = r1 / p.d.y;
    let bi = i0 * p.bs.x + i1 * p.bs.y + i2 * p.bs.z + i3 * p.bs.w;
    let av = p.a_scale * a[i];
    let bv = p.b_scale * b[bi];
    var v: f32;
    if (p.op == 0u) { v = av + bv; } else if (p.op == 1u) { v = av - bv; } else if (p.op == 2u) { v = av * bv; } else { v = av / bv; }
    y[i] = v;
}
