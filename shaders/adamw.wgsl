// adamw: one in-place AdamW step (Loshchilov & Hutter; the update of PyTorch's AdamW)
//   g' = clip * s * g, s = inv_scale (1, or 1 / loss scale under mixed precision),
//   clip = min(1, max_norm / (sqrt(gsq[0] s^2) + 1e-6)) when clipping, else 1;
//   with skip_nonfinite set, a non-finite gsq[0] (an f16 overflow) skips the step
//   p <- p * (1 - lr * wd)                       (decoupled weight decay)
//   m <- b1 m + (1 - b1) g';  v <- b2 v + (1 - b2) g'^2
//   p <- p - (lr / bc1) * m / (sqrt(v) / sqrt(bc2) + eps),  bc_k = 1 - b_k^step
//   p, g, m, v: [n]; gsq: [1] global sum of squared gradients (read on the device,
//   so clipping needs no readback)
// Dispatch: one invocation per element, 256 per workgroup, folded over x/y.
// CPU twin: ops::adamw::cpu::step.

// #include "prelude_index.wgsl"

struct Params {
    n: u32, clip: u32, lr: f32, b1: f32,
    b2: f32, eps: f32, wd: f32, bc1: f32,
    bc2: f32, max_norm: f32, inv_scale: f32, skip_nonfinite: u32,
}

@group(0) @binding(0) var<storage, read> g: array<f32>;
@group(0) @binding(1) var<storage, read> gsq: array<f32>;
@group(0) @binding(2) var<storage, read_write> param: array<f32>;
@group(0) @binding(3) var<storage, read_write> m: array<f32>;
@group(0) @binding(4) var<storage, read_write> v: array<f32>;
@group(0) @binding(5) var<uniform> p: Params;

@compute @workgroup_size(256, 1, 1)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_id) lid: vec3<u32>) {
    let i = group_index(wid, nwg) * 256u + lid.x;
    if (i >= p.n) { return; }
    let gs = gsq[0];
    if (p.skip_nonfinite != 0u && (bitcast<u32>(gs) & 0x7f800000u) == 0x7f800000u) { return; }
    let s = p.inv_scale;
    var c = 1.0;
    if (p.clip != 0u) { c = min(1.0, p.max_norm / (sqrt(gs * s * s) + 1e-6)); }
    let gi = c * s * g[i];
    let pi = param[i] * (1.0 - p.lr * p.wd);
    let mi = p.b1 * m[i] + (1.0 - p.b1) * gi;
    let vi = p.b2 * v[i] + (1.0 - p.b2) * gi * gi;
    m[i] = mi;
    v[i] = vi;
    param[i] = pi - (p.lr / p.bc1) * mi / (sqrt(vi) / sqrt(p.bc2) + p.eps);
}
