//! Feeding sta-tfm from your own 2D detector: whatever runs on your cameras
//! (RTMPose, ViTPose, MediaPipe, a custom network) gives, per camera and frame,
//! pixel coordinates and a confidence per keypoint. Put them in H36M-17 order
//! as a `Frame2d` (`Some([[x, y, confidence]; 17])`, `None` when the detector
//! found nobody) and push one frame of every camera at a time.
//!
//!     cargo run --release --example own_detector [-- WEIGHTS.safetensors]
//!
//! The "detector" here is a stand-in that projects a walking stick figure into
//! three cameras around it; replace `detect` with yours. For COCO-17, HALPE-26
//! or BODY_25 keypoints, `sta_tfm::data::skeleton::Format2d` maps them to H36M-17.

use sta_tfm::data::skeleton::{h36m, J};
use sta_tfm::infer::lift::Frame2d;
use sta_tfm::infer::{Joint, Model, PoseFrame, Streaming};
use sta_tfm::Device;
use std::path::PathBuf;

/// Your detector: camera `cam`'s keypoints at frame `t`, in pixels, H36M order.
fn detect(cam: usize, t: usize) -> Frame2d {
    if cam == 2 && (40..46).contains(&t) {
        return None; // this camera lost the person for a moment
    }
    // A person of about 1.7 m walking in place, seen from a camera at `yaw`.
    let yaw = cam as f32 * 2.1;
    let swing = (t as f32 * 0.15).sin() * 0.25;
    let body: [[f32; 3]; J] = {
        let mut b = [[0.0f32; 3]; J];
        let set = |b: &mut [[f32; 3]; J], j: usize, p: [f32; 3]| b[j] = p;
        set(&mut b, h36m::PELVIS, [0.0, 0.0, 0.95]);
        set(&mut b, h36m::R_HIP, [0.0, -0.12, 0.95]);
        set(&mut b, h36m::R_KNEE, [swing, -0.12, 0.52]);
        set(&mut b, h36m::R_ANKLE, [swing, -0.12, 0.08]);
        set(&mut b, h36m::L_HIP, [0.0, 0.12, 0.95]);
        set(&mut b, h36m::L_KNEE, [-swing, 0.12, 0.52]);
        set(&mut b, h36m::L_ANKLE, [-swing, 0.12, 0.08]);
        set(&mut b, h36m::SPINE, [0.0, 0.0, 1.2]);
        set(&mut b, h36m::THORAX, [0.0, 0.0, 1.45]);
        set(&mut b, h36m::NOSE, [0.08, 0.0, 1.57]);
        set(&mut b, h36m::HEAD, [0.0, 0.0, 1.7]);
        set(&mut b, h36m::L_SHOULDER, [0.0, 0.18, 1.42]);
        set(&mut b, h36m::L_ELBOW, [swing, 0.2, 1.15]);
        set(&mut b, h36m::L_WRIST, [swing, 0.2, 0.9]);
        set(&mut b, h36m::R_SHOULDER, [0.0, -0.18, 1.42]);
        set(&mut b, h36m::R_ELBOW, [-swing, -0.2, 1.15]);
        set(&mut b, h36m::R_WRIST, [-swing, -0.2, 0.9]);
        b
    };
    // A pinhole camera 4 m away, 1000 px focal length, 1920x1080 image.
    let (s, c) = yaw.sin_cos();
    Some(body.map(|[x, y, z]| {
        let (u, depth) = (-s * x + c * y, 4.0 + c * x + s * y);
        [
            960.0 + 1000.0 * u / depth,
            540.0 - 1000.0 * (z - 0.9) / depth,
            0.9,
        ]
    }))
}

fn main() -> anyhow::Result<()> {
    let (device, _) = Device::default_compute_device();
    let model = match std::env::args().nth(1).map(PathBuf::from) {
        Some(w) => Model::load(&w, &device)?,
        None => Model::load_default(&device)?,
    };
    let cameras = 3;
    let mut stream = Streaming::new(&model, cameras, 8);
    let mut poses: Vec<PoseFrame> = Vec::new();
    for t in 0..120 {
        // One frame of every camera, in their order around the subject.
        let frame: Vec<Frame2d> = (0..cameras).map(|cam| detect(cam, t)).collect();
        for p in stream.push(&frame)? {
            poses.push(p); // each pose as soon as its window is complete
        }
    }
    poses.extend(stream.finish()?);
    // To metres for a subject of known height: the median standing height of the poses.
    let with_pose = poses.iter().filter(|p| p.state.has_pose()).map(|p| &p.pose);
    let scale = sta_tfm::infer::scale::sequence_scale(with_pose, 1.7);
    let p = &poses[60];
    let wrist = p.pose[Joint::LWrist].map(|c| c * scale);
    println!(
        "{} poses; frame {}: {} views, confidence {:.2}, left wrist {:.2?} m from the pelvis (Z up)",
        poses.len(),
        p.index,
        p.views,
        p.confidence,
        wrist
    );
    let gap = &poses[42];
    println!(
        "frame {}: {} of {cameras} cameras saw the person",
        gap.index, gap.views
    );
    Ok(())
}
