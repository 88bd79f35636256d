//! Training: the optimizer (and, in the training issue, schedules, the loop and checkpoints).

pub mod optimizer;

pub use optimizer::AdamW;
