//! GPU vs CPU reference for every kernel, forward and backward, through the
//! same case table as `sta-tfm selftest` (tolerances are stated there, per kernel).
//! Also the CPU backend (f32) against the same f64 reference.

mod common;

use sta_tfm::ops::KERNELS;
use sta_tfm::selftest;
use sta_tfm::Device;

fn run_kernel(dev: &Device, kernel: &str) {
    if kernel == "matmul_f16" && dev.gpu().is_some_and(|g| !g.has_f16()) {
        eprintln!("SKIPPING matmul_f16 on {}: no SHADER_F16", dev.name());
        return;
    }
    let entry = KERNELS.iter().find(|k| k.name == kernel).unwrap();
    let results = selftest::run(dev, &|k| k == kernel).expect("device error");
    assert!(!results.is_empty(), "{kernel}: no cases ran");
    let failed: Vec<String> = results
        .iter()
        .filter(|r| !r.ok)
        .map(|r| {
            format!(
                "{:?} {}: max abs {:.3e}, max rel {:.3e}\n    {}",
                r.pass,
                r.shape,
                r.max_abs_err,
                r.max_rel_err,
                r.mismatches.join("\n    ")
            )
        })
        .collect();
    assert!(
        failed.is_empty(),
        "{kernel} on {}: {} of {} cases failed:\n{}",
        dev.name(),
        failed.len(),
        results.len(),
        failed.join("\n")
    );
    // Every pass the registry declares for the kernel has cases, and no other.
    for pass in [selftest::Pass::Forward, selftest::Pass::Backward] {
        assert_eq!(
            results.iter().any(|r| r.pass == pass),
            entry.passes.contains(&pass),
            "{kernel}: {pass:?} cases do not match the registry's passes {:?}",
            entry.passes
        );
    }
}

// One GPU test and one CPU-backend test per line of the kernel registry.
macro_rules! kernel_tests {
    ($($module:ident {
        $($name:ident [$($pass:ident)*]: $cases:ident { $($variant:ident = $file:literal),+ $(,)? })+
    })*) => {
        mod gpu { $($(
            #[test]
            fn $name() {
                let _serial = super::common::serial();
                if let Some(dev) = super::common::gpu() {
                    super::run_kernel(&dev, stringify!($name));
                }
            }
        )+)* }
        mod cpu_backend { $($(
            #[test]
            fn $name() { super::run_kernel(&sta_tfm::Device::Cpu, stringify!($name)); }
        )+)* }
    };
}

sta_tfm::for_each_kernel!(kernel_tests);

#[test]
fn every_shader_belongs_to_one_registered_kernel_named_by_its_stem() {
    for k in KERNELS {
        for s in k.shaders {
            let file = s.shader().file;
            assert!(
                file.starts_with(k.name),
                "{file} is registered under {}, whose name it does not start with",
                k.name
            );
        }
    }
    let names: Vec<&str> = selftest::kernel_names().collect();
    for k in [
        "matmul",
        "binary",
        "mix2",
        "strided_copy",
        "attention",
        "adamw",
    ] {
        assert!(names.contains(&k), "{k} missing from the registry");
    }
}

#[test]
fn the_device_picks_kernels_by_adapter_type_and_the_tiled_set_dispatches_its_shaders() {
    use sta_tfm::gpu::{with_kernel_set, KernelSet};
    let _serial = common::serial();
    let Some(dev) = common::gpu() else { return };
    let gpu = dev.gpu().unwrap();
    // The suite runs without STA_TFM_KERNELS unless a run asks for one set.
    let expected = match std::env::var(sta_tfm::gpu::KERNELS_ENV) {
        Ok(v) if !v.trim().is_empty() => v.parse().unwrap(),
        _ if gpu.is_cpu_adapter() => KernelSet::Portable,
        _ => KernelSet::Tiled,
    };
    assert_eq!(gpu.kernel_set(), expected, "{}", gpu.describe());
    // [70, 40] x [40, 90]: two tiles of either size in each direction, K not a
    // multiple of the tiled kernel's block.
    let a = common::rand_vec(1, 70 * 40, -1.0, 1.0);
    let b = common::rand_vec(2, 40 * 90, -1.0, 1.0);
    let run = |set| {
        with_kernel_set(set, || {
            let ta = sta_tfm::Tensor::from_vec(&dev, &[70, 40], common::f32s(&a)).unwrap();
            let tb = sta_tfm::Tensor::from_vec(&dev, &[40, 90], common::f32s(&b)).unwrap();
            let c = sta_tfm::ops::matmul::forward(&ta, &tb, None, false, false).unwrap();
            c.to_vec().unwrap()
        })
    };
    let tiled = run(KernelSet::Tiled);
    assert!(gpu.compiled_shaders().contains(&"matmul_tiled.wgsl"));
    let portable = run(KernelSet::Portable);
    assert!(gpu.compiled_shaders().contains(&"matmul.wgsl"));
    // Both accumulate the same products in k order: equal up to f32 rounding
    // of the 40-term sums (TOL_MATMUL's reasoning).
    let want: Vec<f64> = portable.iter().map(|&v| v as f64).collect();
    let got: Vec<f64> = tiled.iter().map(|&v| v as f64).collect();
    common::assert_close("tiled vs portable matmul", &got, &want, 1e-5, 1e-4);

    // Attention along a 40-position axis (long enough for the tiled kernels),
    // forward and backward, under both sets.
    use sta_tfm::ops::attention::{self, Geometry};
    let g = Geometry::fused(2, 40, 3, 2, 16).unwrap();
    let qkv = common::rand_vec(3, g.rows() * 48, -1.5, 1.5);
    let d_o = common::rand_vec(4, g.rows() * 16, -1.0, 1.0);
    let run = |set| {
        with_kernel_set(set, || {
            let q = sta_tfm::Tensor::from_vec(&dev, &[g.rows(), 48], common::f32s(&qkv)).unwrap();
            let (o, lse) = attention::forward(&q, None, &g).unwrap();
            let go = sta_tfm::Tensor::from_vec(&dev, &[g.rows(), 16], common::f32s(&d_o)).unwrap();
            let dq = attention::backward(&go, &q, None, &o, &lse, &g).unwrap();
            let f = |t: &sta_tfm::Tensor| -> Vec<f64> {
                t.to_vec().unwrap().iter().map(|&v| v as f64).collect()
            };
            (f(&o), f(&dq))
        })
    };
    let (o_t, dq_t) = run(KernelSet::Tiled);
    for f in [
        "attention_forward_tiled.wgsl",
        "attention_backward_q_tiled.wgsl",
        "attention_backward_kv_tiled.wgsl",
    ] {
        assert!(
            gpu.compiled_shaders().contains(&f),
            "{f} was not dispatched"
        );
    }
    let (o_p, dq_p) = run(KernelSet::Portable);
    // Same sums in the same order; TOL_ATTENTION's margins.
    common::assert_close("tiled vs portable attention", &o_t, &o_p, 1e-5, 1e-4);
    common::assert_close("tiled vs portable attention dqkv", &dq_t, &dq_p, 1e-5, 1e-4);

    // Layernorm forward and backward (dx, dgamma, dbeta) under both sets.
    use sta_tfm::ops::layernorm;
    let (rows, ch) = (37, 100);
    let x = common::rand_vec(5, rows * ch, -3.0, 3.0);
    let dy = common::rand_vec(6, rows * ch, -1.0, 1.0);
    let run = |set| {
        with_kernel_set(set, || {
            let t = |v: &[f64], shape: &[usize]| {
                sta_tfm::Tensor::from_vec(&dev, shape, common::f32s(v)).unwrap()
            };
            let (xt, gm, bt) = (
                t(&x, &[rows, ch]),
                t(&[1.25; 100], &[ch]),
                t(&[0.5; 100], &[ch]),
            );
            let (y, saved) = layernorm::forward(&xt, &gm, &bt, 1e-5).unwrap();
            let (dx, affine) =
                layernorm::backward(&t(&dy, &[rows, ch]), &xt, &gm, &saved, true, true).unwrap();
            let (dg, db) = affine.unwrap();
            [y, dx.unwrap(), dg, db].map(|t| {
                t.to_vec()
                    .unwrap()
                    .iter()
                    .map(|&v| v as f64)
                    .collect::<Vec<f64>>()
            })
        })
    };
    let tiled = run(KernelSet::Tiled);
    for f in [
        "layernorm_forward_tiled.wgsl",
        "layernorm_backward_tiled.wgsl",
        "layernorm_backward_affine_tiled.wgsl",
    ] {
        assert!(
            gpu.compiled_shaders().contains(&f),
            "{f} was not dispatched"
        );
    }
    let portable = run(KernelSet::Portable);
    // Sums of up to 100 (rows: 37) terms in another order: TOL_LAYERNORM.
    for (what, (t, p)) in ["y", "dx", "dgamma", "dbeta"]
        .iter()
        .zip(tiled.iter().zip(&portable))
    {
        common::assert_close(
            &format!("tiled vs portable layernorm {what}"),
            t,
            p,
            1e-5,
            1e-4,
        );
    }
}

#[test]
fn the_tiled_reductions_dispatch_their_shaders_and_agree_with_the_portable_ones() {
    use sta_tfm::gpu::{with_kernel_set, KernelSet};
    use sta_tfm::ops::{binary, reduce};
    let _serial = common::serial();
    let Some(dev) = common::gpu() else { return };
    let gpu = dev.gpu().unwrap();
    // [300, 70]: two passes of reduce_chunks (21 000 terms), and bias
    // gradients of 70 channels (the last workgroup of 16 partly empty).
    let (rows, ch) = (300, 70);
    let x = common::rand_vec(7, rows * ch, -1.0, 1.0);
    let run = |set| {
        with_kernel_set(set, || {
            let t = sta_tfm::Tensor::from_vec(&dev, &[rows, ch], common::f32s(&x)).unwrap();
            let f = |t: sta_tfm::Tensor| -> Vec<f64> {
                t.to_vec().unwrap().iter().map(|&v| v as f64).collect()
            };
            [
                f(reduce::sum(&t).unwrap()),
                f(reduce::sum_sq(&t).unwrap()),
                f(binary::reduce_broadcast(&t, &[ch]).unwrap()),
            ]
        })
    };
    let tiled = run(KernelSet::Tiled);
    for f in ["reduce_chunks_tiled.wgsl", "reduce_broadcast_tiled.wgsl"] {
        assert!(
            gpu.compiled_shaders().contains(&f),
            "{f} was not dispatched"
        );
    }
    let portable = run(KernelSet::Portable);
    // The same terms added in another order: TOL_REDUCE (sums of up to
    // 21 000 values of magnitude <= 1).
    for (what, (t, p)) in ["sum", "sum_sq", "bias gradient"]
        .iter()
        .zip(tiled.iter().zip(&portable))
    {
        common::assert_close(&format!("tiled vs portable {what}"), t, p, 1e-4, 1e-5);
    }
}

/// The sum of an empty tensor is 0 on the GPU too, and not whatever the
/// recycled output buffer held: the pool hands out buffers by size, last in
/// first out, so a dropped [4] buffer of 7s is the empty sum's output buffer.
/// Both entry points: `sum`/`sum_sq`, and `sum_sq_many` with an empty tensor
/// among others (its partials slot).
#[test]
fn an_empty_sum_is_zero_on_the_gpu_whatever_the_pool_held() {
    use sta_tfm::ops::reduce;
    let _serial = common::serial();
    let Some(dev) = common::gpu() else { return };
    let empty = sta_tfm::Tensor::from_vec(&dev, &[0], vec![]).unwrap();
    let ones = sta_tfm::Tensor::from_vec(&dev, &[3], vec![1.0; 3]).unwrap();
    let dirty = || drop(sta_tfm::Tensor::from_vec(&dev, &[4], vec![7.0; 4]).unwrap());
    dirty();
    assert_eq!(reduce::sum(&empty).unwrap().to_vec().unwrap(), vec![0.0]);
    dirty();
    assert_eq!(reduce::sum_sq(&empty).unwrap().to_vec().unwrap(), vec![0.0]);
    dirty();
    let many = reduce::sum_sq_many(&[&ones, &empty]).unwrap();
    assert_eq!(many.to_vec().unwrap(), vec![3.0]);
}
