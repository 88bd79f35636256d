//! Savitzky-Golay smoothing (least-squares polynomial fit in a sliding
//! window, evaluated at the window centre), for the MPL + SG baseline.
//! Near the ends the window is shifted inward and the fitted polynomial is
//! evaluated at the frame's own position, so every frame is smoothed by a fit
//! of the same order and width.

/// Weights w[k] (k = 0..window) such that y_hat(pos) = sum_k w[k] y[k] for a
/// polynomial of `order` fitted to `window` samples at positions 0..window.
pub fn weights(window: usize, order: usize, pos: usize) -> Vec<f64> {
    let m = order + 1;
    // Normal equations (A^T A) c = A^T y with A[k][i] = (k - pos)^i; y_hat(pos) = c_0.
    let mut ata = vec![vec![0.0f64; m]; m];
    for k in 0..window {
        let x = k as f64 - pos as f64;
        for (i, row) in ata.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v += x.powi((i + j) as i32);
            }
        }
    }
    let inv = invert(ata);
    (0..window)
        .map(|k| {
            let x = k as f64 - pos as f64;
            (0..m).map(|j| inv[0][j] * x.powi(j as i32)).sum()
        })
        .collect()
}

fn invert(mut a: Vec<Vec<f64>>) -> Vec<Vec<f64>> {
    let n = a.len();
    let mut inv: Vec<Vec<f64>> = (0..n)
        .map(|i| (0..n).map(|j| (i == j) as u8 as f64).collect())
        .collect();
    for c in 0..n {
        // total_cmp: NaN input gives NaN weights, not a panic.
        let p = (c..n)
            .max_by(|&i, &j| a[i][c].abs().total_cmp(&a[j][c].abs()))
            .unwrap_or(c);
        a.swap(c, p);
        inv.swap(c, p);
        let d = a[c][c];
        for j in 0..n {
            a[c][j] /= d;
            inv[c][j] /= d;
        }
        for r in 0..n {
            if r != c {
                let f = a[r][c];
                for j in 0..n {
                    a[r][j] -= f * a[c][j];
                    inv[r][j] -= f * inv[c][j];
                }
            }
        }
    }
    inv
}

/// Smooth a sequence of `frames` rows of `width` values (row-major) along time.
/// `window` is made odd and at most the sequence length; order < window.
pub fn smooth(x: &[f32], frames: usize, width: usize, window: usize, order: usize) -> Vec<f32> {
    let mut w = window.min(frames);
    if w % 2 == 0 {
        w = w.saturating_sub(1);
    }
    if w <= order || w < 3 {
        return x.to_vec();
    }
    let half = w / 2;
    let mut out = vec![0.0f32; x.len()];
    let mut cache: std::collections::HashMap<usize, Vec<f64>> = Default::default();
    for t in 0..frames {
        let start = t.saturating_sub(half).min(frames - w);
        let pos = t - start;
        let wt = cache.entry(pos).or_insert_with(|| weights(w, order, pos));
        for c in 0..width {
            out[t * width + c] = (0..w)
                .map(|k| wt[k] * x[(start + k) * width + c] as f64)
                .sum::<f64>() as f32;
        }
    }
    out
}
