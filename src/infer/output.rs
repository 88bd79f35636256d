//! Writing lifted poses: JSON (per frame: H36M-17 names and xyz, plus the
//! frame's confidence), CSV, safetensors, and TRC (the marker format OpenSim
//! and Pose2Sim open; written Y up, as OpenSim expects). Files are written to a
//! temporary name and renamed. `--height` rescales the normalised poses so the
//! subject's standing height (ankle to head along the bones, median over the
//! clip) reads in metres.

use crate::data::skeleton::{h36m, H36M_NAMES, J};
use crate::error::{Error, Result};
use crate::infer::angles;
use crate::infer::lift::Lifted;
use std::fmt::Write;
use std::path::Path;

/// Output formats.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OutFormat {
    Json,
    Csv,
    Safetensors,
    Trc,
}

impl OutFormat {
    /// From `--out-format` or the extension of the output path.
    ///
    /// # Errors
    /// When neither names a known format.
    pub fn choose(explicit: Option<&str>, path: &Path) -> Result<OutFormat> {
        let e = explicit
            .map(str::to_lowercase)
            .or_else(|| {
                path.extension()
                    .and_then(|x| x.to_str())
                    .map(str::to_lowercase)
            })
            .unwrap_or_default();
        Ok(match e.as_str() {
            "json" => OutFormat::Json,
            "csv" => OutFormat::Csv,
            "safetensors" => OutFormat::Safetensors,
            "trc" => OutFormat::Trc,
            o => return Err(Error::Invalid(format!("output format {o:?}: json, csv, safetensors or trc (from --out-format or the extension of --out)"))),
        })
    }
}

/// Standing-height proxy of a pose: ankle-knee-hip (mean of both legs) plus pelvis-spine-thorax-nose-head.
pub fn height_proxy(p: &[[f32; 3]; J]) -> f32 {
    let d = |a: usize, b: usize| ((0..3).map(|c| (p[a][c] - p[b][c]).powi(2)).sum::<f32>()).sqrt();
    let leg = 0.5
        * (d(h36m::L_ANKLE, h36m::L_KNEE)
            + d(h36m::L_KNEE, h36m::L_HIP)
            + d(h36m::R_ANKLE, h36m::R_KNEE)
            + d(h36m::R_KNEE, h36m::R_HIP));
    // The hips sit beside the pelvis, not below it, so the hip-pelvis bones add no height.
    leg + d(h36m::PELVIS, h36m::SPINE)
        + d(h36m::SPINE, h36m::THORAX)
        + d(h36m::THORAX, h36m::NOSE)
        + d(h36m::NOSE, h36m::HEAD)
}

/// Scale factor that makes the median height proxy equal `height_m`.
pub fn height_scale(poses: &[[[f32; 3]; J]], height_m: f32) -> f32 {
    let mut h: Vec<f32> = poses
        .iter()
        .map(height_proxy)
        .filter(|v| v.is_finite() && *v > 0.0)
        .collect();
    if h.is_empty() {
        return 1.0;
    }
    h.sort_by(|a, b| a.partial_cmp(b).unwrap());
    height_m / h[h.len() / 2]
}

/// With `--height`, the scale is the median height proxy over this many
/// leading frames (all of a shorter clip), so output can stream after them.
pub const HEIGHT_FRAMES: usize = 3000;

/// How output poses are scaled.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Scaling {
    /// Multiply by this factor (1: the model's normalised units).
    Fixed(f32),
    /// Rescale so the subject is this tall, in metres (see [`HEIGHT_FRAMES`]).
    Height(f32),
}

/// Streams poses to a file frame by frame, in constant memory (the safetensors
/// confidence column aside, 4 bytes a frame), under a temporary name renamed
/// by [`PoseWriter::finish`]; a crash or an error leaves no partial output.
#[derive(Debug)]
pub struct PoseWriter {
    file: crate::io::AtomicFile,
    fmt: OutFormat,
    frames: usize,
    fps: f64,
    with_angles: bool,
    scaling: Scaling,
    /// Decided scale (None while a --height median is still being gathered).
    scale: Option<f32>,
    pending: Vec<crate::infer::lift::PoseFrame>,
    written: usize,
    confidence: Vec<f32>,
    line: String,
}

impl PoseWriter {
    /// Open `path` for `frames` frames and write the header.
    ///
    /// # Errors
    /// When the file cannot be created.
    #[allow(clippy::too_many_arguments)]
    pub fn create(
        path: &Path,
        fmt: OutFormat,
        frames: usize,
        window: usize,
        stride: usize,
        fps: f64,
        scaling: Scaling,
        with_angles: bool,
    ) -> Result<PoseWriter> {
        let mut file = crate::io::AtomicFile::create(path)?;
        let units = match scaling {
            Scaling::Height(_) => "m",
            Scaling::Fixed(1.0) => "normalised",
            Scaling::Fixed(_) => "scaled",
        };
        let mut h = String::new();
        match fmt {
            OutFormat::Json => {
                let _ = write!(h, "{{\"format\":\"sta-tfm poses\",\"joints\":{},\"fps\":{fps},\"units\":\"{units}\",\"up\":\"z\",\"window\":{window},\"stride\":{stride},", serde_json::to_string(&H36M_NAMES).unwrap());
                if with_angles {
                    let _ = write!(
                        h,
                        "\"angle_names\":{},",
                        serde_json::to_string(&angles::NAMES).unwrap()
                    );
                }
                h.push_str("\"frames\":[");
            }
            OutFormat::Csv => {
                h.push_str("frame,confidence,views");
                for n in H36M_NAMES {
                    let _ = write!(h, ",{n}_x,{n}_y,{n}_z");
                }
                if with_angles {
                    for n in angles::NAMES {
                        let _ = write!(h, ",{n}");
                    }
                }
                h.push('\n');
            }
            OutFormat::Safetensors => {
                // The header fixes every offset from the frame count, so the
                // poses can follow it as they come; the confidence goes last.
                let pose_bytes = frames * J * 3 * 4;
                let meta = serde_json::json!({"fps": fps.to_string(), "units": units, "up": "z", "source": "sta-tfm infer", "window": window.to_string(), "stride": stride.to_string()});
                let header = serde_json::json!({
                    "__metadata__": meta,
                    "joints3d": {"dtype": "F32", "shape": [frames, J, 3], "data_offsets": [0, pose_bytes]},
                    "confidence": {"dtype": "F32", "shape": [frames], "data_offsets": [pose_bytes, pose_bytes + frames * 4]},
                });
                let mut js =
                    serde_json::to_string(&header).map_err(|e| Error::Invalid(e.to_string()))?;
                while (8 + js.len()) % 8 != 0 {
                    js.push(' ');
                }
                file.write_all(&(js.len() as u64).to_le_bytes())?;
                file.write_all(js.as_bytes())?;
            }
            OutFormat::Trc => {
                let name = path
                    .file_name()
                    .and_then(|n| n.to_str())
                    .unwrap_or("poses.trc");
                let n = frames;
                let _ = write!(h, "PathFileType\t4\t(X/Y/Z)\t{name}\nDataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\n{fps}\t{fps}\t{n}\t{J}\t{units}\t{fps}\t1\t{n}\nFrame#\tTime");
                for nm in H36M_NAMES {
                    let _ = write!(h, "\t{nm}\t\t");
                }
                h.push_str("\n\t");
                for j in 1..=J {
                    let _ = write!(h, "\tX{j}\tY{j}\tZ{j}");
                }
                h.push_str("\n\n");
            }
        }
        file.write_all(h.as_bytes())?;
        let scale = match scaling {
            Scaling::Fixed(s) => Some(s),
            Scaling::Height(_) => None,
        };
        Ok(PoseWriter {
            file,
            fmt,
            frames,
            fps,
            with_angles,
            scaling,
            scale,
            pending: Vec::new(),
            written: 0,
            confidence: Vec::new(),
            line: String::new(),
        })
    }

    /// The scale in use (decided after [`HEIGHT_FRAMES`] frames with `--height`).
    pub fn scale(&self) -> Option<f32> {
        self.scale
    }

    /// Add the next frame.
    ///
    /// # Errors
    /// When frames come out of order or past the declared count, or on a write failure.
    pub fn push(&mut self, f: crate::infer::lift::PoseFrame) -> Result<()> {
        let next = self.written + self.pending.len();
        if f.index != next || next >= self.frames {
            return Err(Error::Invalid(format!(
                "pose writer: frame {} given where frame {next} of {} was expected",
                f.index, self.frames
            )));
        }
        match self.scale {
            Some(s) => self.write_frame(&f, s),
            None => {
                self.pending.push(f);
                if self.pending.len() >= HEIGHT_FRAMES {
                    self.decide_scale()?;
                }
                Ok(())
            }
        }
    }

    fn decide_scale(&mut self) -> Result<()> {
        let Scaling::Height(h) = self.scaling else {
            return Ok(());
        };
        let poses: Vec<[[f32; 3]; J]> = self.pending.iter().map(|f| f.pose).collect();
        let s = height_scale(&poses, h);
        self.scale = Some(s);
        for f in std::mem::take(&mut self.pending) {
            self.write_frame(&f, s)?;
        }
        Ok(())
    }

    fn write_frame(&mut self, f: &crate::infer::lift::PoseFrame, scale: f32) -> Result<()> {
        let p = f.pose.map(|q| q.map(|c| c * scale));
        let t = f.index;
        let s = &mut self.line;
        s.clear();
        match self.fmt {
            OutFormat::Json => {
                let _ = write!(
                    s,
                    "{}{{\"frame\":{t},\"confidence\":{:.4},\"views\":{},\"pose\":[",
                    if t > 0 { "," } else { "" },
                    f.confidence,
                    f.views
                );
                for (j, q) in p.iter().enumerate() {
                    let _ = write!(
                        s,
                        "{}[{:.5},{:.5},{:.5}]",
                        if j > 0 { "," } else { "" },
                        q[0],
                        q[1],
                        q[2]
                    );
                }
                s.push(']');
                if self.with_angles {
                    let a = angles::angles(&p);
                    let _ = write!(
                        s,
                        ",\"angles\":[{}]",
                        a.iter()
                            .map(|x| format!("{x:.2}"))
                            .collect::<Vec<_>>()
                            .join(",")
                    );
                }
                s.push_str("}\n");
            }
            OutFormat::Csv => {
                let _ = write!(s, "{t},{:.4},{}", f.confidence, f.views);
                for q in &p {
                    let _ = write!(s, ",{:.5},{:.5},{:.5}", q[0], q[1], q[2]);
                }
                if self.with_angles {
                    for a in angles::angles(&p) {
                        let _ = write!(s, ",{a:.2}");
                    }
                }
                s.push('\n');
            }
            OutFormat::Safetensors => {
                let flat: Vec<f32> = p.iter().flatten().copied().collect();
                self.confidence.push(f.confidence);
                self.written += 1;
                return self.file.write_all(bytemuck::cast_slice(&flat));
            }
            OutFormat::Trc => {
                let _ = write!(s, "{}\t{:.5}", t + 1, t as f64 / self.fps);
                for q in &p {
                    // Z up -> Y up: (x, y, z) -> (x, z, -y).
                    let _ = write!(s, "\t{:.5}\t{:.5}\t{:.5}", q[0], q[2], -q[1]);
                }
                s.push('\n');
            }
        }
        self.written += 1;
        let bytes = std::mem::take(&mut self.line);
        let r = self.file.write_all(bytes.as_bytes());
        self.line = bytes;
        r
    }

    /// Write the trailer and rename the file into place; returns the scale used.
    ///
    /// # Errors
    /// When fewer frames came than declared, or on a write failure.
    pub fn finish(mut self) -> Result<f32> {
        if self.scale.is_none() {
            self.decide_scale()?;
        }
        if self.written != self.frames {
            return Err(Error::Invalid(format!(
                "pose writer: {} of {} frames were written",
                self.written, self.frames
            )));
        }
        match self.fmt {
            OutFormat::Json => self.file.write_all(b"]}\n")?,
            OutFormat::Safetensors => {
                let c = std::mem::take(&mut self.confidence);
                self.file.write_all(bytemuck::cast_slice(&c))?;
            }
            OutFormat::Csv | OutFormat::Trc => {}
        }
        let s = self.scale.unwrap_or(1.0);
        self.file.commit()?;
        Ok(s)
    }
}

/// Write a whole lifted sequence `l` to `path` in `fmt`; `with_angles` adds
/// joint angles (JSON, CSV); returns the scale used.
///
/// # Errors
/// On write failures.
pub fn write(
    path: &Path,
    fmt: OutFormat,
    l: &Lifted,
    scaling: Scaling,
    fps: f64,
    with_angles: bool,
) -> Result<f32> {
    let mut w = PoseWriter::create(
        path,
        fmt,
        l.poses.len(),
        l.window,
        l.stride,
        fps,
        scaling,
        with_angles,
    )?;
    for (t, p) in l.poses.iter().enumerate() {
        w.push(crate::infer::lift::PoseFrame {
            index: t,
            pose: *p,
            confidence: l.confidence[t],
            views: l.valid_views[t],
        })?;
    }
    w.finish()
}
