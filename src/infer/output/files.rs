//! The general-purpose pose files: JSON (serde, one frame object at a time),
//! CSV and safetensors. Coordinates are root-centred (pelvis at the origin),
//! Z up, or with `--refine` in the world of the estimated cameras; the header says which.

use super::{OutputOptions, Sink, Summary};
use crate::data::skeleton::J;
use crate::error::{Error, Result};
use crate::infer::angles;
use crate::infer::lift::{PoseFrame, PoseState};
use crate::io::AtomicFile;
use serde::Serialize;
use std::fmt::Write;
use std::path::Path;

/// Round to `digits` decimals (the precision the formats promise).
fn round(v: f32, digits: i32) -> f32 {
    let p = 10f64.powi(digits);
    ((v as f64 * p).round() / p) as f32
}

fn state_name(s: PoseState) -> &'static str {
    match s {
        PoseState::Lifted => "lifted",
        PoseState::Missing => "missing",
        PoseState::Interpolated => "interpolated",
    }
}

/// The units of every quantity, as written into the JSON header.
#[derive(Serialize)]
struct Units {
    position: &'static str,
    time: &'static str,
    angles: &'static str,
    confidence: &'static str,
}

#[derive(Serialize)]
struct JsonHeader<'a> {
    format: &'static str,
    version: u32,
    joints: &'a [&'static str; J],
    units: Units,
    coordinates: &'static str,
    fps: f64,
    frame_count: usize,
    window: usize,
    stride: usize,
    filter: String,
    fill_gaps: usize,
    #[serde(skip_serializing_if = "Option::is_none")]
    angle_names: Option<&'static [&'static str; angles::COUNT]>,
}

#[derive(Serialize)]
struct JsonFrame<'a> {
    frame: usize,
    time: f64,
    state: &'static str,
    confidence: f32,
    views: usize,
    joint_confidence: [f32; J],
    pose: Option<[[f32; 3]; J]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    angles: Option<Option<&'a [f32]>>,
}

#[derive(Serialize)]
struct JsonTrailer {
    scale: f32,
    missing_frames: usize,
    interpolated_frames: usize,
}

/// `{header..., "frames": [frame, ...], trailer...}`, each frame serialised as it comes.
#[derive(Debug)]
pub(super) struct Json {
    file: AtomicFile,
    fps: f64,
    angles: bool,
    first: bool,
    buf: Vec<u8>,
}

fn json_err(e: serde_json::Error) -> Error {
    Error::Invalid(format!("json output: {e}"))
}

impl Json {
    pub(super) fn create(
        path: &Path,
        frames: usize,
        opts: &OutputOptions,
        names: &[&'static str; J],
    ) -> Result<Json> {
        let mut file = AtomicFile::create(path)?;
        let header = JsonHeader {
            format: "sta-tfm poses",
            version: 2,
            joints: names,
            units: Units {
                position: opts.scaling.units(),
                time: "s",
                angles: "deg",
                confidence: "0 to 1 (mean keypoint confidence over the view slots)",
            },
            coordinates: opts.scaling.coordinates(),
            fps: opts.fps,
            frame_count: frames,
            window: opts.window,
            stride: opts.stride,
            filter: opts.filter.to_string(),
            fill_gaps: opts.fill_gaps,
            angle_names: opts.angles.then_some(&angles::NAMES),
        };
        let mut h = serde_json::to_vec(&header).map_err(json_err)?;
        // Reopen the object to append the frames array and the trailer.
        h.pop();
        h.extend_from_slice(b",\"frames\":[\n");
        file.write_all(&h)?;
        Ok(Json {
            file,
            fps: opts.fps,
            angles: opts.angles,
            first: true,
            buf: Vec::new(),
        })
    }
}

impl Sink for Json {
    fn frame(&mut self, f: &PoseFrame, a: Option<&[f32; angles::COUNT]>) -> Result<()> {
        let rounded = a.map(|a| a.map(|v| round(v, 2)));
        let fr = JsonFrame {
            frame: f.index,
            time: f.index as f64 / self.fps,
            state: state_name(f.state),
            confidence: round(f.confidence, 4),
            views: f.views,
            joint_confidence: f.joint_confidence.map(|c| round(c, 4)),
            pose: f
                .state
                .has_pose()
                .then(|| f.pose.map(|q| q.map(|c| round(c, 5)))),
            angles: self.angles.then_some(rounded.as_ref().map(|a| &a[..])),
        };
        self.buf.clear();
        if !self.first {
            self.buf.extend_from_slice(b",\n");
        }
        self.first = false;
        serde_json::to_writer(&mut self.buf, &fr).map_err(json_err)?;
        self.file.write_all(&self.buf)
    }

    fn finish(mut self: Box<Self>, s: &Summary) -> Result<()> {
        let t = JsonTrailer {
            scale: s.scale,
            missing_frames: s.missing,
            interpolated_frames: s.interpolated,
        };
        let mut tail = serde_json::to_vec(&t).map_err(json_err)?;
        // `{"scale":...}` -> `],"scale":...}`: the trailer's fields close the document.
        tail[0] = b',';
        self.file.write_all(b"\n]")?;
        self.file.write_all(&tail)?;
        self.file.write_all(b"\n")?;
        self.file.commit()
    }
}

/// One row per frame; empty fields where a frame has no pose.
#[derive(Debug)]
pub(super) struct Csv {
    file: AtomicFile,
    fps: f64,
    angles: bool,
    line: String,
}

impl Csv {
    pub(super) fn create(
        path: &Path,
        opts: &OutputOptions,
        names: &[&'static str; J],
    ) -> Result<Csv> {
        let mut file = AtomicFile::create(path)?;
        let mut h = String::from("frame,time,state,confidence,views");
        for n in names {
            let _ = write!(h, ",{n}_x,{n}_y,{n}_z");
        }
        for n in names {
            let _ = write!(h, ",{n}_confidence");
        }
        if opts.angles {
            for n in angles::NAMES {
                let _ = write!(h, ",{n}");
            }
        }
        h.push('\n');
        file.write_all(h.as_bytes())?;
        Ok(Csv {
            file,
            fps: opts.fps,
            angles: opts.angles,
            line: String::new(),
        })
    }
}

impl Sink for Csv {
    fn frame(&mut self, f: &PoseFrame, a: Option<&[f32; angles::COUNT]>) -> Result<()> {
        let s = &mut self.line;
        s.clear();
        let _ = write!(
            s,
            "{},{},{},{:.4},{}",
            f.index,
            f.index as f64 / self.fps,
            state_name(f.state),
            f.confidence,
            f.views
        );
        for q in &f.pose {
            if f.state.has_pose() {
                let _ = write!(s, ",{:.5},{:.5},{:.5}", q[0], q[1], q[2]);
            } else {
                s.push_str(",,,");
            }
        }
        for c in &f.joint_confidence {
            let _ = write!(s, ",{c:.4}");
        }
        if self.angles {
            match a {
                Some(a) => a.iter().for_each(|v| {
                    let _ = write!(s, ",{v:.2}");
                }),
                None => s.push_str(&",".repeat(angles::COUNT)),
            }
        }
        s.push('\n');
        self.file.write_all(self.line.as_bytes())
    }

    fn finish(self: Box<Self>, _: &Summary) -> Result<()> {
        self.file.commit()
    }
}

/// joints3d [T, 17, 3] streamed after a header that fixes every offset; the
/// per-frame columns (confidence, valid) follow at the end.
#[derive(Debug)]
pub(super) struct Tensors {
    file: AtomicFile,
    confidence: Vec<f32>,
    valid: Vec<f32>,
}

impl Tensors {
    pub(super) fn create(path: &Path, frames: usize, opts: &OutputOptions) -> Result<Tensors> {
        let mut file = AtomicFile::create(path)?;
        let pose_bytes = frames * J * 3 * 4;
        let meta = serde_json::json!({
            "fps": opts.fps.to_string(),
            "units": opts.scaling.units(),
            "up": "z",
            "source": "sta-tfm infer",
            "window": opts.window.to_string(),
            "stride": opts.stride.to_string(),
            "filter": opts.filter.to_string(),
            "valid": "1 where the frame has a pose, 0 where it has none (its joints3d are zeros)",
        });
        let header = serde_json::json!({
            "__metadata__": meta,
            "joints3d": {"dtype": "F32", "shape": [frames, J, 3], "data_offsets": [0, pose_bytes]},
            "confidence": {"dtype": "F32", "shape": [frames], "data_offsets": [pose_bytes, pose_bytes + frames * 4]},
            "valid": {"dtype": "F32", "shape": [frames], "data_offsets": [pose_bytes + frames * 4, pose_bytes + frames * 8]},
        });
        let mut js = serde_json::to_string(&header).map_err(json_err)?;
        while (8 + js.len()) % 8 != 0 {
            js.push(' ');
        }
        file.write_all(&(js.len() as u64).to_le_bytes())?;
        file.write_all(js.as_bytes())?;
        Ok(Tensors {
            file,
            confidence: Vec::with_capacity(frames),
            valid: Vec::with_capacity(frames),
        })
    }
}

impl Sink for Tensors {
    fn frame(&mut self, f: &PoseFrame, _: Option<&[f32; angles::COUNT]>) -> Result<()> {
        let has = f.state.has_pose();
        let flat: Vec<f32> = f
            .pose
            .iter()
            .flatten()
            .map(|&c| if has { c } else { 0.0 })
            .collect();
        self.confidence.push(f.confidence);
        self.valid.push(has as u8 as f32);
        self.file.write_all(bytemuck::cast_slice(&flat))
    }

    fn finish(mut self: Box<Self>, _: &Summary) -> Result<()> {
        self.file
            .write_all(bytemuck::cast_slice(&self.confidence))?;
        self.file.write_all(bytemuck::cast_slice(&self.valid))?;
        self.file.commit()
    }
}
