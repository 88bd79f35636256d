//! Pinhole cameras (OpenCV convention: x right, y down, z forward), projection
//! and linear (DLT) triangulation, confidence-weighted, skipping missing views.

use glam::{DMat3, DVec3};

/// A calibrated pinhole camera: pixel = K (R X + t), no distortion.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// World to camera rotation.
    pub r: DMat3,
    /// World to camera translation (t = -R c for camera centre c).
    pub t: DVec3,
    /// Image size in pixels (width, height).
    pub size: (f64, f64),
}

impl Camera {
    /// Camera-frame coordinates of a world point.
    pub fn to_camera(&self, x: DVec3) -> DVec3 {
        self.r * x + self.t
    }

    /// Pixel coordinates and depth of a world point.
    pub fn project(&self, x: DVec3) -> (f64, f64, f64) {
        let c = self.to_camera(x);
        (
            self.fx * c.x / c.z + self.cx,
            self.fy * c.y / c.z + self.cy,
            c.z,
        )
    }

    /// The camera centre in world coordinates.
    pub fn centre(&self) -> DVec3 {
        -(self.r.transpose() * self.t)
    }

    /// The 3x4 projection matrix P = K [R | t], row-major.
    pub fn projection(&self) -> [[f64; 4]; 3] {
        let k = [
            [self.fx, 0.0, self.cx],
            [0.0, self.fy, self.cy],
            [0.0, 0.0, 1.0],
        ];
        let rt = |i: usize, j: usize| if j < 3 { self.r.col(j)[i] } else { self.t[i] };
        let mut p = [[0.0; 4]; 3];
        for (i, row) in p.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = (0..3).map(|m| k[i][m] * rt(m, j)).sum();
            }
        }
        p
    }

    /// Flatten as [fx, fy, cx, cy, R row-major (9), t (3), width, height] (18 values).
    pub fn to_array(&self) -> [f32; 18] {
        let mut a = [0.0f32; 18];
        a[..4].copy_from_slice(&[
            self.fx as f32,
            self.fy as f32,
            self.cx as f32,
            self.cy as f32,
        ]);
        for i in 0..3 {
            for j in 0..3 {
                a[4 + 3 * i + j] = self.r.col(j)[i] as f32;
            }
        }
        a[13..16].copy_from_slice(&[self.t.x as f32, self.t.y as f32, self.t.z as f32]);
        a[16] = self.size.0 as f32;
        a[17] = self.size.1 as f32;
        a
    }

    /// Inverse of [`Camera::to_array`].
    pub fn from_array(a: &[f32]) -> Camera {
        let g = |i: usize| a[i] as f64;
        let r = DMat3::from_cols(
            DVec3::new(g(4), g(7), g(10)),
            DVec3::new(g(5), g(8), g(11)),
            DVec3::new(g(6), g(9), g(12)),
        );
        Camera {
            fx: g(0),
            fy: g(1),
            cx: g(2),
            cy: g(3),
            r,
            t: DVec3::new(g(13), g(14), g(15)),
            size: (g(16), g(17)),
        }
    }
}

/// Triangulate one point from (camera, pixel u, v, weight) observations with
/// the homogeneous DLT: minimise sum_k w_k^2 |A_k X|^2 over unit X, A_k the two
/// rows u P3 - P1, v P3 - P2. Views with weight 0 are skipped. Returns None with
/// fewer than two usable views or a degenerate solution.
pub fn triangulate(obs: &[(Camera, f64, f64, f64)]) -> Option<DVec3> {
    let mut ata = [[0.0f64; 4]; 4];
    let mut n = 0;
    for (cam, u, v, w) in obs {
        if *w <= 0.0 || !u.is_finite() || !v.is_finite() {
            continue;
        }
        n += 1;
        let p = cam.projection();
        // Normalise rows by the focal length so pixels and weights set the scale, not K.
        let s = 1.0 / cam.fx.abs().max(1e-12);
        for (pix, row) in [(*u, 0usize), (*v, 1usize)] {
            let a: [f64; 4] = std::array::from_fn(|j| (pix * p[2][j] - p[row][j]) * s * w);
            for i in 0..4 {
                for j in 0..4 {
                    ata[i][j] += a[i] * a[j];
                }
            }
        }
    }
    if n < 2 {
        return None;
    }
    let x = crate::linalg::extreme_eigenvector(ata, false);
    if x[3].abs() < 1e-12 {
        return None;
    }
    Some(DVec3::new(x[0] / x[3], x[1] / x[3], x[2] / x[3]))
}
