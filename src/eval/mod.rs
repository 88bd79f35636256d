//! Evaluation: metrics (as the STA-TFM paper defines them), Procrustes
//! alignment, the triangulation baseline, Savitzky-Golay filtering.

pub mod experiments;
pub mod metrics;
pub mod predict;
pub mod procrustes;
pub mod run;
pub mod savgol;
pub mod triangulation;
