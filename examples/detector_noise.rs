//! The 2D errors of a real detector, measured on the bundled sample against
//! calibrated triangulation (docs/RESULTS.md, "Detector errors of the bundled
//! sample"), in the units of the rig's detector terms (`data::rig::detector`):
//!
//!     cargo run --release --example detector_noise [-- VIEW_DIR... CALIB]
//!
//! Per frame and joint seen by k >= 3 views: triangulate with the real
//! calibration (examples/data/pose2sim/Calib.toml), reproject, and divide each
//! residual by the body height in pixels in that view (the vertical extent of
//! the reprojected pose), scaled by sqrt(2k / (2k - 3)) for the 3 degrees of
//! freedom the triangulation fits. From these:
//! - per-joint noise: sigma_j, per coordinate, robust (median residual / 1.1774,
//!   a 2D Gaussian's median radius) and rms, and sigma_j over their mean (the
//!   rig's `joint_scale`);
//! - tails: the fraction of residuals beyond 4 sigma_j (a Gaussian puts 0.03%
//!   there) and their rms size, in body heights;
//! - temporal correlation: lag-1 autocorrelation of each view-joint's residual
//!   over consecutive frames, at the sample's 60 fps (at 30 fps: its square for
//!   an AR(1)), raw and with each view-joint's mean residual removed;
//! - confidence against error: the slope of confidence on g = 1 - exp(-e^2/8)
//!   (e the residual in sigma_j), over the range of confidences (the rig's
//!   `confidence_error` weight);
//! - missing joints: the fraction of view-frame-joints with confidence 0 (the
//!   person seen) and the mean length of their runs;
//! - left/right swaps: view-frames whose 2D fits the projection of the other
//!   views' triangulation better with left and right exchanged (cost under half).

use glam::DVec3;
use sta_tfm::data::camera::{triangulate, Camera};
use sta_tfm::data::skeleton::{H36M_NAMES, J, LEFT_RIGHT};
use sta_tfm::infer::source::{read_view, Options};
use std::path::PathBuf;

type Kp = [[f32; 3]; J];
/// A view-frame's residuals: (du, dv) over the body height, DOF-corrected, and the confidence.
type Residuals = [Option<(f64, f64, f64)>; J];

fn mirror(kp: &Kp) -> Kp {
    let mut m = *kp;
    for &(l, r) in &LEFT_RIGHT {
        m.swap(l, r);
    }
    m
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn percentile(mut v: Vec<f64>, q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

/// Triangulate joint j of frame t from the views in `use_view` that see it.
fn point(
    views: &[Vec<Option<Kp>>],
    cams: &[Camera],
    t: usize,
    j: usize,
    use_view: &dyn Fn(usize) -> bool,
) -> (Option<DVec3>, usize) {
    let obs: Vec<(Camera, f64, f64, f64)> = (0..views.len())
        .filter(|&v| use_view(v))
        .filter_map(|v| {
            let kp = views[v][t]?;
            (kp[j][2] > 0.0).then_some((cams[v], kp[j][0] as f64, kp[j][1] as f64, kp[j][2] as f64))
        })
        .collect();
    (triangulate(&obs), obs.len())
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (dirs, calib): (Vec<PathBuf>, PathBuf) = if args.len() >= 3 {
        let (c, d) = args.split_last().unwrap();
        (d.iter().map(PathBuf::from).collect(), PathBuf::from(c))
    } else {
        let data =
            sta_tfm::infer::demo_data().ok_or_else(|| anyhow::anyhow!("bundled sample missing"))?;
        (
            (1..=4)
                .map(|i| data.join(format!("cam0{i}_json")))
                .collect(),
            data.join("Calib.toml"),
        )
    };
    let views: Vec<Vec<Option<Kp>>> = dirs
        .iter()
        .map(|d| read_view(d, &Options::default()).map(|v| v.frames))
        .collect::<Result<_, _>>()?;
    let cams = sta_tfm::infer::compare::read_calibration(&calib)?;
    anyhow::ensure!(
        cams.len() == views.len(),
        "{} views but {} cameras",
        views.len(),
        cams.len()
    );
    let n = views.iter().map(Vec::len).min().unwrap_or(0);
    let v_n = views.len();

    // residual[v][t][j]: (du, dv) / body height, DOF-corrected; conf; the view's body height.
    let mut res: Vec<Vec<Residuals>> = vec![vec![[None; J]; n]; v_n];
    let mut px = Vec::new();
    for t in 0..n {
        let pts: Vec<(Option<DVec3>, usize)> = (0..J)
            .map(|j| point(&views, &cams, t, j, &|_| true))
            .collect();
        if pts.iter().any(|p| p.0.is_none()) {
            continue;
        }
        for v in 0..v_n {
            let Some(kp) = views[v][t] else { continue };
            let proj: Vec<(f64, f64)> = pts
                .iter()
                .map(|p| {
                    let (u, w, _) = cams[v].project(p.0.unwrap());
                    (u, w)
                })
                .collect();
            let h = proj.iter().map(|p| p.1).fold(f64::MIN, f64::max)
                - proj.iter().map(|p| p.1).fold(f64::MAX, f64::min);
            for j in 0..J {
                let k = pts[j].1;
                if kp[j][2] <= 0.0 || k < 3 {
                    continue;
                }
                let dof = (2.0 * k as f64 / (2.0 * k as f64 - 3.0)).sqrt();
                let (du, dv) = (kp[j][0] as f64 - proj[j].0, kp[j][1] as f64 - proj[j].1);
                px.push((du * du + dv * dv).sqrt());
                res[v][t][j] = Some((du / h * dof, dv / h * dof, kp[j][2] as f64));
            }
        }
    }
    println!("frames {n}, views {v_n}; reprojection error (all joints seen by 3+ views): median {:.1} px, 90th percentile {:.1} px", median(px.clone()), percentile(px, 0.9));

    // Per-joint sigma (per coordinate, fraction of body height).
    let radii = |j: usize| -> Vec<f64> {
        res.iter()
            .flat_map(|vr| {
                vr.iter()
                    .filter_map(move |f| f[j].map(|(a, b, _)| (a * a + b * b).sqrt()))
            })
            .collect()
    };
    let robust: Vec<f64> = (0..J)
        .map(|j| median(radii(j)) / (2.0f64 * 2.0f64.ln()).sqrt())
        .collect();
    let rms: Vec<f64> = (0..J)
        .map(|j| {
            let r = radii(j);
            (r.iter().map(|x| x * x).sum::<f64>() / (2.0 * r.len().max(1) as f64)).sqrt()
        })
        .collect();
    let mean_robust = robust.iter().sum::<f64>() / J as f64;
    println!("\nper-joint noise, per coordinate, % of body height: robust (median), rms; robust / mean of robust");
    for j in 0..J {
        println!(
            "  {:<10} {:>6.2} {:>6.2}   {:.2}",
            H36M_NAMES[j],
            100.0 * robust[j],
            100.0 * rms[j],
            robust[j] / mean_robust
        );
    }
    println!(
        "  mean       {:>6.2} {:>6.2}",
        100.0 * mean_robust,
        100.0 * rms.iter().sum::<f64>() / J as f64
    );
    let scales: Vec<String> = robust
        .iter()
        .map(|s| format!("{:.2}", s / mean_robust))
        .collect();
    println!("  joint_scale = [{}]", scales.join(", "));

    // Tails beyond 4 sigma_j.
    let (mut beyond, mut all, mut tail_sq) = (0usize, 0usize, 0.0f64);
    for j in 0..J {
        for r in radii(j) {
            all += 1;
            if r > 4.0 * robust[j] {
                beyond += 1;
                tail_sq += r * r / 2.0;
            }
        }
    }
    println!("\ntails: {:.2}% of residuals beyond 4 sigma_j (Gaussian: 0.03%), their size {:.1}% of body height (rms per coordinate)",
        100.0 * beyond as f64 / all as f64, 100.0 * (tail_sq / beyond.max(1) as f64).sqrt());

    // Lag-1 autocorrelation over consecutive frames, per view-joint, pooled.
    let autocorr = |demean: bool| -> f64 {
        let (mut num, mut den) = (0.0, 0.0);
        for vr in &res {
            for j in 0..J {
                let seq: Vec<Option<(f64, f64)>> =
                    vr.iter().map(|f| f[j].map(|(a, b, _)| (a, b))).collect();
                let got: Vec<(f64, f64)> = seq.iter().flatten().copied().collect();
                if got.len() < 3 {
                    continue;
                }
                let m = if demean {
                    (
                        got.iter().map(|p| p.0).sum::<f64>() / got.len() as f64,
                        got.iter().map(|p| p.1).sum::<f64>() / got.len() as f64,
                    )
                } else {
                    (0.0, 0.0)
                };
                for w in seq.windows(2) {
                    if let (Some(a), Some(b)) = (w[0], w[1]) {
                        num += (a.0 - m.0) * (b.0 - m.0) + (a.1 - m.1) * (b.1 - m.1);
                    }
                }
                den += got
                    .iter()
                    .map(|p| (p.0 - m.0).powi(2) + (p.1 - m.1).powi(2))
                    .sum::<f64>();
            }
        }
        num / den
    };
    let (raw, demeaned) = (autocorr(false), autocorr(true));
    println!("\ntemporal correlation, lag 1 frame at 60 fps: raw {raw:.2}, per view-joint mean removed {demeaned:.2} (at 30 fps, as AR(1): {:.2}, {:.2})", raw * raw, demeaned * demeaned);

    // Confidence against error.
    let (mut gs, mut cs) = (Vec::new(), Vec::new());
    for vr in &res {
        for f in vr {
            for (j, r) in f.iter().enumerate() {
                if let Some((a, b, c)) = r {
                    let e = (a * a + b * b).sqrt() / robust[j];
                    gs.push(1.0 - (-e * e / 8.0).exp());
                    cs.push(*c);
                }
            }
        }
    }
    let (mg, mc) = (
        gs.iter().sum::<f64>() / gs.len() as f64,
        cs.iter().sum::<f64>() / cs.len() as f64,
    );
    let cov: f64 = gs.iter().zip(&cs).map(|(g, c)| (g - mg) * (c - mc)).sum();
    let var: f64 = gs.iter().map(|g| (g - mg).powi(2)).sum();
    let (clo, chi) = (percentile(cs.clone(), 0.05), percentile(cs.clone(), 0.95));
    let slope = cov / var;
    println!("\nconfidence: 5-95% range {clo:.2}-{chi:.2}, mean {mc:.2}; slope on g(e) {slope:.3}: confidence_error = {:.2}", -slope / (chi - clo));

    // Missing joints (the person seen in the view-frame) and their runs.
    let (mut miss, mut seen, mut runs) = (0usize, 0usize, 0usize);
    for seq in &views {
        for j in 0..J {
            let mut prev = false;
            for f in seq.iter().take(n) {
                let Some(kp) = f else {
                    prev = false;
                    continue;
                };
                let m = kp[j][2] <= 0.0;
                seen += 1;
                miss += m as usize;
                runs += (m && !prev) as usize;
                prev = m;
            }
        }
    }
    let empty: usize = views
        .iter()
        .map(|s| s.iter().take(n).filter(|f| f.is_none()).count())
        .sum();
    println!("\nmissing: {:.2}% of joints in view-frames with a person, in runs of {:.1} frames on average; {empty} view-frames without anyone",
        100.0 * miss as f64 / seen as f64, miss as f64 / runs.max(1) as f64);

    // Left/right swaps: each view against the other views' triangulation.
    let mut swapped = vec![0usize; v_n];
    let mut tested = vec![0usize; v_n];
    for t in 0..n {
        for v in 0..v_n {
            let Some(kp) = views[v][t] else { continue };
            let others: Vec<Option<DVec3>> = (0..J)
                .map(|j| point(&views, &cams, t, j, &|u| u != v).0)
                .collect();
            let cost = |k: &Kp| -> Option<f64> {
                let mut s = 0.0;
                for &(l, r) in &LEFT_RIGHT {
                    for j in [l, r] {
                        let x = others[j]?;
                        if k[j][2] <= 0.0 {
                            return None;
                        }
                        let (u, w, _) = cams[v].project(x);
                        s += ((k[j][0] as f64 - u).powi(2) + (k[j][1] as f64 - w).powi(2)).sqrt();
                    }
                }
                Some(s)
            };
            if let (Some(a), Some(b)) = (cost(&kp), cost(&mirror(&kp))) {
                tested[v] += 1;
                swapped[v] += (b < 0.5 * a) as usize;
            }
        }
    }
    println!(
        "\nleft/right swapped view-frames (of those tested), per view: {}",
        (0..v_n)
            .map(|v| format!("{}/{}", swapped[v], tested[v]))
            .collect::<Vec<_>>()
            .join(", ")
    );
    Ok(())
}
