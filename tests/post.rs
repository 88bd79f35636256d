//! Post-processing with known answers: the Butterworth design against the
//! analogue prototype's response, the zero-phase gain and phase on sinusoids,
//! the streamed filters against their whole-signal definitions, gap filling on
//! a straight line, and the look-ahead bound.

use sta_tfm::data::skeleton::J;
use sta_tfm::infer::lift::{PoseFrame, PoseState};
use sta_tfm::infer::post::butterworth::{filtfilt, Design};
use sta_tfm::infer::post::{Filter, Pipeline};
use std::f64::consts::PI;

/// A frame whose joint 0 x carries `x`, other coordinates fixed offsets.
fn frame(t: usize, x: f64, state: PoseState) -> PoseFrame {
    let mut pose = [[0.0f32; 3]; J];
    for (j, q) in pose.iter_mut().enumerate() {
        *q = [j as f32 * 0.1, 0.5, -0.25];
    }
    pose[0][0] = x as f32;
    PoseFrame {
        index: t,
        pose,
        confidence: 0.8,
        joint_confidence: [0.8; J],
        views: 2,
        state,
    }
}

/// Stream `xs` (None: a frame without a pose) through `p`; returns the
/// frames out, and checks order and the look-ahead bound on the way.
fn stream(p: &mut Pipeline, xs: &[Option<f64>]) -> Vec<PoseFrame> {
    let look = p.lookahead();
    let mut out: Vec<PoseFrame> = Vec::new();
    for (t, x) in xs.iter().enumerate() {
        let f = match x {
            Some(v) => frame(t, *v, PoseState::Lifted),
            None => frame(t, 0.0, PoseState::Missing),
        };
        p.push(f, &mut |g| {
            out.push(g);
            Ok(())
        })
        .unwrap();
        assert!(
            out.len() + look > t,
            "frame {t}: only {} out with a look-ahead of {look}",
            out.len()
        );
    }
    p.finish(&mut |g| {
        out.push(g);
        Ok(())
    })
    .unwrap();
    assert_eq!(
        out.iter().map(|f| f.index).collect::<Vec<_>>(),
        (0..xs.len()).collect::<Vec<_>>()
    );
    out
}

#[test]
fn the_butterworth_design_has_the_bilinear_butterworth_response() {
    // Bilinear transform with a prewarped cutoff: |H(f)|^2 = 1 / (1 + (tan(pi f/fs) / tan(pi fc/fs))^(2n)).
    let (fs, fc) = (60.0, 6.0);
    for n in 1..=6 {
        let d = Design::lowpass(n, fc, fs).unwrap();
        for f in [0.0, 1.0, 3.0, 6.0, 10.0, 20.0, 29.0] {
            let r = ((PI * f / fs).tan() / (PI * fc / fs).tan()).powi(2 * n as i32);
            let want = 1.0 / (1.0 + r).sqrt();
            let got = d.gain(f, fs);
            assert!(
                (got - want).abs() < 1e-9,
                "order {n} at {f} Hz: {got} vs {want}"
            );
        }
    }
    // -3 dB at the cutoff for one pass.
    let d = Design::lowpass(2, fc, fs).unwrap();
    assert!((d.gain(fc, fs) - 0.5f64.sqrt()).abs() < 1e-12);
    assert!(Design::lowpass(2, 30.0, 60.0).is_err(), "Nyquist");
    assert!(Design::lowpass(2, 0.0, 60.0).is_err());
}

#[test]
fn sinusoids_come_out_with_the_zero_phase_gain_and_no_lag() {
    let (fs, fc) = (60.0, 6.0);
    let d = Design::lowpass(2, fc, fs).unwrap();
    for f in [1.0, 4.0, 6.0, 9.0, 15.0] {
        let n = 3000;
        let xs: Vec<Option<f64>> = (0..n)
            .map(|t| Some((2.0 * PI * f * t as f64 / fs).sin()))
            .collect();
        let mut p = Pipeline::new(
            0,
            Filter::Butterworth {
                cutoff_hz: fc,
                order: 4,
            },
            fs,
        )
        .unwrap();
        let out = stream(&mut p, &xs);
        // Least-squares fit a sin + b cos over the middle, away from the ends.
        let (mut ss, mut sc, mut cc, mut ys, mut yc) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for t in 500..2500 {
            let w = 2.0 * PI * f * t as f64 / fs;
            let y = out[t].pose[0][0] as f64;
            ss += w.sin() * w.sin();
            sc += w.sin() * w.cos();
            cc += w.cos() * w.cos();
            ys += y * w.sin();
            yc += y * w.cos();
        }
        let det = ss * cc - sc * sc;
        let (a, b) = ((ys * cc - yc * sc) / det, (yc * ss - ys * sc) / det);
        let gain = (a * a + b * b).sqrt();
        let want = d.gain(f, fs).powi(2);
        // f32 storage of the poses limits agreement to about 1e-6; 1e-4 leaves margin.
        assert!(
            (gain - want).abs() < 1e-4,
            "{f} Hz: gain {gain}, expected |H|^2 = {want}"
        );
        assert!(b.atan2(a).abs() < 1e-3, "{f} Hz: phase {}", b.atan2(a));
    }
}

#[test]
fn the_streamed_butterworth_equals_filtfilt_on_each_run() {
    let fs = 100.0;
    // A wandering signal with two frames without a pose splitting it into runs,
    // plus a run shorter than the padding.
    let mut v = 0.3f64;
    let mut xs: Vec<Option<f64>> = (0..3000)
        .map(|t| {
            v += 0.05 * ((t as f64 * 0.37).sin() + (t as f64 * 1.7).cos());
            Some(v)
        })
        .collect();
    for t in [900, 901, 1500, 1505] {
        xs[t] = None;
    }
    for order in [2, 4, 8] {
        let filt = Filter::Butterworth {
            cutoff_hz: 4.0,
            order,
        };
        let mut p = Pipeline::new(0, filt, fs).unwrap();
        let out = stream(&mut p, &xs);
        let d = Design::lowpass(order / 2, 4.0, fs).unwrap();
        let mut t = 0;
        let mut worst = 0.0f64;
        while t < xs.len() {
            if xs[t].is_none() {
                assert_eq!(out[t].state, PoseState::Missing);
                t += 1;
                continue;
            }
            let end = (t..xs.len()).find(|&k| xs[k].is_none()).unwrap_or(xs.len());
            // The definition works on what the stream sees: f32 poses.
            let run: Vec<f64> = xs[t..end]
                .iter()
                .map(|x| x.unwrap() as f32 as f64)
                .collect();
            for (k, want) in filtfilt(&d, &run).into_iter().enumerate() {
                worst = worst.max((out[t + k].pose[0][0] as f64 - want).abs());
            }
            t = end;
        }
        // The truncated backward passes differ by < 1e-9 of the signal's
        // variation; the rest is the f32 rounding of values up to ~5 (3e-7).
        assert!(worst < 1e-6, "order {order}: {worst}");
        // The other coordinates are constant and stay so.
        assert!(out.iter().all(|f| (f.pose[3][1] - 0.5).abs() < 1e-6));
    }
}

#[test]
fn the_streamed_savitzky_golay_equals_the_whole_run_smoother() {
    let mut xs: Vec<Option<f64>> = (0..400)
        .map(|t| Some((t as f64 * 0.21).sin() + 0.01 * ((t * 7919) % 13) as f64))
        .collect();
    // Runs of 6 (shorter than the window), 1, and long ones.
    for t in [100, 107, 109, 300] {
        xs[t] = None;
    }
    for (window, order) in [(9, 2), (5, 3), (21, 2)] {
        let mut p = Pipeline::new(0, Filter::SavGol { window, order }, 30.0).unwrap();
        let out = stream(&mut p, &xs);
        let mut t = 0;
        while t < xs.len() {
            if xs[t].is_none() {
                t += 1;
                continue;
            }
            let end = (t..xs.len()).find(|&k| xs[k].is_none()).unwrap_or(xs.len());
            // smooth() over the run's frames, all 51 channels.
            let rows: Vec<f32> = (t..end)
                .flat_map(|k| {
                    frame(k, xs[k].unwrap(), PoseState::Lifted)
                        .pose
                        .into_iter()
                        .flatten()
                })
                .collect();
            let want = sta_tfm::eval::savgol::smooth(&rows, end - t, J * 3, window, order);
            for k in t..end {
                let got: Vec<f32> = out[k].pose.iter().flatten().copied().collect();
                assert_eq!(
                    got[..],
                    want[(k - t) * J * 3..(k - t + 1) * J * 3],
                    "window {window} frame {k}"
                );
            }
            t = end;
        }
    }
}

#[test]
fn short_gaps_are_filled_on_the_line_and_long_or_open_ones_stay_missing() {
    let line = |t: usize| 0.5 + 0.01 * t as f64;
    let missing = [0, 1, 10, 11, 12, 30, 31, 32, 33, 34, 35, 48, 49];
    let xs: Vec<Option<f64>> = (0..50)
        .map(|t| (!missing.contains(&t)).then(|| line(t)))
        .collect();
    let mut p = Pipeline::new(5, Filter::None, 30.0).unwrap();
    let out = stream(&mut p, &xs);
    for (t, f) in out.iter().enumerate() {
        let want = match t {
            // Before the first pose and after the last: nothing to interpolate from.
            0 | 1 | 48 | 49 => PoseState::Missing,
            // A gap of 6 > 5.
            30..=35 => PoseState::Missing,
            10..=12 => PoseState::Interpolated,
            _ => PoseState::Lifted,
        };
        assert_eq!(f.state, want, "frame {t}");
        if want == PoseState::Interpolated {
            assert!((f.pose[0][0] as f64 - line(t)).abs() < 1e-6, "frame {t}");
            assert_eq!((f.confidence, f.joint_confidence[0]), (0.0, 0.0));
            assert_eq!(f.pose[5], [0.5, 0.5, -0.25], "constant joints stay");
        }
    }
    // Filling then filtering: the filter sees one run across the filled gap.
    let mut p = Pipeline::new(
        5,
        Filter::Butterworth {
            cutoff_hz: 3.0,
            order: 2,
        },
        30.0,
    )
    .unwrap();
    let out = stream(&mut p, &xs);
    // A straight line is unchanged by a zero-phase low-pass away from the run's
    // ends (there the steady-state start leaves a transient, as in filtfilt:
    // 1.3e-4 at the first frame, halving each frame). The run is 2..30, the
    // filled gap 10..12 in its middle; 8 frames in, the transient is < 1e-6.
    for t in 10..=21 {
        let e = (out[t].pose[0][0] as f64 - line(t)).abs();
        assert!(e < 2e-6, "frame {t}: {e}");
    }
}

#[test]
fn a_low_cutoff_at_a_high_rate_streams_in_bounded_memory() {
    // 1 Hz at 240 fps settles slowly; the look-ahead is still bounded and met.
    let mut p = Pipeline::new(
        10,
        Filter::Butterworth {
            cutoff_hz: 1.0,
            order: 4,
        },
        240.0,
    )
    .unwrap();
    let look = p.lookahead();
    assert!(look < 5000, "look-ahead {look}");
    let xs: Vec<Option<f64>> = (0..20_000).map(|t| Some((t as f64 * 0.01).sin())).collect();
    stream(&mut p, &xs);
}

#[test]
fn filter_specs_parse_with_defaults_and_reject_bad_values() {
    let p = |s: &str| s.parse::<Filter>();
    assert_eq!(p("none").unwrap(), Filter::None);
    assert_eq!(
        p("butterworth").unwrap(),
        Filter::Butterworth {
            cutoff_hz: 6.0,
            order: 4
        }
    );
    assert_eq!(
        p("butterworth:8").unwrap(),
        Filter::Butterworth {
            cutoff_hz: 8.0,
            order: 4
        }
    );
    assert_eq!(
        p("butterworth:2.5:6").unwrap(),
        Filter::Butterworth {
            cutoff_hz: 2.5,
            order: 6
        }
    );
    assert_eq!(
        p("savgol").unwrap(),
        Filter::SavGol {
            window: 9,
            order: 2
        }
    );
    assert_eq!(
        p("savgol:15:3").unwrap(),
        Filter::SavGol {
            window: 15,
            order: 3
        }
    );
    for (bad, why) in [
        ("butterworth:6:3", "even"),
        ("butterworth:-1", "positive"),
        ("butterworth:nan", "positive"),
        ("butterworth:x", "not a number"),
        ("savgol:8", "odd"),
        ("savgol:5:5", "below the window"),
        ("kalman", "unknown"),
        ("none:1", "unknown"),
    ] {
        let e = p(bad).unwrap_err().to_string();
        assert!(e.contains(why) && e.contains(bad), "{bad}: {e}");
    }
    // The cutoff must sit below Nyquist at the clip's rate.
    let f = p("butterworth:40").unwrap();
    let e = f.check(60.0).unwrap_err().to_string();
    assert!(e.contains("below half the frame rate"), "{e}");
    assert!(f.check(100.0).is_ok());
}
