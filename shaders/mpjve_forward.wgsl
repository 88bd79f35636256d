// mpjve_forward: per-joint weighted velocity error, summed afterwards by reduce_chunks
//   V_t = X_{t+1} - X_t;  dist[(b*(T-1) + t) * J + j] = w[b,t] w[b,t+1] || Vpred - Vtarget ||_2
//   pred, gt: [B, T, J, 3]; w: [B, T]; dist: [B, T-1, J]
//   The loss is sum(dist) / (J * sum_t w[b,t] w[b,t+1]); the division is done by the launcher.
// Dispatch: one invocation per (b, t < T-1, j), 256 per workgroup, folded over x/y.
// CPU twin: ops::loss::cpu::mpjve.

// #include "prelude_index.wgsl"

struct Params { batch: u32, frames: u32, joints: u32, _p: u32, }

@group(0) @binding(0) var<storage, read> pred: array<f32>;
@group(0) @binding(1) var<storage, read> gt: array<f32>;
@group(0) @binding(2) var<storage, read> w: array<f32>;
@group(0) @binding(3) var<storage, read_write> dist: array<f32>;
@group(0) @binding(4) var<uniform> p: Params;

@compute @workgroup_size(256, 1, 1)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_id) lid: vec3<u32>) {
    let i = group_index(wid, nwg) * 256u + lid.x;
    let tm = p.frames - 1u;
    if (i >= p.batch * tm * p.joints) { return; }
    let j = i % p.joints;
    let t = (i / p.joints) % tm;
    let b = i / (p.joints * tm);
    let a0 = ((b * p.frames + t) * p.joints + j) * 3u;
    let a1 = a0 + p.joints * 3u;
    var e = vec3<f32>(0.0);
    for (var c = 0u; c < 3u; c++) {
        e[c] = (pred[a1 + c] - pred[a0 + c]) - (gt[a1 + c] - gt[a0 + c]);
    }
    dist[i] = w[b * p.frames + t] * w[b * p.frames + t + 1u] * length(e);
}
