//! Model selection: which epoch's model is `best.safetensors`, and the checks
//! beyond the synthetic validation that it may use. A check ([`EpochCheck`])
//! measures the current model after every epoch and gives one number in
//! millimetres (lower is better); `infer::validation` provides the real-data
//! one (the median error against calibrated triangulation of real 2D). The
//! loop only sees the interface, so training does not depend on how 2D files
//! are read or cameras triangulated.

use crate::error::Result;
use crate::model::LoadedModel;

/// What `best.safetensors` is chosen by.
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    Eq,
    serde::Serialize,
    serde::Deserialize,
    clap::ValueEnum,
)]
#[serde(rename_all = "lowercase")]
pub enum SelectBy {
    /// The synthetic validation split's P-MPJPE (mm).
    Synthetic,
    /// The mean over the real samples of the median error against calibrated triangulation (mm).
    Real,
    /// The mean of the two, in mm (the default); either alone when the other is missing.
    #[default]
    Both,
}

/// One check's result at the end of an epoch.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CheckScore {
    pub name: String,
    /// The measure (mm; for the real samples the median over frames of the
    /// Procrustes-aligned mean joint distance to calibrated triangulation).
    pub mm: f64,
    /// Wall time of the check.
    pub seconds: f64,
}

/// A measurement of the current model after each epoch.
pub trait EpochCheck {
    /// A short name for logs and column headers (letters, digits, `-`, `_`).
    fn name(&self) -> &str;

    /// Measure `model`, handing it back (lifting a sequence holds the model by
    /// value). `Ok(None)`: the check does not apply to this kind of model.
    ///
    /// # Errors
    /// On model errors (the model is still handed back).
    fn measure(&mut self, model: LoadedModel) -> (LoadedModel, Result<Option<f64>>);

    /// The run's target yaw (`TrainConfig::target_yaw`), told before the first
    /// measurement, for checks that lift sequences (a yaw-free model's windows are
    /// joined in one yaw, `infer::Model::target_yaw`). Default: not needed.
    fn set_target_yaw(&mut self, _yaw: crate::model::batch::TargetYaw) {}
}

/// The number `best` minimises: `synthetic` is the validation P-MPJPE (NaN
/// without a validation split), `checks` the epoch's check scores.
pub fn score(by: SelectBy, synthetic: f64, checks: &[CheckScore]) -> f64 {
    let real = if checks.is_empty() {
        f64::NAN
    } else {
        checks.iter().map(|c| c.mm).sum::<f64>() / checks.len() as f64
    };
    let either = |a: f64, b: f64| if a.is_finite() { a } else { b };
    match by {
        SelectBy::Synthetic => synthetic,
        SelectBy::Real => either(real, synthetic),
        SelectBy::Both if real.is_finite() && synthetic.is_finite() => 0.5 * (real + synthetic),
        SelectBy::Both => either(real, synthetic),
    }
}
