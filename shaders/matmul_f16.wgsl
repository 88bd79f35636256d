// matmul_f16: matmul.wgsl with f16 arithmetic (mixed precision): each operand
//   element is rounded to f16, each product a*b is computed in f16, and the
//   products are accumulated in f32; bias and accumulation stay f32.
//   Same Params, shapes, strides, offsets and outputs as matmul.wgsl:
//   op(A): [M, K], op(B): [K, N], C: [batch, M, N] (f32 storage), bias: [N].
//   Needs the adapter's SHADER_F16 feature (`enable f16`).
// Dispatch: as matmul.wgsl, one workgroup of 8x8 invocations per 32x32 tile
//   of C, tiles numbered over (batch, tile_m, tile_n) and folded into x/y,
//   a 4x4 register block per invocation, no workgroup memory.
// CPU twin: ops::matmul::cpu::matmul_f16.
enable f16;

// #include "prelude_matmul.wgsl"

@group(0) @binding(0) var<storage, read> a: array<f32>;
@group(0) @binding(1) var<storage, read> b: array<f32>;
@group(0) @binding(2) var<storage, read> bias: array<f32>;
@group(0) @binding(3) var<storage, read_write> c: array<f32>;
@group(0) @binding(4) var<uniform> p: Params;

// #include "prelude_index.wgsl"

@compute @workgroup_size(8, 8, 1)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_id) lid: vec3<u32>) {
    let tiles_n = (p.n + 31u) / 32u;
    let tiles_m = (p.m + 31u) / 32u;
    let tile = group_index(wid, nwg);
    if (tile >= tiles_n * tiles_m * p.batch) { return; }
    let bt = tile / (tiles_m * tiles_n);
    let rem = tile % (tiles_m * tiles_n);
    let m0 = (rem / tiles_n) * 32u + lid.y;
    let n0 = (rem % tiles_n) * 32u + lid.x;

    var ra: array<u32, 4>;
    var cb: array<u32, 4>;
    for (var i = 0u; i < 4u; i++) {
        ra[i] = p.a_off + bt * p.a_bs + min(m0 + 8u * i, p.m - 1u) * p.a_rs;
        cb[i] = p.b_off + bt * p.b_bs + min(n0 + 8u * i, p.n - 1u) * p.b_cs;
    }
    var acc: array<vec4<f32>, 4>;
    for (var kk = 0u; kk < p.k; kk++) {
        let ka = kk * p.a_cs;
        let kb = kk * p.b_rs;
        let bv = vec4<f16>(vec4<f32>(b[cb[0] + kb], b[cb[1] + kb], b[cb[2] + kb], b[cb[3] + kb]));
        acc[0] += vec4<f32>(f16(a[ra[0] + ka]) * bv);
        acc[1] += vec4<f32>(f16(a[ra[1] + ka]) * bv);
        acc[2] += vec4<f32>(f16(a[ra[2] + ka]) * bv);
        acc[3] += vec4<f32>(f16(a[ra[3] + ka]) * bv);
    }
    for (var i = 0u; i < 4u; i++) {
        let m = m0 + 8u * i;
        if (m >= p.m) { continue; }
        for (var j = 0u; j < 4u; j++) {
            let n = n0 + 8u * j;
            if (n >= p.n) { continue; }
            var v = acc[i][j];
            if ((p.flags & 1u) != 0u) { v += bias[n]; }
            let ci = p.c_off + bt * p.c_bs + m * p.n + n;
            if ((p.flags & 2u) != 0u) { v += c[ci]; }
            c[ci] = v;
        }
    }
}
