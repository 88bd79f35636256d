// prelude_attention_tiled_kv: the staged key block shared by the kernels that
//   stream keys (attention_forward_tiled and attention_backward_q_tiled;
//   include prelude_attention.wgsl and prelude_attention_tiled.wgsl before
//   it, and declare the bindings `qkv` and `mask`): the block's K and V rows
//   (a chunk of up to 64 dimensions) and which of its keys count.

var<workgroup> ks: array<f32, 1024>; // keys: [STREAM, CHUNK]
var<workgroup> vs: array<f32, 1024>; // values: [STREAM, CHUNK]
var<workgroup> kvalid: array<f32, 16>; // 1 for a key inside the sequence and not masked

// Stage dimensions dc .. dc + dcn of the K rows (with `keys`) and the V rows
// (with `values`) of keys kb0 .. kb0 + STREAM; zeros past the sequence's end
// and past dcn. Invocation li stages dimension dc + li of every row.
fn stage_kv(sq: Seq, kb0: u32, dc: u32, dcn: u32, li: u32, keys: bool, values: bool) {
    for (var e = 0u; e < STREAM; e++) {
        let l = kb0 + e;
        var kv = 0.0;
        var vv = 0.0;
        if (l < p.len && li < dcn) {
            let base = token_row(sq, l) * p.qkv_stride + sq.h * p.hd + dc + li;
            if (keys) { kv = qkv[base + p.k_off]; }
            if (values) { vv = qkv[base + p.v_off]; }
        }
        if (keys) { ks[e * CHUNK + li] = kv; }
        if (values) { vs[e * CHUNK + li] = vv; }
    }
}

// Stage kvalid for keys kb0 .. kb0 + STREAM (invocations 0 .. STREAM - 1).
fn stage_key_valid(sq: Seq, kb0: u32, li: u32) {
    if (li < STREAM) {
        let l = kb0 + li;
        var ok = 0.0;
        if (l < p.len && (p.has_mask == 0u || mask[token_row(sq, l)] != 0.0)) { ok = 1.0; }
        kvalid[li] = ok;
    }
}
