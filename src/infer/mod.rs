//! Inference: real multi-view 2D keypoint files in, 3D poses, joint angles and
//! pictures out, without calibration; plus the embedding API (`lift::Model`).

pub mod angles;
pub mod compare;
pub mod lift;
pub mod output;
pub mod readers;
pub mod render;

pub use lift::{Lifted, Model, Streaming};

use crate::error::{Error, Result};
use crate::tensor::Device;
use std::fmt::Write;
use std::path::{Path, PathBuf};

/// What `sta-tfm infer` was asked for.
#[derive(Clone, Debug)]
pub struct InferRequest {
    pub views: Vec<PathBuf>,
    pub format: String,
    pub weights: Option<PathBuf>,
    pub out: PathBuf,
    pub out_format: Option<String>,
    pub height: Option<f32>,
    pub angles: bool,
    pub render: Option<PathBuf>,
    pub fps: f64,
}

/// Read the views, lift, write the outputs; returns a report for the user.
///
/// # Errors
/// On unreadable input, a missing model, or write failures.
pub fn run(req: &InferRequest, device: &Device) -> Result<String> {
    let fmt = readers::FileFormat::parse(&req.format)?;
    let out_fmt = output::OutFormat::choose(req.out_format.as_deref(), &req.out)?;
    if let Some(h) = req.height {
        if !(0.5..=2.6).contains(&h) {
            return Err(Error::Invalid(format!(
                "--height {h}: expected a subject height in metres (0.5 to 2.6)"
            )));
        }
    }
    let model = match &req.weights {
        Some(w) => Model::load(w, device)?,
        None => Model::load_default(device)?,
    };
    let mut report = String::new();
    // Views are opened, not loaded: OpenPose folders and CSV files are read
    // frame by frame as the windows need them.
    let mut streams = Vec::new();
    for (i, v) in req.views.iter().enumerate() {
        let s = readers::open_view(v, fmt)?;
        let _ = writeln!(
            report,
            "view {}: {} ({}), {} frames",
            i + 1,
            v.display(),
            s.format,
            readers::FrameSource::frames(&s)
        );
        for n in &s.notes {
            let _ = writeln!(report, "  {n}");
        }
        streams.push(s);
    }
    let counts: Vec<usize> = streams.iter().map(readers::FrameSource::frames).collect();
    let plan = model.plan_counts(&counts)?;
    let shown = match &req.render {
        Some(r) => Some(render::frames_shown(r, plan.frames, 120)?),
        None => None,
    };
    let scaling = match req.height {
        Some(h) => output::Scaling::Height(h),
        None => output::Scaling::Fixed(1.0),
    };
    // Poses stream to the output as windows finish; only the frames the
    // picture shows are kept, with their 2D.
    let mut writer = output::PoseWriter::create(
        &req.out,
        out_fmt,
        plan.frames,
        plan.window,
        plan.stride,
        req.fps,
        scaling,
        req.angles,
    )?;
    let mut bounds = render::ViewBounds::new(streams.len());
    let mut inputs: std::collections::BTreeMap<usize, Vec<lift::Frame2d>> = Default::default();
    let mut kept = Vec::new();
    let mut with_person = vec![0usize; streams.len()];
    let mut prog: Option<crate::progress::Progress> = None;
    let is_shown = |t: usize| {
        shown
            .as_ref()
            .is_some_and(|(picks, _)| picks.binary_search(&t).is_ok())
    };
    let mut refs: Vec<&mut dyn readers::FrameSource> = streams
        .iter_mut()
        .map(|s| s as &mut dyn readers::FrameSource)
        .collect();
    let done = model.lift_sources(
        &mut refs,
        &mut |d, t| {
            prog.get_or_insert_with(|| crate::progress::Progress::new("lift", t))
                .set(d)
        },
        &mut |t, frame| {
            for (c, f) in with_person.iter_mut().zip(frame) {
                *c += f.is_some() as usize;
            }
            if shown.is_some() {
                bounds.add(frame);
                if is_shown(t) {
                    inputs.insert(t, frame.to_vec());
                }
            }
        },
        &mut |f| {
            if is_shown(f.index) {
                kept.push(f);
            }
            writer.push(f)
        },
    )?;
    let scale = writer.finish()?;
    drop(refs);
    for (i, s) in streams.iter().enumerate() {
        let _ = writeln!(
            report,
            "view {}: a person in {} of {} frames",
            i + 1,
            with_person[i],
            counts[i]
        );
        if s.multi_person_frames() > 0 {
            let _ = writeln!(report, "  {} frames had several people; the main subject was followed (largest, most confident, then nearest)", s.multi_person_frames());
        }
    }
    for w in &done.warnings {
        let _ = writeln!(report, "warning: {w}");
        eprintln!("warning: {w}");
    }
    let units = match req.height {
        Some(h) => format!("metres (scaled by {scale:.4} so the median standing height over the first {} frames is {h} m)", output::HEIGHT_FRAMES),
        None => "normalised".into(),
    };
    let _ = writeln!(report, "lifted {} frames with windows of {} frames, stride {} (overlaps blended); poses root-centred, {units}, Z up", plan.frames, plan.window, plan.stride);
    let _ = writeln!(report, "wrote {}", req.out.display());
    if let (Some(r), Some((_, step))) = (&req.render, &shown) {
        // The picture shows poses at the output's scale.
        let kept: Vec<_> = kept
            .into_iter()
            .map(|mut f| {
                f.pose = f.pose.map(|q| q.map(|c| c * scale));
                let input = inputs.remove(&f.index).unwrap_or_default();
                (f, input)
            })
            .collect();
        render::render_frames(r, &bounds, &kept, req.fps, *step)?;
        let _ = writeln!(report, "wrote {}", r.display());
    }
    Ok(report)
}

/// The bundled real sample (Pose2Sim's 4-camera OpenPose demo), found beside the sources.
pub fn demo_data() -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/data/pose2sim");
    p.join("cam01_json").is_dir().then_some(p)
}

/// `sta-tfm demo`: infer on the bundled sample, write JSON (with angles) and a GIF.
///
/// # Errors
/// As [`run`], or when the bundled data is missing.
pub fn demo(out: &Path, device: &Device) -> Result<String> {
    let data = demo_data().ok_or_else(|| {
        Error::Invalid(
            "the bundled sample (examples/data/pose2sim) is not beside the sources".into(),
        )
    })?;
    std::fs::create_dir_all(out).map_err(|err| Error::Io {
        path: out.to_path_buf(),
        err,
    })?;
    let req = InferRequest {
        views: (1..=4)
            .map(|i| data.join(format!("cam0{i}_json")))
            .collect(),
        format: "auto".into(),
        weights: None,
        out: out.join("poses.json"),
        out_format: None,
        height: Some(1.7),
        angles: true,
        render: Some(out.join("poses.gif")),
        fps: 60.0,
    };
    let mut r = run(&req, device)?;
    let _ = writeln!(r, "demo outputs in {}: poses.json (3D poses in metres for a 1.7 m subject, with joint angles), poses.gif", out.display());
    Ok(r)
}

/// `sta-tfm compare-triangulation` on the bundled sample (or given views and calibration).
///
/// # Errors
/// On unreadable input or a missing model.
pub fn compare_triangulation(
    views: &[PathBuf],
    calib: &Path,
    weights: Option<&Path>,
    device: &Device,
) -> Result<(compare::Comparison, String)> {
    let cams = compare::read_calibration(calib)?;
    if cams.len() != views.len() {
        return Err(Error::Invalid(format!(
            "{} has {} cameras but {} views were given",
            calib.display(),
            cams.len(),
            views.len()
        )));
    }
    let seqs: Vec<Vec<lift::Frame2d>> = views
        .iter()
        .map(|v| readers::read_view(v, readers::FileFormat::Auto).map(|s| s.frames))
        .collect::<Result<_>>()?;
    let model = match weights {
        Some(w) => Model::load(w, device)?,
        None => Model::load_default(device)?,
    };
    let lifted = model.lift(&seqs, &mut |_, _| {})?;
    let c = compare::compare(&cams, &seqs, &lifted.poses);
    let r = compare::report(&c);
    Ok((c, r))
}
