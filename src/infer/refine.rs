//! `infer --refine`'s calibration from the subject, with its one fallback:
//! the 2D as read where the 2D with its swap runs read back is refused.
//! Legend: V views, T frames, J = 17 joints.

use super::lift::Model;
use super::source::Frame2d;
use crate::calib::{calibrate, CalibOptions, Calibrated};
use crate::data::skeleton::J;
use crate::error::Result;

/// What [`calibrate_or_as_read`] calibrated on.
#[derive(Debug)]
pub struct Refined {
    pub calib: Calibrated,
    /// Some(lift) ([T] poses) where the 2D with its swap runs read back was
    /// refused and the 2D as read, lifted again, was calibrated instead.
    pub relifted: Option<Vec<[[f32; 3]; J]>>,
}

/// Calibrate on `views` ([V][T] the 2D with its swap runs read back and its
/// outliers dropped) and `lift` ([T], lifted from them); where that is
/// refused and `as_read` is given ([V][T] the same 2D without the swap runs
/// read back, for clips where some were), once more on it, lifted again by
/// `model`. Why: a swap run that starts while a view sees the subject side-on,
/// where the two readings are alike, is seen only at its end, and then
/// everything after it is read exchanged; the lift of that 2D can leave a view
/// with no camera that fits (docs/RESULTS.md, 3% noise), while the 2D as read
/// calibrates.
///
/// # Errors
/// The first calibration's error where there is no `as_read` or it is refused
/// as well; the lift's errors.
pub fn calibrate_or_as_read(
    model: &Model,
    views: &[Vec<Frame2d>],
    lift: &[[[f32; 3]; J]],
    as_read: Option<&[Vec<Frame2d>]>,
    opts: &CalibOptions,
) -> Result<Refined> {
    let first = match calibrate(views, lift, opts) {
        Ok(calib) => {
            return Ok(Refined {
                calib,
                relifted: None,
            })
        }
        Err(e) => e,
    };
    let Some(as_read) = as_read else {
        return Err(first);
    };
    let relift = model.lift(as_read)?.poses;
    match calibrate(as_read, &relift, opts) {
        Ok(calib) => Ok(Refined {
            calib,
            relifted: Some(relift),
        }),
        Err(_) => Err(first),
    }
}
