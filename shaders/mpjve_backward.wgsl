// mpjve_backward: dpred[b, t, j] = u[b, t-1, j] - u[b, t, j] where
//   u[b, t, j] = g * inv_norm * w[b,t] w[b,t+1] * e_t / ||e_t||, e_t = Vpred_t - Vtarget_t,
//   defined for 0 <= t < T-1 and zero outside (and where ||e_t|| = 0).
//   pred, gt, dpred: [B, T, J, 3]; w: [B, T]; g: [1] upstream gradient
// Dispatch: one invocation per (b, t, j), 256 per workgroup, folded over x/y.
// CPU twin: ops::loss::cpu::mpjve_backward.

// #include "prelude_index.wgsl"

struct Params { batch: u32, frames: u32, joints: u32, inv_norm: f32, }

@group(0) @binding(0) var<storage, read> pred: array<f32>;
@group(0) @binding(1) var<storage, read> gt: array<f32>;
@group(0) @binding(2) var<storage, read> w: array<f32>;
@group(0) @binding(3) var<storage, read> g: array<f32>;
@group(0) @binding(4) var<storage, read_write> dpred: array<f32>;
@group(0) @binding(5) var<uniform> p: Params;

fn u_vec(b: u32, t: u32, j: u32) -> vec3<f32> {
    let a0 = ((b * p.frames + t) * p.joints + j) * 3u;
    let a1 = a0 + p.joints * 3u;
    var e = vec3<f32>(0.0);
    for (var c = 0u; c < 3u; c++) {
        e[c] = (pred[a1 + c] - pred[a0 + c]) - (gt[a1 + c] - gt[a0 + c]);
    }
    let n = length(e);
    let s = select(0.0, g[0] * p.inv_norm * w[b * p.frames + t] * w[b * p.frames + t + 1u] / n, n > 0.0);
    return s * e;
}

@compute @workgroup_size(256, 1, 1)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_id) lid: vec3<u32>) {
    let i = group_index(wid, nwg) * 256u + lid.x;
    if (i >= p.batch * p.frames * p.joints) { return; }
    let j = i % p.joints;
    let t = (i / p.joints) % p.frames;
    let b = i / (p.joints * p.frames);
    var d = vec3<f32>(0.0);
    if (t > 0u) { d += u_vec(b, t - 1u, j); }
    if (t + 1u < p.frames) { d -= u_vec(b, t, j); }
    dpred[3u * i] = d.x;
    dpred[3u * i + 1u] = d.y;
    dpred[3u * i + 2u] = d.z;
}
