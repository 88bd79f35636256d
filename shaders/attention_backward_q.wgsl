// attention_backward_q: dQ for masked softmax attention (see attention_forward).
//   P[q, l] = exp(scale * q.k_l - lse[q]), dP[q, l] = dO[q] . v_l
//   dQ[q] = scale * sum_l P[q, l] * (dP[q, l] - delta[q]) * k_l
//   qkv: [rows, qkv_stride]; mask: [rows]; d_o: [rows, heads*hd];
//   lse, delta: [rows, heads]; dqkv: [rows, qkv_stride], this kernel writes the q columns.
// Dispatch: one invocation per (query row, head), 64 per workgroup, folded over x/y.
// CPU twin: ops::attention::cpu::backward (its dq).

// #include "prelude_attention.wgsl"

// #include "prelude_index.wgsl"

@group(0) @binding(0) var<storage, read> qkv: array<f32>;
@group(0) @binding(1) var<storage, read> mask: array<f32>;
@group(0) @binding(2) var<storage, read> d_o: array<f32>;
@group(0) @binding(3) var<storage, read> lse: array<f32>;
@group(0) @binding(4) var<storage, read> delta: array<f32>;
@group(0) @binding(5) var<storage, read_write> dqkv: array<f32>;
@group(0) @binding(6) var<uniform> p: Params;

@compute @workgroup_size(64, 1, 1)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_id) lid: vec3<u32>) {
    let t = group_index(wid, nwg) * 64u + lid.x;
    let rows = p.outer * p.len * p.inner;
    if (t >= rows * p.heads) { return; }
    let r = t / p.heads;
    let h = t % p.heads;
    let key0 = (r / (p.len * p.inner)) * p.len * p.inner + r % p.inner;
    let qb = r * p.qkv_stride + p.q_off + h * p.hd;
    let gb = r * p.heads * p.hd + h * p.hd;
    let lq = lse[t];
    let dq = delta[t];
    var acc: array<f32, 64>;
    for (var d0 = 0u; d0 < p.hd; d0 += CHUNK) {
        let dn = min(CHUNK, p.hd - d0);
        for (var d = 0u; d < CHUNK; d++) { acc[d] = 0.0; }
        for (var l = 0u; l < p.len; l++) {
            let kr = key0 + l * p.inner;
            if (p.has_mask != 0u && mask[kr] == 0.0) { continue; }
            let kb = kr * p.qkv_stride + p.k_off + h * p.hd;
            let vb = kr * p.qkv_stride + p.v_off + h * p.hd;
            var s = 0.0;
            var dp = 0.0;
            for (var d = 0u; d < p.hd; d++) {
                s += qkv[qb + d] * qkv[kb + d];
                dp += d_o[gb + d] * qkv[vb + d];
            }
            let pr = exp(s * p.scale - lq);
            let w = pr * (dp - dq);
            for (var d = 0u; d < dn; d++) { acc[d] += w * qkv[kb + d0 + d]; }
        }
        for (var d = 0u; d < dn; d++) { dqkv[qb + d0 + d] = p.scale * acc[d]; }
    }
}
