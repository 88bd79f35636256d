//! Embedding sta-tfm: load a model once, feed per-view 2D keypoints, get 3D poses.
//!
//!     cargo run --release --example lift [-- WEIGHTS.safetensors]
//!
//! Uses the bundled 4-camera OpenPose sample and the shipped weights by default
//! ($STA_TFM_WEIGHTS names other weights). `examples/own_detector.rs` shows how
//! to feed keypoints from your own 2D detector instead of files.

use sta_tfm::infer::source::{open_view, read_view, FrameSource, Options};
use sta_tfm::infer::{Joint, Model, Streaming};
use sta_tfm::Device;
use std::path::PathBuf;

fn main() -> anyhow::Result<()> {
    let (device, _) = Device::default_compute_device();
    let model = match std::env::args().nth(1).map(PathBuf::from) {
        Some(w) => Model::load(&w, &device)?,
        None => Model::load_default(&device)?,
    };
    let data =
        sta_tfm::infer::demo_data().ok_or_else(|| anyhow::anyhow!("bundled sample missing"))?;
    let cams: Vec<PathBuf> = (1..=4)
        .map(|i| data.join(format!("cam0{i}_json")))
        .collect();

    // Per-view sequences of H36M-17 keypoints (pixels + confidence; None where nobody was seen).
    let views: Vec<_> = cams
        .iter()
        .map(|c| read_view(c, &Options::default()).map(|v| v.frames))
        .collect::<Result<_, _>>()?;

    // Whole sequence at once: overlapping windows, blended.
    let mut lifted = model.lift(&views)?;
    println!(
        "{} frames lifted (window {}, stride {})",
        lifted.poses.len(),
        lifted.window,
        lifted.stride
    );
    println!(
        "frame 0, head (x, y, z), normalised: {:?}",
        lifted.poses[0][Joint::Head]
    );
    // Metres: for the default 1.7 m subject, or the subject's own height.
    lifted.set_height(1.75);
    let m = lifted.pose_m(0);
    println!(
        "frame 0, head above the pelvis for a 1.75 m subject: {:.2} m (Z up)",
        m[Joint::Head][2] - m[Joint::Pelvis][2]
    );

    // Streaming, as frames arrive from live capture: each pose comes back once
    // its window is complete, as the same PoseFrame the other forms give.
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
    let mut files: Vec<_> = cams
        .iter()
        .map(|c| open_view(c, &Options::default()))
        .collect::<Result<_, _>>()?;
    let mut sources: Vec<&mut dyn FrameSource> = files
        .iter_mut()
        .map(|f| f as &mut dyn FrameSource)
        .collect();
    let mut last = None;
    model.lift_sources(&mut sources, &mut |pose| {
        last = Some(pose.index);
        Ok(())
    })?;
    println!("lift_sources handed out frames up to {last:?}");
    Ok(())
}
