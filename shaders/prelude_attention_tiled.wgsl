// prelude_attention_tiled: the workgroup layout shared by the tiled attention
//   kernels (attention_forward_tiled, attention_backward_q_tiled,
//   attention_backward_kv_tiled; include prelude_attention.wgsl before it).
//   A workgroup of 64 invocations owns 64 consecutive positions of one
//   sequence (o, i) of one head h: workgroups are numbered over
//   (o, i, h, block of 64 positions) and folded into x/y. The other side of
//   the product (keys for the forward and dQ, queries for dK/dV) is streamed
//   through workgroup memory in blocks of 16 positions x 64 head dimensions,
//   consecutive invocations loading consecutive dimensions of one row.

const BLOCK: u32 = 64u; // positions per workgroup
const STREAM: u32 = 16u; // streamed positions per staged block

// The workgroup's sequence, head and first position.
struct Seq {
    row0: u32, // token row of position 0 of the sequence
    h: u32,
    l0: u32, // first position of this workgroup's block
}

fn seq_of(g: u32) -> Seq {
    let blocks = (p.len + BLOCK - 1u) / BLOCK;
    let s = g / blocks;
    let h = s % p.heads;
    let oi = s / p.heads;
    let o_idx = oi / p.inner;
    let i_idx = oi % p.inner;
    return Seq(o_idx * p.len * p.inner + i_idx, h, (g % blocks) * BLOCK);
}

// Number of workgroups of a dispatch (the launcher's count).
fn seq_groups() -> u32 {
    return p.outer * p.inner * p.heads * ((p.len + BLOCK - 1u) / BLOCK);
}

// The token row of position l of the workgroup's sequence.
fn token_row(s: Seq, l: u32) -> u32 {
    return s.row0 + l * p.inner;
}
