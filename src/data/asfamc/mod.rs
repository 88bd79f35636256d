//! Acclaim ASF/AMC reader (CMU's original format, also HDM05's) with forward
//! kinematics. Convention (it reproduces the CMU BVH conversions exactly on
//! the legs, see the tests): for rotation axes listed in order (a1, a2, a3),
//! the rotation is R_a3 R_a2 R_a1; C = that of the ASF `axis` angles,
//! M = that of the AMC dof values, R_bone = R_parent C M C^T, and
//! bone end = bone start + R_bone (direction * length).
//!
//! asf.rs reads the skeleton (and finds the one an `.amc` belongs to), amc.rs
//! the motion; this file holds the types, the rotation helpers both use and
//! the kinematics.

use crate::error::{Error, Result};
use glam::{DMat3, DVec3};
use std::path::{Path, PathBuf};

mod amc;
mod asf;

pub use amc::{parse_amc, read_amc, Amc};
pub use asf::{find_asf, parse_asf, read_asf};

/// One bone of the skeleton.
#[derive(Clone, Debug)]
pub struct Bone {
    pub name: String,
    pub parent: Option<usize>,
    pub direction: DVec3,
    pub length: f64,
    /// C of the bone's local axes.
    pub axis: DMat3,
    /// Degrees of freedom in file order: 0..3 rotations about x, y, z.
    pub dof: Vec<usize>,
}

/// A parsed ASF file.
#[derive(Clone, Debug)]
pub struct Asf {
    pub path: PathBuf,
    /// Metres per ASF length unit (0.0254 / `length` of `:units`).
    pub metres_per_unit: f64,
    pub degrees: bool,
    /// Root channel order: 0..3 translation x, y, z; 3..6 rotation x, y, z.
    pub root_order: Vec<usize>,
    pub root_axis: DMat3,
    pub root_position: DVec3,
    /// Bones; parents always come before children.
    pub bones: Vec<Bone>,
}

fn perr(path: &Path, line: usize, msg: impl Into<String>) -> Error {
    Error::Parse {
        path: path.to_path_buf(),
        position: format!("line {line}"),
        msg: msg.into(),
    }
}

fn num(path: &Path, line: usize, t: &str, what: &str) -> Result<f64> {
    let v: f64 = t
        .trim_matches(|c| c == '(' || c == ')')
        .parse()
        .map_err(|_| {
            perr(
                path,
                line,
                format!("expected a number for {what}, found `{t}`"),
            )
        })?;
    if !v.is_finite() {
        return Err(perr(path, line, format!("{what}: value {v} is not finite")));
    }
    Ok(v)
}

fn axis_index(c: char) -> Option<usize> {
    match c.to_ascii_lowercase() {
        'x' => Some(0),
        'y' => Some(1),
        'z' => Some(2),
        _ => None,
    }
}

fn rot(axis: usize, angle: f64) -> DMat3 {
    match axis {
        0 => DMat3::from_rotation_x(angle),
        1 => DMat3::from_rotation_y(angle),
        _ => DMat3::from_rotation_z(angle),
    }
}

/// R_a3 R_a2 R_a1 for angles given per axis in `order`.
fn ordered(order: &[usize], angles: &[f64]) -> DMat3 {
    let mut m = DMat3::IDENTITY;
    for (a, v) in order.iter().zip(angles) {
        m = rot(*a, *v) * m;
    }
    m
}

impl Asf {
    /// The joints as pivots: `root`, then each bone's start point by bone
    /// name (`lfemur` is the hip), then `<bone>_end` at the end of each bone
    /// without children (`head_end`), parents first.
    pub fn skeleton(&self) -> (Vec<String>, Vec<Option<usize>>) {
        let mut names = vec!["root".to_string()];
        let mut parents = vec![None];
        for b in &self.bones {
            names.push(b.name.clone());
            parents.push(Some(b.parent.map_or(0, |p| 1 + p)));
        }
        let mut has_child = vec![false; self.bones.len()];
        for b in &self.bones {
            if let Some(p) = b.parent {
                has_child[p] = true;
            }
        }
        for (i, b) in self.bones.iter().enumerate() {
            if !has_child[i] {
                names.push(format!("{}_end", b.name));
                parents.push(Some(1 + i));
            }
        }
        (names, parents)
    }

    /// Pivot positions (see [`Asf::skeleton`]) of one frame's values
    /// (`None`: the rest pose), in ASF units and axes.
    pub fn pose(&self, vals: Option<&[f64]>) -> Vec<DVec3> {
        let ang = |v: f64| if self.degrees { v.to_radians() } else { v };
        let (mut t, mut r) = (self.root_position, [0.0; 3]);
        if let Some(v) = vals {
            for (k, &ch) in self.root_order.iter().enumerate() {
                if ch < 3 {
                    t[ch] = v[k];
                } else {
                    r[ch - 3] = ang(v[k]);
                }
            }
        }
        let c = self.root_axis;
        let r_root = c * ordered(&[0, 1, 2], &r) * c.transpose();
        let mut rots = vec![DMat3::IDENTITY; self.bones.len()];
        let mut ends = vec![DVec3::ZERO; self.bones.len()];
        let mut starts = Vec::with_capacity(self.bones.len());
        let mut at = self.root_order.len();
        let mut has_child = vec![false; self.bones.len()];
        for (i, b) in self.bones.iter().enumerate() {
            let (pr, start) = match b.parent {
                None => (r_root, t),
                Some(p) => {
                    has_child[p] = true;
                    (rots[p], ends[p])
                }
            };
            let m = match vals {
                Some(v) => {
                    let a: Vec<f64> = v[at..at + b.dof.len()].iter().map(|&x| ang(x)).collect();
                    ordered(&b.dof, &a)
                }
                None => DMat3::IDENTITY,
            };
            at += b.dof.len();
            rots[i] = pr * b.axis * m * b.axis.transpose();
            ends[i] = start + rots[i] * (b.direction * b.length);
            starts.push(start);
        }
        let leaf_ends = (0..self.bones.len())
            .filter(|&i| !has_child[i])
            .map(|i| ends[i]);
        std::iter::once(t).chain(starts).chain(leaf_ends).collect()
    }

    /// Pivot positions per frame.
    pub fn positions(&self, amc: &Amc) -> Vec<Vec<DVec3>> {
        amc.values
            .chunks_exact(amc.stride.max(1))
            .map(|v| self.pose(Some(v)))
            .collect()
    }
}
