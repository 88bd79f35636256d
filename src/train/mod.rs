//! Training: the optimizer (and, in the training issue, schedules, the loop and checkpoints).

pub mod optimizer;
pub mod run;
pub mod schedule;

pub use optimizer::AdamW;
