// matmul_tiled: matmul.wgsl for GPUs, operands tiled through workgroup memory.
//   C[b] = op(A[b]) @ op(B[b]) (+ bias[n]) (+ C[b] when accumulate)
//   op(A): [M, K], op(B): [K, N], C: [batch, M, N], bias: [N]; the same
//   Params, strides, offsets and flags as matmul.wgsl (prelude_matmul.wgsl).
// Dispatch: one workgroup of 16x16 invocations per 64x64 tile of C, tiles
//   numbered linearly over (batch, tile_m, tile_n) and folded into x/y; K in
//   blocks of 16 staged in workgroup memory (prelude_matmul_tiled.wgsl), two
//   barriers per block, a 4x4 register tile per invocation, f32 accumulation
//   in k order. Chosen for non-CPU adapters (gpu::KernelSet::Tiled).
// CPU twin: ops::matmul::cpu::matmul.

// #include "prelude_matmul.wgsl"

// #include "prelude_matmul_tiled.wgsl"

// #include "prelude_index.wgsl"

@compute @workgroup_size(16, 16, 1)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_id) lid: vec3<u32>,
        @builtin(local_invocation_index) li: u32) {
    let tiles_n = (p.n + TILE - 1u) / TILE;
    let tiles_m = (p.m + TILE - 1u) / TILE;
    let tile = group_index(wid, nwg);
    if (tile >= tiles_n * tiles_m * p.batch) { return; }
    let bt = tile / (tiles_m * tiles_n);
    let rem = tile % (tiles_m * tiles_n);
    let m0 = (rem / tiles_n) * TILE;
    let n0 = (rem % tiles_n) * TILE;

    var acc: array<vec4<f32>, 4>;
    for (var k0 = 0u; k0 < p.k; k0 += TK) {
        stage(li, bt, m0, n0, k0);
        workgroupBarrier();
        for (var kk = 0u; kk < TK; kk++) {
            let r = kk * PITCH;
            let bv = vec4<f32>(sb[r + lid.x], sb[r + lid.x + 16u], sb[r + lid.x + 32u], sb[r + lid.x + 48u]);
            acc[0] += sa[r + lid.y] * bv;
            acc[1] += sa[r + lid.y + 16u] * bv;
            acc[2] += sa[r + lid.y + 32u] * bv;
            acc[3] += sa[r + lid.y + 48u] * bv;
        }
        workgroupBarrier();
    }
    store(bt, m0, n0, lid, acc);
}
