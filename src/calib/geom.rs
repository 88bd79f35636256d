//! Small geometry and dense linear algebra for calibration: rotation vectors
//! (Rodrigues / axis-angle, as OpenCV and Pose2Sim store rotations), the
//! nearest rotation to a 3x3 matrix, in-place Cholesky solves for the bundle
//! adjustment's blocks, and the normal of a least-squares plane.

use glam::{DMat3, DQuat, DVec3};

/// Rotation matrix of a rotation vector (axis times angle in radians; OpenCV's `Rodrigues`).
pub fn rotation_from_vector(v: DVec3) -> DMat3 {
    let a = v.length();
    if a < 1e-12 {
        // First order: I + [v]x (exact to the precision of f64 at this size).
        return DMat3::from_cols(
            DVec3::new(1.0, v.z, -v.y),
            DVec3::new(-v.z, 1.0, v.x),
            DVec3::new(v.y, -v.x, 1.0),
        );
    }
    DMat3::from_axis_angle(v / a, a)
}

/// Rotation vector of a rotation matrix, angle in [0, pi]. Uses atan2 on the
/// quaternion, so small angles keep full precision (acos would lose half the digits).
pub fn vector_from_rotation(r: DMat3) -> DVec3 {
    let mut q = DQuat::from_mat3(&r).normalize();
    if q.w < 0.0 {
        q = -q;
    }
    let v = DVec3::new(q.x, q.y, q.z);
    let s = v.length();
    if s < 1e-300 {
        return 2.0 * v;
    }
    v * (2.0 * s.atan2(q.w) / s)
}

/// Angle of a rotation matrix (radians, in [0, pi]).
pub fn rotation_angle(r: DMat3) -> f64 {
    vector_from_rotation(r).length()
}

/// The rotation R maximising tr(R^T A) (the nearest rotation in the Frobenius
/// sense, reflections excluded), by Horn's quaternion method through
/// [`crate::eval::procrustes::similarity`]: aligning the points +-e_i onto
/// +-A e_i maximises sum_i (A e_i) . (R e_i) = tr(R^T A).
pub fn nearest_rotation(a: DMat3) -> DMat3 {
    let e = [DVec3::X, DVec3::Y, DVec3::Z];
    let from: Vec<DVec3> = e.iter().chain(&e.map(|x| -x)).copied().collect();
    let to: Vec<DVec3> = (0..3)
        .map(|i| a.col(i))
        .chain((0..3).map(|i| -a.col(i)))
        .collect();
    crate::eval::procrustes::similarity(&from, &to).1
}

/// [v]x, the cross-product matrix: [v]x w = v x w.
pub fn skew(v: DVec3) -> DMat3 {
    DMat3::from_cols(
        DVec3::new(0.0, v.z, -v.y),
        DVec3::new(-v.z, 0.0, v.x),
        DVec3::new(v.y, -v.x, 0.0),
    )
}

/// Cholesky factorisation in place of a symmetric positive definite n x n
/// matrix (row-major, lower triangle used and overwritten with L). Returns
/// false when a pivot is not positive (the matrix is not positive definite).
pub fn cholesky(a: &mut [f64], n: usize) -> bool {
    for j in 0..n {
        let mut d = a[j * n + j];
        for k in 0..j {
            d -= a[j * n + k] * a[j * n + k];
        }
        if d.is_nan() || d <= 0.0 || !d.is_finite() {
            return false;
        }
        let d = d.sqrt();
        a[j * n + j] = d;
        for i in j + 1..n {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= a[i * n + k] * a[j * n + k];
            }
            a[i * n + j] = s / d;
        }
    }
    true
}

/// Solve L L^T x = b in place for `nrhs` right-hand sides stored column by
/// column in `b` (b[r * n .. r * n + n] is the r-th), L from [`cholesky`].
pub fn cholesky_solve(l: &[f64], n: usize, b: &mut [f64], nrhs: usize) {
    for r in 0..nrhs {
        let x = &mut b[r * n..(r + 1) * n];
        for i in 0..n {
            let mut s = x[i];
            for k in 0..i {
                s -= l[i * n + k] * x[k];
            }
            x[i] = s / l[i * n + i];
        }
        for i in (0..n).rev() {
            let mut s = x[i];
            for k in i + 1..n {
                s -= l[k * n + i] * x[k];
            }
            x[i] = s / l[i * n + i];
        }
    }
}

/// Unit normal of the least-squares plane through `pts` (the direction of
/// least spread) and the two spreads along the plane (standard deviations,
/// largest first), or None with fewer than three points.
pub fn plane_normal(pts: &[DVec3]) -> Option<(DVec3, [f64; 2])> {
    if pts.len() < 3 {
        return None;
    }
    let n = pts.len() as f64;
    let m = pts.iter().sum::<DVec3>() / n;
    let mut c = [[0.0f64; 4]; 4];
    for p in pts {
        let d = *p - m;
        for i in 0..3 {
            for j in 0..3 {
                c[i][j] += d[i] * d[j] / n;
            }
        }
    }
    // Pad to 4x4 with an eigenvalue above the others so the 4x4 solver's
    // extra direction is never the one picked.
    c[3][3] = 1.0 + 2.0 * (c[0][0] + c[1][1] + c[2][2]);
    let (vals, vecs) = crate::linalg::sym_eig4(c);
    let mut idx: Vec<usize> = (0..4).filter(|&k| vecs[3][k].abs() < 0.5).collect();
    idx.sort_by(|&a, &b| vals[a].total_cmp(&vals[b]));
    if idx.len() != 3 {
        return None;
    }
    let v = |k: usize| DVec3::new(vecs[0][k], vecs[1][k], vecs[2][k]).normalize();
    Some((
        v(idx[0]),
        [vals[idx[2]].max(0.0).sqrt(), vals[idx[1]].max(0.0).sqrt()],
    ))
}

/// Eigen-decomposition of a symmetric n x n matrix (row-major) by cyclic
/// Jacobi rotations: (eigenvalues ascending, eigenvectors as columns of a
/// row-major n x n matrix in the same order). For the small DLT systems of
/// the pose-based PnP (n = 9 or 12), where Jacobi's accuracy on the smallest
/// eigenvalue matters more than its O(n^3) sweeps.
pub fn sym_eig(a: &[f64], n: usize) -> (Vec<f64>, Vec<f64>) {
    assert_eq!(
        a.len(),
        n * n,
        "sym_eig: {} values for a {n} x {n} matrix",
        a.len()
    );
    let mut a = a.to_vec();
    let mut v = vec![0.0; n * n];
    for i in 0..n {
        v[i * n + i] = 1.0;
    }
    for _ in 0..60 {
        let off: f64 = (0..n)
            .flat_map(|i| (0..n).filter(move |&j| j != i).map(move |j| (i, j)))
            .map(|(i, j)| a[i * n + j] * a[i * n + j])
            .sum();
        let diag: f64 = (0..n).map(|i| a[i * n + i] * a[i * n + i]).sum();
        if off <= 1e-30 * diag.max(1e-300) {
            break;
        }
        for p in 0..n {
            for q in p + 1..n {
                let apq = a[p * n + q];
                if apq == 0.0 {
                    continue;
                }
                let theta = (a[q * n + q] - a[p * n + p]) / (2.0 * apq);
                let t = if theta == 0.0 {
                    1.0
                } else {
                    theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt())
                };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..n {
                    let (akp, akq) = (a[k * n + p], a[k * n + q]);
                    a[k * n + p] = c * akp - s * akq;
                    a[k * n + q] = s * akp + c * akq;
                }
                for k in 0..n {
                    let (apk, aqk) = (a[p * n + k], a[q * n + k]);
                    a[p * n + k] = c * apk - s * aqk;
                    a[q * n + k] = s * apk + c * aqk;
                }
                for k in 0..n {
                    let (vkp, vkq) = (v[k * n + p], v[k * n + q]);
                    v[k * n + p] = c * vkp - s * vkq;
                    v[k * n + q] = s * vkp + c * vkq;
                }
            }
        }
    }
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&i, &j| a[i * n + i].total_cmp(&a[j * n + j]));
    let vals = order.iter().map(|&k| a[k * n + k]).collect();
    let mut vecs = vec![0.0; n * n];
    for (c, &k) in order.iter().enumerate() {
        for r in 0..n {
            vecs[r * n + c] = v[r * n + k];
        }
    }
    (vals, vecs)
}

/// Solve the symmetric positive definite system A x = b (A row-major n x n,
/// consumed), or None when A is not positive definite.
pub fn solve_spd(mut a: Vec<f64>, n: usize, b: &[f64]) -> Option<Vec<f64>> {
    if !cholesky(&mut a, n) {
        return None;
    }
    let mut x = b.to_vec();
    cholesky_solve(&a, n, &mut x, 1);
    x.iter().all(|v| v.is_finite()).then_some(x)
}
