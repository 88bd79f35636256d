//! OpenSim's file formats, as OpenSim's readers and Pose2Sim check them:
//!
//! - TRC (`TRCFileAdapter`): `PathFileType` line; the eight metadata keys
//!   `DataRate CameraRate NumFrames NumMarkers Units OrigDataRate
//!   OrigDataStartFrame OrigNumFrames` and their values (`Units` = `m`, which
//!   OpenSim's unit conversion knows); `Frame#`, `Time` and one name per
//!   marker; `X1 Y1 Z1 ...`; a blank line; then one row per frame: frame
//!   number from 1, time from 0 (frame / rate, printed exactly, so the steps
//!   do not alternate), x y z per marker in metres, Y up. Every field is
//!   followed by a tab, as OpenSim writes them, so a row whose last markers
//!   are missing still has all its fields: missing markers are empty fields,
//!   which OpenSim reads as NaN and Pose2Sim (pandas) as NaN.
//! - `.mot` (OpenSim storage, as `Storage` and `STOFileAdapter` read it): a
//!   name line, `version=1`, `nRows`, `nColumns` (time included),
//!   `inDegrees=yes`, `endheader`, a tab-separated label line starting with
//!   `time`, then exactly nRows rows of nColumns numbers. Empty or NaN fields
//!   are not allowed there, so frames without a pose are left out (times stay
//!   exact; OpenSim interpolates between rows). The row count is known only
//!   at the end, so rows are spooled to a temporary file and copied after the header.

use super::{Sink, Summary};
use crate::data::skeleton::J;
use crate::error::{Error, Result};
use crate::infer::angles;
use crate::infer::lift::PoseFrame;
use crate::io::AtomicFile;
use std::fmt::Write as _;
use std::io::{Read, Seek, Write};
use std::path::{Path, PathBuf};

/// The TRC marker file.
#[derive(Debug)]
pub(super) struct Trc {
    file: AtomicFile,
    fps: f64,
    line: String,
}

impl Trc {
    pub(super) fn create(path: &Path, frames: usize, fps: f64, names: &[&str; J]) -> Result<Trc> {
        let mut file = AtomicFile::create(path)?;
        let name = path
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or("poses.trc");
        let mut h = String::new();
        let _ = writeln!(h, "PathFileType\t4\t(X/Y/Z)\t{name}");
        h.push_str("DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\n");
        let _ = writeln!(h, "{fps}\t{fps}\t{frames}\t{J}\tm\t{fps}\t1\t{frames}");
        h.push_str("Frame#\tTime\t");
        for n in names {
            let _ = write!(h, "{n}\t\t\t");
        }
        h.push_str("\n\t\t");
        for j in 1..=J {
            let _ = write!(h, "X{j}\tY{j}\tZ{j}\t");
        }
        h.push_str("\n\n");
        file.write_all(h.as_bytes())?;
        Ok(Trc {
            file,
            fps,
            line: String::new(),
        })
    }
}

impl Sink for Trc {
    fn frame(&mut self, f: &PoseFrame, _: Option<&[f32; angles::COUNT]>) -> Result<()> {
        let s = &mut self.line;
        s.clear();
        let _ = write!(s, "{}\t{}\t", f.index + 1, f.index as f64 / self.fps);
        for q in &f.pose {
            if f.state.has_pose() {
                // Z up -> Y up, a rotation about X: (x, y, z) -> (x, z, -y).
                let _ = write!(s, "{:.5}\t{:.5}\t{:.5}\t", q[0], q[2], -q[1]);
            } else {
                s.push_str("\t\t\t");
            }
        }
        s.push('\n');
        self.file.write_all(self.line.as_bytes())
    }

    fn finish(self: Box<Self>, _: &Summary) -> Result<()> {
        self.file.commit()
    }
}

/// A temporary file beside the output, removed when dropped.
#[derive(Debug)]
struct Spool {
    path: PathBuf,
    w: Option<std::io::BufWriter<std::fs::File>>,
}

impl Spool {
    fn create(beside: &Path) -> Result<Spool> {
        let mut p = beside.as_os_str().to_owned();
        p.push(format!(".rows{}", std::process::id()));
        let path = PathBuf::from(p);
        let f = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(true)
            .open(&path)
            .map_err(|err| Error::Io {
                path: path.clone(),
                err,
            })?;
        Ok(Spool {
            path,
            w: Some(std::io::BufWriter::new(f)),
        })
    }

    fn write(&mut self, b: &[u8]) -> Result<()> {
        let w = self.w.as_mut().expect("spool used after copying");
        w.write_all(b).map_err(|err| Error::Io {
            path: self.path.clone(),
            err,
        })
    }

    /// Copy everything written into `out`.
    fn copy_into(&mut self, out: &mut AtomicFile) -> Result<()> {
        let io = |err| Error::Io {
            path: self.path.clone(),
            err,
        };
        let w = self.w.take().expect("spool copied twice");
        let mut f = w.into_inner().map_err(|e| io(e.into_error()))?;
        f.rewind().map_err(io)?;
        let mut buf = vec![0u8; 1 << 16];
        loop {
            let n = f.read(&mut buf).map_err(io)?;
            if n == 0 {
                return Ok(());
            }
            out.write_all(&buf[..n])?;
        }
    }
}

impl Drop for Spool {
    fn drop(&mut self) {
        self.w.take();
        let _ = std::fs::remove_file(&self.path);
    }
}

/// The joint angles as an OpenSim motion (storage) file, in degrees.
#[derive(Debug)]
pub(super) struct Mot {
    path: PathBuf,
    rows: Spool,
    n: usize,
    line: String,
    fps: f64,
}

impl Mot {
    pub(super) fn create(path: &Path, fps: f64) -> Result<Mot> {
        Ok(Mot {
            path: path.to_path_buf(),
            rows: Spool::create(path)?,
            n: 0,
            line: String::new(),
            fps,
        })
    }
}

impl Sink for Mot {
    fn frame(&mut self, f: &PoseFrame, a: Option<&[f32; angles::COUNT]>) -> Result<()> {
        let Some(a) = a else {
            return Ok(());
        };
        let s = &mut self.line;
        s.clear();
        let _ = write!(s, "{}", f.index as f64 / self.fps);
        for v in a {
            let _ = write!(s, "\t{v:.4}");
        }
        s.push('\n');
        self.n += 1;
        let line = std::mem::take(&mut self.line);
        let r = self.rows.write(line.as_bytes());
        self.line = line;
        r
    }

    fn finish(mut self: Box<Self>, _: &Summary) -> Result<()> {
        if self.n == 0 {
            return Err(Error::Invalid(format!(
                "{}: no frame has a pose (no view had data in any frame), so there are no joint angles to write",
                self.path.display()
            )));
        }
        let mut file = AtomicFile::create(&self.path)?;
        let mut h = String::new();
        h.push_str("sta-tfm joint angles\nversion=1\n");
        let _ = writeln!(h, "nRows={}", self.n);
        let _ = writeln!(h, "nColumns={}", angles::COUNT + 1);
        h.push_str("inDegrees=yes\n");
        h.push_str("Angles in degrees and time in seconds; definitions in docs/OUTPUTS.md. Frames without a pose are left out.\n");
        h.push_str("endheader\ntime");
        for n in angles::NAMES {
            let _ = write!(h, "\t{n}");
        }
        h.push('\n');
        file.write_all(h.as_bytes())?;
        self.rows.copy_into(&mut file)?;
        file.commit()
    }
}
