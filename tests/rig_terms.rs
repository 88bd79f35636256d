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
