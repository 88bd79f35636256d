// attention_forward_tiled: attention_forward.wgsl with the keys and values
//   streamed through workgroup memory (flash-attention style), for GPUs.
//   Same inputs, outputs and masking: qkv: [rows, qkv_stride], mask: [rows],
//   o: [rows, heads*hd], lse: [rows, heads] (1e30 for a row whose keys are all
//   masked, whose o is 0). Scores are summed over d in order and the softmax
//   runs online over keys in order, as in the portable kernel.
// Dispatch: one workgroup of 64 invocations per (sequence, head, block of 64
//   query positions) (prelude_attention_tiled.wgsl), one query per
//   invocation; keys in blocks of 16, each block's K (per 64-dimension chunk)
//   and V chunk staged in workgroup memory between barriers
//   (prelude_attention_tiled_kv.wgsl). Used by the
//   tiled kernel set for sequences of at least 32 positions.
// CPU twin: ops::attention::cpu::forward.

// #include "prelude_attention.wgsl"

// #include "prelude_attention_tiled.wgsl"

// #include "prelude_index.wgsl"

@group(0) @binding(0) var<storage, read> qkv: array<f32>;
@group(0) @binding(1) var<storage, read> mask: array<f32>;
@group(0) @binding(2) var<storage, read_write> o: array<f32>;
@group(0) @binding(3) var<storage, read_write> lse: array<f32>;
@group(0) @binding(4) var<uniform> p: Params;

// #include "prelude_attention_tiled_kv.wgsl"

@compute @workgroup_size(64, 1, 1)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_id) lid: vec3<u32>) {
    let g = group_index(wid, nwg);
    if (g >= seq_groups()) { return; }
    let sq = seq_of(g);
    let lq = sq.l0 + lid.x;
    let live = lq < p.len;
    let r = token_row(sq, min(lq, p.len - 1u));
    let qb = r * p.qkv_stride + p.q_off + sq.h * p.hd;
    let ob = r * p.heads * p.hd + sq.h * p.hd;

    var acc: array<f32, 64>;
    var s: array<f32, 16>;
    var m = -3.0e38;
    var s_sum = 0.0;
    for (var d0 = 0u; d0 < p.hd; d0 += CHUNK) {
        let dn = min(CHUNK, p.hd - d0);
        for (var d = 0u; d < CHUNK; d++) { acc[d] = 0.0; }
        m = -3.0e38;
        s_sum = 0.0;
        for (var kb0 = 0u; kb0 < p.len; kb0 += STREAM) {
            for (var j = 0u; j < STREAM; j++) { s[j] = 0.0; }
            // Scores over all of hd, K staged a chunk of dimensions at a time.
            for (var dc = 0u; dc < p.hd; dc += CHUNK) {
                let dcn = min(CHUNK, p.hd - dc);
                workgroupBarrier();
                stage_kv(sq, kb0, dc, dcn, lid.x, true, false);
                stage_key_valid(sq, kb0, lid.x);
                workgroupBarrier();
                for (var d = 0u; d < dcn; d++) {
                    let qd = qkv[qb + dc + d];
                    for (var j = 0u; j < STREAM; j++) { s[j] += qd * ks[j * CHUNK + d]; }
                }
            }
            // This key block's values, dimensions d0 .. d0 + dn.
            workgroupBarrier();
            stage_kv(sq, kb0, d0, dn, lid.x, false, true);
            workgroupBarrier();
            for (var j = 0u; j < STREAM; j++) {
                if (kvalid[j] == 0.0) { continue; }
                let sj = s[j] * p.scale;
                let m_new = max(m, sj);
                let corr = exp(m - m_new);
                let e = exp(sj - m_new);
                s_sum = s_sum * corr + e;
                for (var d = 0u; d < dn; d++) { acc[d] = acc[d] * corr + e * vs[j * CHUNK + d]; }
                m = m_new;
            }
        }
        if (live) {
            let inv = select(0.0, 1.0 / s_sum, s_sum > 0.0);
            for (var d = 0u; d < dn; d++) { o[ob + d0 + d] = acc[d] * inv; }
        }
    }
    if (live) {
        lse[r * p.heads + sq.h] = select(1.0e30, m + log(s_sum), s_sum > 0.0);
    }
}
