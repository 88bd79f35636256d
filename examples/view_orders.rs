//! How much a model depends on the order its views are listed in: the bundled
//! sample lifted with its four cameras in each of their 24 orders, each result
//! against calibrated triangulation of the same 2D (as `compare-triangulation`:
//! median over frames of the per-joint error after similarity alignment).
//!
//!     cargo run --release --example view_orders [-- WEIGHTS]
//!
//! Prints the median error per order and their spread (largest over smallest,
//! and the largest relative to the given order's). Default weights: the
//! shipped model ($STA_TFM_WEIGHTS overrides), run as `lift` runs it (test-time flip).

use sta_tfm::infer::compare::{compare, read_calibration};
use sta_tfm::infer::source::{read_view, Options};
use sta_tfm::infer::Model;
use sta_tfm::Device;
use std::path::PathBuf;

/// Every permutation of 0..n, the identity first.
fn permutations(n: usize) -> Vec<Vec<usize>> {
    if n == 0 {
        return vec![vec![]];
    }
    let mut out = Vec::new();
    for p in permutations(n - 1) {
        for k in (0..=p.len()).rev() {
            let mut q = p.clone();
            q.insert(k, n - 1);
            out.push(q);
        }
    }
    out
}

fn main() -> anyhow::Result<()> {
    let (device, _) = Device::default_compute_device();
    let model = match std::env::args().nth(1) {
        Some(w) => Model::load(&PathBuf::from(w), &device)?,
        None => Model::load_default(&device)?,
    };
    let data =
        sta_tfm::infer::demo_data().ok_or_else(|| anyhow::anyhow!("bundled sample missing"))?;
    let views: Vec<Vec<_>> = (1..=4)
        .map(|i| {
            read_view(&data.join(format!("cam0{i}_json")), &Options::default()).map(|v| v.frames)
        })
        .collect::<Result<_, _>>()?;
    let cams = read_calibration(&data.join("Calib.toml"))?;
    let mut rows = Vec::new();
    for p in permutations(views.len()) {
        let ordered: Vec<_> = p.iter().map(|&v| views[v].clone()).collect();
        let lifted = model.lift(&ordered)?;
        let c = compare(&cams, &views, &lifted.poses);
        println!(
            "order {:?}: median {:.1} mm, mean {:.1} mm",
            p.iter().map(|v| v + 1).collect::<Vec<_>>(),
            c.aligned_diff_mm_median,
            c.aligned_diff_mm_mean
        );
        rows.push(c.aligned_diff_mm_median);
    }
    let lo = rows.iter().copied().fold(f64::MAX, f64::min);
    let hi = rows.iter().copied().fold(f64::MIN, f64::max);
    println!(
        "{} orders: median error {lo:.1} to {hi:.1} mm (largest / smallest {:.2}; largest / given order {:.2})",
        rows.len(),
        hi / lo,
        hi / rows[0]
    );
    Ok(())
}
