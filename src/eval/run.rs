//! `sta-tfm eval`: test windows regenerated from the dataset's held-out clips
//! under a chosen condition (cameras kept, ordered or random camera dropout,
//! 2D noise, keypoint dropout, window length), then every requested method
//! scored with the paper's metrics.

use crate::data::dataset::{Dataset, Split, SplitChoice};
use crate::data::motion::{self, LoadOptions};
use crate::data::rig::{self, RigConfig, ViewOrder, Window};
use crate::data::skeleton::J;
use crate::error::{Error, Result};
use crate::eval::metrics::{Accumulator, Summary};
use crate::eval::{predict, savgol, triangulation};
use crate::model::batch::{best_yaw, to_anchored_frame, turn_about_z, TargetYaw};
use crate::model::test_time::TestTime;
use crate::model::{LoadedModel, ModelConfig, MplConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::{Path, PathBuf};

/// Which cameras are removed when fewer than all are kept.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum,
)]
#[serde(rename_all = "lowercase")]
pub enum ViewDrop {
    /// Keep views 0..N (the same cameras everywhere).
    Ordered,
    /// Keep N random views per window.
    Random,
}

/// The test condition.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Condition {
    pub views: usize,
    pub drop: ViewDrop,
    /// 2D noise as a fraction of body height (None: the dataset's).
    pub noise: Option<f64>,
    pub kp_drop: Option<(usize, usize)>,
    /// Window length (None: the dataset's).
    pub window: Option<usize>,
    /// Evaluate at most this many windows, evenly spaced over the split (None: all).
    pub max_windows: Option<usize>,
    /// The order each window's views reach the models in (after the cameras
    /// are dropped): `Given` is the rig's (around the subject from its first
    /// camera), `Ring` and `Shuffle` draw one per window, as training does.
    pub view_order: ViewOrder,
    pub seed: u64,
}

impl Default for Condition {
    fn default() -> Self {
        Condition {
            views: 4,
            drop: ViewDrop::Ordered,
            noise: None,
            kp_drop: None,
            window: None,
            max_windows: None,
            view_order: ViewOrder::Given,
            seed: 1234,
        }
    }
}

/// Rebuild test (or val) windows of the dataset under a condition:
/// non-overlapping windows of the held-out clips, with view dropout and
/// flicker off, so the cameras kept are exactly those asked for.
///
/// # Errors
/// When the dataset's clips cannot be re-read.
pub fn windows(
    ds: &Dataset,
    split: SplitChoice,
    cond: &Condition,
) -> Result<(RigConfig, Vec<Window>)> {
    let base = &ds.manifest.rig;
    let cfg = RigConfig {
        noise: cond.noise.unwrap_or(base.noise),
        kp_drop: cond.kp_drop.unwrap_or(base.kp_drop),
        window: cond.window.unwrap_or(base.window),
        // Non-overlapping windows, so no frame is counted twice.
        stride: cond.window.unwrap_or(base.window),
        view_drop: 0.0,
        flicker: 0.0,
        seed: base.seed ^ cond.seed,
        ..base.clone()
    };
    if cond.views == 0 || cond.views > cfg.views {
        return Err(Error::Invalid(format!(
            "--views {}: the rig has {} cameras",
            cond.views, cfg.views
        )));
    }
    let mut out = Vec::new();
    let mut rng = ChaCha8Rng::seed_from_u64(cond.seed);
    // Its own stream, so the cameras a Random drop keeps do not change with the order.
    let mut order_rng = ChaCha8Rng::seed_from_u64(cond.seed ^ 0x004f_5244_4552);
    for (i, c) in ds.manifest.clips.iter().enumerate() {
        // `all` is every clip once: an augmented copy repeats its clip.
        if !split.includes(c.split) || (split == SplitChoice::All && c.augment.is_some()) {
            continue;
        }
        let m = motion::load_file(&PathBuf::from(&c.path), &LoadOptions::default())?;
        let m = match &c.augment {
            Some(a) => a.apply(&m)?,
            None => m,
        };
        let m = motion::resample(&m, cfg.fps)?;
        for mut w in rig::clip_windows(&cfg, &m, i)? {
            let keep: Vec<usize> = match cond.drop {
                ViewDrop::Ordered => (0..cond.views).collect(),
                ViewDrop::Random => {
                    let mut v: Vec<usize> = (0..cfg.views).collect();
                    for k in (1..v.len()).rev() {
                        v.swap(k, rng.random_range(0..=k));
                    }
                    v.truncate(cond.views);
                    v
                }
            };
            for v in 0..cfg.views {
                if !keep.contains(&v) {
                    let t_n = cfg.window;
                    w.mask[v * t_n..(v + 1) * t_n]
                        .iter_mut()
                        .for_each(|x| *x = 0.0);
                    let b = v * t_n * J * 3;
                    w.x2d[b..b + t_n * J * 3].iter_mut().for_each(|x| *x = 0.0);
                    w.x2d_px[b..b + t_n * J * 3]
                        .iter_mut()
                        .for_each(|x| *x = 0.0);
                }
            }
            if cond.view_order != ViewOrder::Given {
                w = w.with_view_order(&cond.view_order.draw(cfg.views, &mut order_rng));
            }
            out.push(w);
        }
    }
    if let Some(m) = cond.max_windows {
        if out.len() > m && m > 0 {
            let n = out.len();
            out = (0..m).map(|k| out[k * n / m].clone()).collect();
        }
    }
    Ok((cfg, out))
}

/// One method's scores.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct Row {
    pub model: String,
    pub views: usize,
    #[serde(flatten)]
    pub summary: Summary,
}

/// Score multi-view predictions [T, J, 3] per window against the windows'
/// ground truth in their anchored frame (`model::batch::to_anchored_frame`,
/// the frame the multi-view models predict in).
pub fn score(ws: &[&Window], preds: &[Vec<f32>]) -> Summary {
    score_yaw(TargetYaw::Anchored, ws, preds)
}

/// [`score`] for a model trained with target yaw `yaw`: with `free`, each window's
/// anchored ground truth is first turned about Z onto its prediction
/// (`model::batch::best_yaw`, frame weights as in training), since such a model
/// states no yaw. Only MPJPE, PCK and MPJVE can change: the P- metrics align
/// every frame's rotation anyway.
pub fn score_yaw(yaw: TargetYaw, ws: &[&Window], preds: &[Vec<f32>]) -> Summary {
    let mut acc = Accumulator::default();
    for (w, p) in ws.iter().zip(preds) {
        let gt = to_anchored_frame(&w.target_m, w);
        let gt = match yaw {
            TargetYaw::Anchored => gt,
            TargetYaw::Free => turn_about_z(&gt, best_yaw(p, &gt, &w.frame_weight)),
        };
        acc.add(w.clip, p, &gt, &w.frame_weight);
    }
    acc.summary()
}

/// Score a model's predictions: multi-view models against the world ground truth; a
/// monocular model (its view 0) against view 0's camera-frame ground truth, on the
/// frames where view 0 sees the subject.
pub fn score_model(monocular: bool, ws: &[&Window], preds: &[Vec<f32>], frames: usize) -> Summary {
    score_model_yaw(monocular, TargetYaw::Anchored, ws, preds, frames)
}

/// [`score_model`] for a model trained with target yaw `yaw` (multi-view models: see
/// [`score_yaw`]; a monocular model's camera frame has its yaw).
pub fn score_model_yaw(
    monocular: bool,
    yaw: TargetYaw,
    ws: &[&Window],
    preds: &[Vec<f32>],
    frames: usize,
) -> Summary {
    if !monocular {
        return score_yaw(yaw, ws, preds);
    }
    let mut acc = Accumulator::default();
    for (w, p) in ws.iter().zip(preds) {
        let gt = crate::model::batch::to_camera_frame(&w.target_m, w, 0, frames);
        let fw: Vec<f32> = (0..frames).map(|t| w.frame_weight[t] * w.mask[t]).collect();
        acc.add(w.clip, p, &gt, &fw);
    }
    acc.summary()
}

/// Triangulation of every window, turned from the world into the window's
/// anchored frame so it is scored like the learned models.
pub fn triangulate_all(ws: &[&Window], views: usize, frames: usize) -> Vec<Vec<f32>> {
    ws.iter()
        .map(|w| {
            let world = triangulation::triangulate_window(w, views, frames);
            to_anchored_frame(&world, w)
        })
        .collect()
}

/// Savitzky-Golay filtering of predictions over each window's frames.
pub fn filter_all(preds: &[Vec<f32>], frames: usize, window: usize, order: usize) -> Vec<Vec<f32>> {
    preds
        .iter()
        .map(|p| savgol::smooth(p, frames, J * 3, window, order))
        .collect()
}

/// Choose the Savitzky-Golay window (odd, 5..=31) and order (2 or 3) with the lowest
/// P-MPJPE on `val` windows of an MPL model.
///
/// # Errors
/// On model errors.
pub fn choose_savgol(
    mpl: &LoadedModel,
    val: &[&Window],
    views: usize,
    frames: usize,
    test_time: TestTime,
) -> Result<(usize, usize, f64)> {
    let preds = predict::predict(
        mpl,
        val,
        views,
        frames,
        16,
        0,
        TargetYaw::Anchored,
        test_time,
    )?;
    let mut best = (0, 0, f64::INFINITY);
    for order in [2usize, 3] {
        for w in (5..=31).step_by(2) {
            if w > frames {
                continue;
            }
            let s = score(val, &filter_all(&preds, frames, w, order))
                .p_mpjpe
                .mean;
            if s < best.2 {
                best = (w, order, s);
            }
        }
    }
    Ok(best)
}

/// The paper-style table: one row per method, mean ± std per metric.
pub fn table(rows: &[Row]) -> String {
    let f = |s: &crate::eval::metrics::Stat| format!("{:.1} ± {:.1}", s.mean, s.std);
    let mut out = String::new();
    out.push_str("| model | views | MPJPE (mm) | P-MPJPE (mm) | PCK (%) | P-PCK (%) | MPJVE (mm/frame) | P-MPJVE (mm/frame) | mAP (%) |\n");
    out.push_str("|---|---|---|---|---|---|---|---|---|\n");
    for r in rows {
        let s = &r.summary;
        out.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            r.model,
            r.views,
            f(&s.mpjpe),
            f(&s.p_mpjpe),
            f(&s.pck),
            f(&s.p_pck),
            f(&s.mpjve),
            f(&s.p_mpjve),
            f(&s.map)
        ));
    }
    out
}

/// A method compared with the model.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Baseline {
    /// DLT triangulation with the rig's true cameras (which STA-TFM does not need).
    Triangulation,
    /// The MPL baseline (needs its weights).
    Mpl,
    /// MPL smoothed by a Savitzky-Golay filter chosen on the validation split.
    MplSg,
}

/// What `sta-tfm eval` was asked for.
#[derive(Clone, Debug)]
pub struct EvalRequest {
    pub weights: Option<PathBuf>,
    pub mpl_weights: Option<PathBuf>,
    pub baselines: Vec<Baseline>,
    pub condition: Condition,
    pub split: SplitChoice,
    /// How the models (STA-TFM and MPL alike) are run on each window.
    pub test_time: TestTime,
}

/// Evaluate the requested methods under the condition.
///
/// # Errors
/// On missing MPL weights, or model/data errors.
pub fn evaluate(
    ds: &Dataset,
    req: &EvalRequest,
    device: &crate::tensor::Device,
) -> Result<Vec<Row>> {
    evaluate_with(ds, req, device, None)
}

/// [`evaluate`], and with `render` = Some(path) a PNG of the first frame of
/// `RENDER_SAMPLES` evenly spaced test windows: the ground truth, then every
/// method's prediction, each similarity-aligned to the ground truth (as
/// P-MPJPE scores it) and drawn over it in grey, from the front and the side.
///
/// # Errors
/// As [`evaluate`], or when the picture cannot be written.
pub fn evaluate_with(
    ds: &Dataset,
    req: &EvalRequest,
    device: &crate::tensor::Device,
    render: Option<&Path>,
) -> Result<Vec<Row>> {
    let (cfg, ws) = windows(ds, req.split, &req.condition)?;
    let refs: Vec<&Window> = ws.iter().collect();
    let (views, frames) = (cfg.views, cfg.window);
    let mut rows = Vec::new();
    // (row label, predictions) for the picture.
    let mut shown: Vec<(String, Vec<Vec<f32>>)> = Vec::new();
    if let Some(p) = &req.weights {
        let file = crate::io::tensors::read(p)?;
        let m = LoadedModel::from_file(&file, p, device)?;
        // A yaw-free model (train --target-yaw free) is scored after each window's best yaw.
        let yaw = TargetYaw::from_metadata(&file.metadata, p)?;
        drop(file);
        let mono = m.kind().is_monocular();
        let name = match (mono, yaw) {
            (true, _) => format!("{} (1 view)", m.arch()),
            (false, TargetYaw::Free) => format!("{} (yaw-free)", m.arch()),
            (false, TargetYaw::Anchored) => m.arch().to_string(),
        };
        let preds = predict::predict(&m, &refs, views, frames, 16, 0, yaw, req.test_time)?;
        let summary = score_model_yaw(mono, yaw, &refs, &preds, frames);
        rows.push(Row {
            model: name.clone(),
            views: if mono { 1 } else { req.condition.views },
            summary,
        });
        if render.is_some() {
            shown.push((name, preds));
        }
    }
    let wants = |b: Baseline| req.baselines.contains(&b);
    if wants(Baseline::Mpl) || wants(Baseline::MplSg) {
        let p = req.mpl_weights.as_ref().ok_or_else(|| Error::Invalid("the mpl baselines need --mpl-weights FILE (train one with `sta-tfm train --arch mpl`)".into()))?;
        let m = LoadedModel::load(p, device)?;
        if m.arch() != MplConfig::ARCH {
            return Err(Error::Invalid(format!(
                "{}: --mpl-weights holds a {} model",
                p.display(),
                m.arch()
            )));
        }
        // MPL has per-view weights and an anchored target.
        let preds = predict::predict(
            &m,
            &refs,
            views,
            frames,
            16,
            0,
            TargetYaw::Anchored,
            req.test_time,
        )?;
        if wants(Baseline::Mpl) {
            rows.push(Row {
                model: "mpl".into(),
                views: req.condition.views,
                summary: score(&refs, &preds),
            });
        }
        if wants(Baseline::MplSg) {
            let val = ds.load(Split::Val)?;
            let vr: Vec<&Window> = val.iter().take(200).collect();
            let (w, order, _) = choose_savgol(&m, &vr, views, frames, req.test_time)?;
            let smoothed = filter_all(&preds, frames, w, order);
            rows.push(Row {
                model: format!("mpl-sg (window {w}, order {order})"),
                views: req.condition.views,
                summary: score(&refs, &smoothed),
            });
            if render.is_some() {
                shown.push(("mpl-sg".into(), smoothed));
            }
        }
        if render.is_some() && wants(Baseline::Mpl) {
            shown.push(("mpl".into(), preds));
        }
    }
    if wants(Baseline::Triangulation) {
        let tri = triangulate_all(&refs, views, frames);
        rows.push(Row {
            model: "triangulation".into(),
            views: req.condition.views,
            summary: score(&refs, &tri),
        });
        if render.is_some() {
            shown.push(("triangulation".into(), tri));
        }
    }
    if let Some(out) = render {
        render_comparison(out, &refs, &shown)?;
    }
    Ok(rows)
}

/// Test windows shown by `eval --render`.
pub const RENDER_SAMPLES: usize = 4;

fn render_comparison(out: &Path, ws: &[&Window], shown: &[(String, Vec<Vec<f32>>)]) -> Result<()> {
    use crate::data::skeleton::h36m;
    use crate::viz::{self, Canvas};
    use glam::DVec3;
    if ws.is_empty() {
        return Err(Error::Invalid(format!(
            "--render {}: no test windows to draw",
            out.display()
        )));
    }
    const PANEL: usize = 200;
    let picks: Vec<usize> = (0..RENDER_SAMPLES.min(ws.len()))
        .map(|k| k * ws.len() / RENDER_SAMPLES.min(ws.len()))
        .collect();
    let pose = |v: &[f32], t: usize| -> [[f32; 3]; J] {
        std::array::from_fn(|j| {
            [
                v[(t * J + j) * 3],
                v[(t * J + j) * 3 + 1],
                v[(t * J + j) * 3 + 2],
            ]
        })
    };
    let cols = 1 + shown.len();
    let mut c = Canvas::new(PANEL * cols, 30 + 2 * PANEL * picks.len(), viz::WHITE);
    c.text(
        6,
        8,
        "GROUND TRUTH, THEN EACH METHOD ALIGNED TO IT (GREY)",
        if cols > 3 { 2 } else { 1 },
        viz::BLACK,
    );
    for (r, &wi) in picks.iter().enumerate() {
        let w = ws[wi];
        // The first frame (a window always starts on real data; padding is at the end).
        let t = 0;
        // Metres, so the aligned error reads in mm as P-MPJPE scores it.
        let gt = pose(&w.target_m, t);
        let gt_v: Vec<DVec3> = gt
            .iter()
            .map(|q| DVec3::new(q[0] as f64, q[1] as f64, q[2] as f64))
            .collect();
        // Face the viewer: the hips' left-right line runs across the front panel.
        let hip = gt_v[h36m::L_HIP] - gt_v[h36m::R_HIP];
        let az = (hip.y.atan2(hip.x) as f32).to_degrees();
        let extent = gt
            .iter()
            .flat_map(|q| q.iter().map(|c| c.abs()))
            .fold(0.3f32, f32::max)
            * 1.1;
        let y0 = 30 + 2 * PANEL * r;
        c.paste(
            &viz::panel_3d_over(
                &gt,
                None,
                PANEL,
                az,
                extent,
                &format!("CLIP {} FRONT", w.clip),
            ),
            0,
            y0,
        );
        c.paste(
            &viz::panel_3d_over(&gt, None, PANEL, az + 90.0, extent, "SIDE"),
            0,
            y0 + PANEL,
        );
        for (k, (name, preds)) in shown.iter().enumerate() {
            let p = pose(&preds[wi], t);
            let pv: Vec<DVec3> = p
                .iter()
                .map(|q| DVec3::new(q[0] as f64, q[1] as f64, q[2] as f64))
                .collect();
            let al = crate::eval::procrustes::align(&pv, &gt_v);
            let a: [[f32; 3]; J] =
                std::array::from_fn(|j| [al[j].x as f32, al[j].y as f32, al[j].z as f32]);
            let mm = 1000.0 * (0..J).map(|j| (al[j] - gt_v[j]).length()).sum::<f64>() / J as f64;
            let label = format!("{} {mm:.0}MM", name.to_uppercase());
            let x = PANEL * (k + 1);
            c.paste(
                &viz::panel_3d_over(&a, Some(&gt), PANEL, az, extent, &label),
                x,
                y0,
            );
            c.paste(
                &viz::panel_3d_over(&a, Some(&gt), PANEL, az + 90.0, extent, ""),
                x,
                y0 + PANEL,
            );
        }
    }
    c.save_png(out)
}

/// The JSON form: {"rows": [{"model", "views", "mpjpe": {"mean", "std"}, ...}]}.
pub fn to_json(rows: &[Row]) -> serde_json::Value {
    serde_json::json!({ "rows": rows })
}
