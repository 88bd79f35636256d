//! Training, one concern per file: config (what to train), optimizer (AdamW),
//! schedule (cosine), precision (mixed precision and loss scaling), cache (the
//! frozen backbone's output), checkpoint, log (steps.csv, log.jsonl, epochs.csv,
//! the plots), select (which epoch is best; checks beyond the synthetic
//! validation) and run (the loop, validation).

pub mod cache;
pub mod checkpoint;
pub mod config;
pub mod log;
pub mod optimizer;
pub mod precision;
pub mod run;
pub mod schedule;
pub mod select;

pub use optimizer::AdamW;
