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
use crate::nn::weights;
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
        let e = explicit.map(str::to_lowercase).or_else(|| path.extension().and_then(|x| x.to_str()).map(str::to_lowercase)).unwrap_or_default();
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
    let leg = 0.5 * (d(h36m::L_ANKLE, h36m::L_KNEE) + d(h36m::L_KNEE, h36m::L_HIP) + d(h36m::R_ANKLE, h36m::R_KNEE) + d(h36m::R_KNEE, h36m::R_HIP));
    // The hips sit beside the pelvis, not below it, so the hip-pelvis bones add no height.
    leg + d(h36m::PELVIS, h36m::SPINE) + d(h36m::SPINE, h36m::THORAX) + d(h36m::THORAX, h36m::NOSE) + d(h36m::NOSE, h36m::HEAD)
}

/// Scale factor that makes the median height proxy equal `height_m`.
pub fn height_scale(poses: &[[[f32; 3]; J]], height_m: f32) -> f32 {
    let mut h: Vec<f32> = poses.iter().map(height_proxy).filter(|v| v.is_finite() && *v > 0.0).collect();
    if h.is_empty() {
        return 1.0;
    }
    h.sort_by(|a, b| a.partial_cmp(b).unwrap());
    height_m / h[h.len() / 2]
}

/// Write `l` (poses scaled by `scale`) to `path` in `fmt`; `with_angles` adds joint angles (JSON, CSV).
///
/// # Errors
/// On write failures.
pub fn write(path: &Path, fmt: OutFormat, l: &Lifted, scale: f32, fps: f64, units: &str, with_angles: bool) -> Result<()> {
    let poses: Vec<[[f32; 3]; J]> = l.poses.iter().map(|p| p.map(|q| q.map(|c| c * scale))).collect();
    match fmt {
        OutFormat::Json => {
            let mut s = String::with_capacity(poses.len() * 700);
            let _ = write!(s, "{{\"format\":\"sta-tfm poses\",\"joints\":{},\"fps\":{fps},\"units\":\"{units}\",\"up\":\"z\",\"window\":{},\"stride\":{},", serde_json::to_string(&H36M_NAMES).unwrap(), l.window, l.stride);
            if with_angles {
                let _ = write!(s, "\"angle_names\":{},", serde_json::to_string(&angles::NAMES).unwrap());
            }
            s.push_str("\"frames\":[");
            for (t, p) in poses.iter().enumerate() {
                if t > 0 {
                    s.push(',');
                }
                let _ = write!(s, "{{\"frame\":{t},\"confidence\":{:.4},\"views\":{},\"pose\":[", l.confidence[t], l.valid_views[t]);
                for (j, q) in p.iter().enumerate() {
                    let _ = write!(s, "{}[{:.5},{:.5},{:.5}]", if j > 0 { "," } else { "" }, q[0], q[1], q[2]);
                }
                s.push(']');
                if with_angles {
                    let a = angles::angles(p);
                    let _ = write!(s, ",\"angles\":[{}]", a.iter().map(|x| format!("{x:.2}")).collect::<Vec<_>>().join(","));
                }
                s.push('}');
            }
            s.push_str("]}\n");
            weights::write_atomic(path, s.as_bytes())
        }
        OutFormat::Csv => {
            let mut s = String::from("frame,confidence,views");
            for n in H36M_NAMES {
                let _ = write!(s, ",{n}_x,{n}_y,{n}_z");
            }
            if with_angles {
                for n in angles::NAMES {
                    let _ = write!(s, ",{n}");
                }
            }
            s.push('\n');
            for (t, p) in poses.iter().enumerate() {
                let _ = write!(s, "{t},{:.4},{}", l.confidence[t], l.valid_views[t]);
                for q in p {
                    let _ = write!(s, ",{:.5},{:.5},{:.5}", q[0], q[1], q[2]);
                }
                if with_angles {
                    for a in angles::angles(p) {
                        let _ = write!(s, ",{a:.2}");
                    }
                }
                s.push('\n');
            }
            weights::write_atomic(path, s.as_bytes())
        }
        OutFormat::Safetensors => {
            let flat: Vec<f32> = poses.iter().flat_map(|p| p.iter().flatten().copied()).collect();
            let meta = std::collections::HashMap::from([
                ("fps".to_string(), fps.to_string()),
                ("units".to_string(), units.to_string()),
                ("up".to_string(), "z".to_string()),
                ("source".to_string(), "sta-tfm infer".to_string()),
            ]);
            weights::write(path, &[("joints3d".into(), vec![poses.len(), J, 3], &flat), ("confidence".into(), vec![poses.len()], &l.confidence)], &meta)
        }
        OutFormat::Trc => {
            let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("poses.trc");
            let n = poses.len();
            let mut s = format!("PathFileType\t4\t(X/Y/Z)\t{name}\nDataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\n{fps}\t{fps}\t{n}\t{J}\t{units}\t{fps}\t1\t{n}\nFrame#\tTime");
            for nm in H36M_NAMES {
                let _ = write!(s, "\t{nm}\t\t");
            }
            s.push_str("\n\t");
            for j in 1..=J {
                let _ = write!(s, "\tX{j}\tY{j}\tZ{j}");
            }
            s.push_str("\n\n");
            for (t, p) in poses.iter().enumerate() {
                let _ = write!(s, "{}\t{:.5}", t + 1, t as f64 / fps);
                for q in p {
                    // Z up -> Y up: (x, y, z) -> (x, z, -y).
                    let _ = write!(s, "\t{:.5}\t{:.5}\t{:.5}", q[0], q[2], -q[1]);
                }
                s.push('\n');
            }
            weights::write_atomic(path, s.as_bytes())
        }
    }
}
