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
