//! Inference: real multi-view 2D keypoint files in, 3D poses, joint angles and
//! pictures out, without calibration; plus the embedding API (`lift::Model`).

pub mod angles;
pub mod batch;
pub mod compare;
pub mod lift;
pub mod output;
pub mod post;
pub mod refine;
pub mod render;
pub mod scale;
pub mod source;
pub mod validation;

pub use lift::{Joint, LiftHooks, Lifted, Model, Pose, PoseFrame, PoseState, Streaming};

use crate::error::{Error, Result};
pub use crate::model::test_time::TestTime;
use crate::tensor::Device;
use std::fmt::Write;
use std::path::{Path, PathBuf};

/// What `sta-tfm infer` was asked for.
#[derive(Clone, Debug)]
pub struct InferRequest {
    pub views: Vec<PathBuf>,
    /// How to read the views (`--format`, `--keypoints`, `--image-size`).
    pub source: source::Options,
    pub weights: Option<PathBuf>,
    pub out: PathBuf,
    pub out_format: Option<output::OutFormat>,
    /// Subject height in metres (default: [`output::DEFAULT_HEIGHT_M`], said in the report).
    pub height: Option<f32>,
    pub angles: bool,
    pub render: Option<PathBuf>,
    /// Frames per second (default: the input's, else [`output::DEFAULT_FPS`] with a warning).
    pub fps: Option<f64>,
    /// Joint names (default: Pose2Sim's for TRC, H36M's otherwise).
    pub markers: Option<output::Markers>,
    pub filter: post::Filter,
    /// Fill gaps of up to this many frames without a pose (0: none).
    pub fill_gaps: usize,
    /// Estimate the cameras from the subject and write the refined 3D in
    /// their world, with the root trajectory (see [`crate::calib`]).
    pub refine: bool,
    /// With `refine`: write the estimated cameras here (Pose2Sim's Calib.toml).
    pub calib_out: Option<PathBuf>,
    /// With `refine`: principal points in pixels (`--principal-point`), one per
    /// view in view order or one for every view; empty: each image's centre.
    pub principal_points: Vec<(f64, f64)>,
    /// With `refine`: the focal tie's standard deviation (`--focal-tie`,
    /// [`crate::calib::CalibOptions::focal_sigma`]; 0: off, for cameras of
    /// unrelated models); None: the default.
    pub focal_tie: Option<f64>,
    /// The input as given, or averaged with its mirror image (`--test-time`).
    pub test_time: TestTime,
}

impl InferRequest {
    /// Lift `views` to `out` with the defaults: shipped weights, auto-detected
    /// formats, no angles, no picture, no post-processing.
    pub fn new(views: Vec<PathBuf>, out: PathBuf) -> InferRequest {
        InferRequest {
            views,
            source: source::Options::default(),
            weights: None,
            out,
            out_format: None,
            height: None,
            angles: false,
            render: None,
            fps: None,
            markers: None,
            filter: post::Filter::None,
            fill_gaps: 0,
            refine: false,
            calib_out: None,
            principal_points: Vec::new(),
            focal_tie: None,
            test_time: TestTime::default(),
        }
    }
}

/// What one `infer` run did.
#[derive(Clone, Debug, Default)]
pub struct InferReport {
    /// Frames lifted (the longest view's).
    pub frames: usize,
    /// Views read.
    pub views: usize,
    /// Files written: the pose file first (then the `.mot`, then the picture).
    pub files: Vec<PathBuf>,
    /// What the user should know about the result (each once, not in `text`).
    pub warnings: Vec<String>,
    /// The report's lines: the views, the scaling, what was written.
    pub text: String,
}

impl std::fmt::Display for InferReport {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str(&self.text)
    }
}

/// Load the model `req` names (or the shipped one), then [`run_with`] it.
///
/// # Errors
/// On unreadable input, a missing model, or write failures.
pub fn run(req: &InferRequest, device: &Device) -> Result<InferReport> {
    let model = match &req.weights {
        Some(w) => Model::load(w, device)?,
        None => Model::load_default(device)?,
    };
    run_with(req, &model.with_test_time(req.test_time))
}

/// Read the views, lift with `model` (`req.weights` is not looked at), write
/// the outputs; returns a report for the user.
///
/// # Errors
/// On unreadable input or write failures.
pub fn run_with(req: &InferRequest, model: &Model) -> Result<InferReport> {
    let out_fmt = output::OutFormat::choose(req.out_format, &req.out)?;
    if let Some(h) = req.height {
        if !output::HEIGHT_RANGE_M.contains(&h) {
            return Err(Error::Invalid(format!(
                "--height {h}: expected a subject height in metres ({} to {})",
                output::HEIGHT_RANGE_M.start(),
                output::HEIGHT_RANGE_M.end()
            )));
        }
    }
    if req.calib_out.is_some() && !req.refine {
        return Err(Error::Invalid(
            "--calib-out: the cameras are estimated only with --refine".into(),
        ));
    }
    let principal_points = principal_points(req)?;
    if req.focal_tie.is_some() && !req.refine {
        return Err(Error::Invalid(
            "--focal-tie: the focal tie is used only with --refine".into(),
        ));
    }
    // The readers carry no frame rate yet: --fps or the default.
    let (fps, fps_note) = output::choose_fps(req.fps, None)?;
    req.filter.check(fps)?;
    let mut report = String::new();
    let mut warnings = Vec::new();
    // Views are opened, not loaded: OpenPose folders and CSV files are read
    // frame by frame as the windows need them.
    let mut streams = Vec::new();
    for (i, v) in req.views.iter().enumerate() {
        let s = source::open_view(v, &req.source)?;
        let _ = writeln!(
            report,
            "view {}: {} ({}), {} frames",
            i + 1,
            v.display(),
            s.format,
            source::FrameSource::frames(&s)
        );
        for n in &s.notes {
            let _ = writeln!(report, "  {n}");
        }
        for w in &s.warnings {
            warnings.push(format!("view {}: {w}", i + 1));
        }
        streams.push(s);
    }
    let counts: Vec<usize> = streams.iter().map(source::FrameSource::frames).collect();
    let plan = model.plan_counts(&counts)?;
    let shown = match &req.render {
        Some(r) => Some(render::frames_shown(r, plan.frames, 120, fps)?),
        None => None,
    };
    let height = req.height.unwrap_or(output::DEFAULT_HEIGHT_M);
    let opts = output::OutputOptions {
        markers: req.markers,
        angles: req.angles,
        filter: req.filter,
        fill_gaps: req.fill_gaps,
        window: plan.window,
        stride: plan.stride,
        ..output::OutputOptions::new(
            out_fmt,
            fps,
            if req.refine {
                output::Scaling::World
            } else {
                output::Scaling::Height(height)
            },
        )
    };
    // Poses stream to the output as windows finish; only the frames the
    // picture shows are kept, with their 2D.
    let mut writer = output::PoseWriter::create(&req.out, plan.frames, &opts)?;
    let lookahead = writer.lookahead();
    if let Some((picks, _)) = &shown {
        // The picture shows the poses as written: scaled and post-processed.
        writer.keep(picks.clone());
    }
    let mut bounds = render::ViewBounds::new(streams.len());
    let mut inputs: std::collections::BTreeMap<usize, Vec<lift::Frame2d>> = Default::default();
    let mut with_person = vec![0usize; streams.len()];
    let mut prog = crate::progress::Progress::new("lift", plan.frames, "frames");
    // With --refine the whole clip is held: its 2D ([V][T]) and lifted frames.
    let mut clip_2d: Vec<Vec<lift::Frame2d>> = vec![Vec::new(); streams.len()];
    let mut held: Vec<lift::PoseFrame> = Vec::new();
    let is_shown = |t: usize| {
        shown
            .as_ref()
            .is_some_and(|(picks, _)| picks.binary_search(&t).is_ok())
    };
    // With --refine every view's 2D is read first and its left/right swap runs
    // (found from the 2D's continuity, calib::swaps) read back before the lift:
    // the lifter, given a view read the wrong way round, returns a worse pose,
    // which the calibration then holds to; then its outlier keypoints (far from
    // the same joint in the frames around, calib::spikes) dropped.
    let mut read_2d: Vec<Vec<lift::Frame2d>> = Vec::new();
    let mut swaps_undone = vec![0usize; streams.len()];
    let mut spikes_dropped = vec![0usize; streams.len()];
    let mut read_as_given: Option<Vec<Vec<lift::Frame2d>>> = None;
    if req.refine {
        for s in streams.iter_mut() {
            let mut seq = Vec::with_capacity(source::FrameSource::frames(s));
            while let Some(f) = source::FrameSource::next_frame(s)? {
                seq.push(f);
            }
            read_2d.push(seq);
        }
        let mut as_read = read_2d.clone();
        swaps_undone = crate::calib::swaps::undo_swaps(&mut read_2d, &Default::default());
        spikes_dropped = crate::calib::spikes::drop_all_spikes(&mut read_2d);
        // The 2D as read, its outliers dropped too: calibrated instead where the
        // 2D with its swap runs read back is refused (refine::calibrate_or_as_read).
        if swaps_undone.iter().any(|&k| k > 0) {
            crate::calib::spikes::drop_all_spikes(&mut as_read);
            read_as_given = Some(as_read);
        }
    }
    let mut slices: Vec<source::SliceSource> = read_2d
        .iter()
        .map(|v| source::SliceSource::new(v))
        .collect();
    let mut refs: Vec<&mut dyn source::FrameSource> = if req.refine {
        slices
            .iter_mut()
            .map(|s| s as &mut dyn source::FrameSource)
            .collect()
    } else {
        streams
            .iter_mut()
            .map(|s| s as &mut dyn source::FrameSource)
            .collect()
    };
    let mut on_input = |t: usize, frame: &[lift::Frame2d]| {
        for (c, f) in with_person.iter_mut().zip(frame) {
            *c += f.is_some() as usize;
        }
        if req.refine {
            for (seq, f) in clip_2d.iter_mut().zip(frame) {
                seq.push(*f);
            }
        }
        if shown.is_some() {
            bounds.add(frame);
            if is_shown(t) {
                inputs.insert(t, frame.to_vec());
            }
        }
    };
    let hooks = lift::LiftHooks {
        input: Some(&mut on_input),
        ..Default::default()
    };
    let done = model.lift_sources_with(&mut refs, hooks, &mut |f| {
        prog.set(f.index + 1);
        if req.refine {
            held.push(f);
            Ok(())
        } else {
            writer.push(f)
        }
    })?;
    let refined = if req.refine {
        let lifted: Vec<[[f32; 3]; crate::data::skeleton::J]> =
            held.iter().map(|f| f.pose).collect();
        let opts = crate::calib::CalibOptions {
            image_size: req
                .source
                .image_size
                .map(|s| (s.width as f64, s.height as f64)),
            principal_points: principal_points.clone(),
            height_m: height as f64,
            focal_sigma: req
                .focal_tie
                .unwrap_or(crate::calib::CalibOptions::default().focal_sigma),
            ..Default::default()
        };
        let r = refine::calibrate_or_as_read(
            model,
            &clip_2d,
            &lifted,
            read_as_given.as_deref(),
            &opts,
        )?;
        if r.relifted.is_some() {
            warnings.push("--refine: the calibration was refused on the 2D with its left/right swap runs read back, so it was made on the 2D as read (lifted again); the poses written are its refined poses".to_string());
        }
        let c = r.calib;
        for (mut f, p) in std::mem::take(&mut held).into_iter().zip(&c.poses) {
            match p {
                Some(p) => f.pose = p.map(|q| q.as_vec3().to_array()),
                None => f.state = lift::PoseState::Missing,
            }
            writer.push(f)?;
        }
        Some(c)
    } else {
        None
    };
    let mut summary = writer.finish()?;
    let scale = summary.scale;
    drop(refs);
    for (i, s) in streams.iter().enumerate() {
        let _ = writeln!(
            report,
            "view {}: a person in {} of {} frames",
            i + 1,
            with_person[i],
            counts[i]
        );
        if swaps_undone[i] > 0 {
            let _ = writeln!(report, "  {} frames read with left and right exchanged back before the lift (runs of swapped labels found from the 2D's continuity)", swaps_undone[i]);
        }
        if spikes_dropped[i] > 0 {
            let _ = writeln!(report, "  {} keypoints dropped before the lift as outliers (far from the same joint in the frames around them)", spikes_dropped[i]);
        }
        if s.multi_person_frames() > 0 {
            let _ = writeln!(report, "  {} frames had several people; the main subject was followed (largest, most confident, then nearest)", s.multi_person_frames());
        }
    }
    warnings.extend(done.warnings.iter().cloned());
    warnings.extend(fps_note);
    if req.height.is_none() {
        warnings.push(format!("no --height given: poses are scaled for a subject {height} m tall (pass --height with the subject's height in metres)"));
    }
    let lifted = summary.frames - summary.missing - summary.interpolated;
    let median_over = if lifted <= output::HEIGHT_FRAMES {
        format!("its {lifted} frames with a pose")
    } else {
        format!("the first {} frames with a pose", output::HEIGHT_FRAMES)
    };
    // TRC turns Z up into Y up (OpenSim's convention), so the floor of --refine is y = 0 there.
    let (up, floor) = match out_fmt {
        output::OutFormat::Trc => ("Y up (OpenSim's convention)", "y = 0"),
        _ => ("Z up", "z = 0"),
    };
    let _ = writeln!(
        report,
        "lifted {} frames with windows of {} frames, stride {} (overlaps blended), {fps} fps",
        plan.frames, plan.window, plan.stride
    );
    match &refined {
        None => {
            let _ = writeln!(report, "poses root-centred (pelvis at the origin), {up}, in metres: scaled by {scale:.4} so the median standing height over {median_over} is {height} m");
        }
        Some(c) => refine_report(
            &mut report,
            c,
            (up, floor),
            height,
            req.calib_out.as_deref(),
        )?,
    }
    if summary.missing > 0 {
        let _ = writeln!(
            report,
            "{} frames have no pose (no view had data): written as empty fields",
            summary.missing
        );
    }
    if req.fill_gaps > 0 {
        let _ = writeln!(
            report,
            "filled {} frames in gaps of at most {} frames by linear interpolation",
            summary.interpolated, req.fill_gaps
        );
    }
    if req.filter != post::Filter::None {
        let _ = writeln!(
            report,
            "filter: {} (holds back at most {lookahead} frames)",
            req.filter
        );
    }
    let mut files = summary.files.clone();
    for f in &files {
        let _ = writeln!(report, "wrote {}", f.display());
    }
    if let (Some(r), Some((_, step))) = (&req.render, &shown) {
        let kept: Vec<_> = std::mem::take(&mut summary.kept)
            .into_iter()
            .map(|mut f| {
                if req.refine {
                    // The picture shows the pose about its pelvis, as without --refine.
                    let root = f.pose[0];
                    f.pose = f.pose.map(|q| std::array::from_fn(|c| q[c] - root[c]));
                }
                let input = inputs.remove(&f.index).unwrap_or_default();
                (f, input)
            })
            .collect();
        // The writer scales to metres (Scaling::Height).
        render::render_frames(r, &bounds, &kept, fps, *step, true)?;
        let is_gif = r.extension().is_some_and(|e| e.eq_ignore_ascii_case("gif"));
        if is_gif {
            let _ = writeln!(
                report,
                "wrote {}: {}",
                r.display(),
                render::gif_timing(fps, *step)
            );
        } else {
            let _ = writeln!(report, "wrote {}", r.display());
        }
        files.push(r.clone());
    }
    Ok(InferReport {
        frames: plan.frames,
        views: streams.len(),
        files,
        warnings,
        text: report,
    })
}

/// `req.principal_points` checked and given to every view: [V] or None (the image centres).
///
/// # Errors
/// Without `refine`, for a count other than one or one per view, and for a
/// point outside `--image-size`; each names `--principal-point`.
fn principal_points(req: &InferRequest) -> Result<Option<Vec<(f64, f64)>>> {
    let given = &req.principal_points;
    if given.is_empty() {
        return Ok(None);
    }
    if !req.refine {
        return Err(Error::Invalid(
            "--principal-point: the principal points are used only with --refine".into(),
        ));
    }
    let views = req.views.len();
    if given.len() != 1 && given.len() != views {
        return Err(Error::Invalid(format!(
            "--principal-point given {} times for {views} views: expected once per view (in --view order) or once for every view",
            given.len()
        )));
    }
    for (i, &(x, y)) in given.iter().enumerate() {
        let inside = |c: f64, side: f64| c.is_finite() && (0.0..=side).contains(&c);
        let (w, h) = req.source.image_size.map_or(
            (
                f64::from(source::MAX_IMAGE_SIDE),
                f64::from(source::MAX_IMAGE_SIDE),
            ),
            |s| (f64::from(s.width), f64::from(s.height)),
        );
        if !(inside(x, w) && inside(y, h)) {
            return Err(Error::Invalid(format!(
                "--principal-point {} of {} ({x},{y}): expected a point in the image, 0 to {w} by 0 to {h} pixels",
                i + 1,
                given.len()
            )));
        }
    }
    Ok(Some(if given.len() == 1 {
        vec![given[0]; views]
    } else {
        given.clone()
    }))
}

/// The report's lines for `--refine`, and the cameras written to `calib_out`.
fn refine_report(
    report: &mut String,
    c: &crate::calib::Calibrated,
    (up, floor): (&str, &str),
    height: f32,
    calib_out: Option<&Path>,
) -> Result<()> {
    let _ = writeln!(report, "refined: cameras estimated from the subject ({} frames in the bundle adjustment); poses triangulated with them, the lift as a prior", c.adjusted_frames);
    let _ = writeln!(report, "poses in the cameras' world, {up}, metres: floor (the lower ankles) at {floor}, origin below the pelvis at the first frame, scaled so the median standing height is {height} m; the pelvis gives the root trajectory");
    for n in &c.notes {
        let _ = writeln!(report, "  {n}");
    }
    for (v, cam) in c.cameras.iter().enumerate() {
        let centre = cam.centre();
        let _ = writeln!(
            report,
            "camera {}: focal {:.0} px, centre ({:.2}, {:.2}, {:.2}) m, reprojection error median {:.1} px, {} frames read with left and right swapped",
            v + 1,
            cam.fx,
            centre.x,
            centre.y,
            centre.z,
            c.reprojection_px[v],
            c.swapped[v]
        );
    }
    if let Some(path) = calib_out {
        let err = crate::calib::median(c.reprojection_px.clone());
        crate::calib::pose2sim::write(
            path,
            &crate::calib::pose2sim::Calibration::from_cameras(&c.cameras, err),
        )?;
        let _ = writeln!(report, "wrote {} (Pose2Sim Calib.toml)", path.display());
    }
    Ok(())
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
pub fn demo(out: &Path, device: &Device) -> Result<InferReport> {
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
        height: Some(1.7),
        angles: true,
        render: Some(out.join("poses.gif")),
        // Pose2Sim's demo videos are 60 fps.
        fps: Some(60.0),
        ..InferRequest::new(
            (1..=4)
                .map(|i| data.join(format!("cam0{i}_json")))
                .collect(),
            out.join("poses.json"),
        )
    };
    let mut r = run(&req, device)?;
    let _ = writeln!(r.text, "demo outputs in {}: poses.json (3D poses in metres for a 1.7 m subject, with joint angles), poses.gif", out.display());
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
    test_time: TestTime,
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
        .map(|v| source::read_view(v, &source::Options::default()).map(|s| s.frames))
        .collect::<Result<_>>()?;
    let model = match weights {
        Some(w) => Model::load(w, device)?,
        None => Model::load_default(device)?,
    }
    .with_test_time(test_time);
    let lifted = model.lift(&seqs)?;
    let c = compare::compare(&cams, &seqs, &lifted.poses);
    if c.frames == 0 {
        let never = compare::joints_never_seen_twice(&seqs, lifted.poses.len());
        let why = if never.is_empty() {
            "in every frame some joint is seen by fewer than two cameras".to_string()
        } else {
            format!(
                "no frame has {} seen by two or more cameras",
                never.join(", ")
            )
        };
        return Err(Error::Invalid(format!(
            "{}: nothing to compare: triangulation needs every joint in two or more views, and {why} (a joint is missing where the 2D reader found no keypoint or a confidence of 0)",
            views
                .iter()
                .map(|v| v.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        )));
    }
    let r = compare::report(&c);
    Ok((c, r))
}
