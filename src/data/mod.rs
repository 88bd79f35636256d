//! Data: skeleton formats, motion readers (BVH, ASF/AMC, DeepMimic, plain 3D joints),
//! the joint-name matcher, 3D augmentation (mirroring, speed),
//! conversion to metres and a Z-up world, resampling, the synthetic
//! multi-view camera rig, windows, splits and dataset files.
//! Legend: T frames, J = 17 joints (H36M order), V views.

pub mod asfamc;
pub mod augment;
pub mod bvh;
pub mod camera;
pub mod dataset;
pub mod deepmimic;
pub mod motion;
pub mod names;
pub mod rig;
pub mod skeleton;
pub mod textfile;
