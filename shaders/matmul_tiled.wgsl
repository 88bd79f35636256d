// matmul_tiled: matmul.wgsl for GPUs, operands tiled through workgroup memory.
//   C[b] = op(A[b]) @ op(B[b]) (+ bias[n]) (+ C[b] when accumulate)
//   op(A): [M, K], op(B): [K, N], C: [batch, M, N], bias: [N]; the same
//   Params, strides, offsets and flags as matmul.wgsl (prelude_matmul.wgsl).
// Dispatch: one workgroup of 16x16 invocations per 64x64 tile of C, tiles
//   numbered linearly over (batch, tile_m, tile_n) and folded into x/y; K in
//   blocks of 16 staged in workgroup memory (prelude_matmul_tiled.wgsl: vec4
//   loads of operands contiguous along the axis read, scalar loads of the
//   rest), two barriers per block, a 4x4 register tile per invocation, f32
//   accumulation in k order. Chosen for non-CPU adapters (gpu::KernelSet::Tiled).
// CPU twin: ops::matmul::cpu::matmul.

// #include "prelude_matmul.wgsl"

// #include "prelude_index.wgsl"

// #include "prelude_matmul_tiled.wgsl"

// One k of the staged block (row offset r = kk * PITCH): acc += a column x b row.
fn mac(acc: ptr<function, array<vec4<f32>, 4>>, r: u32, lid: vec3<u32>) {
    let bv = vec4<f32>(sb[r + lid.x], sb[r + lid.x + 16u], sb[r + lid.x + 32u], sb[r + lid.x + 48u]);
    (*acc)[0] += sa[r + lid.y] * bv;
    (*acc)[1] += sa[r + lid.y + 16u] * bv;
    (*acc)[2] += sa[r + lid.y + 32u] * bv;
    (*acc)[3] += sa[r + lid.y + 48u] * bv;
}

@compute @workgroup_size(16, 16, 1)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_id) lid: vec3<u32>,
        @builtin(local_invocation_index) li: u32) {
    let tile = group_index(wid, nwg);
    // Uniform over the workgroup: every invocation returns or none does.
    if (tile >= tile_count()) { return; }
    run_tile(tile, lid, li);
}
