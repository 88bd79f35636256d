// attention_forward: masked multi-head softmax attention along one axis.
//   Tokens are rows of a [outer, L, inner] grid, row r = (o * L + l) * inner + i;
//   attention runs over l for each (o, i): the joint axis of [B*T, J, C]
//   (inner = 1), the time axis of [B, T, J, C] (inner = J), the view axis of
//   [B*T, V, C] (inner = 1).
//   qkv: [rows, qkv_stride], head h of q/k/v at columns {q,k,v}_off + h*hd .. + hd
//   mask: [rows] (1 = valid key, 0 = masked); ignored unless has_mask
//   o: [rows, heads*hd]; lse: [rows, heads] log-sum-exp of the scaled scores,
//   saved for backward. A row with every key masked gets o = 0 and lse = 1e30,
//   so exp(s - lse) = 0 in backward: zeros, never NaN.
//   Online softmax (running max, running sum) in f32; the head dimension is
//   processed in chunks of 64 so any hd works with a fixed register block.
// Dispatch: one invocation per (row, head), 64 per workgroup, folded over x/y.
// CPU twin: ops::attention::cpu::forward.

// #include "prelude_attention.wgsl"

// #include "prelude_index.wgsl"

@group(0) @binding(0) var<storage, read> qkv: array<f32>;
@group(0) @binding(1) var<storage, read> mask: array<f32>;
@group(0) @binding(2) var<storage, read_write> o: array<f32>;
@group(0) @binding(3) var<storage, read_write> lse: array<f32>;
@group(0) @binding(4) var<uniform> p: Params;

@compute @workgroup_size(64, 1, 1)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_id) lid: vec3<u32>) {
    let t = group_index(wid, nwg) * 64u + lid.x;
    let rows = p.outer * p.len * p.inner;
    if (t >= rows * p.heads) { return; }
    let r = t / p.heads;
    let h = t % p.heads;
    let o_idx = r / (p.len * p.inner);
    let i_idx = r % p.inner;
    let key0 = o_idx * p.len * p.inner + i_idx; // row of key l = 0
    let qb = r * p.qkv_stride + p.q_off + h * p.hd;
    let ob = r * p.heads * p.hd + h * p.hd;

    var acc: array<f32, 64>;
    var m = -3.0e38;
    var s_sum = 0.0;
    for (var d0 = 0u; d0 < p.hd; d0 += CHUNK) {
        let dn = min(CHUNK, p.hd - d0);
        for (var d = 0u; d < CHUNK; d++) { acc[d] = 0.0; }
        m = -3.0e38;
        s_sum = 0.0;
        for (var l = 0u; l < p.len; l++) {
            let kr = key0 + l * p.inner;
            if (p.has_mask != 0u && mask[kr] == 0.0) { continue; }
            let kb = kr * p.qkv_stride + p.k_off + h * p.hd;
            var s = 0.0;
            for (var d = 0u; d < p.hd; d++) { s += qkv[qb + d] * qkv[kb + d]; }
            s *= p.scale;
            let m_new = max(m, s);
            let corr = exp(m - m_new);
            let e = exp(s - m_new);
            s_sum = s_sum * corr + e;
            let vb = kr * p.qkv_stride + p.v_off + h * p.hd + d0;
            for (var d = 0u; d < dn; d++) { acc[d] = acc[d] * corr + e * qkv[vb + d]; }
            m = m_new;
        }
        let inv = select(0.0, 1.0 / s_sum, s_sum > 0.0);
        for (var d = 0u; d < dn; d++) { o[ob + d0 + d] = acc[d] * inv; }
    }
    lse[r * p.heads + h] = select(1.0e30, m + log(s_sum), s_sum > 0.0);
}
