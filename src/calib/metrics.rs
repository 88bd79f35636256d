//! Estimated cameras against a reference calibration. The estimate lives in
//! its own world (see [`crate::calib::gauge`]), so it is first brought onto
//! the reference by the similarity (Horn) that best maps the estimated camera
//! centres onto the reference ones; then per camera:
//! - rotation error: the angle of R_ref R_est'^T (R_est' the estimated
//!   world-to-camera rotation expressed in the reference world), degrees;
//! - centre error: the distance between the aligned and the reference centre,
//!   as a percentage of the reference camera's distance to the subject;
//! - focal error: (f_est - f_ref) / f_ref in percent (f: the mean of fx, fy),
//!   negative when the estimate is short.

use super::geom;
use crate::data::camera::Camera;
use crate::eval::procrustes;
use glam::DVec3;

/// One camera's errors.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct CameraError {
    pub rotation_deg: f64,
    pub centre_pct: f64,
    pub focal_pct: f64,
}

/// Errors of `est` against `reference` (same order); `subject`: a point on
/// the subject in the reference world (e.g. its mean root), for the camera distances.
///
/// # Panics
/// When the two lists differ in length or are empty.
pub fn camera_errors(est: &[Camera], reference: &[Camera], subject: DVec3) -> Vec<CameraError> {
    assert!(
        est.len() == reference.len() && !est.is_empty(),
        "camera_errors: {} estimated cameras against {} reference cameras",
        est.len(),
        reference.len()
    );
    let ce: Vec<DVec3> = est.iter().map(Camera::centre).collect();
    let cr: Vec<DVec3> = reference.iter().map(Camera::centre).collect();
    let (s, a, b) = procrustes::similarity(&ce, &cr);
    est.iter()
        .zip(reference)
        .zip(ce.iter().zip(&cr))
        .map(|((e, r), (c_e, c_r))| {
            // x_ref = s A x_est + b, so the estimate's rotation in the reference world is R_est A^T.
            let rot = r.r * (e.r * a.transpose()).transpose();
            let aligned = s * (a * *c_e) + b;
            let (fe, fr) = (0.5 * (e.fx + e.fy), 0.5 * (r.fx + r.fy));
            CameraError {
                rotation_deg: geom::rotation_angle(rot).to_degrees(),
                centre_pct: 100.0 * (aligned - *c_r).length()
                    / (*c_r - subject).length().max(1e-12),
                focal_pct: 100.0 * (fe - fr) / fr,
            }
        })
        .collect()
}
