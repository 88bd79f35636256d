// attention_backward_kv: dK and dV for masked softmax attention (see attention_forward).
//   For key row l: dV[l] = sum_q P[q, l] * dO[q]
//                  dK[l] = scale * sum_q P[q, l] * (dP[q, l] - delta[q]) * q_q
//   A masked key gets dK = dV = 0 (it received zero weight).
//   qkv: [rows, qkv_stride]; mask: [rows]; d_o: [rows, heads*hd];
//   lse, delta: [rows, heads]; dqkv: [rows, qkv_stride], this kernel writes the k and v columns.
// Dispatch: one invocation per (key row, head), 64 per workgroup, folded over x/y.
// CPU twin: ops::attention::cpu::backward (its dk, dv).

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
    let kr = t / p.heads;
    let h = t % p.heads;
    let kb = kr * p.qkv_stride + p.k_off + h * p.hd;
    let vb = kr * p.qkv_stride + p.v_off + h * p.hd;
    let masked = p.has_mask != 0u && mask[kr] == 0.0;
    let q0 = (kr / (p.len * p.inner)) * p.len * p.inner + kr % p.inner;
    var acc_k: array<f32, 64>;
    var acc_v: array<f32, 64>;
    for (var d0 = 0u; d0 < p.hd; d0 += CHUNK) {
        let dn = min(CHUNK, p.hd - d0);
        for (var d = 0u; d < CHUNK; d++) { acc_k[d] = 0.0; acc_v[d] = 0.0; }
        if (!masked) {
            for (var l = 0u; l < p.len; l++) {
                let qr = q0 + l * p.inner;
                let qb = qr * p.qkv_stride + p.q_off + h * p.hd;
                let gb = qr * p.heads * p.hd + h * p.hd;
                var s = 0.0;
                var dp = 0.0;
                for (var d = 0u; d < p.hd; d++) {
                    s += qkv[qb + d] * qkv[kb + d];
                    dp += d_o[gb + d] * qkv[vb + d];
                }
                let pr = exp(s * p.scale - lse[qr * p.heads + h]);
                let w = pr * (dp - delta[qr * p.heads + h]);
                for (var d = 0u; d < dn; d++) {
                    acc_v[d] += pr * d_o[gb + d0 + d];
                    acc_k[d] += w * qkv[qb + d0 + d];
                }
            }
        }
        for (var d = 0u; d < dn; d++) {
            dqkv[kb + d0 + d] = p.scale * acc_k[d];
            dqkv[vb + d0 + d] = acc_v[d];
        }
    }
}
