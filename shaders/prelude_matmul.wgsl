// prelude_matmul: the Params block shared by the matmul kernels (matmul.wgsl,
//   matmul_f16.wgsl and their _tiled variants; Rust mirror: ops::matmul's
//   Params). Strides and offsets are in elements; flags: 1 = bias,
//   2 = accumulate into C; the tiled kernels' vec4 staging adds 4 = A read as
//   vec4 along k, 8 = B read as vec4 along k, 16 = B read as vec4 along n
//   (prelude_matmul_tiled.wgsl). Each kernel declares its own bindings.

struct Params {
    m: u32, n: u32, k: u32, batch: u32,
    a_rs: u32, a_cs: u32, b_rs: u32, b_cs: u32,
    a_bs: u32, b_bs: u32, c_bs: u32, flags: u32,
    _p: u32, a_off: u32, b_off: u32, c_off: u32, // element offsets inside the bound windows
}
