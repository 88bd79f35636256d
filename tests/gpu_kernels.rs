//! GPU vs CPU reference for every kernel, forward and backward, through the
//! same case table as `sta-tfm selftest` (tolerances are stated there, per kernel).
//! Also the CPU backend (f32) against the same f64 reference.

mod common;

use sta_tfm::selftest;
use sta_tfm::Device;

fn run_kernel(dev: &Device, kernel: &str) {
    if kernel == "matmul_f16" && dev.gpu().is_some_and(|g| !g.has_f16()) {
        eprintln!("SKIPPING matmul_f16 on {}: no SHADER_F16", dev.name());
        return;
    }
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
    for pass in [selftest::Pass::Forward, selftest::Pass::Backward] {
        // AdamW has no backward; matmul_f16's backward is itself with transposes (forward cases cover them).
        if kernel != "adamw" && kernel != "matmul_f16" {
            assert!(
                results.iter().any(|r| r.pass == pass),
                "{kernel}: no {pass:?} case"
            );
        }
    }
}

macro_rules! kernel_tests {
    ($($name:ident => $kernel:literal),* $(,)?) => {
        mod gpu { $(
            #[test]
            fn $name() {
                let _serial = super::common::serial();
                if let Some(dev) = super::common::gpu() { super::run_kernel(&dev, $kernel); }
            }
        )* }
        mod cpu_backend { $(
            #[test]
            fn $name() { super::run_kernel(&sta_tfm::Device::Cpu, $kernel); }
        )* }
    };
}

kernel_tests! {
    matmul => "matmul",
    elementwise => "elementwise",
    gelu => "gelu",
    tanh => "tanh",
    exp => "exp",
    softmax2 => "softmax2",
    layernorm => "layernorm",
    attention_view => "attention_view",
    attention_joint => "attention_joint",
    attention_time => "attention_time",
    reduce => "reduce",
    permute => "permute",
    mpjpe => "mpjpe",
    mpjve => "mpjve",
    adamw => "adamw",
    matmul_f16 => "matmul_f16",
}

#[test]
fn selftest_covers_every_kernel_name_the_issue_lists() {
    for k in [
        "matmul",
        "elementwise",
        "gelu",
        "layernorm",
        "attention_view",
        "attention_joint",
        "attention_time",
        "reduce",
        "permute",
        "mpjpe",
        "mpjve",
        "adamw",
    ] {
        assert!(
            selftest::KERNELS.contains(&k),
            "{k} missing from the selftest table"
        );
    }
}
