//! Pictures of a lifted sequence: an animated GIF (or a PNG strip of frames)
//! of the 3D skeleton from two viewpoints beside the 2D input of each view.

use crate::data::skeleton::J;
use crate::error::{Error, Result};
use crate::infer::lift::{Frame2d, Lifted, PoseFrame};
use crate::progress::Progress;
use crate::viz::{self, Canvas};
use std::path::Path;

const PANEL: usize = 240;

/// One frame's picture; `input` is that frame's 2D per view.
fn frame_canvas(input: &[Frame2d], bounds: &[[f32; 4]], f: &PoseFrame, extent: f32) -> Canvas {
    let t = f.index;
    let v_n = input.len();
    let mut c = Canvas::new(PANEL * (v_n + 2), PANEL + 24, viz::WHITE);
    for (v, kp) in input.iter().enumerate() {
        let kp = kp.unwrap_or([[0.0; 3]; J]);
        let p = viz::panel_2d(&kp, PANEL, bounds[v], &format!("CAM {}", v + 1));
        c.paste(&p, v * PANEL, 0);
    }
    for (k, (az, name)) in [(0.0, "3D FRONT"), (90.0, "3D SIDE")]
        .into_iter()
        .enumerate()
    {
        let panel = if f.state.has_pose() {
            viz::panel_3d(&f.pose, PANEL, az, extent, name)
        } else {
            // No view had data: there is no pose to draw.
            let mut p = Canvas::new(PANEL, PANEL, viz::WHITE);
            p.text(6, 6, name, 2, viz::BLACK);
            p.text(PANEL / 2 - 40, PANEL / 2, "NO POSE", 2, viz::GREY);
            p
        };
        c.paste(&panel, (v_n + k) * PANEL, 0);
    }
    c.text(
        6,
        PANEL + 6,
        &format!("FRAME {t}  VIEWS {}  CONF {:.2}", f.views, f.confidence),
        2,
        viz::BLACK,
    );
    c
}

/// The 2D extent of each view over a clip, gathered frame by frame.
#[derive(Clone, Debug)]
pub struct ViewBounds(Vec<[f32; 4]>);

impl ViewBounds {
    pub fn new(views: usize) -> Self {
        ViewBounds(vec![[f32::MAX, f32::MAX, f32::MIN, f32::MIN]; views])
    }
    /// Widen by one frame's 2D (one entry per view).
    pub fn add(&mut self, frame: &[Frame2d]) {
        for (b, kp) in self.0.iter_mut().zip(frame) {
            for k in kp.iter().flatten().filter(|k| k[2] > 0.0) {
                *b = [
                    b[0].min(k[0]),
                    b[1].min(k[1]),
                    b[2].max(k[0]),
                    b[3].max(k[1]),
                ];
            }
        }
    }
    /// (min x, min y, max x, max y) per view; the unit square for a view that never had data.
    pub fn get(&self) -> Vec<[f32; 4]> {
        self.0
            .iter()
            .map(|b| {
                if b[0] > b[2] {
                    [0.0, 0.0, 1.0, 1.0]
                } else {
                    *b
                }
            })
            .collect()
    }
}

/// What a render of `n` frames shows: the frame indices and the GIF step
/// (`.gif`: every `step`-th frame, at most `max_frames`; `.png`: a strip of 8
/// evenly spaced frames), so a caller streaming poses keeps only those.
///
/// # Errors
/// For an extension other than .gif or .png.
pub fn frames_shown(out: &Path, n: usize, max_frames: usize) -> Result<(Vec<usize>, usize)> {
    let ext = out
        .extension()
        .and_then(|x| x.to_str())
        .unwrap_or("")
        .to_lowercase();
    match ext.as_str() {
        "gif" => {
            let step = n.div_ceil(max_frames.max(1)).max(1);
            Ok(((0..n).step_by(step).collect(), step))
        }
        "png" => {
            let mut picks: Vec<usize> = (0..8.min(n))
                .map(|k| if n <= 8 { k } else { k * (n - 1) / 7 })
                .collect();
            picks.dedup();
            Ok((picks, 1))
        }
        o => Err(Error::Invalid(format!(
            "--render {}: the extension must be .gif or .png, not {o:?}",
            out.display()
        ))),
    }
}

/// Write `out` (see [`frames_shown`]) from the shown frames' poses and 2D
/// input, in order; `bounds` frame each view's 2D panel.
///
/// # Errors
/// For other extensions, no frames, or when encoding or writing fails.
pub fn render_frames(
    out: &Path,
    bounds: &ViewBounds,
    shown: &[(PoseFrame, Vec<Frame2d>)],
    fps: f64,
    step: usize,
) -> Result<()> {
    if shown.is_empty() {
        return Err(Error::Invalid(format!(
            "--render {}: no frames to draw",
            out.display()
        )));
    }
    let bounds = bounds.get();
    let extent = shown
        .iter()
        .filter(|(f, _)| f.state.has_pose())
        .flat_map(|(f, _)| f.pose.iter().flat_map(|q| q.iter().map(|c| c.abs())))
        .fold(0.1f32, f32::max)
        .min(2.0)
        * 1.1;
    let ext = out
        .extension()
        .and_then(|x| x.to_str())
        .unwrap_or("")
        .to_lowercase();
    match ext.as_str() {
        "gif" => {
            let first = frame_canvas(&shown[0].1, &bounds, &shown[0].0, extent);
            let mut bytes = Vec::new();
            {
                let mut enc = gif::Encoder::new(&mut bytes, first.w as u16, first.h as u16, &[])
                    .map_err(|e| Error::Invalid(format!("gif: {e}")))?;
                enc.set_repeat(gif::Repeat::Infinite)
                    .map_err(|e| Error::Invalid(format!("gif: {e}")))?;
                let delay = ((100.0 * step as f64 / fps).round() as u16).max(2);
                let mut p = Progress::new("render", shown.len(), "frames");
                for (k, (f, input)) in shown.iter().enumerate() {
                    let c = frame_canvas(input, &bounds, f, extent);
                    let rgb: Vec<u8> = c.px.iter().flatten().copied().collect();
                    let mut g = gif::Frame::from_rgb_speed(c.w as u16, c.h as u16, &rgb, 20);
                    g.delay = delay;
                    enc.write_frame(&g)
                        .map_err(|e| Error::Invalid(format!("gif: {e}")))?;
                    p.set(k + 1);
                }
            }
            crate::io::write_atomic(out, &bytes)
        }
        "png" => {
            let tiles: Vec<Canvas> = shown
                .iter()
                .map(|(f, input)| frame_canvas(input, &bounds, f, extent))
                .collect();
            let (w, h) = (tiles[0].w, tiles[0].h);
            let mut strip = Canvas::new(w, h * tiles.len(), viz::WHITE);
            for (k, t) in tiles.iter().enumerate() {
                strip.paste(t, 0, k * h);
            }
            strip.save_png(out)
        }
        o => Err(Error::Invalid(format!(
            "--render {}: the extension must be .gif or .png, not {o:?}",
            out.display()
        ))),
    }
}

/// Write `out` as an animated GIF or a PNG strip of a whole lifted sequence.
///
/// # Errors
/// As [`render_frames`].
pub fn render(
    out: &Path,
    views: &[Vec<Frame2d>],
    l: &Lifted,
    fps: f64,
    max_frames: usize,
) -> Result<()> {
    let (picks, step) = frames_shown(out, l.poses.len(), max_frames)?;
    let mut bounds = ViewBounds::new(views.len());
    let n = views.iter().map(Vec::len).max().unwrap_or(0);
    let input =
        |t: usize| -> Vec<Frame2d> { views.iter().map(|s| s.get(t).copied().flatten()).collect() };
    for t in 0..n {
        bounds.add(&input(t));
    }
    let shown: Vec<(PoseFrame, Vec<Frame2d>)> =
        picks.iter().map(|&t| (l.frame(t), input(t))).collect();
    render_frames(out, &bounds, &shown, fps, step)
}
