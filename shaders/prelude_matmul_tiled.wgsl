// prelude_matmul_tiled: the workgroup tiles, staging and store shared by
//   matmul_tiled.wgsl and matmul_f16_tiled.wgsl (include prelude_matmul.wgsl
//   before it: it uses its Params `p` and bindings a, b, bias, c).
//   A workgroup of 16x16 invocations owns a 64x64 tile of C and walks K in
//   blocks of 16: per block it stages op(A)[64 rows, 16 k] and
//   op(B)[16 k, 64 cols] in workgroup memory, each invocation loading 4
//   elements of each, consecutive invocations reading consecutive addresses
//   along the operand's contiguous axis (k for A with a_cs = 1 and for a
//   Linear weight with b_rs = 1, else rows / columns). Each invocation then
//   owns a 4x4 register tile: rows ty + 16 i, columns tx + 16 j.
//   Edge handling: only on edge tiles are rows and columns clamped to the
//   last valid one (those lanes are never stored), and only the last K block
//   is filled with zeros past K.

const TILE: u32 = 64u;
const TK: u32 = 16u;
// Row pitch of the staged blocks: 64 + 1, so the k-major stores of
// consecutive invocations (stride one pitch) fall in different banks.
const PITCH: u32 = 65u;

var<workgroup> sa: array<f32, 1040>; // op(A) block: sa[kk * PITCH + row], [TK, PITCH]
var<workgroup> sb: array<f32, 1040>; // op(B) block: sb[kk * PITCH + col], [TK, PITCH]

// The (row or column, k) that staging element e of a 64x16 block maps to.
fn block_coord(e: u32, k_contiguous: bool) -> vec2<u32> {
    if (k_contiguous) { return vec2<u32>(e / TK, e % TK); }
    return vec2<u32>(e % TILE, e / TILE);
}

// Stage the K block starting at k0 of batch bt's tile at (m0, n0).
fn stage(li: u32, bt: u32, m0: u32, n0: u32, k0: u32) {
    let a_base = p.a_off + bt * p.a_bs;
    let b_base = p.b_off + bt * p.b_bs;
    let edge_m = m0 + TILE > p.m;
    let edge_n = n0 + TILE > p.n;
    let edge_k = k0 + TK > p.k;
    for (var i = 0u; i < 4u; i++) {
        let e = li + 256u * i;
        let ca = block_coord(e, p.a_cs == 1u);
        var row = m0 + ca.x;
        if (edge_m) { row = min(row, p.m - 1u); }
        var va = 0.0;
        if (!edge_k || k0 + ca.y < p.k) {
            va = a[a_base + row * p.a_rs + (k0 + ca.y) * p.a_cs];
        }
        sa[ca.y * PITCH + ca.x] = va;

        let cb = block_coord(e, p.b_rs == 1u);
        var col = n0 + cb.x;
        if (edge_n) { col = min(col, p.n - 1u); }
        var vb = 0.0;
        if (!edge_k || k0 + cb.y < p.k) {
            vb = b[b_base + (k0 + cb.y) * p.b_rs + col * p.b_cs];
        }
        sb[cb.y * PITCH + cb.x] = vb;
    }
}

// Write an invocation's 4x4 register tile (+ bias, + C when accumulating).
fn store(bt: u32, m0: u32, n0: u32, lid: vec3<u32>, acc: array<vec4<f32>, 4>) {
    let edge = m0 + TILE > p.m || n0 + TILE > p.n;
    for (var i = 0u; i < 4u; i++) {
        let m = m0 + lid.y + 16u * i;
        if (edge && m >= p.m) { continue; }
        for (var j = 0u; j < 4u; j++) {
            let n = n0 + lid.x + 16u * j;
            if (edge && n >= p.n) { continue; }
            var v = acc[i][j];
            if ((p.flags & 1u) != 0u) { v += bias[n]; }
            let ci = p.c_off + bt * p.c_bs + m * p.n + n;
            if ((p.flags & 2u) != 0u) { v += c[ci]; }
            c[ci] = v;
        }
    }
}
