// prelude_attention: the Params block shared by attention_forward.wgsl,
//   attention_backward_q.wgsl and attention_backward_kv.wgsl (Rust mirror:
//   ops::attention's Params), and the head-dimension chunk they loop over.
//   Row r of the token grid [outer, len, inner] is (o * len + l) * inner + i;
//   head h of q/k/v sits at columns {q,k,v}_off + h*hd .. + hd of a qkv row.

struct Params {
    outer: u32, len: u32, inner: u32, heads: u32,
    hd: u32, qkv_stride: u32, q_off: u32, k_off: u32,
    v_off: u32, has_mask: u32, scale: f32, _p: u32,
}

const CHUNK: u32 = 64u;
