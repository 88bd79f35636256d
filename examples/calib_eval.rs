//! Calibration from the subject, measured (docs/RESULTS.md, "Calibration from the subject").
//!
//!     cargo run --release --example calib_eval [-- real|synth [seeds=N] [seed=N] [clip=TEXT]
//!         [only=TEXT] [terms=LIST] [pp] [unswap] [truelift] [diag] [pnp]]
//!
//! (a) real: the bundled Pose2Sim sample (4 OpenPose views, 100 frames) lifted
//!     with the shipped model; the cameras estimated from the lift against the
//!     real Qualisys calibration (examples/data/pose2sim/Calib.toml), the refined
//!     3D against calibrated triangulation of the same 2D, the root trajectory
//!     against the calibrated one, and the run time.
//! (b) synth: CMU walks (tests/fixtures/mocap) seen by the rig's cameras, the
//!     rig's detector model at 1% and 3% noise, with and without the rig's
//!     detector-like errors (and 1% with left/right swap runs and outliers on
//!     top), lifted by the shipped model (and at 1% with the true pose as the
//!     lift, which separates what the lift costs from what the 2D allow); camera
//!     errors against the known cameras over `seeds` seeds per clip (10 unless
//!     given), and the worst camera named. `only=TEXT`: the conditions whose name
//!     contains TEXT (`only==NAME`: the one named NAME). `diag`: at 1% noise, the principal point given or not, the
//!     model's lift or the true pose, noise or none, one at a time. `pnp`: per
//!     scene, each view's PnP hypotheses against its true camera, the view-frames
//!     truly swapped and those labelled against the truth, and the lift against
//!     the true pose. `seed=N`: that
//!     seed only; `clip=TEXT`: the clips whose name contains TEXT; `pp`: the
//!     true principal points given in every condition. `terms=LIST`:
//!     where a condition has the rig's detector-like errors, only these of them
//!     (comma-separated: scale, jitter, outliers, confidence, misses, swaps; `none`
//!     draws the 2D through the detector model with no term on, the baseline
//!     for the others, as that model draws its noise in another order).
//!     `unswap`: every truly swapped view-frame read back the right way round
//!     before the lift and the calibration (what the swaps cost); `truelift`:
//!     the true pose as the lift in every condition.
//!
//! As `infer --refine` does, each view's left/right swap runs are found from
//! the 2D's continuity and read back before the lift (`calib::swaps`), in both
//! (a) and (b); `noundo` leaves the 2D as drawn (the measurements before that
//! step), `cams` prints every camera's errors, `focal=X` sets the focal tie
//! (`CalibOptions::focal_sigma`, 0: off), `vel` predicts each frame by constant velocity, `switch=X`,
//! `swapcost=X` and `firstcost=X` set `SwapOptions`' costs. After it, again as `infer --refine`
//! does, outlier keypoints are dropped (`calib::spikes`) unless `nospikes`. Each synthetic condition reports the
//! view-frames truly swapped in the 2D before and after that step.

use glam::DVec3;
use sta_tfm::calib::metrics::{camera_errors, CameraError};
use sta_tfm::calib::spikes::drop_all_spikes;
use sta_tfm::calib::swaps::{undo_swaps, SwapOptions};
use sta_tfm::calib::synth::{scene, SceneOptions};
use sta_tfm::calib::{calibrate, median, CalibOptions};
use sta_tfm::data::camera::{triangulate, Camera};
use sta_tfm::data::motion::{self, LoadOptions};
use sta_tfm::data::rig::{DetectorErrors, RigConfig};
use sta_tfm::data::skeleton::J;
use sta_tfm::eval::procrustes;
use sta_tfm::infer::refine::calibrate_or_as_read;
use sta_tfm::infer::source::{read_view, Options};
use sta_tfm::infer::Model;
use sta_tfm::Device;
use std::path::Path;
use std::time::Instant;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let which = args.first().cloned().unwrap_or_else(|| "all".into());
    let seeds = args
        .iter()
        .find_map(|a| a.strip_prefix("seeds="))
        .map(str::parse)
        .transpose()?
        .unwrap_or(SEEDS);
    let diag = args.iter().any(|a| a == "diag");
    let swaps = swap_options(&args)?;
    let (device, _) = Device::default_compute_device();
    let model = Model::load_default(&device)?;
    if which == "all" || which == "real" {
        real(&model, swaps)?;
    }
    if which == "all" || which == "synth" {
        synthetic(&model, seeds, diag, swaps)?;
    }
    Ok(())
}

/// `SwapOptions` from the command line; None with `noundo`.
fn swap_options(args: &[String]) -> anyhow::Result<Option<SwapOptions>> {
    if args.iter().any(|a| a == "noundo") {
        return Ok(None);
    }
    let mut o = SwapOptions {
        velocity: args.iter().any(|a| a == "vel"),
        ..SwapOptions::default()
    };
    for a in args {
        if let Some(x) = a.strip_prefix("switch=") {
            o.switch_cost = x.parse()?;
        }
        if let Some(x) = a.strip_prefix("swapcost=") {
            o.swapped_cost = x.parse()?;
        }
        if let Some(x) = a.strip_prefix("firstcost=") {
            o.first_swapped_cost = x.parse()?;
        }
    }
    Ok(Some(o))
}

/// `focal=X`: the focal tie's standard deviation (`CalibOptions::focal_sigma`;
/// 0 turns it off), else the default.
fn focal_sigma() -> anyhow::Result<f64> {
    Ok(std::env::args()
        .find_map(|a| a.strip_prefix("focal=").map(str::parse))
        .transpose()?
        .unwrap_or(CalibOptions::default().focal_sigma))
}

/// Seeds per clip unless `seeds=N` is given.
const SEEDS: u64 = 10;

/// The detector-like terms of `DetectorErrors::measured` that `terms=LIST` names.
fn detector_terms(list: &str) -> anyhow::Result<DetectorErrors> {
    let all = DetectorErrors::measured();
    // No term, yet drawn by the detector model: unit noise scales.
    let mut d = DetectorErrors {
        joint_scale: Some([1.0; J]),
        ..DetectorErrors::default()
    };
    for term in list.split(',').map(str::trim) {
        match term {
            "all" => d = all.clone(),
            "none" => {}
            "scale" => d.joint_scale = all.joint_scale,
            "jitter" => d.jitter_corr = all.jitter_corr,
            "outliers" => (d.outlier_rate, d.outlier_scale) = (all.outlier_rate, all.outlier_scale),
            "confidence" => d.confidence_error = all.confidence_error,
            "misses" => (d.miss_rate, d.miss_frames) = (all.miss_rate, all.miss_frames),
            "swaps" => (d.swap_rate, d.swap_frames) = (all.swap_rate, all.swap_frames),
            _ => anyhow::bail!("terms={list}: {term:?} is not one of all, none, scale, jitter, outliers, confidence, misses, swaps"),
        }
    }
    Ok(d)
}

fn summary(errs: &[CameraError]) -> String {
    let range = |f: &dyn Fn(&CameraError) -> f64| {
        let v: Vec<f64> = errs.iter().map(f).collect();
        let lo = v.iter().copied().fold(f64::MAX, f64::min);
        let hi = v.iter().copied().fold(f64::MIN, f64::max);
        format!("{lo:.2} to {hi:.2} (median {:.2})", median(v))
    };
    format!(
        "rotation {} deg; centre {} % of distance; focal {} %",
        range(&|e| e.rotation_deg),
        range(&|e| e.centre_pct),
        range(&|e| e.focal_pct)
    )
}

fn real(model: &Model, swaps: Option<SwapOptions>) -> anyhow::Result<()> {
    let data =
        sta_tfm::infer::demo_data().ok_or_else(|| anyhow::anyhow!("bundled sample missing"))?;
    let mut views: Vec<Vec<_>> = (1..=4)
        .map(|i| {
            read_view(&data.join(format!("cam0{i}_json")), &Options::default()).map(|v| v.frames)
        })
        .collect::<Result<_, _>>()?;
    let truth = sta_tfm::calib::pose2sim::read(&data.join("Calib.toml"))?.cams();
    // Calibrated triangulation is of the 2D as read.
    let read = views.clone();
    let t0 = Instant::now();
    let undone = swaps.map(|o| undo_swaps(&mut views, &o));
    let dropped = (!std::env::args().any(|a| a == "nospikes")).then(|| drop_all_spikes(&mut views));
    let lifted = model.lift(&views)?;
    let lift_s = t0.elapsed().as_secs_f64();
    let opts = CalibOptions {
        image_size: Some(truth[0].size),
        focal_sigma: focal_sigma()?,
        ..CalibOptions::default()
    };
    let t1 = Instant::now();
    let c = calibrate(&views, &lifted.poses, &opts)?;
    let calib_s = t1.elapsed().as_secs_f64();

    // Calibrated triangulation of the same 2D (frames where every joint triangulates).
    let n = lifted.poses.len();
    let tri: Vec<Option<[DVec3; J]>> = (0..n)
        .map(|t| {
            let mut p = [DVec3::ZERO; J];
            for j in 0..J {
                let obs: Vec<(Camera, f64, f64, f64)> = read
                    .iter()
                    .zip(&truth)
                    .filter_map(|(seq, cam)| {
                        seq.get(t)
                            .copied()
                            .flatten()
                            .map(|kp| (*cam, kp[j][0] as f64, kp[j][1] as f64, kp[j][2] as f64))
                    })
                    .collect();
                p[j] = triangulate(&obs)?;
            }
            Some(p)
        })
        .collect();
    let both: Vec<usize> = (0..n)
        .filter(|&t| tri[t].is_some() && c.poses[t].is_some())
        .collect();
    let subject = both.iter().map(|&t| tri[t].unwrap()[0]).sum::<DVec3>() / both.len() as f64;
    let errs = camera_errors(&c.cameras, &truth, subject);
    // Per-frame similarity alignment (as compare-triangulation measures the lift).
    let per_frame = |poses: &dyn Fn(usize) -> Vec<DVec3>| -> f64 {
        median(
            both.iter()
                .map(|&t| {
                    let g = tri[t].unwrap();
                    let a = procrustes::align(&poses(t), &g);
                    1000.0
                        * a.iter()
                            .zip(&g)
                            .map(|(x, y)| (*x - *y).length())
                            .sum::<f64>()
                        / J as f64
                })
                .collect(),
        )
    };
    let refined_mm = per_frame(&|t| c.poses[t].unwrap().to_vec());
    let lift_mm = per_frame(&|t| {
        lifted.poses[t]
            .iter()
            .map(|q| DVec3::new(q[0] as f64, q[1] as f64, q[2] as f64))
            .collect()
    });
    // One similarity for the whole clip: the world poses and the root trajectory.
    let (est, gt): (Vec<DVec3>, Vec<DVec3>) = both
        .iter()
        .flat_map(|&t| c.poses[t].unwrap().into_iter().zip(tri[t].unwrap()))
        .unzip();
    let clip_mm = {
        let a = procrustes::align(&est, &gt);
        let d: Vec<f64> = a
            .iter()
            .zip(&gt)
            .map(|(x, y)| 1000.0 * (*x - *y).length())
            .collect();
        median(d)
    };
    let (re, rg): (Vec<DVec3>, Vec<DVec3>) = both
        .iter()
        .map(|&t| (c.poses[t].unwrap()[0], tri[t].unwrap()[0]))
        .unzip();
    let ra = procrustes::align(&re, &rg);
    let root_mm = 1000.0
        * ra.iter()
            .zip(&rg)
            .map(|(x, y)| (*x - *y).length())
            .sum::<f64>()
        / rg.len() as f64;
    let travel = 1000.0 * rg.windows(2).map(|w| (w[1] - w[0]).length()).sum::<f64>();
    println!(
        "## (a) real: bundled Pose2Sim sample, {} frames, {} compared",
        n,
        both.len()
    );
    match undone {
        Some(k) => println!("swap runs read back before the lift, frames per view: {k:?}"),
        None => println!("swap runs not looked for (noundo)"),
    }
    match dropped {
        Some(k) => println!("outlier keypoints dropped before the lift, per view: {k:?}"),
        None => println!("outlier keypoints not looked for (nospikes)"),
    }
    println!("estimated vs Qualisys calibration: {}", summary(&errs));
    for (v, e) in errs.iter().enumerate() {
        println!(
            "  camera {}: rotation {:.2} deg, centre {:.2} %, focal {:+.1} % (estimated {:.0} px, real {:.0} px), reprojection median {:.1} px, {} swapped frames, {} PnP inliers",
            v + 1,
            e.rotation_deg,
            e.centre_pct,
            e.focal_pct,
            c.cameras[v].fx,
            truth[v].fx,
            c.reprojection_px[v],
            c.swapped[v],
            c.pnp_inliers[v]
        );
    }
    println!("vs calibrated triangulation of the same 2D, per-frame similarity alignment, median over frames of the mean joint error: refined {refined_mm:.1} mm, pure lift {lift_mm:.1} mm");
    println!("whole clip under one similarity (world poses), median joint error: {clip_mm:.1} mm");
    println!("root trajectory (pelvis) under one similarity: {root_mm:.1} mm per frame (calibrated root travels {travel:.0} mm)");
    for note in &c.notes {
        println!("  note: {note}");
    }
    println!(
        "time: lift {lift_s:.2} s; calibration and refinement {calib_s:.2} s (PnP {:.2} s, bundle adjustment {:.2} s in {} iterations, every frame {:.2} s)",
        c.seconds[0], c.seconds[1], c.adjust_iterations, c.seconds[2]
    );
    Ok(())
}

/// The synthetic clips (tests/fixtures/mocap).
const CLIPS: [&str; 2] = ["02_01.bvh", "12_01.bvh"];

/// What a synthetic condition varies.
#[derive(Clone, Copy)]
struct Condition {
    name: &'static str,
    /// 2D noise, a fraction of the body height.
    noise: f64,
    /// The rig's detector-like errors (`DetectorErrors::measured`).
    detector: bool,
    /// Swap runs (view 2 over a quarter of the clip, view 4 over its first sixth) and 5% outliers.
    extra: bool,
    /// The true pose as the lift (else the shipped model's lift of the 2D).
    true_lift: bool,
    /// The true principal points given (else the image centre).
    pp_given: bool,
}

const fn cond(name: &'static str, noise: f64, detector: bool, extra: bool) -> Condition {
    Condition {
        name,
        noise,
        detector,
        extra,
        true_lift: false,
        pp_given: false,
    }
}

/// Which view-frames read left/right swapped against the true cameras and
/// joints, where the two readings differ: [V][T] Some(swapped), None where the
/// view has no keypoints or the readings are within 1 px of each other (the
/// median joint error), e.g. a view of the subject's side.
fn true_swaps(s: &sta_tfm::calib::synth::Scene) -> Vec<Vec<Option<bool>>> {
    s.views
        .iter()
        .zip(&s.cameras)
        .map(|(seq, cam)| {
            seq.iter()
                .zip(&s.joints)
                .map(|(kp, x)| {
                    let kp = kp.as_ref()?;
                    let err = |kp: &sta_tfm::calib::Keypoints| {
                        median(
                            (0..J)
                                .filter(|&j| kp[j][2] > 0.0)
                                .map(|j| {
                                    let (u, v, _) = cam.project(x[j]);
                                    (u - kp[j][0] as f64).hypot(v - kp[j][1] as f64)
                                })
                                .collect(),
                        )
                    };
                    let (a, b) = (err(kp), err(&sta_tfm::calib::swap_sides(kp)));
                    ((a - b).abs() > 1.0).then_some(b < a)
                })
                .collect()
        })
        .collect()
}

/// Each view's PnP hypotheses against the true camera: rotation error (the
/// lift's frame brought onto the true lift's by Horn over every joint), focal
/// error, inliers, cost, swapped frames found / true.
fn pnp_report(
    s: &sta_tfm::calib::synth::Scene,
    lift: &[[[f32; 3]; J]],
    truth_swaps: &[Vec<Option<bool>>],
) {
    use sta_tfm::calib::geom;
    let pts = |l: &[[[f32; 3]; J]]| -> Vec<DVec3> {
        l.iter()
            .flat_map(|p| {
                p.iter()
                    .map(|q| DVec3::new(q[0] as f64, q[1] as f64, q[2] as f64))
            })
            .collect()
    };
    let (sc, q, _) = procrustes::similarity(&pts(lift), &pts(&s.lift));
    // The lift against the truth's under the clip's one similarity, frame by
    // frame, read as given and with its own left and right exchanged.
    {
        let (mut mirrored, mut err_given, mut err_best) = (0, Vec::new(), Vec::new());
        let mut in_swap = (0, 0);
        for (t, (l, g)) in lift.iter().zip(&s.lift).enumerate() {
            let err = |mirror: bool| {
                (0..J)
                    .map(|j| {
                        let k = if mirror {
                            sta_tfm::calib::mirror_joint(j)
                        } else {
                            j
                        };
                        let a = DVec3::new(l[k][0] as f64, l[k][1] as f64, l[k][2] as f64);
                        let b = DVec3::new(g[j][0] as f64, g[j][1] as f64, g[j][2] as f64);
                        (q * a * sc - b).length()
                    })
                    .sum::<f64>()
                    / J as f64
            };
            let (a, b) = (err(false), err(true));
            err_given.push(a);
            err_best.push(a.min(b));
            if b < a {
                mirrored += 1;
                let any_swapped = truth_swaps.iter().any(|v| v[t] == Some(true));
                in_swap.0 += any_swapped as usize;
            }
            in_swap.1 += truth_swaps.iter().any(|v| v[t] == Some(true)) as usize;
        }
        // Each frame's own rotation of the lift onto the truth's, away from the clip's.
        let (mut rot_sw, mut rot_ok) = (Vec::new(), Vec::new());
        for (t, (l, g)) in lift.iter().zip(&s.lift).enumerate() {
            let a: Vec<DVec3> = l
                .iter()
                .map(|q| DVec3::new(q[0] as f64, q[1] as f64, q[2] as f64))
                .collect();
            let b: Vec<DVec3> = g
                .iter()
                .map(|q| DVec3::new(q[0] as f64, q[1] as f64, q[2] as f64))
                .collect();
            let (_, qt, _) = procrustes::similarity(&a, &b);
            let ang = sta_tfm::calib::geom::rotation_angle(qt * q.transpose()).to_degrees();
            if truth_swaps.iter().any(|v| v[t] == Some(true)) {
                rot_sw.push(ang);
            } else {
                rot_ok.push(ang);
            }
        }
        let p90 = |mut v: Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v.get(v.len() * 9 / 10).copied().unwrap_or(f64::NAN)
        };
        println!(
            "    lift's own rotation per frame away from the clip's, degrees: frames with a swapped view median {:.1} (90% {:.1}, {} frames), others median {:.1} (90% {:.1}, {} frames)",
            median(rot_sw.clone()),
            p90(rot_sw.clone()),
            rot_sw.len(),
            median(rot_ok.clone()),
            p90(rot_ok.clone()),
            rot_ok.len()
        );
        println!(
            "    lift vs truth (clip similarity, units of the pose's extent): median {:.3}, {:.3} with each frame's better labelling; {mirrored} of {} frames fit better with the lift's left and right exchanged ({} of them among the {} frames where some view is swapped)",
            median(err_given),
            median(err_best),
            lift.len(),
            in_swap.0,
            in_swap.1
        );
    }
    let yaw = glam::DMat3::from_rotation_z(30f64.to_radians());
    for (v, cam) in s.cameras.iter().enumerate() {
        let hyps = match sta_tfm::calib::pnp::estimate_view(
            v,
            &s.views[v],
            lift,
            (0.5 * cam.size.0, 0.5 * cam.size.1),
            cam.size.0.max(cam.size.1),
            0,
        ) {
            Ok(h) => h,
            Err(e) => {
                println!("    view {}: {e}", v + 1);
                continue;
            }
        };
        let line: Vec<String> = hyps
            .iter()
            .map(|h| {
                let err = geom::rotation_angle(h.r * q.transpose() * yaw * cam.r.transpose())
                    .to_degrees();
                let wrong = truth_swaps[v]
                    .iter()
                    .zip(&h.swapped)
                    .filter(|(t, h)| t.is_some_and(|t| t != **h))
                    .count();
                format!(
                    "[rot {err:.1} deg, focal {:+.1} %, {} inliers, cost {:.3e}, {} swapped, {wrong} labelled against the truth]",
                    100.0 * (h.f - cam.fx) / cam.fx,
                    h.inliers,
                    h.cost,
                    h.swapped.iter().filter(|x| **x).count()
                )
            })
            .collect();
        println!("    view {}: {}", v + 1, line.join(" "));
    }
}

fn synthetic(
    model: &Model,
    seeds: u64,
    diag: bool,
    swaps: Option<SwapOptions>,
) -> anyhow::Result<()> {
    let show_pnp = std::env::args().any(|a| a == "pnp");
    let focal_sigma = focal_sigma()?;
    // `cams`: every camera's errors, one line each.
    let show_cams = std::env::args().any(|a| a == "cams");
    let arg = |key: &str| std::env::args().find_map(|a| a.strip_prefix(key).map(String::from));
    let detector = detector_terms(&arg("terms=").unwrap_or_else(|| "all".into()))?;
    let only_seed: Option<u64> = arg("seed=").map(|s| s.parse()).transpose()?;
    let only_clip = arg("clip=");
    // `unswap`: each view-frame's truly swapped 2D read back the right way
    // round before anything else (a diagnosis: what the swaps cost).
    let unswap = std::env::args().any(|a| a == "unswap");
    // Outlier keypoints dropped before the lift (as infer --refine does) unless `nospikes`.
    let spikes = !std::env::args().any(|a| a == "nospikes");
    // `truelift`: the true pose as the lift in every condition.
    let true_lift = std::env::args().any(|a| a == "truelift");
    // `pp`: every condition with the true principal points given.
    let pp_all = std::env::args().any(|a| a == "pp");
    if arg("terms=").is_some() || pp_all {
        println!(
            "detector-like terms where on: {detector:?}{}",
            if pp_all {
                "; the true principal points given"
            } else {
                ""
            }
        );
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/mocap");
    let clips: Vec<_> = CLIPS
        .iter()
        .map(|f| {
            motion::load_file(&root.join(f), &LoadOptions::default())
                .and_then(|m| motion::resample(&m, 30.0))
        })
        .collect::<Result<_, _>>()?;
    println!("## (b) synthetic: the rig's cameras (4 views, 1920x1080, focal 1400 px +-5%, principal point +-2%), CMU 02_01 and 12_01 at 30 fps, lifted by the shipped model (or the true pose as the lift), seeds 0-{}", seeds - 1);
    let conditions: Vec<Condition> = if diag {
        // What the centre error comes from: the principal point, the lift, the noise, one at a time.
        let base = cond("", 0.01, false, false);
        let mut v = Vec::new();
        for (name, noise, true_lift, pp_given) in [
            ("1% noise", 0.01, false, false),
            ("1% noise, principal points given", 0.01, false, true),
            ("1% noise, the true pose as the lift", 0.01, true, false),
            (
                "1% noise, the true pose as the lift, principal points given",
                0.01,
                true,
                true,
            ),
            ("no noise, the true pose as the lift", 0.0, true, false),
            (
                "no noise, the true pose as the lift, principal points given",
                0.0,
                true,
                true,
            ),
        ] {
            v.push(Condition {
                name,
                noise,
                true_lift,
                pp_given,
                ..base
            });
        }
        v
    } else {
        vec![
            cond("1% noise", 0.01, false, false),
            Condition {
                true_lift: true,
                ..cond("1% noise, the true pose as the lift", 0.01, false, false)
            },
            cond(
                "1% noise + the rig's detector-like errors",
                0.01,
                true,
                false,
            ),
            cond("3% noise", 0.03, false, false),
            cond(
                "3% noise + the rig's detector-like errors",
                0.03,
                true,
                false,
            ),
            cond("1% noise + swaps + 5% outliers", 0.01, false, true),
        ]
    };
    // `only=TEXT`: the conditions whose name contains TEXT.
    let conditions: Vec<Condition> =
        match std::env::args().find_map(|a| a.strip_prefix("only=").map(String::from)) {
            // `only==NAME`: that condition alone.
            Some(text) => conditions
                .into_iter()
                .filter(|c| match text.strip_prefix('=') {
                    Some(name) => c.name == name,
                    None => c.name.contains(&text),
                })
                .collect(),
            None => conditions,
        };
    // Scenes and the model's lifts, made once per (noise, detector, extra).
    // (clip, seed, scene, the model's lift, the 2D as drawn where swap runs were read back).
    type Views = Vec<Vec<Option<sta_tfm::calib::Keypoints>>>;
    type Made = Vec<(
        usize,
        u64,
        sta_tfm::calib::synth::Scene,
        Vec<[[f32; 3]; J]>,
        Option<Views>,
    )>;
    let mut made: Vec<((u64, bool, bool), Made)> = Vec::new();
    // Per (noise, detector, extra): view-frames truly swapped in the 2D before
    // and after the swap runs are read back, and the frames read back.
    let mut swap_counts: Vec<((u64, bool, bool), [usize; 4])> = Vec::new();
    let count_swapped = |s: &sta_tfm::calib::synth::Scene| {
        true_swaps(s)
            .iter()
            .flatten()
            .filter(|x| **x == Some(true))
            .count()
    };
    for c in &conditions {
        let key = ((c.noise * 1e6) as u64, c.detector, c.extra);
        if made.iter().any(|(k, _)| *k == key) {
            continue;
        }
        let mut list = Vec::new();
        let mut counts = [0usize; 4];
        for (k, m) in clips.iter().enumerate() {
            if only_clip
                .as_ref()
                .is_some_and(|c| !CLIPS[k].contains(c.as_str()))
            {
                continue;
            }
            for seed in 0..seeds {
                if only_seed.is_some_and(|s| s != seed) {
                    continue;
                }
                let n = m.joints.len();
                let opts = SceneOptions {
                    rig: RigConfig {
                        noise: c.noise,
                        kp_drop: (0, 1),
                        flicker: 0.01,
                        seed,
                        detector: if c.detector {
                            detector.clone()
                        } else {
                            DetectorErrors::default()
                        },
                        ..RigConfig::default()
                    },
                    swap_runs: if c.extra {
                        vec![(1, n / 4, n / 4), (3, 0, n / 6)]
                    } else {
                        vec![]
                    },
                    outliers: if c.extra { 0.05 } else { 0.0 },
                    ..SceneOptions::default()
                };
                let mut s = scene(m, &opts)?;
                if unswap {
                    // The truth's labelling restored before the lift (what a perfect
                    // swap handling could do at best).
                    let truth = true_swaps(&s);
                    for (seq, sw) in s.views.iter_mut().zip(&truth) {
                        for (kp, sw) in seq.iter_mut().zip(sw) {
                            if let (Some(kp), Some(true)) = (kp.as_mut(), sw) {
                                *kp = sta_tfm::calib::swap_sides(kp);
                            }
                        }
                    }
                }
                counts[0] += count_swapped(&s);
                if let Some(dir) = arg("dump=") {
                    // The 2D as drawn and the truth's labelling, for study elsewhere.
                    let json = serde_json::json!({
                        "views": s.views,
                        "truth": true_swaps(&s),
                    });
                    let path = Path::new(&dir).join(format!(
                        "{}_{}_{}_{seed}.json",
                        (c.noise * 100.0).round(),
                        c.detector as u8,
                        CLIPS[k].trim_end_matches(".bvh")
                    ));
                    std::fs::write(&path, json.to_string())?;
                }
                if show_pnp {
                    // Per view, frame by frame: the truth ('S' swapped, '.' not, ' '
                    // where the readings are alike or no keypoints) over the labels found ('S').
                    let truth = true_swaps(&s);
                    for (v, seq) in s.views.iter().enumerate() {
                        let found = swaps
                            .map(|o| sta_tfm::calib::swaps::find_swaps(seq, &o))
                            .unwrap_or_default();
                        let line =
                            |f: &dyn Fn(usize) -> char| (0..seq.len()).map(f).collect::<String>();
                        println!(
                            "    view {} truth: {}",
                            v + 1,
                            line(&|t| match truth[v][t] {
                                Some(true) => 'S',
                                Some(false) => '.',
                                None => ' ',
                            })
                        );
                        println!(
                            "    view {} found: {}",
                            v + 1,
                            line(&|t| if found.get(t) == Some(&true) {
                                'S'
                            } else {
                                '.'
                            })
                        );
                    }
                }
                let mut as_read = s.views.clone();
                let mut any_undone = false;
                if let Some(o) = &swaps {
                    let undone = undo_swaps(&mut s.views, o);
                    any_undone = undone.iter().any(|&k| k > 0);
                    counts[2] += undone.iter().sum::<usize>();
                    if show_pnp {
                        println!(
                            "  clip {}, seed {seed}: swap runs read back before the lift, frames per view: {undone:?}",
                            CLIPS[k]
                        );
                    }
                }
                counts[1] += count_swapped(&s);
                if spikes {
                    let dropped = drop_all_spikes(&mut s.views);
                    counts[3] += dropped.iter().sum::<usize>();
                    drop_all_spikes(&mut as_read);
                }
                // As infer --refine: the 2D as drawn is calibrated where the 2D
                // with its swap runs read back is refused.
                let as_read = any_undone.then_some(as_read);
                let lift = if true_lift || conditions.iter().all(|c| c.true_lift) {
                    s.lift.clone()
                } else {
                    model.lift(&s.views)?.poses
                };
                list.push((k, seed, s, lift, as_read));
            }
        }
        made.push((key, list));
        swap_counts.push((key, counts));
    }
    for c in conditions {
        let key = ((c.noise * 1e6) as u64, c.detector, c.extra);
        let list = &made.iter().find(|(k, _)| *k == key).unwrap().1;
        let mut all = Vec::new();
        let mut worst = (0.0, String::new());
        let mut failed = 0;
        let mut times = Vec::new();
        let mut fell_back = 0;
        for (k, seed, s, model_lift, as_read) in list {
            let lift = if c.true_lift || true_lift {
                &s.lift
            } else {
                model_lift
            };
            let truth_swaps = true_swaps(s);
            let t0 = Instant::now();
            let opts = CalibOptions {
                image_size: Some(s.cameras[0].size),
                principal_points: (c.pp_given || pp_all)
                    .then(|| s.cameras.iter().map(|c| (c.cx, c.cy)).collect()),
                focal_sigma,
                ..CalibOptions::default()
            };
            // The fallback lifts again with the model, so not with the true pose as the lift.
            let fallback = if c.true_lift || true_lift {
                None
            } else {
                as_read.as_deref()
            };
            let res = calibrate_or_as_read(model, &s.views, lift, fallback, &opts).map(|r| {
                fell_back += r.relifted.is_some() as usize;
                r.calib
            });
            times.push(t0.elapsed().as_secs_f64());
            let Ok(res) = res else {
                failed += 1;
                if show_pnp {
                    println!(
                        "  clip {}, seed {seed}: refused: {}",
                        CLIPS[*k],
                        res.unwrap_err()
                    );
                }
                continue;
            };
            let errs = camera_errors(&res.cameras, &s.cameras, s.subject_centre());
            if show_pnp {
                let worst = errs.iter().map(|e| e.centre_pct).fold(0.0, f64::max);
                println!(
                    "  clip {}, seed {seed}: worst centre {worst:.2} %, rotations {:?}, swapped {:?}",
                    CLIPS[*k],
                    errs.iter().map(|e| (e.rotation_deg * 100.0).round() / 100.0).collect::<Vec<_>>(),
                    res.swapped
                );
                println!(
                    "    truly swapped view-frames (where the readings differ by over 1 px): {:?} of {:?}",
                    truth_swaps
                        .iter()
                        .map(|v| v.iter().filter(|x| **x == Some(true)).count())
                        .collect::<Vec<_>>(),
                    truth_swaps
                        .iter()
                        .map(|v| v.iter().filter(|x| x.is_some()).count())
                        .collect::<Vec<_>>()
                );
                // The final labelling of every frame (the refinement's choice) against the truth.
                let nv = s.views.len();
                let mut wrong = vec![0usize; nv];
                for t in 0..lift.len() {
                    let obs: Vec<_> = s.views.iter().map(|v| v[t]).collect();
                    if let Some((_, sw)) = res.refiner.frame(&obs, &lift[t], &vec![false; nv]) {
                        for v in 0..nv {
                            wrong[v] += truth_swaps[v][t].is_some_and(|x| x != sw[v]) as usize;
                        }
                    }
                }
                println!("    refined labelling against the truth: {wrong:?} view-frames wrong");
                pnp_report(s, lift, &truth_swaps);
            }
            if show_cams {
                for (v, e) in errs.iter().enumerate() {
                    println!(
                        "  clip {}, seed {seed}, camera {}: rotation {:.2} deg, centre {:.2} %, focal {:+.2} %",
                        CLIPS[*k],
                        v + 1,
                        e.rotation_deg,
                        e.centre_pct,
                        e.focal_pct
                    );
                }
            }
            for (v, e) in errs.iter().enumerate() {
                if e.centre_pct > worst.0 {
                    let cam = &s.cameras[v];
                    worst = (
                        e.centre_pct,
                        format!(
                            "clip {}, seed {seed}, camera {}: centre {:.2} %, rotation {:.2} deg, focal {:+.1} %, principal point {:+.0}, {:+.0} px off the image centre",
                            CLIPS[*k],
                            v + 1,
                            e.centre_pct,
                            e.rotation_deg,
                            e.focal_pct,
                            cam.cx - 0.5 * cam.size.0,
                            cam.cy - 0.5 * cam.size.1
                        ),
                    );
                }
            }
            all.extend(errs);
        }
        println!(
            "{}: {} cameras: {}; {} cameras over 5 % of distance, {} over 2 deg; calibration {:.2} s per clip (median){}",
            c.name,
            all.len(),
            summary(&all),
            all.iter().filter(|e| e.centre_pct > 5.0).count(),
            all.iter().filter(|e| e.rotation_deg > 2.0).count(),
            median(times),
            if failed > 0 { format!("; {failed} clips refused") } else { String::new() }
        );
        if fell_back > 0 {
            println!("  {fell_back} clips refused with the swap runs read back, calibrated on the 2D as drawn (lifted again)");
        }
        println!("  worst centre: {}", worst.1);
        let sc = swap_counts.iter().find(|(k, _)| *k == key).unwrap().1;
        println!(
            "  view-frames truly swapped in the 2D: {} as drawn, {} after the swap runs were read back ({} view-frames read back){}; {} outlier keypoints dropped",
            sc[0],
            sc[1],
            sc[2],
            if swaps.is_none() { " (noundo)" } else { "" },
            sc[3]
        );
    }
    Ok(())
}
