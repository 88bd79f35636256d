//! Small dense linear algebra for geometry: symmetric 4x4 eigenvectors
//! (cyclic Jacobi), used by DLT triangulation and Horn's absolute orientation.

/// Eigenvalues and eigenvectors (columns) of a symmetric 4x4 matrix.
pub fn sym_eig4(mut a: [[f64; 4]; 4]) -> ([f64; 4], [[f64; 4]; 4]) {
    let mut v = [[0.0; 4]; 4];
    for (i, row) in v.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    for _ in 0..100 {
        let off: f64 = (0..4)
            .flat_map(|i| (0..4).filter(move |&j| j != i).map(move |j| (i, j)))
            .map(|(i, j)| a[i][j] * a[i][j])
            .sum();
        let diag: f64 = (0..4).map(|i| a[i][i] * a[i][i]).sum();
        if off <= 1e-30 * diag.max(1e-300) {
            break;
        }
        for p in 0..4 {
            for q in p + 1..4 {
                if a[p][q] == 0.0 {
                    continue;
                }
                let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                let t = if theta == 0.0 {
                    1.0
                } else {
                    theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt())
                };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for row in a.iter_mut() {
                    let (akp, akq) = (row[p], row[q]);
                    row[p] = c * akp - s * akq;
                    row[q] = s * akp + c * akq;
                }
                let (rp, rq) = (a[p], a[q]);
                for k in 0..4 {
                    a[p][k] = c * rp[k] - s * rq[k];
                    a[q][k] = s * rp[k] + c * rq[k];
                }
                for row in v.iter_mut() {
                    let (vkp, vkq) = (row[p], row[q]);
                    row[p] = c * vkp - s * vkq;
                    row[q] = s * vkp + c * vkq;
                }
            }
        }
    }
    ([a[0][0], a[1][1], a[2][2], a[3][3]], v)
}

/// The eigenvector of the smallest (`largest = false`) or largest eigenvalue.
pub fn extreme_eigenvector(a: [[f64; 4]; 4], largest: bool) -> [f64; 4] {
    let (vals, v) = sym_eig4(a);
    // total_cmp: a NaN eigenvalue (from NaN input) is ordered, never a panic.
    let k = (0..4)
        .max_by(|&i, &j| {
            if largest {
                vals[i].total_cmp(&vals[j])
            } else {
                vals[j].total_cmp(&vals[i])
            }
        })
        .unwrap_or(0);
    [v[0][k], v[1][k], v[2][k], v[3][k]]
}
