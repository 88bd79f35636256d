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

/// The most joints (end sites included) a hierarchy may declare: real
/// skeletons have tens to a few hundred; past this a file is refused.
pub const MAX_JOINTS: usize = 10_000;

/// Whitespace-separated words, read lazily line by line (the motion section
/// of a long clip is never held as a token list).
struct Tokens<'a> {
    path: &'a Path,
    lines: std::iter::Enumerate<std::str::Lines<'a>>,
    cur: Vec<&'a str>,
    idx: usize,
    /// 1-based number of the line `cur` came from (0 before the first).
    line: usize,
}

impl<'a> Tokens<'a> {
    fn new(path: &'a Path, text: &'a str) -> Self {
        Tokens {
            path,
            lines: text.lines().enumerate(),
            cur: Vec::new(),
            idx: 0,
            line: 0,
        }
    }
    fn err(&self, msg: impl Into<String>) -> Error {
        self.err_at(self.line.max(1), msg)
    }
    fn err_at(&self, line: usize, msg: impl Into<String>) -> Error {
        Error::Parse {
            path: self.path.to_path_buf(),
            position: format!("line {line}"),
            msg: msg.into(),
        }
    }
    /// Make `cur[idx]` the next word; false at the end of the text.
    fn fill(&mut self) -> bool {
        while self.idx >= self.cur.len() {
            match self.lines.next() {
                Some((i, l)) => {
                    self.line = i + 1;
                    self.cur = l.split_whitespace().collect();
                    self.idx = 0;
                }
                None => return false,
            }
        }
        true
    }
    fn peek(&mut self) -> Option<&'a str> {
        self.fill().then(|| self.cur[self.idx])
    }
    fn next(&mut self, what: &str) -> Result<&'a str> {
        if !self.fill() {
            return Err(self.err(format!("file ends where {what} was expected")));
        }
        self.idx += 1;
        Ok(self.cur[self.idx - 1])
    }
    /// The rest of the current line as one name (joint names may hold spaces,
    /// e.g. `Bip01 L Thigh`); the next word when the line has no more.
    fn name(&mut self, what: &str) -> Result<String> {
        if self.idx < self.cur.len() {
            let n = self.cur[self.idx..].join(" ");
            self.idx = self.cur.len();
            return Ok(n);
        }
        self.next(what).map(str::to_string)
    }
    fn expect(&mut self, word: &str) -> Result<()> {
        let t = self.next(&format!("`{word}`"))?;
        if t.eq_ignore_ascii_case(word) {
            Ok(())
        } else {
            Err(self.err(format!("expected `{word}`, found `{t}`")))
        }
    }
    fn number(&mut self, what: &str) -> Result<f64> {
        let t = self.next(what)?;
        parse_number(t, what).map_err(|m| self.err(m))
    }
    fn count(&mut self, what: &str) -> Result<usize> {
        let t = self.next(what)?;
        t.parse::<usize>()
            .map_err(|_| self.err(format!("expected a whole number for {what}, found `{t}`")))
    }
}

fn parse_number(t: &str, what: &str) -> std::result::Result<f64, String> {
    match t.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(v) => Err(format!("{what}: value {v} is not finite")),
        Err(_) => Err(format!("expected a number for {what}, found `{t}`")),
    }
}

/// Read and parse a BVH file (UTF-8, else latin-1).
///
/// # Errors
/// On I/O failure or malformed content (the error names the file and line).
pub fn read(path: &Path) -> Result<Bvh> {
    let text = crate::data::textfile::read_text(path)?;
    parse(path, &text)
}

/// Parse BVH text (`path` names the source in errors).
///
/// # Errors
/// On malformed content, a hierarchy of more than [`MAX_JOINTS`] joints or
/// none with a channel, and a frame count that the data does not hold.
pub fn parse(path: &Path, text: &str) -> Result<Bvh> {
    let mut tk = Tokens::new(path, text);
    if tk.peek().is_none() {
        return Err(tk.err_at(1, "empty file; a BVH file starts with HIERARCHY"));
    }
    tk.expect("HIERARCHY")?;
    tk.expect("ROOT")?;
    let joints = parse_hierarchy(&mut tk)?;
    if tk.peek().is_some_and(|t| t.eq_ignore_ascii_case("ROOT")) {
        return Err(tk.err("more than one ROOT; only single-hierarchy files are supported"));
    }
    let n_values: usize = joints.iter().map(|j| j.channels.len()).sum();
    tk.expect("MOTION")?;
    tk.expect("Frames:")?;
    let n_frames = tk.count("the frame count")?;
    tk.expect("Frame")?;
    tk.expect("Time:")?;
    let frame_time = tk.number("the frame time")?;
    if frame_time <= 0.0 {
        return Err(tk.err(format!("frame time {frame_time} must be positive")));
    }
    if n_values == 0 {
        return Err(tk.err("the hierarchy declares no channels, so there is no motion to read"));
    }
    if tk.idx < tk.cur.len() {
        return Err(tk.err("frame values must start on the line after `Frame Time:`"));
    }
    // One frame per non-empty line, each with exactly n_values numbers. Memory
    // grows with the lines present, never with the declared count.
    let mut frames = Vec::new();
    let mut last_line = tk.line;
    let lines = std::mem::replace(&mut tk.lines, "".lines().enumerate());
    for (i, l) in lines {
        last_line = i + 1;
        let ln = i + 1;
        let mut words = l.split_whitespace().peekable();
        if words.peek().is_none() {
            continue;
        }
        let f = frames.len();
        if f == n_frames {
            return Err(tk.err_at(
                ln,
                format!("unexpected data after the {n_frames} declared frames"),
            ));
        }
        let mut row = Vec::with_capacity(n_values);
        for w in words {
            if row.len() == n_values {
                return Err(tk.err_at(
                    ln,
                    format!("frame {f} has more than the {n_values} values the hierarchy declares"),
                ));
            }
            let c = row.len();
            row.push(
                parse_number(w, &format!("frame {f}, channel {c}"))
                    .map_err(|m| tk.err_at(ln, m))?,
            );
        }
        if row.len() < n_values {
            return Err(tk.err_at(
                ln,
                format!(
                    "frame {f} has fewer than the {n_values} values the hierarchy declares ({}; truncated?)",
                    row.len()
                ),
            ));
        }
        frames.push(row);
    }
    if frames.len() < n_frames {
        return Err(tk.err_at(
            last_line.max(1),
            format!(
                "file ends in frame {} of the {n_frames} declared; truncated?",
                frames.len()
            ),
        ));
    }
    Ok(Bvh {
        joints,
        frames,
        frame_time,
    })
}

/// The joint tree after `ROOT`, read with an explicit stack (no recursion,
/// so a deep hierarchy cannot overflow the call stack).
fn parse_hierarchy(tk: &mut Tokens) -> Result<Vec<BvhJoint>> {
    let mut joints: Vec<BvhJoint> = Vec::new();
    let mut n_values = 0usize;
    // (joint index, is an end site)
    let mut stack: Vec<(usize, bool)> = Vec::new();
    let mut pending: Option<(String, bool)> = Some((tk.name("the root's name")?, false));
    loop {
        if let Some((name, end_site)) = pending.take() {
            if joints.len() == MAX_JOINTS {
                return Err(tk.err(format!(
                    "more than {MAX_JOINTS} joints; a skeleton may have at most {MAX_JOINTS}"
                )));
            }
            let parent = stack.last().map(|s| s.0);
            let j = parse_joint_head(tk, name, parent, end_site, n_values)?;
            n_values += j.channels.len();
            stack.push((joints.len(), end_site));
            joints.push(j);
        }
        let Some(&(top, top_end)) = stack.last() else {
            return Ok(joints);
        };
        let t = tk.next("`JOINT`, `End Site` or `}`")?;
        if t == "}" {
            stack.pop();
            if stack.is_empty() {
                return Ok(joints);
            }
        } else if t.eq_ignore_ascii_case("JOINT") && !top_end {
            pending = Some((tk.name("a joint name")?, false));
        } else if t.eq_ignore_ascii_case("End") && !top_end {
            tk.expect("Site")?;
            pending = Some((format!("{}_end", joints[top].name), true));
        } else {
            return Err(tk.err(format!(
                "expected `JOINT`, `End Site` or `}}` inside {}, found `{t}`",
                joints[top].name
            )));
        }
    }
}

/// `{ OFFSET x y z [CHANNELS n ...]` of one joint.
fn parse_joint_head(
    tk: &mut Tokens,
    name: String,
    parent: Option<usize>,
    end_site: bool,
    first_value: usize,
) -> Result<BvhJoint> {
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
                return Err(tk.err(format!(
                    "joint {name}: unknown channel `{c}` (expected Xposition ... Zrotation)"
                )));
            });
        }
    }
    Ok(BvhJoint {
        name,
        parent,
        offset,
        channels,
        first_value,
    })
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
