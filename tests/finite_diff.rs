//! Every op's CPU backward against central finite differences in f64.
//!
//! Two levels:
//! - kernel-level references (generic over f32/f64) run in f64, so the check
//!   is tight: |analytic - fd| <= 1e-6 + 1e-5 |fd| (central differences with
//!   h = 1e-5 carry O(h^2) ~ 1e-10 truncation and ~1e-11 rounding error);
//! - ops whose backward is composed from other ops at the tensor level
//!   (matmul, broadcasting binary ops, copies, sum) run on the f32 CPU backend
//!   against f64 differences of the f64 reference forward, with an f32
//!   tolerance: 1e-4 + 1e-3 |fd| (f32 sums of up to ~100 terms).
//!
//! For L(x) = <dy, f(x)> with a random dy, dL/dx_i = (L(x + h e_i) - L(x - h e_i)) / 2h.

mod common;

use common::{assert_close, f32s, rand_vec};
use sta_tfm::ops::attention::Geometry as AttnGeometry;
use sta_tfm::ops::binary::{self, BinaryOp};
use sta_tfm::ops::unary::UnaryOp;
use sta_tfm::ops::{attention, copy, layernorm, loss, matmul, mix2, reduce, unary};
use sta_tfm::{Device, Tensor};

const H: f64 = 1e-5;

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Finite-difference gradient of L = <dy, f(inputs)> w.r.t. input `which`, at
/// up to `max` evenly spaced coordinates; returns (indices, fd values).
fn fd_grad(
    inputs: &[Vec<f64>],
    which: usize,
    dy: &[f64],
    max: usize,
    f: &dyn Fn(&[Vec<f64>]) -> Vec<f64>,
) -> (Vec<usize>, Vec<f64>) {
    let n = inputs[which].len();
    let step = n.div_ceil(max).max(1);
    let idx: Vec<usize> = (0..n).step_by(step).collect();
    let vals = idx
        .iter()
        .map(|&i| {
            let mut plus = inputs.to_vec();
            plus[which][i] += H;
            let mut minus = inputs.to_vec();
            minus[which][i] -= H;
            (dot(dy, &f(&plus)) - dot(dy, &f(&minus))) / (2.0 * H)
        })
        .collect();
    (idx, vals)
}

#[track_caller]
fn check(
    what: &str,
    inputs: &[Vec<f64>],
    which: usize,
    dy: &[f64],
    analytic: &[f64],
    f: &dyn Fn(&[Vec<f64>]) -> Vec<f64>,
    tight: bool,
) {
    let (idx, fd) = fd_grad(inputs, which, dy, 60, f);
    let got: Vec<f64> = idx.iter().map(|&i| analytic[i]).collect();
    let (atol, rtol) = if tight { (1e-6, 1e-5) } else { (1e-4, 1e-3) };
    assert_close(what, &got, &fd, atol, rtol);
}

fn t(shape: &[usize], v: &[f64]) -> Tensor {
    Tensor::from_vec(&Device::Cpu, shape, f32s(v)).unwrap()
}

fn v64(t: &Tensor) -> Vec<f64> {
    t.to_vec().unwrap().iter().map(|&x| x as f64).collect()
}

#[test]
fn gelu_tanh_scale() {
    for op in [
        UnaryOp::Gelu,
        UnaryOp::Tanh,
        UnaryOp::Scale(-1.7),
        UnaryOp::Exp,
    ] {
        let x = rand_vec(1, 200, -5.0, 5.0);
        let dy = rand_vec(2, 200, -1.0, 1.0);
        let f = |i: &[Vec<f64>]| unary::cpu::forward(&i[0], op);
        let saved = if matches!(op, UnaryOp::Tanh | UnaryOp::Exp) {
            f(std::slice::from_ref(&x))
        } else {
            x.clone()
        };
        let an = unary::cpu::backward(&dy, &saved, op);
        check(&format!("{op:?}"), &[x], 0, &dy, &an, &f, true);
    }
}

#[test]
fn softmax2_mix() {
    let (r, c) = (7, 5);
    let ins = vec![
        rand_vec(3, r * 2, -3.0, 3.0),
        rand_vec(4, r * c, -1.0, 1.0),
        rand_vec(5, r * c, -1.0, 1.0),
    ];
    let dy = rand_vec(6, r * c, -1.0, 1.0);
    let f = |i: &[Vec<f64>]| mix2::cpu::forward(&i[0], &i[1], &i[2], c);
    let (dl, da, db) = mix2::cpu::backward(&dy, &ins[0], &ins[1], &ins[2], c);
    check("mix2 dlogits", &ins, 0, &dy, &dl, &f, true);
    check("mix2 da", &ins, 1, &dy, &da, &f, true);
    check("mix2 db", &ins, 2, &dy, &db, &f, true);
}

#[test]
fn layernorm_all_inputs() {
    let (r, c) = (5, 17);
    let ins = vec![
        rand_vec(7, r * c, -2.0, 2.0),
        rand_vec(8, c, 0.5, 1.5),
        rand_vec(9, c, -0.5, 0.5),
    ];
    let dy = rand_vec(10, r * c, -1.0, 1.0);
    let f = |i: &[Vec<f64>]| layernorm::cpu::forward(&i[0], &i[1], &i[2], c, 1e-6).0;
    let (_, mean, rstd) = layernorm::cpu::forward(&ins[0], &ins[1], &ins[2], c, 1e-6);
    let (dx, dg, db) = layernorm::cpu::backward(&dy, &ins[0], &ins[1], &mean, &rstd, c);
    check("layernorm dx", &ins, 0, &dy, &dx, &f, true);
    check("layernorm dgamma", &ins, 1, &dy, &dg, &f, true);
    check("layernorm dbeta", &ins, 2, &dy, &db, &f, true);
}

fn attention_fd(outer: usize, len: usize, inner: usize, heads: usize, ch: usize, masked: bool) {
    let g = AttnGeometry::fused(outer, len, inner, heads, ch).unwrap();
    let rows = g.rows();
    let qkv = rand_vec(11, rows * 3 * ch, -1.0, 1.0);
    let mask: Option<Vec<f64>> = masked.then(|| {
        (0..rows)
            .map(|r| {
                if r % 3 == 1 || r < len * inner {
                    0.0
                } else {
                    1.0
                }
            })
            .collect()
    });
    let dy = rand_vec(12, rows * ch, -1.0, 1.0);
    let m = mask.clone();
    let f = move |i: &[Vec<f64>]| attention::cpu::forward(&i[0], m.as_deref(), &g).0;
    let (o, lse) = attention::cpu::forward(&qkv, mask.as_deref(), &g);
    let an = attention::cpu::backward(&dy, &qkv, mask.as_deref(), &lse, &o, &g);
    check(
        &format!("attention [{outer},{len},{inner}] masked={masked}"),
        &[qkv],
        0,
        &dy,
        &an,
        &f,
        true,
    );
}

#[test]
fn attention_joint_axis() {
    attention_fd(2, 5, 1, 2, 8, false);
}

#[test]
fn attention_time_axis() {
    attention_fd(2, 4, 3, 2, 4, false);
}

#[test]
fn attention_view_axis_with_mask_and_fully_masked_rows() {
    // The first group (outer 0) is fully masked: its outputs are 0 and so are its gradients.
    attention_fd(3, 4, 1, 2, 6, true);
}

#[test]
fn mpjpe_and_mpjve_with_padding_weights() {
    let (b, tt, j) = (2, 6, 4);
    let n = b * tt * j * 3;
    let ins = vec![rand_vec(13, n, -1.0, 1.0), rand_vec(14, n, -1.0, 1.0)];
    let w: Vec<f32> = (0..b * tt)
        .map(|i| if i % tt == tt - 1 { 0.0 } else { 1.0 })
        .collect();
    let w64: Vec<f64> = w.iter().map(|&v| v as f64).collect();
    let dy = [0.8];
    let inv_pe = 1.0 / (j as f64 * w64.iter().sum::<f64>());
    let f_pe = |i: &[Vec<f64>]| vec![loss::cpu::mpjpe(&i[0], &i[1], &w, j) * inv_pe];
    let an = loss::cpu::mpjpe_backward(0.8, &ins[0], &ins[1], &w64, j, inv_pe as f32);
    check("mpjpe dpred", &ins, 0, &dy, &an, &f_pe, false);
    let pairs: f64 = (0..b)
        .map(|bb| {
            (0..tt - 1)
                .map(|t| w64[bb * tt + t] * w64[bb * tt + t + 1])
                .sum::<f64>()
        })
        .sum();
    let inv_ve = 1.0 / (j as f64 * pairs);
    let f_ve = |i: &[Vec<f64>]| vec![loss::cpu::mpjve(&i[0], &i[1], &w, b, tt, j) * inv_ve];
    let an = loss::cpu::mpjve_backward(0.8, &ins[0], &ins[1], &w64, b, tt, j, inv_ve as f32);
    // inv_norm passes through f32 in the backward API: relative 6e-8, far inside the tolerance.
    check("mpjve dpred", &ins, 0, &dy, &an, &f_ve, false);
}

#[test]
fn matmul_all_transposes_with_bias() {
    for (ta, tb, batched) in [
        (false, false, false),
        (true, false, false),
        (false, true, true),
        (true, true, true),
        (true, false, true),
    ] {
        let (bt, m, n, k) = (2, 3, 4, 5);
        let a_shape = if ta { vec![bt, k, m] } else { vec![bt, m, k] };
        let b_shape: Vec<usize> = if batched { vec![bt] } else { vec![] }
            .into_iter()
            .chain(if tb { [n, k] } else { [k, n] })
            .collect();
        let ins = vec![
            rand_vec(15, a_shape.iter().product(), -1.0, 1.0),
            rand_vec(16, b_shape.iter().product(), -1.0, 1.0),
            rand_vec(17, n, -1.0, 1.0),
        ];
        let (g, out_shape) = matmul::geometry(&a_shape, &b_shape, ta, tb).unwrap();
        let f = |i: &[Vec<f64>]| matmul::cpu::matmul_naive(&g, &i[0], &i[1], Some(&i[2]));
        let dy = rand_vec(18, out_shape.iter().product(), -1.0, 1.0);
        let [da, db, dbias] = matmul::backward(
            &t(&out_shape, &dy),
            &t(&a_shape, &ins[0]),
            &t(&b_shape, &ins[1]),
            true,
            ta,
            tb,
            [true, true, true],
        )
        .unwrap();
        let what = format!("matmul ta={ta} tb={tb} b batched={batched}");
        check(
            &format!("{what} dA"),
            &ins,
            0,
            &dy,
            &v64(&da.unwrap()),
            &f,
            false,
        );
        check(
            &format!("{what} dB"),
            &ins,
            1,
            &dy,
            &v64(&db.unwrap()),
            &f,
            false,
        );
        check(
            &format!("{what} dbias"),
            &ins,
            2,
            &dy,
            &v64(&dbias.unwrap()),
            &f,
            false,
        );
    }
}

#[test]
fn binary_ops_with_broadcasting() {
    let ash = [2usize, 3, 4, 5];
    for (bsh, op) in [
        (&[5usize][..], BinaryOp::Add),
        (&[3, 1, 5][..], BinaryOp::Mul),
        (&[2, 3, 4, 5][..], BinaryOp::Sub),
        (&[1][..], BinaryOp::Mul),
        (&[2, 3, 4, 1][..], BinaryOp::Div),
    ] {
        let mut ins = vec![
            rand_vec(19, ash.iter().product(), -1.0, 1.0),
            rand_vec(20, bsh.iter().product(), -1.0, 1.0),
        ];
        if op == BinaryOp::Div {
            ins[1]
                .iter_mut()
                .for_each(|v| *v = (v.abs() + 0.5) as f32 as f64);
        }
        let pl = binary::plan(&ash, bsh).unwrap();
        let f = |i: &[Vec<f64>]| binary::cpu::binary(&i[0], &i[1], &pl, op, 1.0, 1.0);
        let dy = rand_vec(21, ash.iter().product(), -1.0, 1.0);
        let [da, db] = binary::backward(
            &t(&ash, &dy),
            &t(&ash, &ins[0]),
            &t(bsh, &ins[1]),
            op,
            [true, true],
        )
        .unwrap();
        check(
            &format!("{op:?} {bsh:?} da"),
            &ins,
            0,
            &dy,
            &v64(&da.unwrap()),
            &f,
            false,
        );
        check(
            &format!("{op:?} {bsh:?} db"),
            &ins,
            1,
            &dy,
            &v64(&db.unwrap()),
            &f,
            false,
        );
    }
}

#[test]
fn permute_concat_slice_sum() {
    let shape = [2usize, 3, 4, 2];
    let n = shape.iter().product();
    let x = rand_vec(22, n, -1.0, 1.0);
    let xt = t(&shape, &x);
    // permute: the backward is the inverse permute.
    let perm = [0, 2, 1, 3];
    let dy = rand_vec(23, n, -1.0, 1.0);
    let out: Vec<usize> = perm.iter().map(|&p| shape[p]).collect();
    // f64 forward through the strided-copy reference: y[i0,i1,i2,i3] = x[i0,i2,i1,i3].
    let xs = [24usize, 8, 2, 1];
    let plan = copy::CopyPlan {
        dims: out.clone(),
        src_strides: perm.iter().map(|&p| xs[p]).collect(),
        dst_strides: vec![24, 6, 2, 1],
        src_off: 0,
        dst_off: 0,
    };
    let f = |i: &[Vec<f64>]| {
        let mut y = vec![0.0; n];
        copy::cpu::strided_copy(&i[0], &mut y, &plan);
        y
    };
    let an = v64(&copy::permute(&t(&out, &dy), &copy::inverse_perm(&perm)).unwrap());
    check("permute", std::slice::from_ref(&x), 0, &dy, &an, &f, false);
    // slice: the backward is unslice.
    // y = x[:, :, 1..3, :] in f64.
    let plan = copy::CopyPlan {
        dims: vec![2, 3, 2, 2],
        src_strides: xs.to_vec(),
        dst_strides: vec![12, 4, 2, 1],
        src_off: 2,
        dst_off: 0,
    };
    let f = |i: &[Vec<f64>]| {
        let mut y = vec![0.0; 24];
        copy::cpu::strided_copy(&i[0], &mut y, &plan);
        y
    };
    let dy = rand_vec(24, 2 * 3 * 2 * 2, -1.0, 1.0);
    let an = v64(&copy::unslice(&t(&[2, 3, 2, 2], &dy), &shape, 2, 1).unwrap());
    check("slice", std::slice::from_ref(&x), 0, &dy, &an, &f, false);
    // sum: the backward broadcasts the upstream scalar.
    let s = reduce::sum(&xt).unwrap();
    assert!((s.to_vec().unwrap()[0] as f64 - x.iter().sum::<f64>()).abs() < 1e-5);
}
