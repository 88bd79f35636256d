//! Calibration: camera files (Pose2Sim's `Calib.toml`) and, from the subject
//! itself, cameras estimated from the lifted poses and the 2D they came from.
//! Layer: above `data` (cameras) and `eval` (Procrustes), below `infer`.

pub mod geom;
pub mod pose2sim;
