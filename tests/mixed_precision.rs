//! Mixed precision: the f16 matmul kernel against its CPU twin and an f64
//! reference with a bound derived from f16 rounding, the device-wide switch,
//! AdamW on scaled gradients, and the dynamic loss scale.

mod common;

use sta_tfm::ops::adamw::{self, AdamWConfig};
use sta_tfm::ops::matmul;
use sta_tfm::train::precision::{LossScaler, LOSS_SCALE_GROWTH};
use sta_tfm::{Device, Tensor};

/// f16 unit roundoff (round to nearest, 11-bit significand).
const U16: f64 = 1.0 / 2048.0;

fn operands(
    dev: &Device,
    seed: u64,
    a_shape: &[usize],
    b_shape: &[usize],
) -> (Tensor, Tensor, Vec<f64>, Vec<f64>) {
    let na: usize = a_shape.iter().product();
    let nb: usize = b_shape.iter().product();
    let (a, b) = (
        common::rand_vec(seed, na, -1.0, 1.0),
        common::rand_vec(seed + 1, nb, -1.0, 1.0),
    );
    (
        Tensor::from_vec(dev, a_shape, common::f32s(&a)).unwrap(),
        Tensor::from_vec(dev, b_shape, common::f32s(&b)).unwrap(),
        a,
        b,
    )
}

#[test]
fn the_f16_matmul_matches_its_twin_and_the_f16_error_bound() {
    let mut devs = vec![Device::Cpu];
    devs.extend(common::gpu());
    // (a shape, b shape, trans_a, trans_b): plain, shared B over a batch, both transposed and batched.
    let cases: [(&[usize], &[usize], bool, bool); 3] = [
        (&[37, 70], &[70, 45], false, false),
        (&[2, 33, 19], &[19, 40], false, false),
        (&[3, 50, 29], &[3, 41, 50], true, true),
    ];
    for dev in &devs {
        for (i, (sa, sb, ta, tb)) in cases.iter().enumerate() {
            let (a, b, a64, b64) = operands(dev, 10 + i as u64, sa, sb);
            let got: Vec<f64> = matmul::forward_f16(&a, &b, None, *ta, *tb)
                .unwrap()
                .to_vec()
                .unwrap()
                .iter()
                .map(|&x| x as f64)
                .collect();
            let (g, _) = matmul::geometry(sa, sb, *ta, *tb).unwrap();
            // The twin, on the host.
            let (ac, bc) = (common::f32s(&a64), common::f32s(&b64));
            let mut twin = vec![0.0f32; g.batch * g.m * g.n];
            matmul::cpu::matmul_f16(&g, &ac, &bc, None, &mut twin, false);
            // f64 reference and sum |a||b| per output element.
            let abs_a: Vec<f64> = a64.iter().map(|x| x.abs()).collect();
            let abs_b: Vec<f64> = b64.iter().map(|x| x.abs()).collect();
            let exact = matmul::cpu::matmul_naive(&g, &a64, &b64, None);
            let mag = matmul::cpu::matmul_naive(&g, &abs_a, &abs_b, None);
            let k = g.k as f64;
            for e in 0..exact.len() {
                // Same products in the same k order: equal up to f16 subnormal
                // handling (a flushed product is off by < 2^-24 each).
                let t = twin[e] as f64;
                assert!(
                    (got[e] - t).abs() <= k * 2f64.powi(-24) + 1e-12,
                    "{} case {i} [{e}]: kernel {} vs twin {t}",
                    dev.name(),
                    got[e]
                );
                // Each term: a and b rounded to f16, then the product: at most
                // (1 + u)^3 - 1 relative; f32 accumulation adds k 2^-24 relative
                // of the magnitude; an underflowing product loses < 2^-25.
                let bound =
                    ((1.0 + U16).powi(3) - 1.0 + k * 2f64.powi(-24)) * mag[e] + k * 2f64.powi(-25);
                assert!(
                    (got[e] - exact[e]).abs() <= bound,
                    "{} case {i} [{e}]: {} vs exact {} (bound {bound:.3e})",
                    dev.name(),
                    got[e],
                    exact[e]
                );
            }
            // The f16 path really rounds: the error is far above f32's somewhere.
            let worst = got
                .iter()
                .zip(&exact)
                .map(|(g, e)| (g - e).abs())
                .fold(0.0, f64::max);
            assert!(
                worst > 1e-4,
                "{} case {i}: worst error {worst:.2e} looks like f32 arithmetic",
                dev.name()
            );
        }
    }
}

#[test]
fn the_mixed_precision_switch_routes_every_matmul() {
    let _serial = common::serial();
    let Some(dev) = common::gpu() else { return };
    let gpu = dev.gpu().unwrap().clone();
    let (a, b, _, _) = operands(&dev, 3, &[2, 40, 33], &[33, 20]);
    let f32_out = matmul::forward(&a, &b, None, false, false)
        .unwrap()
        .to_vec()
        .unwrap();
    let f16_out = matmul::forward_f16(&a, &b, None, false, false)
        .unwrap()
        .to_vec()
        .unwrap();
    gpu.set_mixed_precision(true).unwrap();
    let mixed = matmul::forward(&a, &b, None, false, false)
        .unwrap()
        .to_vec()
        .unwrap();
    gpu.set_mixed_precision(false).unwrap();
    let back = matmul::forward(&a, &b, None, false, false)
        .unwrap()
        .to_vec()
        .unwrap();
    assert_eq!(
        mixed, f16_out,
        "with mixed precision on, matmul is the f16 kernel"
    );
    assert_eq!(back, f32_out, "switched off, matmul is f32 again");
    assert_ne!(f32_out, f16_out);
}

#[test]
fn adamw_on_scaled_gradients_equals_adamw_on_plain_ones() {
    let mut devs = vec![Device::Cpu];
    devs.extend(common::gpu());
    let cfg = AdamWConfig {
        lr: 1e-2,
        max_grad_norm: Some(0.5),
        ..Default::default()
    };
    let s = 1024.0f32; // a power of two: scaling and unscaling are exact
    for dev in devs {
        let n = 300;
        let p0 = common::f32s(&common::rand_vec(1, n, -1.0, 1.0));
        let g = common::f32s(&common::rand_vec(2, n, -0.1, 0.1));
        let run = |grad: &[f32], unscale: Option<f32>, gsq: Option<f32>| {
            let mut p = Tensor::from_vec(&dev, &[n], p0.clone()).unwrap();
            let gt = Tensor::from_vec(&dev, &[n], grad.to_vec()).unwrap();
            let gsq = gsq.unwrap_or_else(|| grad.iter().map(|x| x * x).sum());
            let gsq = Tensor::from_vec(&dev, &[1], vec![gsq]).unwrap();
            let (mut m, mut v) = (Tensor::zeros(&dev, &[n]), Tensor::zeros(&dev, &[n]));
            adamw::step_scaled(&mut p, &gt, &mut m, &mut v, &gsq, 1, &cfg, unscale).unwrap();
            (p.to_vec().unwrap(), m.to_vec().unwrap())
        };
        let plain = run(&g, None, None);
        let scaled: Vec<f32> = g.iter().map(|x| x * s).collect();
        let gsq_scaled: f32 = g.iter().map(|x| x * x).sum::<f32>() * s * s;
        assert_eq!(
            run(&scaled, Some(1.0 / s), Some(gsq_scaled)),
            plain,
            "{}: unscaling is exact",
            dev.name()
        );
        // An overflowed step changes nothing.
        let (p, m) = run(&scaled, Some(1.0 / s), Some(f32::INFINITY));
        assert_eq!(
            p,
            p0,
            "{}: a non-finite norm must skip the step",
            dev.name()
        );
        assert!(m.iter().all(|&x| x == 0.0));
    }
}

#[test]
fn the_loss_scale_halves_on_overflow_and_grows_after_good_steps() {
    let mut s = LossScaler {
        scale: 1024.0,
        good_steps: 0,
        skipped: 0,
    };
    assert!(!s.update(f32::INFINITY));
    assert!(!s.update(f32::NAN));
    assert_eq!((s.scale, s.skipped), (256.0, 2));
    for _ in 0..LOSS_SCALE_GROWTH {
        assert!(s.update(1.0));
    }
    assert_eq!((s.scale, s.good_steps), (512.0, 0));
    let mut low = LossScaler {
        scale: 1.0,
        good_steps: 0,
        skipped: 0,
    };
    low.update(f32::INFINITY);
    assert_eq!(low.scale, 1.0, "the scale never drops below 1");
}

#[test]
fn mixed_precision_needs_a_gpu() {
    let e = sta_tfm::gpu::Gpu::new(&sta_tfm::gpu::DeviceRequest::Auto)
        .map(|g| g.set_mixed_precision(true).is_ok() == g.has_f16());
    if let Ok(consistent) = e {
        assert!(
            consistent,
            "set_mixed_precision must succeed exactly when the adapter has f16"
        );
    }
}
