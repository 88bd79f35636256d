//! BVH reader: any hierarchy, any rotation channel order, position channels on
//! any joint, with forward kinematics to world joint positions (file units and
//! axes; `motion.rs` converts).
//!
//! Conventions (the common reading of the format): a joint's local transform
//! is a translation of OFFSET plus its position channels, then rotations in
//! the order the CHANNELS line lists them (intrinsic: R = R1 R2 R3), angles in
//! degrees; world = parent world * local. An End Site becomes a joint named
//! `<parent>_end`.

use crate::error::{Error, Result};
use glam::{DMat3, DVec3};
use std::path::Path;

/// One channel of a joint.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Channel {
    Pos(usize),
    Rot(usize),
}

/// A joint of the hierarchy.
#[derive(Clone, Debug)]
pub struct BvhJoint {
    pub name: String,
    pub parent: Option<usize>,
    pub offset: DVec3,
    pub channels: Vec<Channel>,
    /// Index of this joint's first value in a frame.
    pub first_value: usize,
}

/// A parsed BVH file.
#[derive(Clone, Debug)]
pub struct Bvh {
    pub joints: Vec<BvhJoint>,
    /// values: [frames][channels]
    pub frames: Vec<Vec<f64>>,
    pub frame_time: f64,
}

struct Tokens<'a> {
    path: &'a Path,
    items: Vec<(usize, &'a str)>,
    pos: usize,
}

impl<'a> Tokens<'a> {
    fn new(path: &'a Path, text: &'a str) -> Self {
        let items = text
            .lines()
            .enumerate()
            .flat_map(|(i, l)| l.split_whitespace().map(move |t| (i + 1, t)))
            .collect();
        Tokens {
            path,
            items,
            pos: 0,
        }
    }
    fn line(&self) -> usize {
        self.items
            .get(self.pos.min(self.items.len().saturating_sub(1)))
            .map_or(0, |t| t.0)
    }
    fn err(&self, msg: impl Into<String>) -> Error {
        Error::Parse {
            path: self.path.to_path_buf(),
            position: format!("line {}", self.line()),
            msg: msg.into(),
        }
    }
    fn next(&mut self, what: &str) -> Result<&'a str> {
        let t = self
            .items
            .get(self.pos)
            .map(|t| t.1)
            .ok_or_else(|| self.err(format!("file ends where {what} was expected")))?;
        self.pos += 1;
        Ok(t)
    }
    fn peek(&self) -> Option<&'a str> {
        self.items.get(self.pos).map(|t| t.1)
    }
    fn expect(&mut self, word: &str) -> Result<()> {
        let t = self.next(&format!("`{word}`"))?;
        if t.eq_ignore_ascii_case(word) {
            Ok(())
        } else {
            self.pos -= 1;
            Err(self.err(format!("expected `{word}`, found `{t}`")))
        }
    }
    fn number(&mut self, what: &str) -> Result<f64> {
        let t = self.next(what)?;
        match t.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            Ok(v) => {
                self.pos -= 1;
                Err(self.err(format!("{what}: value {v} is not finite")))
            }
            Err(_) => {
                self.pos -= 1;
                Err(self.err(format!("expected a number for {what}, found `{t}`")))
            }
        }
    }
    fn count(&mut self, what: &str) -> Result<usize> {
        let t = self.next(what)?;
        t.parse::<usize>().map_err(|_| {
            self.pos -= 1;
            self.err(format!("expected a whole number for {what}, found `{t}`"))
        })
    }
}

/// Read and parse a BVH file.
///
/// # Errors
/// On I/O failure or malformed content (the error names the file and line).
pub fn read(path: &Path) -> Result<Bvh> {
    let text = std::fs::read_to_string(path).map_err(|err| Error::Io {
        path: path.to_path_buf(),
        err,
    })?;
    parse(path, &text)
}

/// Parse BVH text (`path` names the source in errors).
///
/// # Errors
/// On malformed content.
pub fn parse(path: &Path, text: &str) -> Result<Bvh> {
    let mut tk = Tokens::new(path, text);
    if tk.items.is_empty() {
        return Err(Error::Parse {
            path: path.to_path_buf(),
            position: "line 1".into(),
            msg: "empty file; a BVH file starts with HIERARCHY".into(),
        });
    }
    tk.expect("HIERARCHY")?;
    let mut joints: Vec<BvhJoint> = Vec::new();
    let mut n_values = 0usize;
    tk.expect("ROOT")?;
    parse_joint(&mut tk, &mut joints, None, &mut n_values, false)?;
    if tk.peek().is_some_and(|t| t.eq_ignore_ascii_case("ROOT")) {
        return Err(tk.err("more than one ROOT; only single-hierarchy files are supported"));
    }
    tk.expect("MOTION")?;
    tk.expect("Frames:")?;
    let n_frames = tk.count("the frame count")?;
    tk.expect("Frame")?;
    tk.expect("Time:")?;
    let frame_time = tk.number("the frame time")?;
    if frame_time <= 0.0 {
        return Err(tk.err(format!("frame time {frame_time} must be positive")));
    }
    let mut frames = Vec::with_capacity(n_frames);
    for f in 0..n_frames {
        let start_line = tk.line();
        let mut row = Vec::with_capacity(n_values);
        for c in 0..n_values {
            if tk.peek().is_none() {
                return Err(Error::Parse {
                    path: path.to_path_buf(),
                    position: format!("line {start_line}"),
                    msg: format!("file ends in frame {f} of {n_frames} (value {c} of {n_values}); truncated?"),
                });
            }
            row.push(tk.number(&format!("frame {f}, channel {c}"))?);
        }
        // Every frame must be on its own line with exactly n_values numbers.
        if let Some(&(line, _)) = tk.items.get(tk.pos) {
            if line == tk.items[tk.pos - 1].0 {
                return Err(tk.err(format!(
                    "frame {f} has more than the {n_values} values the hierarchy declares"
                )));
            }
        }
        let end_line = tk.items[tk.pos - 1].0;
        if n_values > 0 && end_line != start_line {
            return Err(Error::Parse {
                path: path.to_path_buf(),
                position: format!("line {start_line}"),
                msg: format!(
                    "frame {f} has fewer than the {n_values} values the hierarchy declares"
                ),
            });
        }
        frames.push(row);
    }
    if tk.peek().is_some() {
        return Err(tk.err(format!(
            "unexpected data after the {n_frames} declared frames"
        )));
    }
    Ok(Bvh {
        joints,
        frames,
        frame_time,
    })
}

fn parse_joint(
    tk: &mut Tokens,
    joints: &mut Vec<BvhJoint>,
    parent: Option<usize>,
    n_values: &mut usize,
    end_site: bool,
) -> Result<()> {
    let name = if end_site {
        tk.expect("Site")?;
        format!(
            "{}_end",
            parent.map(|p| joints[p].name.clone()).unwrap_or_default()
        )
    } else {
        tk.next("a joint name")?.to_string()
    };
    tk.expect("{")?;
    tk.expect("OFFSET")?;
    let offset = DVec3::new(
        tk.number("OFFSET x")?,
        tk.number("OFFSET y")?,
        tk.number("OFFSET z")?,
    );
    let mut channels = Vec::new();
    if !end_site {
        tk.expect("CHANNELS")?;
        let n = tk.count("the channel count")?;
        if n > 6 {
            return Err(tk.err(format!(
                "joint {name}: {n} channels; at most 6 (3 positions, 3 rotations)"
            )));
        }
        for _ in 0..n {
            let c = tk.next("a channel name")?;
            let axis = match c.chars().next().map(|ch| ch.to_ascii_uppercase()) {
                Some('X') => 0,
                Some('Y') => 1,
                Some('Z') => 2,
                _ => return Err(tk.err(format!("joint {name}: unknown channel `{c}`"))),
            };
            let lc = c.to_ascii_lowercase();
            channels.push(if lc.ends_with("position") {
                Channel::Pos(axis)
            } else if lc.ends_with("rotation") {
                Channel::Rot(axis)
            } else {
                tk.pos -= 1;
                return Err(tk.err(format!(
                    "joint {name}: unknown channel `{c}` (expected Xposition ... Zrotation)"
                )));
            });
        }
    }
    let idx = joints.len();
    joints.push(BvhJoint {
        name,
        parent,
        offset,
        channels: channels.clone(),
        first_value: *n_values,
    });
    *n_values += channels.len();
    loop {
        let t = tk.next("`JOINT`, `End Site` or `}`")?;
        match t {
            "}" => return Ok(()),
            _ if t.eq_ignore_ascii_case("JOINT") && !end_site => {
                parse_joint(tk, joints, Some(idx), n_values, false)?
            }
            _ if t.eq_ignore_ascii_case("End") && !end_site => {
                parse_joint(tk, joints, Some(idx), n_values, true)?
            }
            _ => {
                tk.pos -= 1;
                return Err(tk.err(format!(
                    "expected `JOINT`, `End Site` or `}}` inside {}, found `{t}`",
                    joints[idx].name
                )));
            }
        }
    }
}

fn axis_rot(axis: usize, deg: f64) -> DMat3 {
    let a = deg.to_radians();
    match axis {
        0 => DMat3::from_rotation_x(a),
        1 => DMat3::from_rotation_y(a),
        _ => DMat3::from_rotation_z(a),
    }
}

impl Bvh {
    /// Joint names (end sites included).
    pub fn names(&self) -> Vec<String> {
        self.joints.iter().map(|j| j.name.clone()).collect()
    }

    /// World positions [frames][joints] in file units and axes.
    pub fn positions(&self) -> Vec<Vec<DVec3>> {
        self.frames.iter().map(|row| self.fk(row)).collect()
    }

    /// Forward kinematics of one frame.
    pub fn fk(&self, row: &[f64]) -> Vec<DVec3> {
        let n = self.joints.len();
        let mut rot = vec![DMat3::IDENTITY; n];
        let mut pos = vec![DVec3::ZERO; n];
        for (i, j) in self.joints.iter().enumerate() {
            let mut t = j.offset;
            let mut r = DMat3::IDENTITY;
            for (k, c) in j.channels.iter().enumerate() {
                let v = row[j.first_value + k];
                match *c {
                    Channel::Pos(a) => t[a] += v,
                    Channel::Rot(a) => r *= axis_rot(a, v),
                }
            }
            match j.parent {
                None => {
                    rot[i] = r;
                    pos[i] = t;
                }
                Some(p) => {
                    pos[i] = pos[p] + rot[p] * t;
                    rot[i] = rot[p] * r;
                }
            }
        }
        pos
    }

    /// True when frame 0 looks like the reference pose cgspeed's converters
    /// prepend (every rotation value a whole number, unlike frame 1).
    pub fn has_reference_frame(&self) -> bool {
        if self.frames.len() < 2 {
            return false;
        }
        let rot_values = |row: &[f64]| -> Vec<f64> {
            self.joints
                .iter()
                .flat_map(|j| {
                    j.channels
                        .iter()
                        .enumerate()
                        .filter(|(_, c)| matches!(c, Channel::Rot(_)))
                        .map(|(k, _)| row[j.first_value + k])
                        .collect::<Vec<_>>()
                })
                .collect()
        };
        let whole = |v: &[f64]| v.iter().all(|x| x.fract() == 0.0);
        whole(&rot_values(&self.frames[0])) && !whole(&rot_values(&self.frames[1]))
    }
}
