//! Pose metrics, in millimetres, percent and mm/frame:
//! - MPJPE: mean joint error after scaling the (normalised) prediction to the
//!   ground truth with the least-squares scale (both root-centred);
//! - P-MPJPE: after the per-frame similarity (Procrustes) alignment, reflection excluded;
//! - PCK / P-PCK: percent of joints within 0.2 x torso length (|thorax - pelvis| of the ground truth);
//! - MPJVE / P-MPJVE: velocity error, V_t = X_{t+1} - X_t, of the scale-aligned / aligned sequence;
//! - AP_K, K in {25, 50, 100, 150} mm: percent of frames whose P-MPJPE is below K
//!   (a single subject: each prediction's closest ground truth is its own), and mAP their mean.
//!
//! Means and standard deviations are over sequences (clips), as in the paper's tables.
//! Legend: T frames, J joints.

use crate::data::skeleton::{h36m, J};
use crate::eval::procrustes;
use glam::DVec3;
use std::collections::BTreeMap;

/// AP thresholds in mm.
pub const AP_K: [f64; 4] = [25.0, 50.0, 100.0, 150.0];

/// Mean and standard deviation over sequences (NaN for none: `null` in JSON).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct Stat {
    pub mean: f64,
    pub std: f64,
}

impl<'de> serde::Deserialize<'de> for Stat {
    /// As written: JSON has no NaN, so serde_json writes it as `null`, read back as NaN.
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Stat, D::Error> {
        #[derive(serde::Deserialize)]
        struct Written {
            mean: Option<f64>,
            std: Option<f64>,
        }
        let w = Written::deserialize(d)?;
        Ok(Stat {
            mean: w.mean.unwrap_or(f64::NAN),
            std: w.std.unwrap_or(f64::NAN),
        })
    }
}

impl Stat {
    fn of(v: &[f64]) -> Stat {
        if v.is_empty() {
            return Stat {
                mean: f64::NAN,
                std: f64::NAN,
            };
        }
        let m = v.iter().sum::<f64>() / v.len() as f64;
        let var = v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / v.len() as f64;
        Stat {
            mean: m,
            std: var.sqrt(),
        }
    }
}

/// All metrics of one method.
#[derive(Clone, Debug, Default, serde::Serialize, serde::Deserialize)]
pub struct Summary {
    pub mpjpe: Stat,
    pub p_mpjpe: Stat,
    pub pck: Stat,
    pub p_pck: Stat,
    pub mpjve: Stat,
    pub p_mpjve: Stat,
    pub map: Stat,
    pub ap: [Stat; 4],
    pub sequences: usize,
    pub frames: usize,
}

#[derive(Clone, Debug, Default)]
struct ClipAcc {
    frames: usize,
    mpjpe: f64,
    p_mpjpe: f64,
    pck: f64,
    p_pck: f64,
    vel: f64,
    p_vel: f64,
    vel_n: usize,
    ap: [usize; 4],
}

/// Accumulates windows, grouped by clip.
#[derive(Clone, Debug, Default)]
pub struct Accumulator {
    clips: BTreeMap<usize, ClipAcc>,
}

fn pts(x: &[f32], t: usize) -> Vec<DVec3> {
    (0..J)
        .map(|j| {
            DVec3::new(
                x[(t * J + j) * 3] as f64,
                x[(t * J + j) * 3 + 1] as f64,
                x[(t * J + j) * 3 + 2] as f64,
            )
        })
        .collect()
}

/// The least-squares scale alignment of root-centred `p` onto root-centred `g`.
pub fn scale_align(p: &[DVec3], g: &[DVec3]) -> Vec<DVec3> {
    let (r_p, r_g) = (p[h36m::PELVIS], g[h36m::PELVIS]);
    let pc: Vec<DVec3> = p.iter().map(|q| *q - r_p).collect();
    let num: f64 = pc.iter().zip(g).map(|(a, b)| a.dot(*b - r_g)).sum();
    let den: f64 = pc.iter().map(|a| a.length_squared()).sum();
    let s = if den > 0.0 { num / den } else { 1.0 };
    pc.iter().map(|a| *a * s + r_g).collect()
}

fn mean_err(a: &[DVec3], b: &[DVec3]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (*x - *y).length())
        .sum::<f64>()
        / a.len() as f64
}

fn pck(a: &[DVec3], g: &[DVec3]) -> f64 {
    let thr = 0.2 * (g[h36m::THORAX] - g[h36m::PELVIS]).length();
    100.0
        * a.iter()
            .zip(g)
            .filter(|(x, y)| (**x - **y).length() <= thr)
            .count() as f64
        / a.len() as f64
}

impl Accumulator {
    /// Add one window: pred [T, J, 3] (any scale), gt [T, J, 3] metres, frame weights [T] (0 = padding).
    pub fn add(&mut self, clip: usize, pred: &[f32], gt: &[f32], fw: &[f32]) {
        let t_n = fw.len();
        let acc = self.clips.entry(clip).or_default();
        let mut prev: Option<(Vec<DVec3>, Vec<DVec3>, Vec<DVec3>)> = None;
        for t in 0..t_n {
            if fw[t] <= 0.0 {
                prev = None;
                continue;
            }
            let (p, g) = (pts(pred, t), pts(gt, t));
            let sa = scale_align(&p, &g);
            let pa = procrustes::align(&p, &g);
            let e = 1000.0 * mean_err(&sa, &g);
            let pe = 1000.0 * mean_err(&pa, &g);
            acc.frames += 1;
            acc.mpjpe += e;
            acc.p_mpjpe += pe;
            acc.pck += pck(&sa, &g);
            acc.p_pck += pck(&pa, &g);
            for (k, &kk) in AP_K.iter().enumerate() {
                acc.ap[k] += (pe < kk) as usize;
            }
            if let Some((sa0, pa0, g0)) = &prev {
                let vel = |a: &[DVec3], a0: &[DVec3]| -> Vec<DVec3> {
                    a.iter().zip(a0).map(|(x, y)| *x - *y).collect()
                };
                let vg = vel(&g, g0);
                acc.vel += 1000.0 * mean_err(&vel(&sa, sa0), &vg);
                acc.p_vel += 1000.0 * mean_err(&vel(&pa, pa0), &vg);
                acc.vel_n += 1;
            }
            prev = Some((sa, pa, g));
        }
    }

    /// Mean and std over clips.
    pub fn summary(&self) -> Summary {
        let clips: Vec<&ClipAcc> = self.clips.values().filter(|c| c.frames > 0).collect();
        let per =
            |f: &dyn Fn(&ClipAcc) -> f64| Stat::of(&clips.iter().map(|c| f(c)).collect::<Vec<_>>());
        let velc: Vec<&ClipAcc> = clips.iter().copied().filter(|c| c.vel_n > 0).collect();
        let pv =
            |f: &dyn Fn(&ClipAcc) -> f64| Stat::of(&velc.iter().map(|c| f(c)).collect::<Vec<_>>());
        let ap: [Stat; 4] =
            std::array::from_fn(|k| per(&|c| 100.0 * c.ap[k] as f64 / c.frames as f64));
        Summary {
            mpjpe: per(&|c| c.mpjpe / c.frames as f64),
            p_mpjpe: per(&|c| c.p_mpjpe / c.frames as f64),
            pck: per(&|c| c.pck / c.frames as f64),
            p_pck: per(&|c| c.p_pck / c.frames as f64),
            mpjve: pv(&|c| c.vel / c.vel_n as f64),
            p_mpjve: pv(&|c| c.p_vel / c.vel_n as f64),
            map: per(&|c| {
                AP_K.iter()
                    .enumerate()
                    .map(|(k, _)| 100.0 * c.ap[k] as f64 / c.frames as f64)
                    .sum::<f64>()
                    / AP_K.len() as f64
            }),
            ap,
            sequences: clips.len(),
            frames: clips.iter().map(|c| c.frames).sum(),
        }
    }
}
