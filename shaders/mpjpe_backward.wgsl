// mpjpe_backward: dpred[f, j] = g * inv_norm * w[f] * e / ||e||, e = pred - gt
//   (zero where ||e|| = 0: the subgradient at the kink)
//   pred, gt, dpred: [F, J, 3]; w: [F]; g: [1] upstream gradient of the loss
//   inv_norm = 1 / (J * sum(w)).
// Dispatch: one invocation per (frame, joint), 256 per workgroup, folded over x/y.
// CPU twin: ops::loss::cpu::mpjpe_backward.

// #include "prelude_index.wgsl"

struct Params { frames: u32, joints: u32, inv_norm: f32, _p: u32, }

@group(0) @binding(0) var<storage, read> pred: array<f32>;
@group(0) @binding(1) var<storage, read> gt: array<f32>;
@group(0) @binding(2) var<storage, read> w: array<f32>;
@group(0) @binding(3) var<storage, read> g: array<f32>;
@group(0) @binding(4) var<storage, read_write> dpred: array<f32>;
@group(0) @binding(5) var<uniform> p: Params;

@compute @workgroup_size(256, 1, 1)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_id) lid: vec3<u32>) {
    let i = group_index(wid, nwg) * 256u + lid.x;
    if (i >= p.frames * p.joints) { return; }
    let f = i / p.joints;
    let e = vec3<f32>(pred[3u * i] - gt[3u * i], pred[3u * i + 1u] - gt[3u * i + 1u],
                      pred[3u * i + 2u] - gt[3u * i + 2u]);
    let n = length(e);
    let s = select(0.0, g[0] * p.inv_norm * w[f] / n, n > 0.0);
    dpred[3u * i] = s * e.x;
    dpred[3u * i + 1u] = s * e.y;
    dpred[3u * i + 2u] = s * e.z;
}
