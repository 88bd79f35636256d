// mix2_backward: gradients of y = w0 * a + w1 * b, w = softmax(logits[r, 0..2])
//   da = w0 * dy, db = w1 * dy,
//   dlogits[r, k] = w_k * (g_k - (w0 g0 + w1 g1)) with g0 = sum_c dy*a, g1 = sum_c dy*b
//   logits, dlogits: [R, 2]; a, b, dy, da, db: [R, C]
// Dispatch: one invocation per row, 64 per workgroup, folded over x/y.
// CPU twin: ops::mix2::cpu::backward.

// #include "prelude_index.wgsl"

struct Params { rows: u32, c: u32, _p0: u32, _p1: u32, }

@group(0) @binding(0) var<storage, read> logits: array<f32>;
@group(0) @binding(1) var<storage, read> a: array<f32>;
@group(0) @binding(2) var<storage, read> b: array<f32>;
@group(0) @binding(3) var<storage, read> dy: array<f32>;
@group(0) @binding(4) var<storage, read_write> dlogits: array<f32>;
@group(0) @binding(5) var<storage, read_write> da: array<f32>;
@group(0) @binding(6) var<storage, read_write> db: array<f32>;
@group(0) @binding(7) var<uniform> p: Params;

@compute @workgroup_size(64, 1, 1)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_id) lid: vec3<u32>) {
    let r = group_index(wid, nwg) * 64u + lid.x;
    if (r >= p.rows) { return; }
    let l0 = logits[2u * r];
    let l1 = logits[2u * r + 1u];
    let mx = max(l0, l1);
    let e0 = exp(l0 - mx);
    let e1 = exp(l1 - mx);
    let w0 = e0 / (e0 + e1);
    let w1 = 1.0 - w0;
    var g0 = 0.0;
    var g1 = 0.0;
    let base = r * p.c;
    for (var c = 0u; c < p.c; c++) {
        let g = dy[base + c];
        g0 += g * a[base + c];
        g1 += g * b[base + c];
        da[base + c] = w0 * g;
        db[base + c] = w1 * g;
    }
    let mean = w0 * g0 + w1 * g1;
    dlogits[2u * r] = w0 * (g0 - mean);
    dlogits[2u * r + 1u] = w1 * (g1 - mean);
}
