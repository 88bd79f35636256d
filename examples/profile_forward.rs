//! Times STA-TFM forward passes (for profiling): `cargo run --release --example profile_forward -- small 16 cpu`.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use sta_tfm::autograd::Tape;
use sta_tfm::model::{LoadedModel, StaTfm};
use sta_tfm::nn::Fwd;
use sta_tfm::{Device, Tensor};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let preset = args.get(1).map(String::as_str).unwrap_or("small");
    let b: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(16);
    let dev = Device::from_choice(args.get(3).map(String::as_str).unwrap_or("cpu"))?;
    let m = LoadedModel::init("sta-tfm", preset, &dev, 0)?;
    let s = m
        .get::<StaTfm>()
        .ok_or_else(|| anyhow::anyhow!("not an sta-tfm model"))?;
    let n = b * 4 * 36 * 51;
    let x = Tensor::from_vec(
        &dev,
        &[b, 4, 36, 17, 3],
        (0..n)
            .map(|i| ((i * 7919) % 1000) as f32 / 500.0 - 1.0)
            .collect(),
    )?;
    let mask = vec![1.0f32; b * 4 * 36];
    for _ in 0..3 {
        let t0 = std::time::Instant::now();
        let mut tape = Tape::new();
        let mut f = Fwd::new(&mut tape, &m.store);
        let xv = f.tape.leaf(x.clone(), false);
        let y = s.forward(&mut f, xv, &mask)?;
        let v = f.tape.value(y).to_vec()?;
        println!(
            "{preset} B={b}: {:.1} ms ({} outputs, {} tape nodes)",
            t0.elapsed().as_secs_f64() * 1e3,
            v.len(),
            tape.len()
        );
    }
    Ok(())
}
