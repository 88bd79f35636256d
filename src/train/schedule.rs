//! Learning-rate schedule: cosine annealing (Loshchilov & Hutter, SGDR,
//! without restarts) from `lr` at step 0 to `min_lr` at the last step.

/// Cosine annealing.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Cosine {
    pub lr: f32,
    pub min_lr: f32,
    pub total_steps: u64,
}

impl Cosine {
    /// The rate at `step` (0-based); constant `min_lr` past the end.
    pub fn at(&self, step: u64) -> f32 {
        if self.total_steps <= 1 {
            return self.lr;
        }
        let p = (step.min(self.total_steps - 1) as f64) / ((self.total_steps - 1) as f64);
        (self.min_lr as f64
            + 0.5 * (self.lr - self.min_lr) as f64 * (1.0 + (std::f64::consts::PI * p).cos()))
            as f32
    }
}
