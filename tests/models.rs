//! STA-TFM and MPL: sizes of the presets, GPU forward equal to CPU forward,
//! gradients against finite differences, masked views never leak, a tiny model
//! overfits one batch on each backend, weights files round-trip, and loading
//! errors name what is wrong.
//!
//! One file though past 600 lines: every file under tests/ is its own test
//! binary, linked against the whole library, so each file more adds a link
//! to every build of the suite; the tests of one area share one file.

mod common;

use common::{f32s, rand_vec};
use sta_tfm::autograd::Tape;
use sta_tfm::model::{LoadedModel, Mpl, StaTfm, StaTfmConfig};
use sta_tfm::nn::Fwd;
use sta_tfm::ops::adamw::AdamWConfig;
use sta_tfm::train::AdamW;
use sta_tfm::{Device, Tensor};
use std::collections::HashMap;

fn devices() -> Vec<Device> {
    let mut d = vec![Device::Cpu];
    d.extend(common::gpu());
    d
}

fn sta(m: &LoadedModel) -> &StaTfm {
    m.get::<StaTfm>().expect("an sta-tfm model")
}

fn mpl(m: &LoadedModel) -> &Mpl {
    m.get::<Mpl>().expect("an mpl model")
}

/// STA-TFM tiny forward: x [B=2, V=4, T=9, 17, 3].
fn sta_forward(m: &LoadedModel, dev: &Device, x: &[f64], mask: &[f32]) -> Vec<f32> {
    let mut tape = Tape::new();
    let mut f = Fwd::new(&mut tape, &m.store);
    let xv = f.tape.leaf(
        Tensor::from_vec(dev, &[2, 4, 9, 17, 3], f32s(x)).unwrap(),
        false,
    );
    let y = sta(m).forward(&mut f, xv, mask).unwrap();
    f.tape.value(y).to_vec().unwrap()
}

fn mpl_forward(m: &LoadedModel, dev: &Device, x: &[f64], mask: Option<&[f32]>) -> Vec<f32> {
    let mut tape = Tape::new();
    let mut f = Fwd::new(&mut tape, &m.store);
    let xv = f.tape.leaf(
        Tensor::from_vec(dev, &[3, 4, 17, 3], f32s(x)).unwrap(),
        false,
    );
    let y = mpl(m).forward(&mut f, xv, mask).unwrap();
    f.tape.value(y).to_vec().unwrap()
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

#[test]
fn paper_preset_has_the_papers_size() {
    let m = LoadedModel::init("sta-tfm", "paper", &Device::Cpu, 0).unwrap();
    let (total, trainable) = m.store.counts();
    eprintln!("sta-tfm paper: {total} parameters, {trainable} trainable");
    // The paper: about 51M parameters of which about 35M trainable.
    assert!((50_000_000..53_000_000).contains(&total), "{total}");
    assert!((34_000_000..37_000_000).contains(&trainable), "{trainable}");
    assert_eq!(
        total - trainable,
        16_001_549,
        "the frozen part is exactly MotionBERT-Lite"
    );
}

#[test]
fn sta_tfm_gpu_forward_equals_cpu_forward() {
    let _serial = common::serial();
    let Some(gpu) = common::gpu() else { return };
    let x = rand_vec(1, 2 * 4 * 9 * 51, -1.0, 1.0);
    let mask: Vec<f32> = (0..2 * 4 * 9)
        .map(|i| if i % 7 == 3 { 0.0 } else { 1.0 })
        .collect();
    let cpu = LoadedModel::init("sta-tfm", "tiny", &Device::Cpu, 5).unwrap();
    let gpum = LoadedModel::init("sta-tfm", "tiny", &gpu, 5).unwrap();
    let (a, b) = (
        sta_forward(&cpu, &Device::Cpu, &x, &mask),
        sta_forward(&gpum, &gpu, &x, &mask),
    );
    // f32 on both sides through ~60 ops; outputs are O(0.1).
    assert!(max_diff(&a, &b) < 2e-5, "max diff {}", max_diff(&a, &b));
}

#[test]
fn mpl_gpu_forward_equals_cpu_forward() {
    let _serial = common::serial();
    let Some(gpu) = common::gpu() else { return };
    let x = rand_vec(2, 3 * 4 * 51, -1.0, 1.0);
    let cpu = LoadedModel::init("mpl", "tiny", &Device::Cpu, 6).unwrap();
    let gpum = LoadedModel::init("mpl", "tiny", &gpu, 6).unwrap();
    let mask = [1.0, 1.0, 0.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.0, 1.0, 1.0, 1.0];
    let (a, b) = (
        mpl_forward(&cpu, &Device::Cpu, &x, Some(&mask)),
        mpl_forward(&gpum, &gpu, &x, Some(&mask)),
    );
    assert!(max_diff(&a, &b) < 2e-5, "max diff {}", max_diff(&a, &b));
}

#[test]
fn masked_view_data_does_not_leak() {
    let _serial = common::serial();
    for dev in devices() {
        let m = LoadedModel::init("sta-tfm", "tiny", &dev, 7).unwrap();
        let x = rand_vec(3, 2 * 4 * 9 * 51, -1.0, 1.0);
        // View 2 of sample 0 is missing throughout; view 0 of sample 1 flickers off in frames 2..5.
        let mut mask = vec![1.0f32; 2 * 4 * 9];
        for t in 0..9 {
            mask[2 * 9 + t] = 0.0;
        }
        for t in 2..5 {
            mask[(4) * 9 + t] = 0.0;
        }
        let mut x2 = x.clone();
        let noise = rand_vec(4, x.len(), -5.0, 5.0);
        for (i, v) in x2.iter_mut().enumerate() {
            let (b, rest) = (i / (4 * 9 * 51), i % (4 * 9 * 51));
            let (vi, t) = (rest / (9 * 51), (rest / 51) % 9);
            if mask[(b * 4 + vi) * 9 + t] == 0.0 {
                *v = noise[i];
            }
        }
        let (a, b) = (
            sta_forward(&m, &dev, &x, &mask),
            sta_forward(&m, &dev, &x2, &mask),
        );
        // The backbone runs per view and frames mix only within a view, so a
        // masked view's data reaches nothing but its own (masked) tokens.
        // A flickered frame changes that view's other frames through temporal
        // attention, but those tokens are still valid inputs, so compare only
        // sample 0 (a whole view missing) exactly, and sample 1 for finiteness.
        let per = 9 * 17 * 3;
        assert_eq!(
            &a[..per],
            &b[..per],
            "{}: masked view leaked into the output",
            dev.name()
        );
        assert!(b.iter().all(|v| v.is_finite()));
    }
}

#[test]
fn fewer_cameras_than_slots_work() {
    let m = LoadedModel::init("sta-tfm", "tiny", &Device::Cpu, 8).unwrap();
    let x = rand_vec(5, 2 * 4 * 9 * 51, -1.0, 1.0);
    for valid in 1..=4usize {
        let mask: Vec<f32> = (0..2 * 4 * 9)
            .map(|i| if (i / 9) % 4 < valid { 1.0 } else { 0.0 })
            .collect();
        let y = sta_forward(&m, &Device::Cpu, &x, &mask);
        assert!(y.iter().all(|v| v.is_finite()), "{valid} cameras");
    }
    // No valid view at all: defined output (the head applied to the bias), no NaN.
    let y = sta_forward(&m, &Device::Cpu, &x, &vec![0.0; 72]);
    assert!(y.iter().all(|v| v.is_finite()));
}

/// One run of [`chunked_and_whole`]: output, fusion gradient, backbone gradient.
type OutAndGrads = (Vec<f32>, Vec<f32>, Option<Vec<f32>>);

/// The tiny model on B = 5 (20 sequences of 9 frames, 153 tokens each: the
/// frozen backbone runs in a chunk of 16 sequences and one of 4) against the
/// backbone recorded whole through `forward_from_rep`; L = <w, output>,
/// backpropagated. Returns the output, and the gradients of a fusion weight
/// and of a backbone weight (None when it gets none).
fn chunked_and_whole(m: &LoadedModel) -> [OutAndGrads; 2] {
    let (b, v, t) = (5usize, 4usize, 9usize);
    let x = f32s(&rand_vec(11, b * v * t * 51, -1.0, 1.0));
    let mask: Vec<f32> = (0..b * v * t)
        .map(|i| if i % 6 == 1 { 0.0 } else { 1.0 })
        .collect();
    let w = Tensor::from_vec(
        &Device::Cpu,
        &[b, t, 17, 3],
        f32s(&rand_vec(12, b * t * 51, -1.0, 1.0)),
    )
    .unwrap();
    let s = sta(m);
    [true, false].map(|chunked| {
        let mut tape = Tape::new();
        let mut f = Fwd::new(&mut tape, &m.store);
        let xv = f.tape.leaf(
            Tensor::from_vec(&Device::Cpu, &[b, v, t, 17, 3], x.clone()).unwrap(),
            false,
        );
        let y = if chunked {
            s.forward(&mut f, xv, &mask).unwrap()
        } else {
            let xs = f.tape.reshape(xv, &[b * v, t, 17, 3]).unwrap();
            let rep = s.backbone.representation(&mut f, xs).unwrap();
            s.forward_from_rep(&mut f, rep, &mask, b).unwrap()
        };
        let out = f.tape.value(y).to_vec().unwrap();
        let vars = f.param_vars().to_vec();
        let grads = tape.backward_with(&[(y, w.clone())]).unwrap();
        let grad = |name: &str| {
            let id = m.store.id(name).unwrap();
            grads.get(vars[id.0]).map(|g| g.to_vec().unwrap())
        };
        (
            out,
            grad("fusion.0.attn.qkv.weight").expect("fusion gradient"),
            grad("backbone.blocks_st.0.attn_t.qkv.weight"),
        )
    })
}

#[test]
fn a_frozen_backbone_in_chunks_computes_what_the_whole_graph_does() {
    let mut m = LoadedModel::init("sta-tfm", "tiny", &Device::Cpu, 10).unwrap();
    // Every op of the backbone works per sequence, and each chunk's products
    // are the same row-wise products, so the values agree exactly.
    let [chunked, whole] = chunked_and_whole(&m);
    assert_eq!(chunked.0, whole.0, "outputs differ");
    assert_eq!(chunked.1, whole.1, "fusion gradients differ");
    assert!(
        chunked.2.is_none() && whole.2.is_none(),
        "a frozen backbone got a gradient"
    );
    // A store that trains the backbone although the config says frozen (as the
    // finite-difference test sets it): the gradient must still reach it.
    m.store.set_requires_grad("", true);
    let [chunked, whole] = chunked_and_whole(&m);
    assert_eq!(chunked.0, whole.0, "outputs differ");
    let (gc, gw) = (chunked.2.expect("backbone gradient"), whole.2.unwrap());
    assert_eq!(gc, gw, "backbone gradients differ");
}

#[test]
fn sta_tfm_gradients_match_finite_differences() {
    // L = <w, model(x)>; central differences on the f32 CPU forward with h = 1e-2
    // (f32 rounding of L ~ 1e-7 / h = 1e-5; truncation O(h^2)); sampled parameters.
    let mut m = LoadedModel::init("sta-tfm", "tiny", &Device::Cpu, 9).unwrap();
    m.store.set_requires_grad("", true); // check the backbone too
    let x = rand_vec(6, 2 * 4 * 9 * 51, -1.0, 1.0);
    let mask: Vec<f32> = (0..72)
        .map(|i| if i % 5 == 0 { 0.0 } else { 1.0 })
        .collect();
    let w = rand_vec(7, 2 * 9 * 51, -1.0, 1.0);
    let loss = |m: &LoadedModel| -> f64 {
        sta_forward(m, &Device::Cpu, &x, &mask)
            .iter()
            .zip(&w)
            .map(|(a, b)| *a as f64 * b)
            .sum()
    };
    let mut tape = Tape::new();
    let mut f = Fwd::new(&mut tape, &m.store);
    let xv = f.tape.leaf(
        Tensor::from_vec(&Device::Cpu, &[2, 4, 9, 17, 3], f32s(&x)).unwrap(),
        false,
    );
    let y = sta(&m).forward(&mut f, xv, &mask).unwrap();
    let vars = f.param_vars().to_vec();
    let seed = Tensor::from_vec(&Device::Cpu, &[2, 9, 17, 3], f32s(&w)).unwrap();
    let grads = tape.backward_with(&[(y, seed)]).unwrap();
    let names = [
        "backbone.joints_embed.weight",
        "backbone.blocks_st.0.attn_t.qkv.weight",
        "backbone.ts_attn.0.weight",
        "bottleneck.weight",
        "view_embed",
        "fusion.0.attn.qkv.weight",
        "fusion.0.mlp.fc1.bias",
        "norm.weight",
        "weighted_mean.weight",
        "head.fc2.weight",
    ];
    check_fd(
        &mut m,
        &grads,
        &vars,
        &names,
        1e-2,
        |n| [0, n / 3, n - 1],
        &loss,
    );
}

/// Central differences of `loss` at three coordinates (`at(len)`) of each named parameter,
/// against the tape's gradients: |fd - analytic| <= 2e-3 + 2e-2 |fd|.
fn check_fd(
    m: &mut LoadedModel,
    grads: &sta_tfm::autograd::Grads,
    vars: &[sta_tfm::autograd::Var],
    names: &[&str],
    h: f32,
    at: fn(usize) -> [usize; 3],
    loss: &dyn Fn(&LoadedModel) -> f64,
) {
    for &name in names {
        let id = m.store.id(name).unwrap_or_else(|| panic!("{name}"));
        let g = grads.get(vars[id.0]).unwrap().to_vec().unwrap();
        let base = m.store.get(id).value.to_vec().unwrap();
        let shape = m.store.get(id).value.shape().to_vec();
        for i in at(g.len()) {
            let set = |m: &mut LoadedModel, v: f32| {
                let mut d = base.clone();
                d[i] = v;
                m.store.get_mut(id).value = Tensor::from_vec(&Device::Cpu, &shape, d).unwrap();
            };
            set(m, base[i] + h);
            let lp = loss(m);
            set(m, base[i] - h);
            let lm = loss(m);
            set(m, base[i]);
            let fd = (lp - lm) / (2.0 * h as f64);
            let an = g[i] as f64;
            assert!(
                (fd - an).abs() <= 2e-3 + 2e-2 * fd.abs(),
                "{name}[{i}]: analytic {an:.6e}, finite difference {fd:.6e}"
            );
        }
    }
}

#[test]
fn mpl_gradients_match_finite_differences() {
    // As for STA-TFM: L = <w, mpl(x)>, central differences on the f32 forward.
    let mut m = LoadedModel::init("mpl", "tiny", &Device::Cpu, 10).unwrap();
    let x = rand_vec(8, 3 * 4 * 51, -1.0, 1.0);
    let w = rand_vec(9, 3 * 51, -1.0, 1.0);
    let mask = [1.0, 1.0, 0.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.0, 1.0, 1.0];
    let loss = |m: &LoadedModel| -> f64 {
        mpl_forward(m, &Device::Cpu, &x, Some(&mask))
            .iter()
            .zip(&w)
            .map(|(a, b)| *a as f64 * b)
            .sum()
    };
    let mut tape = Tape::new();
    let mut f = Fwd::new(&mut tape, &m.store);
    let xv = f.tape.leaf(
        Tensor::from_vec(&Device::Cpu, &[3, 4, 17, 3], f32s(&x)).unwrap(),
        false,
    );
    let y = mpl(&m).forward(&mut f, xv, Some(&mask)).unwrap();
    let vars = f.param_vars().to_vec();
    let seed = Tensor::from_vec(&Device::Cpu, &[3, 17, 3], f32s(&w)).unwrap();
    let grads = tape.backward_with(&[(y, seed)]).unwrap();
    let names = [
        "Spatial_patch_to_embedding.0.weight",
        "Spatial_blocks.1.0.attn.qkv.weight",
        "Spatial_norm.weight",
        "pos_3d_embed",
        "blocks.0.mlp.fc2.weight",
        "View_norm.bias",
        "weighted_mean.weight",
        "head.1.weight",
    ];
    // MPL's tiny widths (8 channels per LayerNorm) make it strongly curved: h = 1e-2 leaves a
    // 3-4% truncation error on the largest gradients, h = 1e-3 does not (f32 rounding of L,
    // ~1e-5, over 2h stays below the 2e-3 absolute allowance).
    check_fd(
        &mut m,
        &grads,
        &vars,
        &names,
        1e-3,
        |n| [0, n / 2, n - 1],
        &loss,
    );
}

fn overfit(arch: &str, dev: &Device) -> (f32, f32) {
    let mut m = LoadedModel::init(arch, "tiny", dev, 11).unwrap();
    m.store.set_requires_grad("", true);
    let mut opt = AdamW::new(
        AdamWConfig {
            lr: 1e-2,
            weight_decay: 0.0,
            max_grad_norm: Some(1.0),
            ..Default::default()
        },
        &m.store,
    );
    let (first, mut last) = (f32::NAN, f32::NAN);
    let mut first = first;
    let steps = 300;
    for step in 0..steps {
        let mut tape = Tape::new();
        let mut f = Fwd::new(&mut tape, &m.store);
        let loss = if arch == "sta-tfm" {
            let x = f.tape.leaf(
                Tensor::from_vec(
                    dev,
                    &[1, 4, 9, 17, 3],
                    f32s(&rand_vec(12, 4 * 9 * 51, -1.0, 1.0)),
                )
                .unwrap(),
                false,
            );
            let y = sta(&m).forward(&mut f, x, &[1.0; 36]).unwrap();
            let tg = f.tape.leaf(
                Tensor::from_vec(dev, &[1, 9, 17, 3], f32s(&rand_vec(13, 9 * 51, -0.5, 0.5)))
                    .unwrap(),
                false,
            );
            f.tape.mpjpe(y, tg, None).unwrap()
        } else {
            let x = f.tape.leaf(
                Tensor::from_vec(
                    dev,
                    &[3, 4, 17, 3],
                    f32s(&rand_vec(14, 3 * 4 * 51, -1.0, 1.0)),
                )
                .unwrap(),
                false,
            );
            let y = mpl(&m).forward(&mut f, x, None).unwrap();
            let y = f.tape.reshape(y, &[3, 1, 17, 3]).unwrap();
            let tg = f.tape.leaf(
                Tensor::from_vec(dev, &[3, 1, 17, 3], f32s(&rand_vec(15, 3 * 51, -0.5, 0.5)))
                    .unwrap(),
                false,
            );
            f.tape.mpjpe(y, tg, None).unwrap()
        };
        let vars = f.param_vars().to_vec();
        let grads = tape.backward(loss).unwrap();
        if step == 0 || step == steps - 1 {
            let l = tape.value(loss).to_vec().unwrap()[0];
            if step == 0 {
                first = l
            } else {
                last = l
            }
        }
        opt.step(&mut m.store, &vars, &grads).unwrap();
    }
    (first, last)
}

#[test]
fn tiny_models_overfit_one_batch_on_every_device() {
    let _serial = common::serial();
    for dev in devices() {
        for arch in ["sta-tfm", "mpl"] {
            let (first, last) = overfit(arch, &dev);
            eprintln!("{arch} on {}: loss {first:.4} -> {last:.4}", dev.name());
            assert!(
                last * 10.0 <= first,
                "{arch} on {}: loss fell only from {first} to {last}",
                dev.name()
            );
        }
    }
}

#[test]
fn weights_round_trip_through_a_file() {
    let dir = tempdir();
    for arch in ["sta-tfm", "mpl", "dstformer"] {
        let m = LoadedModel::init(arch, "tiny", &Device::Cpu, 21).unwrap();
        let path = dir.join(format!("{arch}.safetensors"));
        m.save(&path, &HashMap::new()).unwrap();
        let back = LoadedModel::load(&path, &Device::Cpu).unwrap();
        assert_eq!(back.arch(), arch);
        assert_eq!(back.store.counts(), m.store.counts());
        for ((_, a), (_, b)) in m.store.iter().zip(back.store.iter()) {
            assert_eq!(a.name, b.name);
            assert_eq!(
                a.value.to_vec().unwrap(),
                b.value.to_vec().unwrap(),
                "{}",
                a.name
            );
            assert_eq!(a.requires_grad, b.requires_grad, "{}", a.name);
        }
    }
}

fn tempdir() -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!(
        "sta-tfm-test-{}-{:?}",
        std::process::id(),
        std::thread::current().id()
    ));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn loading_errors_say_what_is_wrong() {
    use sta_tfm::io::tensors;
    let dir = tempdir();
    let m = LoadedModel::init("mpl", "tiny", &Device::Cpu, 22).unwrap();
    let mut tensors = m.store.export().unwrap();
    let meta = m.metadata();
    let write = |name: &str, ts: &[(String, Vec<usize>, Vec<f32>)]| {
        let p = dir.join(name);
        let refs: Vec<(String, Vec<usize>, &[f32])> = ts
            .iter()
            .map(|(n, s, d)| (n.clone(), s.clone(), d.as_slice()))
            .collect();
        tensors::write(&p, &refs, &meta).unwrap();
        p
    };
    let load_err =
        |p: &std::path::Path| LoadedModel::load(p, &Device::Cpu).unwrap_err().to_string();
    // Missing key.
    let removed = tensors.remove(3);
    let e = load_err(&write("missing.safetensors", &tensors));
    assert!(e.contains("missing") && e.contains(&removed.0), "{e}");
    // Extra key, and a `module.` prefix is accepted.
    tensors.insert(3, removed);
    let mut extra: Vec<_> = tensors
        .iter()
        .map(|(n, s, d)| (format!("module.{n}"), s.clone(), d.clone()))
        .collect();
    assert!(LoadedModel::load(&write("prefixed.safetensors", &extra), &Device::Cpu).is_ok());
    extra.push(("module.not_a_param".into(), vec![2], vec![0.0, 1.0]));
    let e = load_err(&write("extra.safetensors", &extra));
    assert!(e.contains("unexpected") && e.contains("not_a_param"), "{e}");
    // Wrong shape.
    let mut wrong = tensors.clone();
    wrong[0].1 = vec![wrong[0].2.len(), 1];
    let e = load_err(&write("shape.safetensors", &wrong));
    assert!(
        e.contains("wrong shape") && e.contains(&wrong[0].0) && e.contains("expected"),
        "{e}"
    );
    // Wrong dtype: an I32 tensor.
    let p = dir.join("dtype.safetensors");
    let bytes = safetensors::serialize(
        [(
            "x".to_string(),
            safetensors::tensor::TensorView::new(safetensors::Dtype::I32, vec![2], &[0u8; 8])
                .unwrap(),
        )],
        Some(meta.clone()),
    )
    .unwrap();
    std::fs::write(&p, bytes).unwrap();
    let e = load_err(&p);
    assert!(
        e.contains("dtype") && e.contains("I32") && e.contains("dtype.safetensors"),
        "{e}"
    );
    // Truncated file.
    let good = write("good.safetensors", &tensors);
    let bytes = std::fs::read(&good).unwrap();
    let p = dir.join("truncated.safetensors");
    std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
    let e = load_err(&p);
    assert!(
        e.contains("truncated.safetensors") && e.contains("truncated or corrupt"),
        "{e}"
    );
    // Empty file, no arch.
    std::fs::write(dir.join("empty.safetensors"), b"").unwrap();
    let e = load_err(&dir.join("empty.safetensors"));
    assert!(e.contains("0 bytes"), "{e}");
    let mut no_arch = meta.clone();
    no_arch.remove("arch");
    let refs: Vec<(String, Vec<usize>, &[f32])> = tensors
        .iter()
        .map(|(n, s, d)| (n.clone(), s.clone(), d.as_slice()))
        .collect();
    tensors::write(&dir.join("noarch.safetensors"), &refs, &no_arch).unwrap();
    assert!(load_err(&dir.join("noarch.safetensors")).contains("arch"));
}

#[test]
fn presets_exist_and_are_consistent() {
    for p in ["paper", "small", "tiny"] {
        let c = StaTfmConfig::preset(p).unwrap();
        assert_eq!(c.token_dim() % c.fusion_heads, 0, "{p}");
    }
    assert!(StaTfmConfig::preset("huge").is_err());
}

#[test]
fn every_registered_model_predicts_from_the_common_input() {
    use sta_tfm::model::{Input, Kind, MODELS};
    for reg in MODELS {
        let m = LoadedModel::init(reg.arch, "tiny", &Device::Cpu, 3).unwrap();
        assert_eq!(m.arch(), reg.arch);
        assert!(reg.presets.contains(&"tiny"), "{}", reg.arch);
        let (n, t) = (2, 9);
        let v = m.kind().views().unwrap_or(3);
        let input = Input {
            n,
            views: v,
            frames: t,
            x: f32s(&rand_vec(30, n * v * t * 51, -1.0, 1.0)),
            mask: vec![1.0; n * v * t],
        };
        let mut tape = Tape::new();
        let mut f = Fwd::new(&mut tape, &m.store);
        let y = m.model.predict(&mut f, &input, &Device::Cpu).unwrap();
        // Multi-view models give one pose sequence per window; a monocular one lifts each view.
        let rows = match m.kind() {
            Kind::Monocular => n * v,
            Kind::MultiViewFrame { .. } | Kind::MultiViewWindow { .. } => n,
        };
        assert_eq!(f.tape.value(y).shape(), [rows, t, 17, 3], "{}", reg.arch);
        assert!(f
            .tape
            .value(y)
            .to_vec()
            .unwrap()
            .iter()
            .all(|x| x.is_finite()));
    }
}

/// The weights metadata, each of which panicked (division by zero,
/// capacity overflow), aborted allocating 4.6e18 bytes or was OOM-killed at
/// 23 GB, because the model was built from the metadata before any tensor
/// shape was checked: each is now a clear error naming the file and the key,
/// before any parameter is allocated. The test binary's heap is not capped;
/// an allocation of the sizes asked for here would abort the process.
#[test]
fn weights_metadata_sizes_are_checked_before_anything_is_allocated() {
    use sta_tfm::io::tensors::TensorFile;
    let path = std::path::Path::new("bad-meta.safetensors");
    /// (arch, metadata entries replaced, what the error must say)
    type Case<'a> = (&'a str, &'a [(&'a str, &'a str)], &'a str);
    let cases: &[Case] = &[
        ("mpl", &[("heads", "0")], "heads = 0"),
        ("mpl", &[("dim", "1000000000")], "dim = 1000000000"),
        ("mpl", &[("mlp_ratio", "1e300")], "mlp_ratio"),
        (
            "mpl",
            &[("num_joints", "18446744073709551615")],
            "num_joints",
        ),
        ("mpl", &[("views", "100000")], "views = 100000"),
        ("mpl", &[("depth", "1000000000")], "depth = 1000000000"),
        ("mpl", &[("depth", "1e9")], "not a number"),
        ("mpl", &[("heads", "3")], "divides dim = 8"),
        ("mpl", &[("ln_eps", "NaN")], "ln_eps"),
        (
            "dstformer",
            &[("dim_feat", "4611686018427387904")],
            "dim_feat",
        ),
        ("dstformer", &[("maxlen", "4611686018427387904")], "maxlen"),
        ("dstformer", &[("num_heads", "0")], "num_heads = 0"),
        ("dstformer", &[("mlp_ratio", "inf")], "mlp_ratio"),
        ("dstformer", &[("depth", "1000000000")], "depth"),
        (
            "sta-tfm",
            &[("bottleneck", "4611686018427387904")],
            "bottleneck",
        ),
        (
            "sta-tfm",
            &[("fusion_depth", "100000")],
            "fusion_depth = 100000",
        ),
        ("sta-tfm", &[("views", "100000")], "views = 100000"),
        ("sta-tfm", &[("fusion_heads", "0")], "fusion_heads = 0"),
        (
            "sta-tfm",
            &[("backbone.num_heads", "0")],
            "backbone.num_heads = 0",
        ),
        (
            "sta-tfm",
            &[("backbone.num_joints", "100000")],
            "backbone.num_joints",
        ),
        // Each size within its limit, the whole far over the parameter cap.
        (
            "dstformer",
            &[("dim_feat", "16384"), ("depth", "64"), ("num_heads", "8")],
            "more than the cap",
        ),
    ];
    for (arch, entries, want) in cases {
        let m = LoadedModel::init(arch, "tiny", &Device::Cpu, 1).unwrap();
        let mut file = TensorFile {
            metadata: m.metadata(),
            ..Default::default()
        };
        for (n, s, d) in m.store.export().unwrap() {
            file.tensors
                .insert(n, sta_tfm::io::tensors::RawTensor { shape: s, data: d });
        }
        for (k, v) in *entries {
            file.metadata.insert(k.to_string(), v.to_string());
        }
        let e = LoadedModel::from_file(&file, path, &Device::Cpu)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("bad-meta.safetensors") && e.contains("metadata") && e.contains(want),
            "{arch} {entries:?}: {e}"
        );
    }
    // A config within the limits whose tensors in the file do not fit it: the
    // mismatch is reported before the parameters are allocated.
    let m = LoadedModel::init("dstformer", "tiny", &Device::Cpu, 1).unwrap();
    let mut file = TensorFile {
        metadata: m.metadata(),
        ..Default::default()
    };
    for (n, s, d) in m.store.export().unwrap() {
        file.tensors
            .insert(n, sta_tfm::io::tensors::RawTensor { shape: s, data: d });
    }
    file.metadata.insert("maxlen".into(), "10000".into());
    let e = LoadedModel::from_file(&file, path, &Device::Cpu)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("temp_embed")
            && e.contains("[1, 10000, 1, 16]")
            && e.contains("[1, 243, 1, 16]"),
        "{e}"
    );
}

/// Each config field is one metadata entry under its name (a nested config's
/// under `name.`), written as Rust prints the value: the config read from the
/// shipped model gives back the file's config entries byte for byte, the
/// MotionBERT fixture's sizes likewise, and every preset reads back as itself.
#[test]
fn config_metadata_is_written_as_the_weights_files_hold_it() {
    use sta_tfm::io::tensors;
    use sta_tfm::model::{DstformerConfig, ModelConfig, MplConfig};
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    // The default model (shared view slots: one entry more)
    // and the paper-rig model, written before those options.
    for (file, entries) in [
        ("weights/sta-tfm-small.safetensors", 22),
        ("weights/sta-tfm-small-paper-rig.safetensors", 21),
    ] {
        let shipped = tensors::read(&root.join(file)).unwrap();
        let written = StaTfmConfig::from_metadata(&shipped.metadata)
            .unwrap()
            .to_metadata();
        assert_eq!(written.len(), entries, "{file}: {written:?}");
        for (k, v) in &written {
            assert_eq!(shipped.metadata.get(k), Some(v), "{file}: {k}");
        }
    }
    let fixture =
        tensors::read(&root.join("tests/fixtures/dstformer_small_weights.safetensors")).unwrap();
    let written = DstformerConfig::from_metadata(&fixture.metadata)
        .unwrap()
        .to_metadata();
    let mut shared = 0;
    for (k, v) in &fixture.metadata {
        if let Some(w) = written.get(k) {
            assert_eq!(w, v, "{k}");
            shared += 1;
        }
    }
    assert_eq!(shared, fixture.metadata.len(), "{:?}", fixture.metadata);
    fn round_trip<C: ModelConfig + PartialEq + std::fmt::Debug>() {
        for p in C::PRESETS {
            let c = C::preset(p).unwrap();
            assert_eq!(C::from_metadata(&c.to_metadata()).unwrap(), c, "{p}");
        }
    }
    round_trip::<DstformerConfig>();
    round_trip::<StaTfmConfig>();
    round_trip::<MplConfig>();
}

/// `train --backbone` takes a DSTformer file or an STA-TFM model: from an STA-TFM,
/// every `backbone.*` tensor is copied and nothing else (the fusion stays as the
/// new model's own initialisation); any other arch is refused, naming it.
#[test]
fn an_sta_tfm_model_gives_its_backbone() {
    let dev = Device::Cpu;
    let donor = LoadedModel::init("sta-tfm", "tiny", &dev, 1).unwrap();
    let fresh = LoadedModel::init("sta-tfm", "tiny", &dev, 2).unwrap();
    let (_, store) = fresh
        .model
        .with_backbone(&*donor.model, &donor.store, &dev, 2)
        .unwrap()
        .expect("sta-tfm has a backbone");
    let values = |s: &sta_tfm::nn::params::ParamStore| -> HashMap<String, Vec<f32>> {
        s.iter()
            .map(|(_, p)| (p.name.clone(), p.value.to_vec().unwrap()))
            .collect()
    };
    let (got, from, own) = (values(&store), values(&donor.store), values(&fresh.store));
    assert_eq!(got.len(), own.len());
    let (mut taken, mut kept) = (0, 0);
    for (name, v) in &got {
        if name.starts_with("backbone.") {
            assert_eq!(v, &from[name], "{name}: not the donor's");
            taken += 1;
        } else {
            assert_eq!(v, &own[name], "{name}: not the new model's own");
            // Seeds 1 and 2 initialise differently, so the check above can fail.
            if v.iter().any(|x| *x != 0.0 && *x != 1.0) {
                assert_ne!(v, &from[name], "{name}: the donor's fusion was copied");
            }
            kept += 1;
        }
    }
    assert!(
        taken > 0 && kept > 0,
        "{taken} backbone tensors, {kept} others"
    );
    let m = LoadedModel::init("mpl", "tiny", &dev, 0).unwrap();
    let Err(e) = fresh.model.with_backbone(&*m.model, &m.store, &dev, 2) else {
        panic!("an mpl model has no backbone to give");
    };
    let e = e.to_string();
    assert!(e.contains("mpl") && e.contains("dstformer"), "{e}");
}
