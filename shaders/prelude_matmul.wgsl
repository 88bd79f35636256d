// prelude_matmul: the Params block and bindings shared by matmul.wgsl and
//   matmul_f16.wgsl (Rust mirror: ops::matmul's Params). Strides and offsets
//   are in elements; flags: 1 = bias, 2 = accumulate into C.

struct Params {
    m: u32, n: u32, k: u32, batch: u32,
    a_rs: u32, a_cs: u32, b_rs: u32, b_cs: u32,
    a_bs: u32, b_bs: u32, c_bs: u32, flags: u32,
    _p: u32, a_off: u32, b_off: u32, c_off: u32, // element offsets inside the bound windows
}

@group(0) @binding(0) var<storage, read> a: array<f32>;
@group(0) @binding(1) var<storage, read> b: array<f32>;
@group(0) @binding(2) var<storage, read> bias: array<f32>;
@group(0) @binding(3) var<storage, read_write> c: array<f32>;
@group(0) @binding(4) var<uniform> p: Params;
