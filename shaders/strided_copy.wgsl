// strided_copy: y[dst_off + sum_k idx_k * ds_k] = x[src_off + sum_k idx_k * ss_k]
//   over an index space of up to 8 dims d (last fastest). Permutes
//   ([B,T,J,C] <-> [B,J,T,C]), concatenation and slicing along any axis are all
//   this one kernel with different strides.
//   x: [any], y: [any]; every destination element is written at most once.
// Dispatch: one invocation per element of the index space, 256 per workgroup, folded over x/y.
// CPU twin: ops::copy::cpu::strided_copy.

// #include "prelude_index.wgsl"

struct Params {
    d: array<vec4<u32>, 2>,
    ss: array<vec4<u32>, 2>,
    ds: array<vec4<u32>, 2>,
    n: u32, src_off: u32, dst_off: u32, _p: u32,
}

@group(0) @binding(0) var<storage, read> x: array<f32>;
@group(0) @binding(1) var<storage, read_write> y: array<f32>;
@group(0) @binding(2) var<uniform> p: Params;

@compute @workgroup_size(256, 1, 1)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_id) lid: vec3<u32>) {
    let i = group_index(wid, nwg) * 256u + lid.x;
    if (i >= p.n) { return; }
    var rem = i;
    var si = p.src_off;
    var di = p.dst_off;
    for (var k = 7i; k >= 0i; k--) {
        let kk = u32(k);
        let dim = p.d[kk >> 2u][kk & 3u];
        let idx = rem % dim;
        rem = rem / dim;
        si += idx * p.ss[kk >> 2u][kk & 3u];
        di += idx * p.ds[kk >> 2u][kk & 3u];
    }
    y[di] = x[si];
}
