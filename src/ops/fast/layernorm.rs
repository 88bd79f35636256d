//! Fast f32 LayerNorm (the reference is `layernorm::cpu`): rows in parallel,
//! each row's sums and affine map vectorised; dgamma and dbeta from per-thread
//! partial sums over blocks of rows.
//! Legend: R rows, C channels.

use crate::cpu::{pool, vmath};
use rayon::prelude::*;

/// Rows per parallel block.
const ROWS: usize = 64;

vmath::multiversion! {
    /// One row: y = (x - mean) rstd gamma + beta; returns (mean, rstd).
    fn row_forward(x: &[f32], gamma: &[f32], beta: &[f32], y: &mut [f32], eps: f32) -> (f32, f32) {
        let inv_c = 1.0 / x.len() as f32;
        let mu = vmath::sum(x) * inv_c;
        let mut acc = [0.0f32; 16];
        let mut ch = x.chunks_exact(16);
        for c in &mut ch {
            for (a, &v) in acc.iter_mut().zip(c) {
                *a += (v - mu) * (v - mu);
            }
        }
        let tail: f32 = ch.remainder().iter().map(|&v| (v - mu) * (v - mu)).sum();
        let var = (acc.iter().sum::<f32>() + tail) * inv_c;
        let rs = 1.0 / (var + eps).sqrt();
        for (((o, &v), &g), &b) in y.iter_mut().zip(x).zip(gamma).zip(beta) {
            *o = (v - mu) * rs * g + b;
        }
        (mu, rs)
    }
}

/// (y [R, C], mean [R], rstd [R]); same meaning as `layernorm::cpu::forward`.
pub fn forward(
    x: &[f32],
    gamma: &[f32],
    beta: &[f32],
    c: usize,
    eps: f32,
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let rows = x.len() / c;
    let mut y = pool::take(x.len());
    let (mut mean, mut rstd) = (vec![0.0; rows], vec![0.0; rows]);
    y.par_chunks_mut(ROWS * c)
        .zip(x.par_chunks(ROWS * c))
        .zip(mean.par_chunks_mut(ROWS).zip(rstd.par_chunks_mut(ROWS)))
        .for_each(|((y, x), (m, r))| {
            for (k, (yr, xr)) in y.chunks_exact_mut(c).zip(x.chunks_exact(c)).enumerate() {
                (m[k], r[k]) = row_forward(xr, gamma, beta, yr, eps);
            }
        });
    (y, mean, rstd)
}

vmath::multiversion! {
    /// One row of dx, and its terms of dgamma (+= dy xhat) and dbeta (+= dy).
    fn row_backward(dy: &[f32], x: &[f32], gamma: &[f32], stats: (f32, f32), dx: Option<&mut [f32]>, dg: &mut [f32], db: &mut [f32]) {
        let (mu, rs) = stats;
        let inv_c = 1.0 / x.len() as f32;
        let (mut sg, mut sgx) = ([0.0f32; 16], [0.0f32; 16]);
        let n16 = x.len() / 16 * 16;
        for k0 in (0..n16).step_by(16) {
            for l in 0..16 {
                let k = k0 + l;
                let xh = (x[k] - mu) * rs;
                let g = dy[k] * gamma[k];
                sg[l] += g;
                sgx[l] += g * xh;
            }
        }
        let (mut tg, mut tgx) = (0.0f32, 0.0f32);
        for k in n16..x.len() {
            let xh = (x[k] - mu) * rs;
            let g = dy[k] * gamma[k];
            tg += g;
            tgx += g * xh;
        }
        let sg = (sg.iter().sum::<f32>() + tg) * inv_c;
        let sgx = (sgx.iter().sum::<f32>() + tgx) * inv_c;
        for k in 0..x.len() {
            let xh = (x[k] - mu) * rs;
            dg[k] += dy[k] * xh;
            db[k] += dy[k];
        }
        if let Some(dx) = dx {
            for k in 0..x.len() {
                let xh = (x[k] - mu) * rs;
                dx[k] = rs * (dy[k] * gamma[k] - sg - xh * sgx);
            }
        }
    }
}

/// (dx, dgamma, dbeta); same meaning as `layernorm::cpu::backward` (dx empty when not `need_dx`).
pub fn backward(
    dy: &[f32],
    x: &[f32],
    gamma: &[f32],
    mean: &[f32],
    rstd: &[f32],
    c: usize,
    need_dx: bool,
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let rows = x.len() / c;
    let mut dx = if need_dx {
        pool::take(x.len())
    } else {
        Vec::new()
    };
    let blocks = rows.div_ceil(ROWS);
    let parts = rayon::current_num_threads().clamp(1, blocks.max(1));
    let per = (blocks.div_ceil(parts) * ROWS).max(1); // rows per part
    let run = |p: usize, dx: Option<&mut [f32]>| {
        let (mut dg, mut db) = (vec![0.0f32; c], vec![0.0f32; c]);
        let r0 = p * per;
        let r1 = ((p + 1) * per).min(rows);
        let mut dx = dx;
        for r in r0..r1 {
            let rng = r * c..(r + 1) * c;
            let dxr = dx
                .as_deref_mut()
                .map(|d| &mut d[(r - r0) * c..(r - r0 + 1) * c]);
            row_backward(
                &dy[rng.clone()],
                &x[rng],
                gamma,
                (mean[r], rstd[r]),
                dxr,
                &mut dg,
                &mut db,
            );
        }
        (dg, db)
    };
    let partials: Vec<(Vec<f32>, Vec<f32>)> = if need_dx {
        dx.par_chunks_mut(per * c)
            .enumerate()
            .map(|(p, d)| run(p, Some(d)))
            .collect()
    } else {
        (0..parts).into_par_iter().map(|p| run(p, None)).collect()
    };
    let (mut dg, mut db) = (vec![0.0f32; c], vec![0.0f32; c]);
    for (g, b) in partials {
        dg.iter_mut().zip(&g).for_each(|(u, &v)| *u += v);
        db.iter_mut().zip(&b).for_each(|(u, &v)| *u += v);
    }
    (dx, dg, db)
}
