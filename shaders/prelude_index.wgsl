// prelude_index: the linear number of a workgroup. Gpu::dispatch folds a 1-D
//   grid of more than 65535 workgroups over x and y; a kernel rebuilds its
//   element index as group_index(wid, nwg) * WORKGROUP_SIZE + lid.x and
//   bounds-checks it.

fn group_index(wid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return wid.x + wid.y * nwg.x;
}
