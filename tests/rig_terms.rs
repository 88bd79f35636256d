//! The wide rig's terms, each measured on generated data against its configured value.

use glam::{DMat3, DVec3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sta_tfm::data::camera::Camera;
use sta_tfm::data::motion::{self, LoadOptions, Motion3d};
use sta_tfm::data::rig::{self, cameras, RigConfig, RigPreset, Subject};
use sta_tfm::data::skeleton::J;
use std::path::Path;

fn walk() -> Motion3d {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/mocap/02_01.amc");
    motion::resample(
        &motion::load_file(&p, &LoadOptions::default()).unwrap(),
        30.0,
    )
    .unwrap()
}

/// `CLIPS` layouts of the wide rig for the walk's subject, each with its subject.
const CLIPS: usize = 500;

fn wide_layouts() -> (RigConfig, Subject, Vec<Vec<Camera>>) {
    layouts_of(RigPreset::Wide.config())
}

fn layouts_of(cfg: RigConfig) -> (RigConfig, Subject, Vec<Vec<Camera>>) {
    let (norm, metres) = rig::normalise_3d(&walk().joints);
    let subject = Subject::of(&norm, &metres);
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let layouts = (0..CLIPS)
        .map(|_| rig::draw_cameras_for(&cfg, &subject, &mut rng))
        .collect();
    (cfg, subject, layouts)
}

fn quantile(mut v: Vec<f64>, q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

#[test]
fn the_walks_subject_is_measured_in_metres() {
    let (norm, metres) = rig::normalise_3d(&walk().joints);
    let s = Subject::of(&norm, &metres);
    // CMU subject 02 walking: an adult's extent (1.5-1.9 m), hips about 0.9 m above the floor.
    assert!((1.5..1.9).contains(&s.metres_per_unit), "{s:?}");
    assert!(
        (-1.1..-0.8).contains(&(s.floor * s.metres_per_unit)),
        "{s:?}"
    );
    assert!((0.5..1.0).contains(&s.reach), "{s:?}");
}

#[test]
fn wide_cameras_span_the_configured_distances_and_heights_aimed_at_the_subject() {
    let (cfg, s, layouts) = wide_layouts();
    let w = cfg.wide.clone().unwrap();
    let (mut dist, mut height) = (Vec::new(), Vec::new());
    for cams in &layouts {
        assert_eq!(cams.len(), cfg.views);
        for c in cams {
            let p = c.centre();
            dist.push(p.truncate().length() * s.metres_per_unit);
            height.push((p.z - s.floor) * s.metres_per_unit);
            // Aimed at the root: the optical axis (third row of R) against the direction to the
            // origin is within the three rotation noises (each up to 3 degrees): sqrt(3) * 3.
            let axis = DVec3::new(c.r.x_axis.z, c.r.y_axis.z, c.r.z_axis.z);
            let off = axis.angle_between(-p).to_degrees();
            assert!(off <= 3.0 * 3f64.sqrt() + 1e-9, "aim off by {off} deg");
            // So the pitch follows the height: a camera well above the root (pitch beyond the
            // aim noise) looks down, one well below looks up.
            let pitch = p.z.atan2(p.truncate().length()).to_degrees();
            if pitch > 3.0 * 3f64.sqrt() {
                assert!(axis.z < 0.0, "a high camera looking up: {p:?} {axis:?}");
            }
            if pitch < -3.0 * 3f64.sqrt() {
                assert!(axis.z > 0.0, "a low camera looking down: {p:?} {axis:?}");
            }
        }
    }
    let n = CLIPS * cfg.views;
    let eps = 1e-9;
    // Uniform draws: every value inside the range, and its quartiles where a uniform puts them
    // (2,000 draws: the quartile's sampling sd is ~1.5% of the range; allow 5%).
    for (name, v, (lo, hi)) in [
        ("distance", dist, w.distance_m),
        ("height", height, w.height_m),
    ] {
        assert_eq!(v.len(), n);
        let (min, max) = (quantile(v.clone(), 0.0), quantile(v.clone(), 1.0));
        assert!(min >= lo - eps && max <= hi + eps, "{name}: {min}..{max}");
        for q in [0.25, 0.5, 0.75] {
            let want = lo + q * (hi - lo);
            let got = quantile(v.clone(), q);
            assert!(
                (got - want).abs() < 0.05 * (hi - lo),
                "{name} quantile {q}: {got:.2}, uniform {want:.2}"
            );
        }
    }
}

#[test]
fn wide_layouts_are_irregular_with_neighbours_at_least_the_gap_apart() {
    let (cfg, _, layouts) = wide_layouts();
    let w = cfg.wide.clone().unwrap();
    let (mut min_gap, mut uneven, mut rings) = (f64::MAX, 0usize, 0usize);
    for cams in &layouts {
        let gaps = cameras::azimuth_gaps_deg(cams);
        assert!((gaps.iter().sum::<f64>() - 360.0).abs() < 1e-6, "{gaps:?}");
        let (lo, hi) = (
            gaps.iter().copied().fold(f64::MAX, f64::min),
            gaps.iter().copied().fold(0.0, f64::max),
        );
        min_gap = min_gap.min(lo);
        // Far from the paper's even 90 degrees: some gap 20 degrees or more off it.
        uneven += (hi - 90.0 > 20.0 || 90.0 - lo > 20.0) as usize;
        // Views are numbered in increasing azimuth (counter-clockwise from above), from any start.
        let az: Vec<f64> = cams.iter().map(cameras::azimuth_deg).collect();
        let turns = (0..az.len())
            .filter(|&v| az[(v + 1) % az.len()] < az[v])
            .count();
        assert_eq!(turns, 1, "not in azimuth order: {az:?}");
    }
    // The configured smallest gap holds exactly (float rounding of the camera centres aside).
    assert!(min_gap >= w.min_gap_deg - 1e-6, "smallest gap {min_gap}");
    assert!(
        min_gap < w.min_gap_deg + 5.0,
        "the gap is never reached: {min_gap}"
    );
    let uneven = uneven as f64 / CLIPS as f64;
    assert!(uneven > 0.6, "only {uneven} of the layouts are uneven");
    // Without jitter a ring subset's gaps are exact multiples of 360/N for one N in V..=12
    // (360 / 30); free layouts never are. 500 layouts at p = 0.3: sd 0.02, allow 0.07.
    let mut exact = RigPreset::Wide.config();
    exact.wide.as_mut().unwrap().ring_jitter_deg = 0.0;
    let (_, _, layouts) = layouts_of(exact);
    for cams in &layouts {
        let gaps = cameras::azimuth_gaps_deg(cams);
        rings += (4..=12).any(|n: usize| {
            let step = 360.0 / n as f64;
            gaps.iter()
                .all(|g| (g / step - (g / step).round()).abs() * step <= 1e-6)
        }) as usize;
    }
    let rings = rings as f64 / CLIPS as f64;
    assert!(
        (rings - w.ring_subset).abs() < 0.07,
        "{rings} of the layouts are ring subsets, configured {}",
        w.ring_subset
    );
}

#[test]
fn wide_lenses_and_images_cover_phones_webcams_and_machine_vision() {
    let (cfg, s, layouts) = wide_layouts();
    let w = cfg.wide.clone().unwrap();
    let (mut portrait, mut shared, mut ratio, mut fill) = (0usize, 0usize, Vec::new(), Vec::new());
    for cams in &layouts {
        shared += cams.iter().all(|c| c.size == cams[0].size) as usize;
        for c in cams {
            let (wd, ht) = c.size;
            let landscape = if wd >= ht { (wd, ht) } else { (ht, wd) };
            assert!(w.image_sizes.contains(&landscape), "{:?}", c.size);
            portrait += (ht > wd) as usize;
            let f = 0.5 * (c.fx + c.fy);
            // Square pixels within 1% each way, principal points within 4% of the centre.
            assert!((c.fx / c.fy - 1.0).abs() <= 2.0 * cfg.focal_noise + 1e-9);
            assert!((c.cx / wd - 0.5).abs() <= cfg.principal_noise + 1e-9);
            assert!((c.cy / ht - 0.5).abs() <= cfg.principal_noise + 1e-9);
            ratio.push(f / wd.max(ht));
            fill.push(f / c.centre().length() / ht);
        }
    }
    let n = (CLIPS * cfg.views) as f64;
    // Each view is portrait with probability 0.3 whether or not it shares the first view's
    // size; ~2,000 views (correlated in pairs of shared layouts): sd ~0.015, allow 0.05.
    let portrait = portrait as f64 / n;
    assert!((portrait - w.portrait).abs() < 0.05, "portrait {portrait}");
    // same_model 0.5, plus the rare independent draws that agree; 500 clips: sd ~0.022.
    let shared = shared as f64 / CLIPS as f64;
    assert!((shared - w.same_model).abs() < 0.08, "shared {shared}");
    // Focal lengths over the long side within the lens range (the framing never needs more
    // with these ranges) and spread over it: phones' ~0.8 and narrow lenses above 1.5 both occur.
    let (lo, hi) = (quantile(ratio.clone(), 0.0), quantile(ratio.clone(), 1.0));
    let slack = 1.0 + cfg.focal_noise;
    assert!(
        lo >= w.focal_long_side.0 / slack && hi <= w.focal_long_side.1 * slack,
        "f / long side {lo}..{hi}"
    );
    assert!(quantile(ratio.clone(), 0.1) < 0.7 && quantile(ratio, 0.9) > 1.3);
    // The subject (extent 1) fills the configured part of the image height.
    let (flo, fhi) = (quantile(fill.clone(), 0.0), quantile(fill, 1.0));
    assert!(
        flo >= w.subject_fill.0 / slack && fhi <= w.subject_fill.1 * slack,
        "fill {flo}..{fhi}"
    );
    let _ = s;
}

#[test]
fn wide_rig_loses_keypoints_outside_the_image_and_keeps_the_rest() {
    let cfg = RigConfig {
        kp_drop: (0, 0),
        noise: 0.0,
        ..RigConfig::wide()
    };
    let m = walk();
    let (mut lost, mut kept) = (0usize, 0usize);
    for clip in 0..20 {
        let mut rng = ChaCha8Rng::seed_from_u64(clip);
        let rc = rig::rig_clip(&cfg, &m, &mut rng).unwrap();
        for (v, cam) in rc.cameras.iter().enumerate() {
            for (noisy, clean) in rc.px[v].iter().zip(&rc.px_clean[v]) {
                for j in 0..J {
                    let inside = (0.0..cam.size.0 as f32).contains(&clean[j][0])
                        && (0.0..cam.size.1 as f32).contains(&clean[j][1]);
                    // Noise 0: a keypoint is lost exactly when its projection is outside.
                    assert_eq!(noisy[j][2] > 0.0, inside, "view {v} joint {j}");
                    lost += !inside as usize;
                    kept += inside as usize;
                }
            }
        }
    }
    // Cameras frame the subject: few keypoints leave the image.
    let rate = lost as f64 / (lost + kept) as f64;
    assert!(rate < 0.05, "{rate} of the keypoints outside the image");
}

/// A camera at `c` looking at the origin with focal `f` and image `size`, principal point at
/// `(px, py)` times the size.
fn camera(c: DVec3, f: f64, size: (f64, f64), pp: (f64, f64)) -> Camera {
    let z = (-c).normalize();
    let x = z.cross(DVec3::Z).normalize();
    let r = DMat3::from_cols(x, z.cross(x), z).transpose();
    Camera {
        fx: f,
        fy: f,
        cx: pp.0 * size.0,
        cy: pp.1 * size.1,
        r,
        t: -(r * c),
        size,
    }
}

#[test]
fn normalised_2d_does_not_depend_on_image_size_aspect_or_principal_point() {
    // The same pose from the same place, through lenses of one field of view (focal in
    // proportion to the image's long side) on landscape, portrait and VGA images, principal
    // points off centre: after normalise_2d the keypoints agree to f32 rounding. Also the
    // bundled sample's camera (1088x1920 portrait, f 1681, cx 533, cy 948).
    let (norm, _) = rig::normalise_3d(&walk().joints);
    let c = DVec3::new(2.0, 1.0, 0.6);
    let cams = [
        camera(c, 1400.0, (1920.0, 1080.0), (0.5, 0.5)),
        camera(c, 1400.0, (1080.0, 1920.0), (0.5, 0.5)),
        camera(c, 1400.0 / 3.0, (640.0, 480.0), (0.45, 0.55)),
        camera(
            c,
            1681.244873,
            (1088.0, 1920.0),
            (532.97 / 1088.0, 948.14 / 1920.0),
        ),
    ];
    let mut worst = 0.0f32;
    for f in norm.iter().step_by(5) {
        let views: Vec<[[f32; 3]; J]> = cams
            .iter()
            .map(|cam| {
                let mut kp = [[0.0f32; 3]; J];
                for j in 0..J {
                    let (u, v, _) = cam.project(f[j]);
                    kp[j] = [u as f32, v as f32, 0.9];
                }
                rig::normalise_2d(&mut kp);
                kp
            })
            .collect();
        for kp in &views[1..] {
            for j in 0..J {
                for k in 0..3 {
                    worst = worst.max((kp[j][k] - views[0][j][k]).abs());
                }
            }
        }
    }
    // Values of order 1 from pixels of order 1000 in f32: rounding ~1e-7 relative, 1e-4 px; 1e-5.
    assert!(worst < 1e-5, "normalised 2D differs by {worst}");
}

#[test]
fn the_paper_preset_is_the_default_rig_and_the_wide_one_validates() {
    assert_eq!(RigPreset::Paper.config(), RigConfig::default());
    assert!(RigConfig::default().wide.is_none());
    RigConfig::wide().validate().unwrap();
    let mut bad = RigConfig::wide();
    bad.wide.as_mut().unwrap().distance_m = (8.0, 2.0);
    let e = bad.validate().unwrap_err().to_string();
    assert!(e.contains("distance_m") && e.contains("8-2"), "{e}");
    // A manifest written before the wide rig existed reads as the paper's rig.
    let mut old = serde_json::to_value(RigConfig::default()).unwrap();
    let o = old.as_object_mut().unwrap();
    o.remove("wide");
    o.remove("lose_outside");
    let back: RigConfig = serde_json::from_value(old).unwrap();
    assert_eq!(back, RigConfig::default());
}

// ---- The detector terms (data::rig::detector), each measured on generated data. ----

use sta_tfm::data::rig::detector::{swap_sides, POSE2SIM_JOINT_SCALE};
use sta_tfm::data::rig::{DetectorErrors, RiggedClip};

/// The paper's rig with only the given detector terms, no dropped keypoints, `clips` clips of the walk.
fn rigged(noise: f64, det: DetectorErrors, clips: u64) -> (RigConfig, Vec<RiggedClip>) {
    let cfg = RigConfig {
        noise,
        kp_drop: (0, 0),
        detector: det,
        ..RigConfig::paper()
    };
    let m = walk();
    let rcs = (0..clips)
        .map(|s| rig::rig_clip(&cfg, &m, &mut ChaCha8Rng::seed_from_u64(100 + s)).unwrap())
        .collect();
    (cfg, rcs)
}

/// Body height in pixels of a clean view-frame, as the rig measures it.
fn body_px(clean: &[[f32; 3]; J]) -> f64 {
    (clean.iter().map(|p| p[1]).fold(f32::MIN, f32::max)
        - clean.iter().map(|p| p[1]).fold(f32::MAX, f32::min)) as f64
}

/// Every keypoint's error in units of eps_v h_t (the paper's sigma): per clip, view, frame, joint.
fn unit_errors(rc: &RiggedClip) -> Vec<Vec<Vec<[f64; 2]>>> {
    (0..rc.px.len())
        .map(|v| {
            rc.px[v]
                .iter()
                .zip(&rc.px_clean[v])
                .map(|(n, c)| {
                    let s = rc.eps_view[v] * body_px(c);
                    (0..J)
                        .map(|j| {
                            [
                                (n[j][0] - c[j][0]) as f64 / s,
                                (n[j][1] - c[j][1]) as f64 / s,
                            ]
                        })
                        .collect()
                })
                .collect()
        })
        .collect()
}

#[test]
fn per_joint_noise_scales_are_what_is_configured() {
    let det = DetectorErrors {
        joint_scale: Some(POSE2SIM_JOINT_SCALE),
        ..Default::default()
    };
    let (_, rcs) = rigged(0.02, det, 10);
    let (mut ss, mut n) = ([0.0f64; J], 0usize);
    for rc in &rcs {
        for view in unit_errors(rc) {
            for frame in view {
                for j in 0..J {
                    ss[j] += frame[j][0].powi(2) + frame[j][1].powi(2);
                }
                n += 2;
            }
        }
    }
    for j in 0..J {
        let measured = (ss[j] / n as f64).sqrt();
        // ~7,000 draws per joint: the sd's standard error is 1/sqrt(2n) ~ 0.85%; allow 4%.
        assert!(
            (measured / POSE2SIM_JOINT_SCALE[j] - 1.0).abs() < 0.04,
            "joint {j}: measured {measured:.3}, configured {}",
            POSE2SIM_JOINT_SCALE[j]
        );
    }
}

#[test]
fn jitter_has_the_configured_lag_one_autocorrelation_and_unchanged_spread() {
    let rho = 0.6;
    let det = DetectorErrors {
        jitter_corr: rho,
        ..Default::default()
    };
    let (_, rcs) = rigged(0.02, det, 10);
    let (mut lag, mut sq, mut n) = (0.0f64, 0.0f64, 0usize);
    for rc in &rcs {
        for view in unit_errors(rc) {
            for t in 1..view.len() {
                for j in 0..J {
                    for k in 0..2 {
                        lag += view[t][j][k] * view[t - 1][j][k];
                        sq += view[t][j][k].powi(2);
                        n += 1;
                    }
                }
            }
        }
    }
    let (measured, sd) = (lag / sq, (sq / n as f64).sqrt());
    // ~120,000 pairs, but correlated over ~(1 + rho) / (1 - rho) = 4 frames: the estimate's
    // standard error is ~0.005; allow 0.03. The spread stays 1 (stationary AR(1)): 3%.
    assert!(
        (measured - rho).abs() < 0.03,
        "lag-1 autocorrelation {measured:.3}, configured {rho}"
    );
    assert!(
        (sd - 1.0).abs() < 0.03,
        "noise sd {sd:.3} of the configured"
    );
}

#[test]
fn outliers_come_at_the_configured_rate_and_size() {
    let det = DetectorErrors {
        outlier_rate: 0.05,
        outlier_scale: 0.3,
        ..Default::default()
    };
    let (_, rcs) = rigged(0.01, det, 10);
    let (mut out, mut all, mut sq) = (0usize, 0usize, 0.0f64);
    for rc in &rcs {
        for (v, view) in rc.px.iter().enumerate() {
            for (noisy, clean) in view.iter().zip(&rc.px_clean[v]) {
                let h = body_px(clean);
                for j in 0..J {
                    let e = [
                        (noisy[j][0] - clean[j][0]) as f64 / h,
                        (noisy[j][1] - clean[j][1]) as f64 / h,
                    ];
                    all += 1;
                    // Beyond 6 sigma of the base noise (eps_v <= 1.5%): a Gaussian never gets there;
                    // an outlier (0.3 per coordinate) almost always does (P = exp(-0.09^2 / 0.18) ~ 0.96).
                    if (e[0] * e[0] + e[1] * e[1]).sqrt() > 6.0 * rc.eps_view[v] {
                        out += 1;
                        sq += (e[0] * e[0] + e[1] * e[1]) / 2.0;
                    }
                }
            }
        }
    }
    let rate = out as f64 / all as f64;
    let size = (sq / out as f64).sqrt();
    // 60,000 keypoints: the rate's sd ~0.0009; 0.05 x ~0.96 seen: allow 0.047 +- 0.006.
    assert!(
        (rate - 0.047).abs() < 0.006,
        "outlier rate {rate:.4}, configured 0.05"
    );
    // ~2,800 outliers: the rms's error ~1.3%, slightly raised by missing the smallest: 6%.
    assert!(
        (size / 0.3 - 1.0).abs() < 0.06,
        "outlier size {size:.3}, configured 0.3"
    );
}

#[test]
fn confidence_falls_with_the_error_by_the_configured_weight() {
    let w = 0.6;
    let det = DetectorErrors {
        confidence_error: w,
        outlier_rate: 0.05,
        outlier_scale: 0.1,
        ..Default::default()
    };
    let (cfg, rcs) = rigged(0.02, det, 10);
    let (lo, hi) = cfg.confidence;
    let (mut gs, mut cs) = (Vec::new(), Vec::new());
    for rc in &rcs {
        for (v, view) in unit_errors(rc).into_iter().enumerate() {
            for (t, frame) in view.into_iter().enumerate() {
                for j in 0..J {
                    let e2 = frame[j][0].powi(2) + frame[j][1].powi(2);
                    gs.push(1.0 - (-e2 / 8.0).exp());
                    cs.push(rc.px[v][t][j][2] as f64);
                }
            }
        }
    }
    let n = gs.len() as f64;
    let (mg, mc) = (gs.iter().sum::<f64>() / n, cs.iter().sum::<f64>() / n);
    let cov: f64 = gs.iter().zip(&cs).map(|(g, c)| (g - mg) * (c - mc)).sum();
    let var: f64 = gs.iter().map(|g| (g - mg).powi(2)).sum();
    let measured = -(cov / var) / (hi - lo);
    // Confidence is linear in g with slope -(hi - lo) w plus independent uniform noise: over
    // 60,000 keypoints the slope's error is ~0.005; allow 0.03 (f32 rounding of pixels aside).
    assert!(
        (measured - w).abs() < 0.03,
        "confidence weight {measured:.3}, configured {w}"
    );
    assert!(cs.iter().all(|c| (lo - 1e-6..=hi + 1e-6).contains(c)));
}

/// Runs of `true` in a sequence: (lengths of the runs, frames outside runs that could start
/// one); a run cut short by the sequence's end is left out of the lengths.
fn runs(seq: &[bool]) -> (Vec<usize>, usize) {
    let (mut lens, mut free, mut cur) = (Vec::new(), 0usize, 0usize);
    for &x in seq {
        if x {
            cur += 1;
        } else {
            if cur > 0 {
                lens.push(cur);
            }
            cur = 0;
            free += 1;
        }
    }
    (lens, free + (cur > 0) as usize)
}

#[test]
fn missed_joints_come_in_runs_of_the_configured_rate_and_length() {
    let det = DetectorErrors {
        miss_rate: 0.01,
        miss_frames: (2, 6),
        ..Default::default()
    };
    let (_, rcs) = rigged(0.01, det, 20);
    let (mut lens, mut free) = (Vec::new(), 0usize);
    for rc in &rcs {
        for view in &rc.px {
            for j in 0..J {
                let missed: Vec<bool> = view.iter().map(|f| f[j][2] == 0.0).collect();
                let (l, f) = runs(&missed);
                lens.extend(l);
                free += f;
            }
        }
    }
    let mean = lens.iter().sum::<usize>() as f64 / lens.len() as f64;
    let rate = lens.len() as f64 / (free + lens.len()) as f64;
    // ~1,100 runs: mean length 4 (sd 1.4, error ~0.05), merged when one starts right after
    // another (p = 0.01): allow 5%; the start rate's error ~3%: 10%.
    assert!(
        (mean / 4.0 - 1.0).abs() < 0.05,
        "miss runs of {mean:.2} frames, configured 2-6"
    );
    assert!(
        (rate / 0.01 - 1.0).abs() < 0.1,
        "miss start rate {rate:.4}, configured 0.01"
    );
    assert!(
        lens.iter().all(|&l| l >= 2),
        "a miss run shorter than 2 frames"
    );
}

#[test]
fn whole_views_swap_left_and_right_in_runs_of_the_configured_rate_and_length() {
    let det = DetectorErrors {
        swap_rate: 0.02,
        swap_frames: (5, 15),
        ..Default::default()
    };
    // Noise 0: a swapped view-frame is exactly the mirrored projection.
    let (_, rcs) = rigged(0.0, det, 40);
    let (mut lens, mut free, mut swapped, mut frames) = (Vec::new(), 0usize, 0usize, 0usize);
    for rc in &rcs {
        for (v, view) in rc.px.iter().enumerate() {
            let flags: Vec<bool> = view
                .iter()
                .zip(&rc.px_clean[v])
                .map(|(n, c)| {
                    let pos = |k: &[[f32; 3]; J]| k.map(|p| [p[0], p[1]]);
                    let is_swapped = pos(n) == pos(&swap_sides(c));
                    assert!(is_swapped || pos(n) == pos(c), "neither swapped nor clean");
                    is_swapped
                })
                .collect();
            swapped += flags.iter().filter(|&&s| s).count();
            frames += flags.len();
            let (l, f) = runs(&flags);
            lens.extend(l);
            free += f;
        }
    }
    let mean = lens.iter().sum::<usize>() as f64 / lens.len() as f64;
    let rate = lens.len() as f64 / (free + lens.len()) as f64;
    let fraction = swapped as f64 / frames as f64;
    // Stationary fraction p L / (p L + 1 - p) = 0.2 / 1.18 = 0.169 for p = 0.02, L = 10.
    // ~200 runs over 14,000 view-frames: run length error ~0.25 frames, and long runs are the
    // likelier to be cut by the clip's end (88 frames) and left out: allow 15%; fraction and
    // rate 20%.
    assert!(
        (mean / 10.0 - 1.0).abs() < 0.15,
        "swap runs of {mean:.2} frames, configured 5-15"
    );
    assert!(
        (rate / 0.02 - 1.0).abs() < 0.2,
        "swap start rate {rate:.4}, configured 0.02"
    );
    assert!(
        (fraction / 0.169 - 1.0).abs() < 0.2,
        "swapped fraction {fraction:.3}"
    );
}

#[test]
fn detector_terms_are_validated_with_the_term_named() {
    RigConfig {
        detector: DetectorErrors::measured(),
        ..RigConfig::wide()
    }
    .validate()
    .unwrap();
    for (det, needle) in [
        (
            DetectorErrors {
                jitter_corr: 1.0,
                ..Default::default()
            },
            "jitter_corr",
        ),
        (
            DetectorErrors {
                miss_frames: (0, 3),
                ..Default::default()
            },
            "miss_frames",
        ),
        (
            DetectorErrors {
                joint_scale: Some([f64::NAN; J]),
                ..Default::default()
            },
            "joint_scale",
        ),
    ] {
        let cfg = RigConfig {
            detector: det,
            ..RigConfig::paper()
        };
        let e = cfg.validate().unwrap_err().to_string();
        assert!(e.contains(needle), "{needle}: {e}");
    }
}

#[test]
fn synth_flags_choose_the_rig_and_detector_and_land_in_the_manifest() {
    let bin = env!("CARGO_BIN_EXE_sta-tfm");
    let clip = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/mocap/02_01.amc");
    let out = std::env::temp_dir().join(format!("sta-synth-rig-{}", std::process::id()));
    let synth = |extra: &[&str]| {
        let _ = std::fs::remove_dir_all(&out);
        let o = std::process::Command::new(bin)
            .args([
                "synth",
                clip.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
            ])
            .args(extra)
            .output()
            .unwrap();
        (
            o.status.code(),
            String::from_utf8_lossy(&o.stderr).to_string(),
        )
    };
    let manifest = || -> RigConfig {
        let m: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("dataset.json")).unwrap())
                .unwrap();
        serde_json::from_value(m["rig"].clone()).unwrap()
    };
    let (code, err) = synth(&["--rig", "paper", "--detector", "none"]);
    assert_eq!(code, Some(0), "{err}");
    assert_eq!(manifest(), RigConfig::paper());
    let (code, err) = synth(&[]);
    assert_eq!(code, Some(0), "{err}");
    let m = manifest();
    assert_eq!(m.wide, RigConfig::wide().wide);
    assert_eq!(m.detector, DetectorErrors::measured());
    let (code, err) = synth(&[
        "--swap-rate",
        "0.1",
        "--swap-frames",
        "3-4",
        "--joint-scale",
        "uniform",
        "--confidence",
        "0.2-0.9",
    ]);
    assert_eq!(code, Some(0), "{err}");
    let m = manifest();
    assert_eq!(
        (m.detector.swap_rate, m.detector.swap_frames),
        (0.1, (3, 4))
    );
    assert_eq!((m.detector.joint_scale, m.confidence), (None, (0.2, 0.9)));
    assert_eq!(
        m.detector.outlier_rate,
        DetectorErrors::measured().outlier_rate
    );
    let (code, err) = synth(&["--joint-scale", "1,2,3"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("--joint-scale") && err.contains("17"), "{err}");
    let _ = std::fs::remove_dir_all(&out);
}
