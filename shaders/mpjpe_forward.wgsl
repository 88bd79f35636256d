// mpjpe_forward: per-joint weighted position error, summed afterwards by reduce_chunks
//   dist[f * J + j] = w[f] * || pred[f, j] - gt[f, j] ||_2
//   pred, gt: [F, J, 3] (F = B*T frames); w: [F] frame weights (0 on padding)
//   The loss is sum(dist) / (J * sum(w)); the division is done by the launcher.
// Dispatch: one invocation per (frame, joint), 256 per workgroup, folded over x/y.
// CPU twin: ops::loss::cpu::mpjpe.

// #include "prelude_index.wgsl"

struct Params { frames: u32, joints: u32, _p0: u32, _p1: u32, }

@group(0) @binding(0) var<storage, read> pred: array<f32>;
@group(0) @binding(1) var<storage, read> gt: array<f32>;
@group(0) @binding(2) var<storage, read> w: array<f32>;
@group(0) @binding(3) var<storage, read_write> dist: array<f32>;
@group(0) @binding(4) var<uniform> p: Params;

@compute @workgroup_size(256, 1, 1)
fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
        @builtin(local_invocation_id) lid: vec3<u32>) {
    let i = group_index(wid, nwg) * 256u + lid.x;
    if (i >= p.frames * p.joints) { return; }
    let f = i / p.joints;
    let e = vec3<f32>(pred[3u * i] - gt[3u * i], pred[3u * i + 1u] - gt[3u * i + 1u],
                      pred[3u * i + 2u] - gt[3u * i + 2u]);
    dist[i] = w[f] * length(e);
}
