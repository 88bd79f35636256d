// matmul_f16_tiled: matmul_f16.wgsl (f16 products, f32 accumulation) with
//   the operands tiled through workgroup memory as in matmul_tiled.wgsl.
//   Same Params, shapes, strides, offsets and outputs as matmul.wgsl:
//   op(A): [M, K], op(B): [K, N], C: [batch, M, N] (f32 storage), bias: [N].
//   Each operand element is rounded to f16, each product computed in f16,
//   products accumulated in f32 in k order. Needs SHADER_F16.
// Dispatch: as matmul_tiled.wgsl, one workgroup of 16x16 invocations per
//   64x64 tile of C, K in blocks of 16 staged with vec4 or scalar loads
//   (prelude_matmul_tiled.wgsl).
// CPU twin: ops::matmul::cpu::matmul_f16.
enable f16;

// #include "prelude_matmul.wgsl"

// #include "prelude_index.wgsl"

// #include "prelude_matmul_tiled.wgsl"

// One k of the staged block (row offset r = kk * PITCH): f16 products,
// accumulated in f32.
fn mac(acc: ptr<function, array<vec4<f32>, 4>>, r: u32, lid: vec3<u32>) {
    let bv = vec4<f16>(vec4<f32>(sb[r + lid.x], sb[r + lid.x + 16u], sb[r + lid.x + 32u], sb[r + lid.x + 48u]));
    (*acc)[0] += vec4<f32>(f16(sa[r + lid.y]) * bv);
    (*acc)[1] += vec4<f32>(f16(sa[r + lid.y + 16u]) * bv);
    (*acc)[2] += vec4<f32>(f16(sa[r + lid.y + 32u]) * bv);
    (*acc)[3] += vec4<f32>(f16(sa[r + lid.y + 48u]) * bv);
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
