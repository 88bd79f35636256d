//! DSTformer parity with MotionBERT's own code (fixtures made by running it),
//! forward and backward, on the CPU backend and on the GPU; preset layouts
//! against the released checkpoints' key lists.

mod common;

use sta_tfm::autograd::Tape;
use sta_tfm::io::tensors;
use sta_tfm::model::{Dstformer, DstformerConfig, ModelConfig};
use sta_tfm::nn::{Builder, Fwd, ParamStore};
use sta_tfm::{Device, Tensor};
use std::path::Path;

fn fixture(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

fn load(dev: &Device) -> (Dstformer, ParamStore) {
    let path = fixture("dstformer_small_weights.safetensors");
    let file = tensors::read(&path).unwrap();
    let cfg = <DstformerConfig as ModelConfig>::from_metadata(&file.metadata).unwrap();
    assert_eq!(
        (cfg.dim_feat, cfg.dim_rep, cfg.depth, cfg.num_heads),
        (64, 128, 2, 4)
    );
    let mut store = ParamStore::new();
    let model = Dstformer::new(&mut Builder::for_loading(&mut store, dev), "", &cfg).unwrap();
    store.load(&file, &path).unwrap();
    (model, store)
}

fn max_abs_diff(a: &[f32], b: &[f32]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (*x as f64 - *y as f64).abs())
        .fold(0.0, f64::max)
}

fn devices() -> Vec<Device> {
    let mut d = vec![Device::Cpu];
    d.extend(common::gpu());
    d
}

#[test]
fn forward_matches_motionbert() {
    let _serial = common::serial();
    let io = tensors::read(&fixture("dstformer_small_io.safetensors")).unwrap();
    for dev in devices() {
        let (model, store) = load(&dev);
        let input = &io.tensors["input"];
        let mut tape = Tape::new();
        let mut f = Fwd::new(&mut tape, &store);
        let x = f.tape.leaf(
            Tensor::from_vec(&dev, &input.shape, input.data.clone()).unwrap(),
            false,
        );
        let out = model.forward(&mut f, x).unwrap();
        let rep = f.tape.value(out.rep).to_vec().unwrap();
        let o = f.tape.value(out.out).to_vec().unwrap();
        let (er, eo) = (
            max_abs_diff(&rep, &io.tensors["rep"].data),
            max_abs_diff(&o, &io.tensors["out"].data),
        );
        eprintln!(
            "{}: max |rep - torch| = {er:.2e}, max |out - torch| = {eo:.2e}",
            dev.name()
        );
        // The bound: max abs error below 1e-4 (f32 through 2 x 2 blocks).
        assert!(
            er < 1e-4 && eo < 1e-4,
            "{}: rep err {er:.3e}, out err {eo:.3e}",
            dev.name()
        );
    }
}

#[test]
fn backward_matches_pytorch_autograd() {
    let _serial = common::serial();
    let io = tensors::read(&fixture("dstformer_small_io.safetensors")).unwrap();
    let gr = tensors::read(&fixture("dstformer_small_grads.safetensors")).unwrap();
    for dev in devices() {
        let (model, store) = load(&dev);
        let input = &io.tensors["input"];
        let mut tape = Tape::new();
        let mut f = Fwd::new(&mut tape, &store);
        let x = f.tape.leaf(
            Tensor::from_vec(&dev, &input.shape, input.data.clone()).unwrap(),
            true,
        );
        let out = model.forward(&mut f, x).unwrap();
        let vars = f.param_vars().to_vec();
        let seed = |n: &str| {
            Tensor::from_vec(&dev, &gr.tensors[n].shape, gr.tensors[n].data.clone()).unwrap()
        };
        let grads = tape
            .backward_with(&[(out.out, seed("dout")), (out.rep, seed("drep"))])
            .unwrap();
        let mut checked = 0;
        let mut worst = (0.0f64, String::new());
        let mut check = |name: &str, got: &[f32], want: &[f32]| {
            // Relative to the tensor's largest gradient: 1e-4 (f32 accumulation through the
            // whole network; PyTorch's own CPU kernels sum in different orders), plus 1e-3
            // relative per element.
            let scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs() as f64));
            let bad = got
                .iter()
                .zip(want)
                .filter(|(g, w)| {
                    ((**g - **w).abs() as f64) > 1e-4 * scale + 1e-3 * (w.abs() as f64)
                })
                .count();
            let err = max_abs_diff(got, want) / scale.max(1e-30);
            if err > worst.0 {
                worst = (err, name.to_string());
            }
            assert_eq!(
                bad,
                0,
                "{} on {}: {bad} of {} elements off; max err / max |grad| = {err:.3e}",
                name,
                dev.name(),
                want.len()
            );
            checked += 1;
        };
        check(
            "input",
            &grads.get(x).unwrap().to_vec().unwrap(),
            &gr.tensors["grad.input"].data,
        );
        for (id, p) in store.iter() {
            let want = &gr.tensors[&format!("grad.{}", p.name)];
            check(
                &p.name,
                &grads.get(vars[id.0]).unwrap().to_vec().unwrap(),
                &want.data,
            );
        }
        eprintln!(
            "{}: {checked} gradients checked; worst max err / max |grad| = {:.2e} ({})",
            dev.name(),
            worst.0,
            worst.1
        );
        assert_eq!(checked, store.len() + 1);
    }
}

fn key_list(file: &str) -> (usize, Vec<(String, Vec<usize>)>) {
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(fixture(file)).unwrap()).unwrap();
    let mut keys: Vec<(String, Vec<usize>)> = v["keys"]
        .as_array()
        .unwrap()
        .iter()
        .map(|k| {
            (
                k[0].as_str()
                    .unwrap()
                    .trim_start_matches("module.")
                    .to_string(),
                k[1].as_array()
                    .unwrap()
                    .iter()
                    .map(|d| d.as_u64().unwrap() as usize)
                    .collect(),
            )
        })
        .collect();
    keys.sort();
    (v["params"].as_u64().unwrap() as usize, keys)
}

#[test]
fn presets_match_released_checkpoint_layouts() {
    for (cfg, file, count) in [
        (DstformerConfig::mb(), "mb_keys.json", 42_466_317),
        (DstformerConfig::mb_lite(), "mb_lite_keys.json", 16_001_549),
    ] {
        let mut store = ParamStore::new();
        Dstformer::new(
            &mut Builder::for_loading(&mut store, &Device::Cpu),
            "",
            &cfg,
        )
        .unwrap();
        let mut ours: Vec<(String, Vec<usize>)> = store
            .iter()
            .map(|(_, p)| (p.name.clone(), p.value.shape().to_vec()))
            .collect();
        ours.sort();
        let (params, keys) = key_list(file);
        assert_eq!(ours, keys, "{file}: names or shapes differ");
        assert_eq!(store.counts().0, count);
        assert_eq!(params, count);
    }
}

#[test]
fn interpolated_temporal_embedding_runs_and_differs_from_slicing() {
    let mut cfg = DstformerConfig::tiny();
    let mut outs = Vec::new();
    for mode in [
        sta_tfm::model::TemporalEmbedding::Slice,
        sta_tfm::model::TemporalEmbedding::Interpolate,
    ] {
        cfg.temporal_embedding = mode;
        let mut store = ParamStore::new();
        let m = Dstformer::new(&mut Builder::new(&mut store, &Device::Cpu, 3), "", &cfg).unwrap();
        let mut tape = Tape::new();
        let mut f = Fwd::new(&mut tape, &store);
        let x = f.tape.leaf(
            Tensor::from_vec(
                &Device::Cpu,
                &[1, 9, 17, 3],
                common::f32s(&common::rand_vec(1, 9 * 51, -1.0, 1.0)),
            )
            .unwrap(),
            false,
        );
        let o = m.forward(&mut f, x).unwrap();
        outs.push(f.tape.value(o.out).to_vec().unwrap());
    }
    assert!(max_abs_diff(&outs[0], &outs[1]) > 1e-6);
    // Interpolating maxlen rows to maxlen is the identity; to 1 row it is the mean of the middle pair.
    let w = sta_tfm::model::dstformer::interpolation_matrix(4, 4);
    assert_eq!(
        w,
        vec![1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1.]
    );
    assert_eq!(
        sta_tfm::model::dstformer::interpolation_matrix(4, 1),
        vec![0.0, 0.5, 0.5, 0.0]
    );
    // 4 -> 2: sources 0.5 and 2.5.
    assert_eq!(
        sta_tfm::model::dstformer::interpolation_matrix(4, 2),
        vec![0.5, 0.5, 0.0, 0.0, 0.0, 0.0, 0.5, 0.5]
    );
}
