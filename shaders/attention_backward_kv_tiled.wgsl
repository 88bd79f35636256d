// attention_backward_kv_tiled: attention_backward_kv.wgsl (dK, dV) with the
//   queries streamed through workgroup memory, for GPUs.
//   For key row l: dV[l] = sum_q P[q, l] * dO[q]
//                  dK[l] = scale * sum_q P[q, l] * (dP[q, l] - delta[q]) * q_q
//   A masked key gets dK = dV = 0 (it received zero weight).
//   qkv: [rows, qkv_stride]; mask: [rows]; d_o: [rows, heads*hd];
//   lse, delta: [rows, heads]; dqkv: [rows, qkv_stride], this kernel writes the k and v columns.
// Dispatch: one workgroup of 64 invocations per (sequence, head, block of 64
//   key positions) (prelude_attention_tiled.wgsl), one key per invocation;
//   queries in blocks of 16 with their Q and dO rows (per 64-dimension
//   chunk), lse and delta staged in workgroup memory between barriers.
// CPU twin: ops::attention::cpu::backward (its dk, dv).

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

var<workgroup> qs: array<f32, 1024>; // queries: [STREAM, CHUNK]
var<workgroup> gs: array<f32, 1024>; // their dO: [STREAM, CHUNK]
var<workgroup> q_lse: array<f32, 16>;
var<workgroup> q_delta: array<f32, 16>;

// Stage dimensions dc .. dc + dcn of the Q and dO rows of queries qb0 .. + STREAM.
fn stage_q(sq: Seq, qb0: u32, dc: u32, dcn: u32, li: u32) {
    for (var e = 0u; e < STREAM; e++) {
        let l = qb0 + e;
        var qv = 0.0;
        var gv = 0.0;
        if (l < p.len && li < dcn) {
            let qr = token_row(sq, l);
            qv = qkv[qr * p.qkv_stride + p.q_off + sq.h * p.hd + dc + li];
            gv = d_o[qr * p.heads * p.hd + sq.h * p.hd + dc + li];
        }
        qs[e * CHUNK + li] = qv;
        gs[e * CHUNK + li] = gv;
    }
}

@compute @workgroup_size(64, 1, 1)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_id) lid: vec3<u32>) {
    let g = group_index(wid, nwg);
    if (g >= seq_groups()) { return; }
    let sq = seq_of(g);
    let lk = sq.l0 + lid.x;
    let live = lk < p.len;
    let kr = token_row(sq, min(lk, p.len - 1u));
    let kb = kr * p.qkv_stride + p.k_off + sq.h * p.hd;
    let vb = kr * p.qkv_stride + p.v_off + sq.h * p.hd;
    let masked = p.has_mask != 0u && mask[kr] == 0.0;

    var acc_k: array<f32, 64>;
    var acc_v: array<f32, 64>;
    var s: array<f32, 16>;
    var dp: array<f32, 16>;
    for (var d0 = 0u; d0 < p.hd; d0 += CHUNK) {
        let dn = min(CHUNK, p.hd - d0);
        for (var d = 0u; d < CHUNK; d++) { acc_k[d] = 0.0; acc_v[d] = 0.0; }
        for (var qb0 = 0u; qb0 < p.len; qb0 += STREAM) {
            for (var j = 0u; j < STREAM; j++) { s[j] = 0.0; dp[j] = 0.0; }
            for (var dc = 0u; dc < p.hd; dc += CHUNK) {
                let dcn = min(CHUNK, p.hd - dc);
                workgroupBarrier();
                stage_q(sq, qb0, dc, dcn, lid.x);
                if (lid.x < STREAM) {
                    let l = min(qb0 + lid.x, p.len - 1u);
                    q_lse[lid.x] = lse[token_row(sq, l) * p.heads + sq.h];
                    q_delta[lid.x] = delta[token_row(sq, l) * p.heads + sq.h];
                }
                workgroupBarrier();
                for (var d = 0u; d < dcn; d++) {
                    let kd = qkv[kb + dc + d];
                    let vd = qkv[vb + dc + d];
                    for (var j = 0u; j < STREAM; j++) {
                        s[j] += qs[j * CHUNK + d] * kd;
                        dp[j] += gs[j * CHUNK + d] * vd;
                    }
                }
            }
            if (p.hd > CHUNK) {
                // The last chunk staged was not d0's: stage dimensions d0 again.
                workgroupBarrier();
                stage_q(sq, qb0, d0, dn, lid.x);
                workgroupBarrier();
            }
            if (!masked) {
                let jn = min(STREAM, p.len - qb0);
                for (var j = 0u; j < jn; j++) {
                    let pr = exp(s[j] * p.scale - q_lse[j]);
                    let w = pr * (dp[j] - q_delta[j]);
                    for (var d = 0u; d < dn; d++) {
                        acc_v[d] += pr * gs[j * CHUNK + d];
                        acc_k[d] += w * qs[j * CHUNK + d];
                    }
                }
            }
        }
        if (live) {
            for (var d = 0u; d < dn; d++) {
                dqkv[kb + d0 + d] = p.scale * acc_k[d];
                dqkv[vb + d0 + d] = acc_v[d];
            }
        }
    }
}
