// matmul: C[b] = op(A[b]) @ op(B[b]) (+ bias[n]) (+ C[b] when accumulate)
//   op(A): [M, K], op(B): [K, N], C: [batch, M, N], bias: [N]
//   Transposes and broadcasting are expressed with strides (elements):
//   A[b, m, k] = a[b * a_bs + m * a_rs + k * a_cs], B[b, k, n] = b[b * b_bs + k * b_rs + n * b_cs].
//   A batch stride of 0 broadcasts that operand over the batch. a_off/b_off/c_off
//   are element offsets inside the bound ranges (the launcher splits operands
//   larger than one binding into several dispatches).
// Dispatch: one workgroup of 8x8 invocations per 32x32 tile of C; tiles are
//   numbered linearly over (batch, tile_m, tile_n) and folded into x/y.
//   Each invocation accumulates a 4x4 register block (rows ty + 8i, cols tx + 8j),
//   no workgroup memory and no barriers (barriers are slow on CPU drivers).
// CPU twin: ops::matmul::cpu::matmul.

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

    // Clamp row/col indices for loads so the inner loop has no branches; the
    // store below masks the out-of-range outputs.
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
        let bv = vec4<f32>(b[cb[0] + kb], b[cb[1] + kb], b[cb[2] + kb], b[cb[3] + kb]);
        acc[0] += a[ra[0] + ka] * bv;
        acc[1] += a[ra[1] + ka] * bv;
        acc[2] += a[ra[2] + ka] * bv;
        acc[3] += a[ra[3] + ka] * bv;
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
