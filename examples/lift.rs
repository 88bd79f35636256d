//! Embedding sta-tfm: load a model once, feed per-view 2D keypoints, get 3D poses.
//!
//!     cargo run --release --example lift [-- WEIGHTS.safetensors]
//!
//! Uses the bundled 4-camera OpenPose sample and the shipped weights by default.

use sta_tfm::infer::source::{open_view, read_view, FrameSource, Options};
use sta_tfm::infer::{Model, Streaming};
use sta_tfm::Device;
use std::path::PathBuf;

fn main() -> anyhow::Result<()> {
    let weights = std::env::args()
        .nth(1)
        .map(PathBuf::from)
        .or_else(sta_tfm::model::default_weights)
        .ok_or_else(|| anyhow::anyhow!("pass a weights file (no shipped model found)"))?;
    let (device, _) = Device::default_compute_device();
    let model = Model::load(&weights, &device)?;
    let data =
        sta_tfm::infer::demo_data().ok_or_else(|| anyhow::anyhow!("bundled sample missing"))?;

    // Per-view sequences of H36M-17 keypoints (pixels + confidence; None where nobody was seen).
    let views: Vec<_> = (1..=4)
        .map(|i| {
            read_view(&data.join(format!("cam0{i}_json")), &Options::default()).map(|v| v.frames)
        })
        .collect::<Result<_, _>>()?;

    // Whole sequence at once: overlapping windows, blended.
    let lifted = model.lift(&views, &mut |_, _| {})?;
    println!(
        "{} frames lifted (window {}, stride {})",
        lifted.poses.len(),
        lifted.window,
        lifted.stride
    );
    println!(
        "frame 0, head (x, y, z), normalised: {:?}",
        lifted.poses[0][10]
    );

    // Streaming, as frames arrive from live capture: each pose comes back once its window is complete.
    let mut stream = Streaming::new(&model, views.len(), 6);
    let mut done = 0;
    for t in 0..views[0].len() {
        let frame: Vec<_> = views.iter().map(|v| v[t]).collect();
        done += stream.push(&frame)?.len();
    }
    done += stream.finish()?.len(); // the last frames, once the input ends
    println!("streaming returned {done} poses");

    // Files of any length, in bounded memory: open the views (not load them) and take
    // each pose as soon as it is final.
    let mut files: Vec<_> = (1..=4)
        .map(|i| open_view(&data.join(format!("cam0{i}_json")), &Options::default()))
        .collect::<Result<_, _>>()?;
    let mut sources: Vec<&mut dyn FrameSource> = files
        .iter_mut()
        .map(|f| f as &mut dyn FrameSource)
        .collect();
    let mut last = None;
    model.lift_sources(&mut sources, &mut |_, _| {}, &mut |_, _| {}, &mut |pose| {
        last = Some(pose.index);
        Ok(())
    })?;
    println!("lift_sources handed out frames up to {last:?}");
    Ok(())
}
