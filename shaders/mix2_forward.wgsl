// mix2_forward: softmax over 2 logits per row, mixing two streams
//   (DSTformer's ts_attn fusion): w = softmax(logits[r, 0..2]),
//   y[r, c] = w0 * a[r, c] + w1 * b[r, c]
//   logits: [R, 2], a, b, y: [R, C]
// Dispatch: one invocation per element of y, 256 per workgroup, folded over x/y.
// CPU twin: ops::mix2::cpu::forward.

// #include "prelude_index.wgsl"

struct Params { rows: u32, c: u32, _p0: u32, _p1: u32, }

@group(0) @binding(0) var<storage, read> logits: array<f32>;
@group(0) @binding(1) var<storage, read> a: array<f32>;
@group(0) @binding(2) var<storage, read> b: array<f32>;
@group(0) @binding(3) var<storage, read_write> y: array<f32>;
@group(0) @binding(4) var<uniform> p: Params;

@compute @workgroup_size(256, 1, 1)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_id) lid: vec3<u32>) {
    let i = group_index(wid, nwg) * 256u + lid.x;
    if (i >= p.rows * p.c) { return; }
    let r = i / p.c;
    let l0 = logits[2u * r];
    let l1 = logits[2u * r + 1u];
    let mx = max(l0, l1);
    let e0 = exp(l0 - mx);
    let e1 = exp(l1 - mx);
    let w0 = e0 / (e0 + e1);
    y[i] = w0 * a[i] + (1.0 - w0) * b[i];
}
