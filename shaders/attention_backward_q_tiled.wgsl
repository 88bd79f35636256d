// attention_backward_q_tiled: attention_backward_q.wgsl (dQ) with the keys
//   and values streamed through workgroup memory, for GPUs.
//   P[q, l] = exp(scale * q.k_l - lse[q]), dP[q, l] = dO[q] . v_l
//   dQ[q] = scale * sum_l P[q, l] * (dP[q, l] - delta[q]) * k_l
//   qkv: [rows, qkv_stride]; mask: [rows]; d_o: [rows, heads*hd];
//   lse, delta: [rows, heads]; dqkv: [rows, qkv_stride], this kernel writes the q columns.
// Dispatch: as attention_forward_tiled.wgsl: one workgroup of 64 invocations
//   per (sequence, head, block of 64 query positions), one query per
//   invocation, keys in blocks of 16 with their K and V staged per
//   64-dimension chunk (and K's dimensions d0.. again when hd > 64;
//   prelude_attention_tiled_kv.wgsl).
// CPU twin: ops::attention::cpu::backward (its dq).

// #include "prelude_attention.wgsl"

// #include "prelude_attention_tiled.wgsl"

// #include "prelude_index.wgsl"

@group(0) @binding(0) var<storage, read> qkv: array<f32>;
@group(0) @binding(1) var<storage, read> mask: array<f32>;
@group(0) @binding(2) var<storage, read> d_o: array<f32>;
@group(0) @binding(3) var<storage, read> lse: array<f32>;
@group(0) @binding(4) var<storage, read> delta: array<f32>;
@group(0) @binding(5) var<storage, read_write> dqkv: array<f32>;
@group(0) @binding(6) var<uniform> p: Params;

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
    let t = r * p.heads + sq.h;
    let qb = r * p.qkv_stride + p.q_off + sq.h * p.hd;
    let gb = r * p.heads * p.hd + sq.h * p.hd;
    let lq_lse = lse[t];
    let dq = delta[t];

    var acc: array<f32, 64>;
    var s: array<f32, 16>;
    var dp: array<f32, 16>;
    for (var d0 = 0u; d0 < p.hd; d0 += CHUNK) {
        let dn = min(CHUNK, p.hd - d0);
        for (var d = 0u; d < CHUNK; d++) { acc[d] = 0.0; }
        for (var kb0 = 0u; kb0 < p.len; kb0 += STREAM) {
            for (var j = 0u; j < STREAM; j++) { s[j] = 0.0; dp[j] = 0.0; }
            for (var dc = 0u; dc < p.hd; dc += CHUNK) {
                let dcn = min(CHUNK, p.hd - dc);
                workgroupBarrier();
                stage_kv(sq, kb0, dc, dcn, lid.x, true, true);
                stage_key_valid(sq, kb0, lid.x);
                workgroupBarrier();
                for (var d = 0u; d < dcn; d++) {
                    let qd = qkv[qb + dc + d];
                    let gd = d_o[gb + dc + d];
                    for (var j = 0u; j < STREAM; j++) {
                        s[j] += qd * ks[j * CHUNK + d];
                        dp[j] += gd * vs[j * CHUNK + d];
                    }
                }
            }
            if (p.hd > CHUNK) {
                // The last chunk staged was not d0's: stage K's dimensions d0 again.
                workgroupBarrier();
                stage_kv(sq, kb0, d0, dn, lid.x, true, false);
                workgroupBarrier();
            }
            for (var j = 0u; j < STREAM; j++) {
                if (kvalid[j] == 0.0) { continue; }
                let pr = exp(s[j] * p.scale - lq_lse);
                let w = pr * (dp[j] - dq);
                for (var d = 0u; d < dn; d++) { acc[d] += w * ks[j * CHUNK + d]; }
            }
        }
        if (live) {
            for (var d = 0u; d < dn; d++) { dqkv[qb + d0 + d] = p.scale * acc[d]; }
        }
    }
}
