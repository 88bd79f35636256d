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
