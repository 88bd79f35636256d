//! Similarity alignment (rotation, uniform scale, translation; reflection
//! excluded) of a predicted pose to the ground truth, by Horn's closed form
//! with unit quaternions ("Closed-form solution of absolute orientation using
//! unit quaternions", JOSA A 1987): a quaternion always gives a proper rotation.

use glam::{DMat3, DQuat, DVec3};

/// The best similarity transform of `pred` onto `gt`: aligned points.
/// `pred` and `gt` have the same length (>= 1).
pub fn align(pred: &[DVec3], gt: &[DVec3]) -> Vec<DVec3> {
    let (s, r, t) = similarity(pred, gt);
    pred.iter().map(|p| s * (r * *p) + t).collect()
}

/// (scale, rotation, translation) minimising sum |s R p + t - g|^2.
pub fn similarity(pred: &[DVec3], gt: &[DVec3]) -> (f64, DMat3, DVec3) {
    let n = pred.len().max(1) as f64;
    let (pc, gc) = (pred.iter().sum::<DVec3>() / n, gt.iter().sum::<DVec3>() / n);
    let mut s = [[0.0f64; 3]; 3];
    let mut norm = 0.0;
    for (p, g) in pred.iter().zip(gt) {
        let (a, b) = (*p - pc, *g - gc);
        norm += a.length_squared();
        for i in 0..3 {
            for j in 0..3 {
                s[i][j] += a[i] * b[j];
            }
        }
    }
    let [[sxx, sxy, sxz], [syx, syy, syz], [szx, szy, szz]] = s;
    let nm = [
        [sxx + syy + szz, syz - szy, szx - sxz, sxy - syx],
        [syz - szy, sxx - syy - szz, sxy + syx, szx + sxz],
        [szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy],
        [sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz],
    ];
    let q = crate::linalg::extreme_eigenvector(nm, true);
    let rot = DMat3::from_quat(DQuat::from_xyzw(q[1], q[2], q[3], q[0]).normalize());
    let num: f64 = pred
        .iter()
        .zip(gt)
        .map(|(p, g)| (*g - gc).dot(rot * (*p - pc)))
        .sum();
    let scale = if norm > 0.0 { num / norm } else { 1.0 };
    (scale, rot, gc - scale * (rot * pc))
}
