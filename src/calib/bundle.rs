//! Bundle adjustment of the cameras and the subject's joints.
//!
//! Unknowns: per camera v, a rotation (an axis-angle increment on R_v), the
//! centre C_v and log f_v (7 each); per frame t, the 17 joint positions X_tj
//! and the log of the frame's scale s_t (52 each). Residuals: each view's
//! reprojection error of each joint it sees (pixels / sigma_px, Cauchy loss,
//! weighted by confidence; the view-frame's keypoints read with left and
//! right exchanged where that fits better), and the lift as a shape prior,
//! ((X_tj - X_t0) / s_t - L_tj) / sigma_prior for every joint but the pelvis
//! (L_t: the lifted pose, whose frame is the world's until the gauge is fixed).
//! The prior decides what the views do not (a joint seen by one view), and
//! fixes the rotation of the world; translation and scale are left to the
//! damping and fixed afterwards by [`crate::calib::gauge`].
//!
//! The solver is Levenberg-Marquardt on the normal equations with the
//! camera/frame Schur complement: each frame's 52 x 52 block is factored on its
//! own (rayon over frames), leaving a dense 7V x 7V system for the cameras.
//! It is written here rather than taken from a crate: the crates on
//! crates.io that do nonlinear least squares (levenberg-marquardt, argmin,
//! tiny-solver, factrs) either solve dense Jacobians (100 frames x 17 joints x
//! 4 views make a 13,600 x 5,200 Jacobian, too large to treat densely) or
//! need nalgebra and their own graph types without a robust loss plus a
//! per-frame labelling switch; this problem's structure (one camera and one
//! frame per residual) is exploited in 300 lines, in f64 with glam as the
//! rest of the project is.
//! Legend: V views, T frames, J = 17 joints, B = 52 unknowns per frame.

use super::{geom, mirror_joint, points, Cam, Keypoints};
use crate::data::skeleton::{BONES, J};
use glam::{DMat3, DVec3};
use rayon::prelude::*;

/// Unknowns per frame: 17 joints x 3 and the log of the frame's scale.
pub const B: usize = 3 * J + 1;
/// Unknowns per camera: rotation increment, centre, log focal length.
pub const C: usize = 7;

/// One frame's unknowns and labelling.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameState {
    /// Frame index in the clip.
    pub t: usize,
    /// x: [J] joint positions (world).
    pub x: [DVec3; J],
    /// log of the scale from the lifted pose (lift units) to the world.
    pub log_s: f64,
    /// swapped: [V] whether each view's keypoints are read with left and right exchanged.
    pub swapped: Vec<bool>,
}

/// Weights of the terms.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Weights {
    /// Pixel noise scale (residuals are pixels / sigma_px), one for every view:
    /// a scale per view (each view's median error) was measured worse, on the
    /// bundled sample and on the synthetic scenes (docs/RESULTS.md).
    pub sigma_px: f64,
    /// Shape prior scale, in units of the lifted pose (its extent is 1).
    pub sigma_prior: f64,
    /// Cauchy scale, in units of sigma_px.
    pub cauchy: f64,
    /// bones: [16] the subject's bone lengths ([`BONES`] order, world units),
    /// held the same in every frame; None: no bone-length term.
    pub bones: Option<[f64; BONES.len()]>,
    /// Standard deviation of a frame's bone length about `bones`, as a fraction of it.
    pub sigma_bone: f64,
    /// How far each camera's angle of view may stray from the cameras' common
    /// one: the standard deviation of log(f / larger image side) about its mean
    /// over the cameras (0.05: about 5%); 0: no such term (see [`focal_tie`]).
    pub sigma_focal: f64,
}

/// The data: `obs[v][t]` 2D per view and frame, `lift[t]` the lifted poses.
#[derive(Clone, Copy, Debug)]
pub struct Data<'a> {
    pub obs: &'a [Vec<Option<Keypoints>>],
    pub lift: &'a [[[f32; 3]; J]],
}

impl Data<'_> {
    /// View v's keypoint for joint j at frame t under the labelling: (u, v, confidence).
    fn keypoint(&self, v: usize, t: usize, j: usize, swapped: bool) -> Option<(f64, f64, f64)> {
        let kp = self.obs.get(v)?.get(t)?.as_ref()?;
        let k = kp[if swapped { mirror_joint(j) } else { j }];
        (k[2] > 0.0 && k[0].is_finite() && k[1].is_finite()).then_some((
            k[0] as f64,
            k[1] as f64,
            k[2] as f64,
        ))
    }

    /// Views with a detection at frame t.
    pub fn views_at(&self, t: usize) -> usize {
        self.obs
            .iter()
            .filter(|o| o.get(t).is_some_and(|f| f.is_some()))
            .count()
    }
}

/// Robust cost of one squared normalised residual (Cauchy) and its IRLS weight.
fn cauchy(e2: f64, c2: f64) -> (f64, f64) {
    (0.5 * c2 * (1.0 + e2 / c2).ln(), 1.0 / (1.0 + e2 / c2))
}

/// Iterations stop when a step lowers the cost by less than this fraction.
const STOP: f64 = 1e-9;

/// A joint behind a camera costs as a residual of 100 sigma.
const BEHIND_E2: f64 = 1e4;

/// Reprojection cost of view v at one frame under a labelling.
pub fn view_cost(
    cam: &Cam,
    data: &Data,
    t: usize,
    v: usize,
    x: &[DVec3; J],
    swapped: bool,
    w: &Weights,
) -> f64 {
    let c2 = w.cauchy * w.cauchy;
    (0..J)
        .filter_map(|j| {
            let (u, vv, conf) = data.keypoint(v, t, j, swapped)?;
            let e2 = match cam.project(x[j]) {
                Some((pu, pv)) => {
                    ((pu - u).powi(2) + (pv - vv).powi(2)) / (w.sigma_px * w.sigma_px)
                }
                None => BEHIND_E2,
            };
            Some(conf * cauchy(e2, c2).0)
        })
        .sum()
}

/// bones: [16] the median length of every bone over the frames.
pub fn bone_lengths(frames: &[FrameState]) -> [f64; BONES.len()] {
    std::array::from_fn(|k| {
        let (a, b) = BONES[k];
        super::median(
            frames
                .iter()
                .map(|st| (st.x[a] - st.x[b]).length())
                .collect(),
        )
    })
}

/// Pick each view's labelling at one frame by the lower reprojection cost.
pub fn choose_swaps(cams: &[Cam], data: &Data, st: &mut FrameState, w: &Weights) {
    for (v, cam) in cams.iter().enumerate() {
        let a = view_cost(cam, data, st.t, v, &st.x, false, w);
        let b = view_cost(cam, data, st.t, v, &st.x, true, w);
        st.swapped[v] = b < a;
    }
}

/// One frame's normal equations: cost, the frame block W [B x B] and gradient
/// g [B]; with cameras, their diagonal blocks U [V][C x C], gradients gc [V x C]
/// and the coupling Y [V*C x B] (row-major).
struct Terms {
    cost: f64,
    w: Vec<f64>,
    g: Vec<f64>,
    u: Vec<[[f64; C]; C]>,
    gc: Vec<f64>,
    y: Vec<f64>,
}

impl Terms {
    /// Add one residual row of view v at joint j: its derivatives by the joint
    /// (`jx`) and by the camera (`jc`), weight `wt`, residual `res`.
    #[allow(clippy::too_many_arguments)]
    fn add(
        &mut self,
        v: usize,
        j: usize,
        jx: DVec3,
        jc: &[f64; C],
        wt: f64,
        res: f64,
        with_cams: bool,
    ) {
        let b0 = 3 * j;
        for a in 0..3 {
            self.g[b0 + a] += wt * jx[a] * res;
            for b in 0..3 {
                self.w[(b0 + a) * B + b0 + b] += wt * jx[a] * jx[b];
            }
        }
        if !with_cams {
            return;
        }
        let u = &mut self.u[v];
        for a in 0..C {
            self.gc[v * C + a] += wt * jc[a] * res;
            for b in 0..C {
                u[a][b] += wt * jc[a] * jc[b];
            }
            let row = (v * C + a) * B + b0;
            for b in 0..3 {
                self.y[row + b] += wt * jc[a] * jx[b];
            }
        }
    }
}

fn terms(cams: &[Cam], data: &Data, st: &FrameState, w: &Weights, with_cams: bool) -> Terms {
    let nv = cams.len();
    let mut tm = Terms {
        cost: 0.0,
        w: vec![0.0; B * B],
        g: vec![0.0; B],
        u: if with_cams {
            vec![[[0.0; C]; C]; nv]
        } else {
            vec![]
        },
        gc: if with_cams { vec![0.0; nv * C] } else { vec![] },
        y: if with_cams {
            vec![0.0; nv * C * B]
        } else {
            vec![]
        },
    };
    let c2 = w.cauchy * w.cauchy;
    let inv = 1.0 / w.sigma_px;
    for (v, cam) in cams.iter().enumerate() {
        for j in 0..J {
            let Some((u, vv, conf)) = data.keypoint(v, st.t, j, st.swapped[v]) else {
                continue;
            };
            let p = cam.r * (st.x[j] - cam.c);
            if p.z <= 1e-9 {
                tm.cost += conf * cauchy(BEHIND_E2, c2).0;
                continue;
            }
            let (pu, pv) = (cam.f * p.x / p.z, cam.f * p.y / p.z);
            let ru = (pu + cam.pp.0 - u) * inv;
            let rv = (pv + cam.pp.1 - vv) * inv;
            let e2 = ru * ru + rv * rv;
            let (cost, psi) = cauchy(e2, c2);
            tm.cost += conf * cost;
            let ju = DVec3::new(cam.f / p.z, 0.0, -cam.f * p.x / (p.z * p.z)) * inv;
            let jv = DVec3::new(0.0, cam.f / p.z, -cam.f * p.y / (p.z * p.z)) * inv;
            let sk = geom::skew(p);
            // d/dX = jp R; d/dC = -jp R; d/d(delta) = jp (-[p]x); d/dlog f = the projection.
            let row = |jp: DVec3, img: f64| {
                let jx = cam.r.transpose() * jp;
                let jd = sk * jp;
                (jx, [jd.x, jd.y, jd.z, -jx.x, -jx.y, -jx.z, img])
            };
            let (xu, cu) = row(ju, pu * inv);
            let (xv, cv) = row(jv, pv * inv);
            tm.add(v, j, xu, &cu, conf * psi, ru, with_cams);
            tm.add(v, j, xv, &cv, conf * psi, rv, with_cams);
            // The loss's own curvature (Triggs' correction, as Ceres applies it):
            // the Hessian of rho(|r|^2) / 2 is psi J^T J + 2 rho'' (J^T r)(J^T r)^T,
            // and rho'' = -psi^2 / c^2 for the Cauchy loss. Leaving the second term
            // out overstates the curvature, which along the flattest direction
            // (focal length against distance) shortened every step so much that the
            // adjustment crept for hundreds of iterations. Positive semi-definite
            // while |r|^2 < c^2; beyond, the first term alone.
            if e2 < c2 {
                let gx = xu * ru + xv * rv;
                let gc: [f64; C] = std::array::from_fn(|a| cu[a] * ru + cv[a] * rv);
                tm.add(v, j, gx, &gc, -2.0 * conf * psi * psi / c2, 0.0, with_cams);
            }
        }
    }
    // Shape prior: ((X_j - X_0) / s - L_j) / sigma, for j > 0. Measured in the
    // lift's units (the frame's own scale divides it), the prior is unchanged when
    // the whole world is scaled: in world units it would shrink with the world,
    // and the adjustment would lower its cost by collapsing cameras and poses.
    let l = points(&data.lift[st.t]);
    let k = (-st.log_s).exp() / w.sigma_prior;
    for j in 1..J {
        let d = st.x[j] - st.x[0];
        let r = d * k - l[j] / w.sigma_prior;
        tm.cost += 0.5 * r.length_squared();
        let ds = -d * k;
        for a in 0..3 {
            // Rows of this residual component: +k at X_j, -k at X_0, ds at log s.
            let cols = [(3 * j + a, k), (a, -k), (B - 1, ds[a])];
            for &(ci, vi) in &cols {
                tm.g[ci] += vi * r[a];
                for &(cj, vj) in &cols {
                    tm.w[ci * B + cj] += vi * vj;
                }
            }
        }
    }
    // Bone lengths: (|X_a - X_b| - l_k) / (sigma_bone l_k) for every bone k. The
    // subject does not change size, so each frame's joints are held to one set of
    // lengths; with them a camera's images of the subject near and far tell its
    // focal length from its distance, which a shape prior with a free scale per
    // frame leaves to the noise.
    if let Some(bones) = &w.bones {
        for (k, &(a, b)) in BONES.iter().enumerate() {
            let d = st.x[a] - st.x[b];
            let len = d.length();
            let sig = w.sigma_bone * bones[k];
            if len < 1e-12 || sig.is_nan() || sig <= 0.0 {
                continue;
            }
            let r = (len - bones[k]) / sig;
            tm.cost += 0.5 * r * r;
            let jd = d / (len * sig);
            for i in 0..3 {
                let cols = [(3 * a + i, jd[i]), (3 * b + i, -jd[i])];
                for &(ci, vi) in &cols {
                    tm.g[ci] += vi * r;
                    for &(cj, vj) in &cols {
                        tm.w[ci * B + cj] += vi * vj;
                    }
                }
            }
        }
    }
    tm
}

/// The damped block: W + lambda diag(W) + eps I.
fn damped(w: &[f64], n: usize, lambda: f64) -> Vec<f64> {
    let mut a = w.to_vec();
    for i in 0..n {
        a[i * n + i] += lambda * w[i * n + i] + 1e-9;
    }
    a
}

fn apply_frame(st: &FrameState, dx: &[f64]) -> FrameState {
    let mut n = st.clone();
    for j in 0..J {
        n.x[j] += DVec3::new(dx[3 * j], dx[3 * j + 1], dx[3 * j + 2]);
    }
    n.log_s += dx[B - 1];
    n
}

/// Total cost of the frames (reprojection and prior), of the cameras' focal
/// bounds and of their focal tie.
pub fn total_cost(cams: &[Cam], data: &Data, frames: &[FrameState], w: &Weights) -> f64 {
    frames
        .par_iter()
        .map(|st| terms(cams, data, st, w, false).cost)
        .sum::<f64>()
        + cams.iter().map(|c| focal_bound(c).0).sum::<f64>()
        + focal_tie(cams, w.sigma_focal).0
}

/// The focal tie: 0.5 sum_v ((a_v - mean a) / sigma)^2 over the cameras, a_v =
/// log(f_v / larger image side), the log of the angle of view's scale. Why: a
/// camera whose view of a short clip changes little in depth cannot tell its
/// focal length from its distance (a flat valley of the cost: the noise, the
/// more so when correlated over frames, and the lift's errors moved cameras
/// along it by 10-21% at 1% noise, docs/RESULTS.md), while the cameras of one
/// rig are mostly of one model; the
/// tie lets the views whose focal length the data fix carry the others. Off
/// (sigma 0) for cameras of unrelated models. Returns the cost and its
/// gradient by each camera's log f; the Hessian is (I - 1 1^T / V) / sigma^2
/// (the mean moves with every camera; the gradient's mean terms cancel as the
/// deviations sum to zero).
pub fn focal_tie(cams: &[Cam], sigma: f64) -> (f64, Vec<f64>) {
    let nv = cams.len();
    if sigma <= 0.0 || nv < 2 {
        return (0.0, vec![0.0; nv]);
    }
    let a: Vec<f64> = cams
        .iter()
        .map(|c| (c.f / c.size.0.max(c.size.1).max(1.0)).ln())
        .collect();
    let mean = a.iter().sum::<f64>() / nv as f64;
    let ip = 1.0 / (sigma * sigma);
    let cost = 0.5 * ip * a.iter().map(|x| (x - mean).powi(2)).sum::<f64>();
    (cost, a.iter().map(|x| (x - mean) * ip).collect())
}

/// The focal-length bound of one camera ([`super::pnp::focal_bound`], in
/// log f over the larger image side): (cost, derivative, second derivative) by log f.
fn focal_bound(cam: &Cam) -> (f64, f64, f64) {
    super::pnp::focal_bound((cam.f / cam.size.0.max(cam.size.1).max(1.0)).ln())
}

/// Levenberg-Marquardt on one frame with the cameras fixed (triangulation
/// under the prior). Returns the final cost.
pub fn solve_frame(
    cams: &[Cam],
    data: &Data,
    st: &mut FrameState,
    w: &Weights,
    iters: usize,
) -> f64 {
    let mut lambda = 1e-3;
    let mut tm = terms(cams, data, st, w, false);
    for _ in 0..iters {
        let neg: Vec<f64> = tm.g.iter().map(|g| -g).collect();
        let Some(dx) = geom::solve_spd(damped(&tm.w, B, lambda), B, &neg) else {
            lambda *= 10.0;
            continue;
        };
        let trial = apply_frame(st, &dx);
        let t2 = terms(cams, data, &trial, w, false);
        if t2.cost < tm.cost {
            let small = tm.cost - t2.cost <= STOP * tm.cost;
            *st = trial;
            tm = t2;
            lambda = (lambda / 3.0).max(1e-9);
            if small {
                break;
            }
        } else {
            lambda *= 4.0;
            if lambda > 1e8 {
                break;
            }
        }
    }
    tm.cost
}

/// One frame's part of the reduced camera system at a damping.
struct Reduced {
    /// W'^-1 g [B].
    wg: Vec<f64>,
    /// W'^-1 Y^T: [V*C] columns of B values.
    wy: Vec<f64>,
}

fn reduce(tm: &Terms, nc: usize, lambda: f64) -> Option<Reduced> {
    let mut l = damped(&tm.w, B, lambda);
    if !geom::cholesky(&mut l, B) {
        return None;
    }
    let mut wg = tm.g.clone();
    geom::cholesky_solve(&l, B, &mut wg, 1);
    // Columns of Y^T are the rows of Y.
    let mut wy = tm.y.clone();
    geom::cholesky_solve(&l, B, &mut wy, nc);
    Some(Reduced { wg, wy })
}

/// Statistics of an adjustment.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stats {
    pub iterations: usize,
    pub initial_cost: f64,
    pub final_cost: f64,
}

/// Levenberg-Marquardt over cameras and frames together (the labellings held fixed).
pub fn adjust(
    cams: &mut [Cam],
    data: &Data,
    frames: &mut [FrameState],
    w: &Weights,
    iters: usize,
) -> Stats {
    let nv = cams.len();
    let nc = nv * C;
    let mut lambda = 1e-3;
    let eval = |cams: &[Cam], frames: &[FrameState]| -> Vec<Terms> {
        frames
            .par_iter()
            .map(|st| terms(cams, data, st, w, true))
            .collect()
    };
    let mut tms = eval(cams, frames);
    let bound_cost = |cams: &[Cam]| {
        cams.iter().map(|c| focal_bound(c).0).sum::<f64>() + focal_tie(cams, w.sigma_focal).0
    };
    let mut cost: f64 = tms.iter().map(|t| t.cost).sum::<f64>() + bound_cost(cams);
    let initial = cost;
    let mut it = 0;
    while it < iters {
        it += 1;
        let Some(red) = tms
            .par_iter()
            .map(|tm| reduce(tm, nc, lambda))
            .collect::<Option<Vec<Reduced>>>()
        else {
            lambda *= 10.0;
            continue;
        };
        // S = U - sum Y W'^-1 Y^T, b = -gc + sum Y W'^-1 g.
        let (mut s, mut b) = tms
            .par_iter()
            .zip(&red)
            .map(|(tm, rd)| {
                let mut s = vec![0.0; nc * nc];
                let mut b = vec![0.0; nc];
                for a in 0..nc {
                    let ya = &tm.y[a * B..(a + 1) * B];
                    b[a] += ya.iter().zip(&rd.wg).map(|(p, q)| p * q).sum::<f64>() - tm.gc[a];
                    for k in a..nc {
                        let wk = &rd.wy[k * B..(k + 1) * B];
                        let d: f64 = ya.iter().zip(wk).map(|(p, q)| p * q).sum();
                        s[a * nc + k] -= d;
                    }
                }
                for (v, u) in tm.u.iter().enumerate() {
                    for a in 0..C {
                        for k in a..C {
                            s[(v * C + a) * nc + v * C + k] += u[a][k];
                        }
                    }
                }
                (s, b)
            })
            .reduce(
                || (vec![0.0; nc * nc], vec![0.0; nc]),
                |(mut s1, mut b1), (s2, b2)| {
                    s1.iter_mut().zip(&s2).for_each(|(x, y)| *x += y);
                    b1.iter_mut().zip(&b2).for_each(|(x, y)| *x += y);
                    (s1, b1)
                },
            );
        for a in 0..nc {
            for k in 0..a {
                s[a * nc + k] = s[k * nc + a];
            }
        }
        // Marquardt damping on the camera diagonal (the U part; the frames' part is in W').
        let udiag: Vec<f64> = (0..nc)
            .map(|i| tms.iter().map(|t| t.u[i / C][i % C][i % C]).sum::<f64>())
            .collect();
        for i in 0..nc {
            s[i * nc + i] += lambda * udiag[i] + 1e-9;
        }
        // The focal bounds (on each camera's log f, the last of its unknowns).
        for (v, cam) in cams.iter().enumerate() {
            let (_, g, h) = focal_bound(cam);
            let i = v * C + C - 1;
            s[i * nc + i] += h;
            b[i] -= g;
        }
        // The focal tie, which couples the cameras' log f.
        if w.sigma_focal > 0.0 && nv >= 2 {
            let (_, g) = focal_tie(cams, w.sigma_focal);
            let ip = 1.0 / (w.sigma_focal * w.sigma_focal);
            for v in 0..nv {
                let i = v * C + C - 1;
                b[i] -= g[v];
                for u in 0..nv {
                    let k = u * C + C - 1;
                    s[i * nc + k] += ip * (f64::from(u8::from(u == v)) - 1.0 / nv as f64);
                }
            }
        }
        let Some(dc) = geom::solve_spd(s, nc, &b) else {
            lambda *= 10.0;
            continue;
        };
        let trial_cams: Vec<Cam> = cams
            .iter()
            .enumerate()
            .map(|(v, cam)| {
                let d = &dc[v * C..(v + 1) * C];
                Cam {
                    r: geom::rotation_from_vector(DVec3::new(d[0], d[1], d[2])) * cam.r,
                    c: cam.c + DVec3::new(d[3], d[4], d[5]),
                    f: cam.f * d[6].exp(),
                    ..*cam
                }
            })
            .collect();
        let trial_frames: Vec<FrameState> = frames
            .par_iter()
            .zip(&red)
            .map(|(st, rd)| {
                // dx = -W'^-1 g - W'^-1 Y^T dc.
                let dx: Vec<f64> = (0..B)
                    .map(|i| -rd.wg[i] - (0..nc).map(|k| rd.wy[k * B + i] * dc[k]).sum::<f64>())
                    .collect();
                apply_frame(st, &dx)
            })
            .collect();
        let new_cost = total_cost(&trial_cams, data, &trial_frames, w);
        if new_cost < cost {
            let small = cost - new_cost <= STOP * cost;
            cams.copy_from_slice(&trial_cams);
            frames.clone_from_slice(&trial_frames);
            cost = new_cost;
            lambda = (lambda / 3.0).max(1e-9);
            tms = eval(cams, frames);
            if small {
                break;
            }
        } else {
            lambda *= 4.0;
            if lambda > 1e8 {
                break;
            }
        }
    }
    Stats {
        iterations: it,
        initial_cost: initial,
        final_cost: cost,
    }
}

/// Camera centres and per-frame root and scale from the per-view PnP:
/// C_v = root_t + s_t c_tv with c_tv = -R_v^T tau_tv (the camera centre
/// relative to the pelvis in units of frame t's lifted pose), solved by
/// alternating least squares (C given root and s; root and s per frame given C).
/// `tau[v][t]`.
#[derive(Clone, Debug)]
pub struct Centres {
    /// c: [V] the camera centres (in the lift's frame and units, mean scale 1).
    pub c: Vec<DVec3>,
    /// frames: [T] Some((root, s)) where two or more views had tau.
    pub frames: Vec<Option<(DVec3, f64)>>,
    /// How well the views agree: the rms of C_v - root_t - s_t c_tv over the
    /// rms camera distance (0 for exact data); a view whose rotation is wrong
    /// (the twin of `pnp`) puts its camera somewhere else at every frame.
    pub disagreement: f64,
}

pub fn centres(r: &[DMat3], tau: &[Vec<Option<DVec3>>]) -> Centres {
    let nv = r.len();
    let n = tau.iter().map(Vec::len).max().unwrap_or(0);
    // rel[t][v]: the centre of camera v relative to the pelvis, in frame t's units.
    let rel: Vec<Vec<Option<DVec3>>> = (0..n)
        .map(|t| {
            (0..nv)
                .map(|v| {
                    tau[v]
                        .get(t)
                        .copied()
                        .flatten()
                        .map(|x| -(r[v].transpose() * x))
                })
                .collect()
        })
        .collect();
    let usable: Vec<usize> = (0..n)
        .filter(|&t| rel[t].iter().flatten().count() >= 2)
        .collect();
    let mut root = vec![DVec3::ZERO; n];
    let mut scale = vec![1.0f64; n];
    let mut c = vec![DVec3::ZERO; nv];
    for _ in 0..200 {
        for v in 0..nv {
            let (mut sum, mut k) = (DVec3::ZERO, 0.0);
            for &t in &usable {
                if let Some(x) = rel[t][v] {
                    sum += root[t] + x * scale[t];
                    k += 1.0;
                }
            }
            if k > 0.0 {
                c[v] = sum / k;
            }
        }
        for &t in &usable {
            // min over (root, s) of sum_v |C_v - root - s x_v|^2.
            let obs: Vec<(DVec3, DVec3)> = (0..nv)
                .filter_map(|v| rel[t][v].map(|x| (c[v], x)))
                .collect();
            let k = obs.len() as f64;
            let cm = obs.iter().map(|o| o.0).sum::<DVec3>() / k;
            let xm = obs.iter().map(|o| o.1).sum::<DVec3>() / k;
            let num: f64 = obs.iter().map(|(cv, x)| (*cv - cm).dot(*x - xm)).sum();
            let den: f64 = obs.iter().map(|(_, x)| (*x - xm).length_squared()).sum();
            let s = if den > 1e-12 {
                (num / den).max(1e-3)
            } else {
                scale[t]
            };
            scale[t] = s;
            root[t] = cm - xm * s;
        }
        // Keep the mean scale at 1 (the scale gauge).
        let ms = usable.iter().map(|&t| scale[t]).sum::<f64>() / usable.len().max(1) as f64;
        if ms > 0.0 {
            for &t in &usable {
                scale[t] /= ms;
                root[t] /= ms;
            }
            for x in c.iter_mut() {
                *x /= ms;
            }
        }
    }
    let mut out = vec![None; n];
    let (mut res, mut dist, mut k) = (0.0, 0.0, 0.0);
    for &t in &usable {
        out[t] = Some((root[t], scale[t]));
        for v in 0..nv {
            if let Some(x) = rel[t][v] {
                res += (c[v] - root[t] - x * scale[t]).length_squared();
                dist += (c[v] - root[t]).length_squared();
                k += 1.0;
            }
        }
    }
    let disagreement = if k > 0.0 && dist > 0.0 {
        (res / dist).sqrt()
    } else {
        f64::INFINITY
    };
    Centres {
        c,
        frames: out,
        disagreement,
    }
}

/// The pelvis position at one frame for known cameras and scale s: the linear
/// least squares of (r1 - u' r3) . (root + s L_j - C) = 0 (and v') over every
/// view and joint, u' = (u - cx) / f; one view suffices (the pose's known size
/// fixes the depth). None with fewer than two keypoints.
pub fn init_root(cams: &[Cam], data: &Data, t: usize, swapped: &[bool], s: f64) -> Option<DVec3> {
    let l = points(data.lift.get(t)?);
    let mut a = DMat3::ZERO;
    let mut b = DVec3::ZERO;
    let mut k = 0;
    for (v, cam) in cams.iter().enumerate() {
        let rt = cam.r.transpose();
        for j in 0..J {
            let Some((u, vv, conf)) =
                data.keypoint(v, t, j, swapped.get(v).copied().unwrap_or(false))
            else {
                continue;
            };
            k += 1;
            for (img, row) in [
                ((u - cam.pp.0) / cam.f, rt.x_axis),
                ((vv - cam.pp.1) / cam.f, rt.y_axis),
            ] {
                let n = row - rt.z_axis * img;
                a += DMat3::from_cols(n * n.x, n * n.y, n * n.z) * conf;
                b += n * (n.dot(cam.c - l[j] * s) * conf);
            }
        }
    }
    (k >= 2 && a.determinant().abs() > 1e-18).then(|| a.inverse() * b)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cam(f: f64, size: (f64, f64)) -> Cam {
        Cam {
            r: DMat3::IDENTITY,
            c: DVec3::ZERO,
            f,
            pp: (0.5 * size.0, 0.5 * size.1),
            size,
        }
    }

    #[test]
    fn the_focal_tie_is_zero_for_one_angle_of_view_and_its_derivatives_match_differences() {
        // The same angle of view at two resolutions: no cost, no pull.
        let same = [cam(1400.0, (1920.0, 1080.0)), cam(700.0, (960.0, 540.0))];
        let (c0, g0) = focal_tie(&same, 0.05);
        assert!(
            c0.abs() < 1e-12 && g0.iter().all(|g| g.abs() < 1e-9),
            "{c0} {g0:?}"
        );
        // Off: nothing, whatever the focal lengths.
        let cams = [
            cam(1300.0, (1920.0, 1080.0)),
            cam(1500.0, (1920.0, 1080.0)),
            cam(1800.0, (1080.0, 1920.0)),
        ];
        assert_eq!(focal_tie(&cams, 0.0).0, 0.0);
        // Gradient by log f against central differences (h = 1e-6: the cost is
        // quadratic in log f, so the difference is exact to rounding, ~1e-6 here).
        let h = 1e-6;
        let at = |v: usize, d: f64| {
            let mut c = cams;
            c[v].f *= d.exp();
            c
        };
        let (_, g) = focal_tie(&cams, 0.05);
        for v in 0..cams.len() {
            let fd = (focal_tie(&at(v, h), 0.05).0 - focal_tie(&at(v, -h), 0.05).0) / (2.0 * h);
            assert!(
                (fd - g[v]).abs() <= 1e-5 + 1e-6 * g[v].abs(),
                "camera {v}: {fd} vs {}",
                g[v]
            );
            // The Hessian adjust uses, (delta_uv - 1 / V) / sigma^2, against
            // differences of the gradient.
            for u in 0..cams.len() {
                let du = (focal_tie(&at(v, h), 0.05).1[u] - focal_tie(&at(v, -h), 0.05).1[u])
                    / (2.0 * h);
                let want = (f64::from(u8::from(u == v)) - 1.0 / 3.0) / 0.0025;
                assert!(
                    (du - want).abs() <= 1e-3,
                    "d g_{u} / d log f_{v}: {du} vs {want}"
                );
            }
        }
    }
}
