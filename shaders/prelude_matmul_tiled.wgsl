// prelude_matmul_tiled: the bindings, workgroup tiles, staging, tile loop and
//   store shared by matmul_tiled.wgsl and matmul_f16_tiled.wgsl (include
//   prelude_matmul.wgsl and prelude_index.wgsl before it; the kernel defines
//   `fn mac(acc, r, lid)`, one k step of its register tile, and its `main`
//   calls `run_tile`).
//   A workgroup of 16x16 invocations owns a 64x64 tile of C and walks K in
//   blocks of 16: per block it stages op(A)[64 rows, 16 k] and
//   op(B)[16 k, 64 cols] in workgroup memory. Each invocation then owns a
//   4x4 register tile: rows ty + 16 i, columns tx + 16 j.
//   Staging reads an operand as vec4 where the launcher found it contiguous
//   along the axis read, with that axis's length, strides and offset
//   multiples of 4 (flags 4: A along k; 8: B along k, a Linear weight;
//   16: B along n): one vec4 per invocation per block. Otherwise it reads 4
//   scalars per invocation, consecutive invocations reading consecutive
//   addresses along the operand's contiguous axis (k for A with a_cs = 1 and
//   for B with b_rs = 1, else rows / columns).
//   Edge handling: only on edge tiles are rows and columns clamped to the
//   last valid one (vec4 along n: the last valid vec4; those lanes are never
//   stored), and only the last K block is filled with zeros past K (a vec4
//   along k lies wholly inside or outside K, K being a multiple of 4).
//   Bindings: a, b and their vec4 views a4, b4 (the same windows, always
//   bound; read only where the flags say), bias, c, then Params.

@group(0) @binding(0) var<storage, read> a: array<f32>;
@group(0) @binding(1) var<storage, read> b: array<f32>;
@group(0) @binding(2) var<storage, read> a4: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> b4: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read> bias: array<f32>;
@group(0) @binding(5) var<storage, read_write> c: array<f32>;
@group(0) @binding(6) var<uniform> p: Params;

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

// Four consecutive k (kk .. kk + 3) of one row of op(A) / one column of op(B)
// into its staged block.
fn put_a_k4(kk: u32, row: u32, v: vec4<f32>) {
    sa[kk * PITCH + row] = v.x;
    sa[(kk + 1u) * PITCH + row] = v.y;
    sa[(kk + 2u) * PITCH + row] = v.z;
    sa[(kk + 3u) * PITCH + row] = v.w;
}

fn put_b_k4(kk: u32, col: u32, v: vec4<f32>) {
    sb[kk * PITCH + col] = v.x;
    sb[(kk + 1u) * PITCH + col] = v.y;
    sb[(kk + 2u) * PITCH + col] = v.z;
    sb[(kk + 3u) * PITCH + col] = v.w;
}

// Stage the K block starting at k0 of batch bt's tile at (m0, n0).
fn stage(li: u32, bt: u32, m0: u32, n0: u32, k0: u32) {
    let a_base = p.a_off + bt * p.a_bs;
    let b_base = p.b_off + bt * p.b_bs;
    let edge_m = m0 + TILE > p.m;
    let edge_n = n0 + TILE > p.n;
    let edge_k = k0 + TK > p.k;
    if ((p.flags & 4u) != 0u) {
        // 64 rows x 4 vec4 along k.
        var row = m0 + li / 4u;
        if (edge_m) { row = min(row, p.m - 1u); }
        let kk = 4u * (li % 4u);
        var v = vec4<f32>(0.0);
        if (!edge_k || k0 + kk < p.k) { v = a4[(a_base + row * p.a_rs + k0 + kk) / 4u]; }
        put_a_k4(kk, li / 4u, v);
    } else {
        for (var i = 0u; i < 4u; i++) {
            let ca = block_coord(li + 256u * i, p.a_cs == 1u);
            var row = m0 + ca.x;
            if (edge_m) { row = min(row, p.m - 1u); }
            var va = 0.0;
            if (!edge_k || k0 + ca.y < p.k) {
                va = a[a_base + row * p.a_rs + (k0 + ca.y) * p.a_cs];
            }
            sa[ca.y * PITCH + ca.x] = va;
        }
    }
    if ((p.flags & 8u) != 0u) {
        // 64 columns x 4 vec4 along k (a Linear weight [N, K]).
        var col = n0 + li / 4u;
        if (edge_n) { col = min(col, p.n - 1u); }
        let kk = 4u * (li % 4u);
        var v = vec4<f32>(0.0);
        if (!edge_k || k0 + kk < p.k) { v = b4[(b_base + (k0 + kk) + col * p.b_cs) / 4u]; }
        put_b_k4(kk, li / 4u, v);
    } else if ((p.flags & 16u) != 0u) {
        // 16 k x 16 vec4 along n.
        let kk = li / 16u;
        let cq = 4u * (li % 16u);
        var col = n0 + cq;
        if (edge_n) { col = min(col, p.n - 4u); }
        var v = vec4<f32>(0.0);
        if (!edge_k || k0 + kk < p.k) { v = b4[(b_base + (k0 + kk) * p.b_rs + col) / 4u]; }
        let r = kk * PITCH + cq;
        sb[r] = v.x;
        sb[r + 1u] = v.y;
        sb[r + 2u] = v.z;
        sb[r + 3u] = v.w;
    } else {
        for (var i = 0u; i < 4u; i++) {
            let cb = block_coord(li + 256u * i, p.b_rs == 1u);
            var col = n0 + cb.x;
            if (edge_n) { col = min(col, p.n - 1u); }
            var vb = 0.0;
            if (!edge_k || k0 + cb.y < p.k) {
                vb = b[b_base + (k0 + cb.y) * p.b_rs + col * p.b_cs];
            }
            sb[cb.y * PITCH + cb.x] = vb;
        }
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

// Tiles of C over (batch, tile_m, tile_n): the dispatch's workgroup count.
fn tile_count() -> u32 {
    return ((p.m + TILE - 1u) / TILE) * ((p.n + TILE - 1u) / TILE) * p.batch;
}

// The whole of one workgroup's tile (`tile` < tile_count(), the same for
// every invocation of the workgroup): K blocks staged between two barriers,
// the kernel's `mac` once per k of a block, then the store.
fn run_tile(tile: u32, lid: vec3<u32>, li: u32) {
    let tiles_n = (p.n + TILE - 1u) / TILE;
    let tiles_m = (p.m + TILE - 1u) / TILE;
    let bt = tile / (tiles_m * tiles_n);
    let rem = tile % (tiles_m * tiles_n);
    let m0 = (rem / tiles_n) * TILE;
    let n0 = (rem % tiles_n) * TILE;
    var acc: array<vec4<f32>, 4>;
    for (var k0 = 0u; k0 < p.k; k0 += TK) {
        stage(li, bt, m0, n0, k0);
        workgroupBarrier();
        for (var kk = 0u; kk < TK; kk++) {
            mac(&acc, kk * PITCH, lid);
        }
        workgroupBarrier();
    }
    store(bt, m0, n0, lid, acc);
}
