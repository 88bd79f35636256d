//! The tape on small graphs whose gradients are derived by hand, a composite
//! graph against f64 finite differences, GPU against CPU, frozen parameters,
//! single-submission execution, and the large-binding split paths.

mod common;

use common::{assert_close, f32s, rand_vec};
use sta_tfm::autograd::Tape;
use sta_tfm::ops::attention::Geometry as AttnGeometry;
use sta_tfm::ops::{layernorm, loss, matmul, unary};
use sta_tfm::{Device, Tensor};

fn t(dev: &Device, shape: &[usize], v: &[f64]) -> Tensor {
    Tensor::from_vec(dev, shape, f32s(v)).unwrap()
}

fn v64(t: &Tensor) -> Vec<f64> {
    t.to_vec().unwrap().iter().map(|&x| x as f64).collect()
}

fn devices() -> Vec<Device> {
    let mut d = vec![Device::Cpu];
    d.extend(common::gpu());
    d
}

#[test]
fn polynomial_with_fan_out() {
    let _serial = common::serial();
    for dev in devices() {
        // y = sum(x*x + 5x); dy/dx = 2x + 5. x feeds three uses (fan-out).
        let x0 = [-2.0, 0.0, 0.5, 3.0];
        let mut tape = Tape::new();
        let x = tape.leaf(t(&dev, &[4], &x0), true);
        let xx = tape.mul(x, x).unwrap();
        let x5 = tape.scale(x, 5.0).unwrap();
        let s = tape.add(xx, x5).unwrap();
        let y = tape.sum(s).unwrap();
        // y = 4 + 0 + 0.25 + 9 + 5 * 1.5 = 20.75
        assert_close("y", &v64(tape.value(y)), &[20.75], 1e-6, 0.0);
        let g = tape.backward(y).unwrap();
        // dy/dx = [-4 + 5, 5, 1 + 5, 6 + 5]
        assert_close(
            &format!("dy/dx on {}", dev.name()),
            &v64(g.get(x).unwrap()),
            &[1.0, 5.0, 6.0, 11.0],
            1e-6,
            0.0,
        );
    }
}

#[test]
fn linear_layer_gradients_by_hand() {
    let _serial = common::serial();
    for dev in devices() {
        // L = sum(x W^T + b), x: [2, 3], W: [2, 3], b: [2]
        // dL/dW[o, i] = sum_r x[r, i]; dL/db[o] = rows = 2; dL/dx[r, i] = sum_o W[o, i]
        let xv = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let wv = [0.1, 0.2, 0.3, -1.0, 0.0, 1.0];
        let mut tape = Tape::new();
        let x = tape.leaf(t(&dev, &[2, 3], &xv), true);
        let w = tape.leaf(t(&dev, &[2, 3], &wv), true);
        let b = tape.leaf(t(&dev, &[2], &[0.5, -0.5]), true);
        let y = tape.linear(x, w, Some(b)).unwrap();
        // y = [[1.4+0.5, 2+(-0.5)], [3.2+0.5, 2-0.5]]
        assert_close("y", &v64(tape.value(y)), &[1.9, 1.5, 3.7, 1.5], 1e-6, 1e-6);
        let l = tape.sum(y).unwrap();
        let g = tape.backward(l).unwrap();
        assert_close(
            "dW",
            &v64(g.get(w).unwrap()),
            &[5.0, 7.0, 9.0, 5.0, 7.0, 9.0],
            1e-6,
            0.0,
        );
        assert_close("db", &v64(g.get(b).unwrap()), &[2.0, 2.0], 1e-6, 0.0);
        assert_close(
            "dx",
            &v64(g.get(x).unwrap()),
            &[-0.9, 0.2, 1.3, -0.9, 0.2, 1.3],
            1e-6,
            1e-6,
        );
    }
}

#[test]
fn frozen_parameters_get_no_gradient_and_cost_no_kernels() {
    let _serial = common::serial();
    let xv = rand_vec(1, 8 * 16, -1.0, 1.0);
    let wv = rand_vec(2, 16 * 16, -1.0, 1.0);
    let run = |dev: &Device, train_w: bool| {
        let mut tape = Tape::new();
        let x = tape.leaf(t(dev, &[8, 16], &xv), true);
        let w = tape.leaf(t(dev, &[16, 16], &wv), train_w);
        let y = tape.linear(x, w, None).unwrap();
        let y = tape.gelu(y).unwrap();
        let l = tape.sum(y).unwrap();
        let g = tape.backward(l).unwrap();
        (g.get(w).is_some(), v64(g.get(x).unwrap()))
    };
    let (has_dw, dx_frozen) = run(&Device::Cpu, false);
    assert!(!has_dw, "a frozen weight must get no gradient");
    let (has_dw, dx_trained) = run(&Device::Cpu, true);
    assert!(has_dw);
    assert_eq!(dx_frozen, dx_trained, "freezing W must not change dx");
    if let Some(dev) = common::gpu() {
        let gpu = dev.gpu().unwrap().clone();
        let count = |train: bool| {
            let before = gpu.stats().dispatches;
            run(&dev, train);
            gpu.stats().dispatches - before
        };
        let (frozen, trained) = (count(false), count(true));
        // The trainable case adds exactly the dW matmul.
        assert_eq!(
            trained,
            frozen + 1,
            "frozen {frozen} vs trained {trained} dispatches"
        );
    }
}

/// x: [B=2, T=3, 4] -> linear(W [6, 4], b) -> gelu -> layernorm -> as [2, 3, 2, 3] -> mpjpe(target).
fn composite_f64(x: &[f64], w: &[f64], b: &[f64], gm: &[f64], bt: &[f64], target: &[f64]) -> f64 {
    let (g, _) = matmul::geometry(&[2, 3, 4], &[6, 4], false, true).unwrap();
    let y = matmul::cpu::matmul_naive(&g, x, w, Some(b));
    let y = unary::cpu::forward(&y, unary::UnaryOp::Gelu);
    let (y, _, _) = layernorm::cpu::forward(&y, gm, bt, 6, 1e-6f32 as f64);
    loss::cpu::mpjpe(&y, target, &[1.0; 6], 2) / 12.0
}

#[test]
fn composite_graph_matches_finite_differences_on_every_device() {
    let _serial = common::serial();
    let ins = [
        rand_vec(3, 24, -1.0, 1.0),
        rand_vec(4, 24, -1.0, 1.0),
        rand_vec(5, 6, -0.5, 0.5),
        rand_vec(6, 6, 0.5, 1.5),
        rand_vec(7, 6, -0.2, 0.2),
    ];
    let target = rand_vec(8, 36, -1.0, 1.0);
    let shapes: [&[usize]; 5] = [&[2, 3, 4], &[6, 4], &[6], &[6], &[6]];
    let mut per_device = Vec::new();
    for dev in devices() {
        let mut tape = Tape::new();
        let vars: Vec<_> = ins
            .iter()
            .zip(shapes)
            .map(|(v, s)| tape.leaf(t(&dev, s, v), true))
            .collect();
        let tg = tape.leaf(t(&dev, &[2, 3, 2, 3], &target), false);
        let y = tape.linear(vars[0], vars[1], Some(vars[2])).unwrap();
        let y = tape.gelu(y).unwrap();
        let y = tape.layernorm(y, vars[3], vars[4], 1e-6).unwrap();
        let y = tape.reshape(y, &[2, 3, 2, 3]).unwrap();
        let l = tape.mpjpe(y, tg, None).unwrap();
        let lv = v64(tape.value(l))[0];
        let want = composite_f64(&ins[0], &ins[1], &ins[2], &ins[3], &ins[4], &target);
        assert!(
            (lv - want).abs() < 1e-5,
            "{}: loss {lv} vs f64 {want}",
            dev.name()
        );
        let g = tape.backward(l).unwrap();
        let grads: Vec<Vec<f64>> = vars.iter().map(|&v| v64(g.get(v).unwrap())).collect();
        for (k, an) in grads.iter().enumerate() {
            let fd: Vec<f64> = (0..ins[k].len())
                .map(|i| {
                    let h = 1e-5;
                    let mut p = ins.clone();
                    p[k][i] += h;
                    let mut m = ins.clone();
                    m[k][i] -= h;
                    let f = |a: &[Vec<f64>; 5]| {
                        composite_f64(&a[0], &a[1], &a[2], &a[3], &a[4], &target)
                    };
                    (f(&p) - f(&m)) / (2.0 * h)
                })
                .collect();
            // f32 forward and backward through 4 ops: 1e-4 absolute on gradients of O(0.1).
            assert_close(&format!("input {k} on {}", dev.name()), an, &fd, 1e-4, 1e-3);
        }
        per_device.push((lv, grads));
    }
    if per_device.len() == 2 {
        let (cpu, gpu) = (&per_device[0], &per_device[1]);
        assert!((cpu.0 - gpu.0).abs() < 1e-6);
        for k in 0..5 {
            // GPU vs CPU backend on the same graph: both f32, same formulae.
            assert_close(
                &format!("GPU vs CPU grad {k}"),
                &gpu.1[k],
                &cpu.1[k],
                1e-6,
                1e-5,
            );
        }
    }
}

#[test]
fn forward_backward_is_one_submission() {
    let _serial = common::serial();
    let Some(dev) = common::gpu() else { return };
    let gpu = dev.gpu().unwrap().clone();
    let x = t(
        &dev,
        &[2, 17, 3, 16],
        &rand_vec(9, 2 * 17 * 3 * 16, -1.0, 1.0),
    );
    let wq = t(&dev, &[48, 16], &rand_vec(10, 48 * 16, -0.3, 0.3));
    let target = t(&dev, &[2, 17, 16, 3], &rand_vec(11, 2 * 17 * 48, -1.0, 1.0));
    gpu.sync().unwrap();
    let before = gpu.stats();
    let mut tape = Tape::new();
    let xv = tape.leaf(x, true);
    let w = tape.leaf(wq, true);
    let qkv = tape.linear(xv, w, None).unwrap();
    // Temporal attention over T = 17 of [B, T, J = 3, C = 16].
    let o = tape
        .attention(qkv, None, AttnGeometry::fused(2, 17, 3, 4, 16).unwrap())
        .unwrap();
    let o = tape.reshape(o, &[2, 17, 16, 3]).unwrap();
    let tg = tape.leaf(target, false);
    let l = tape.mpjve(o, tg, None).unwrap();
    let g = tape.backward(l).unwrap();
    let after_record = gpu.stats();
    assert_eq!(
        after_record.submissions, before.submissions,
        "recording forward+backward submitted work"
    );
    assert_eq!(after_record.readbacks, before.readbacks);
    let _ = g.get(w).unwrap().to_vec().unwrap();
    let after = gpu.stats();
    assert_eq!(
        after.submissions - before.submissions,
        1,
        "forward + backward + readback should be one submission"
    );
    assert_eq!(after.readbacks - before.readbacks, 1);
}

#[test]
fn matmul_splits_operands_larger_than_one_binding() {
    let _serial = common::serial();
    let Some(dev) = common::gpu() else { return };
    let gpu = dev.gpu().unwrap().clone();
    // 16 KiB cap: 4096 floats per binding. Each case below needs a split.
    gpu.set_max_binding_bytes(16 * 1024);
    let cases = [
        // (a shape, b shape, ta, tb): Linear forward [rows, in] x [out, in]^T (M split)
        (vec![300usize, 40], vec![24usize, 40], false, true),
        // weight gradient dW = dY^T X: A transposed, K = 300 rows (K split with accumulation)
        (vec![300, 24], vec![300, 40], true, false),
        // batched products (batch split)
        (vec![6, 30, 40], vec![6, 40, 30], false, false),
    ];
    for (ash, bsh, ta, tb) in cases {
        let a = rand_vec(12, ash.iter().product(), -1.0, 1.0);
        let b = rand_vec(13, bsh.iter().product(), -1.0, 1.0);
        let got = matmul::forward(&t(&dev, &ash, &a), &t(&dev, &bsh, &b), None, ta, tb).unwrap();
        let (g, _) = matmul::geometry(&ash, &bsh, ta, tb).unwrap();
        let want = matmul::cpu::matmul_naive(&g, &a, &b, None);
        assert_close(
            &format!("split matmul {ash:?} x {bsh:?}"),
            &v64(&got),
            &want,
            1e-5,
            1e-4,
        );
    }
    gpu.set_max_binding_bytes(u64::MAX);
}

#[test]
fn shape_errors_name_the_op_and_shapes() {
    let _serial = common::serial();
    let a = Tensor::zeros(&Device::Cpu, &[4, 17]);
    let b = Tensor::zeros(&Device::Cpu, &[16, 3]);
    let e = matmul::forward(&a, &b, None, false, false)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("matmul") && e.contains("[4, 17]") && e.contains("[16, 3]"),
        "{e}"
    );
    let e = sta_tfm::ops::binary::forward(&a, &b, sta_tfm::ops::binary::BinaryOp::Add)
        .unwrap_err()
        .to_string();
    assert!(e.contains("broadcast") && e.contains("[16, 3]"), "{e}");
    let e = Tensor::from_vec(&Device::Cpu, &[2, 2], vec![1.0; 3])
        .unwrap_err()
        .to_string();
    assert!(e.contains("[2, 2]") && e.contains('3'), "{e}");
}
