//! Pictures of a lifted sequence: an animated GIF (or a PNG strip of frames)
//! of the 3D skeleton from two viewpoints beside the 2D input of each view,
//! each panel framed, with a scale bar, and a legend of the sides' colours.
//!
//! GIF timing: frame delays are whole hundredths of a second, and common
//! viewers (browsers) raise delays under 2 cs to 10 cs, so a GIF cannot show
//! more than 50 frames a second. A faster clip (the bundled sample is 60 fps)
//! shows every `step`-th frame, `step` the smallest that keeps each delay at 2
//! cs or more, with delays rounded so their running sum follows the clip's own
//! clock: at 60 fps every 2nd frame, delays 3, 4, 3, 3, 4, 3, ... cs (30 frames
//! a second shown, in real time).

use crate::data::skeleton::J;
use crate::error::{Error, Result};
use crate::infer::lift::{Frame2d, Lifted, PoseFrame};
use crate::progress::Progress;
use crate::viz::{self, Canvas};
use std::path::Path;

const PANEL: usize = 240;
/// The shortest GIF delay viewers honour, in hundredths of a second.
pub const MIN_GIF_DELAY_CS: f64 = 2.0;
/// Height of the caption and legend strip under the panels.
const FOOTER: usize = 26;

/// One frame's picture; `input` is that frame's 2D per view. 3D poses are in
/// metres when `metres` (the scale bar says so), else in the model's units.
fn frame_canvas(
    input: &[Frame2d],
    bounds: &[[f32; 4]],
    f: &PoseFrame,
    extent: f32,
    metres: bool,
) -> Canvas {
    let t = f.index;
    let v_n = input.len();
    let mut c = Canvas::new(PANEL * (v_n + 2), PANEL + FOOTER, viz::WHITE);
    for (v, kp) in input.iter().enumerate() {
        let kp = kp.unwrap_or([[0.0; 3]; J]);
        let mut p = viz::panel_2d(&kp, PANEL, bounds[v], &format!("CAM {}", v + 1));
        if input[v].is_none() {
            p.text(PANEL / 2 - 48, PANEL / 2, "NO PERSON", 2, viz::GREY);
        }
        c.paste(&p, v * PANEL, 0);
    }
    for (k, (az, name)) in [(0.0, "3D FRONT"), (90.0, "3D SIDE")]
        .into_iter()
        .enumerate()
    {
        let mut panel = if f.state.has_pose() {
            viz::panel_3d(&f.pose, PANEL, az, extent, name)
        } else {
            // No view had data: there is no pose to draw.
            let mut p = Canvas::new(PANEL, PANEL, viz::WHITE);
            p.text(6, 6, name, 2, viz::BLACK);
            p.text(PANEL / 2 - 40, PANEL / 2, "NO POSE", 2, viz::GREY);
            p
        };
        viz::scale_bar_3d(&mut panel, extent, if metres { "M" } else { "" });
        c.paste(&panel, (v_n + k) * PANEL, 0);
    }
    for k in 0..v_n + 2 {
        c.outline(k * PANEL, 0, PANEL, PANEL, viz::GREY);
    }
    let caption = format!("FRAME {t}  VIEWS {}  CONF {:.2}", f.views, f.confidence);
    c.text(6, PANEL + 6, &caption, 2, viz::BLACK);
    // The legend, right-aligned after the caption; left out where it would overlap it.
    let legend = viz::legend_width();
    if 6 + caption.len() * 12 + 16 + legend <= c.w {
        let x = c.w - legend - 6;
        viz::legend(&mut c, x, PANEL + 6);
    }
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

/// What a render of `n` frames at `fps` shows: the frame indices and the GIF
/// step (`.gif`: every `step`-th frame, at most `max_frames`, and no more
/// than 50 a second, see the module's notes; `.png`: a strip of 8 evenly
/// spaced frames), so a caller streaming poses keeps only those.
///
/// # Errors
/// For an extension other than .gif or .png.
pub fn frames_shown(
    out: &Path,
    n: usize,
    max_frames: usize,
    fps: f64,
) -> Result<(Vec<usize>, usize)> {
    let ext = out
        .extension()
        .and_then(|x| x.to_str())
        .unwrap_or("")
        .to_lowercase();
    match ext.as_str() {
        "gif" => {
            let step = n.div_ceil(max_frames.max(1)).max(gif_step(fps));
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

/// The least step between shown frames that keeps GIF delays at
/// [`MIN_GIF_DELAY_CS`] or more at `fps`.
pub fn gif_step(fps: f64) -> usize {
    if !(fps.is_finite() && fps > 0.0) {
        return 1;
    }
    // A hair under, so 50 fps (exactly 2 cs) keeps every frame.
    ((fps * MIN_GIF_DELAY_CS / 100.0) - 1e-9).ceil().max(1.0) as usize
}

/// The delays, in hundredths of a second, of `frames` GIF frames showing every
/// `step`-th frame of a clip at `fps`: rounded so that their running sum is
/// the clip's time rounded, so the GIF keeps the clip's pace.
pub fn gif_delays(frames: usize, fps: f64, step: usize) -> Vec<u16> {
    let at = |k: usize| (100.0 * (k * step) as f64 / fps).round();
    (0..frames)
        .map(|k| (at(k + 1) - at(k)).clamp(MIN_GIF_DELAY_CS, u16::MAX as f64) as u16)
        .collect()
}

/// How the GIF plays, for the report.
pub fn gif_timing(fps: f64, step: usize) -> String {
    let shown = fps / step as f64;
    let d = gif_delays(6, fps, step);
    // One number when every delay is the same, else the first few.
    let delays = if d.iter().all(|&x| x == d[0]) {
        d[0].to_string()
    } else {
        let first: Vec<String> = d[..3].iter().map(u16::to_string).collect();
        first.join(", ") + ", ..."
    };
    let every = if step == 1 {
        "every frame".to_string()
    } else {
        format!("every {} frame", ordinal(step))
    };
    format!(
        "{every}, {shown:.3} a second, in the clip's time ({fps} fps; GIF delays are whole 1/100 s: {delays} cs)"
    )
    .replace(".000 a second", " a second")
}

fn ordinal(n: usize) -> String {
    let suffix = match (n % 10, n % 100) {
        (1, 11) | (2, 12) | (3, 13) => "th",
        (1, _) => "st",
        (2, _) => "nd",
        (3, _) => "rd",
        _ => "th",
    };
    format!("{n}{suffix}")
}

/// Write `out` (see [`frames_shown`]) from the shown frames' poses and 2D
/// input, in order; `bounds` frame each view's 2D panel. Poses are in metres
/// when `metres` (the scale bar's unit).
///
/// # Errors
/// For other extensions, no frames, or when encoding or writing fails.
pub fn render_frames(
    out: &Path,
    bounds: &ViewBounds,
    shown: &[(PoseFrame, Vec<Frame2d>)],
    fps: f64,
    step: usize,
    metres: bool,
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
            let first = frame_canvas(&shown[0].1, &bounds, &shown[0].0, extent, metres);
            let mut bytes = Vec::new();
            {
                let mut enc = gif::Encoder::new(&mut bytes, first.w as u16, first.h as u16, &[])
                    .map_err(|e| Error::Invalid(format!("gif: {e}")))?;
                enc.set_repeat(gif::Repeat::Infinite)
                    .map_err(|e| Error::Invalid(format!("gif: {e}")))?;
                let delays = gif_delays(shown.len(), fps, step);
                let mut p = Progress::new("render", shown.len(), "frames");
                for (k, (f, input)) in shown.iter().enumerate() {
                    let c = frame_canvas(input, &bounds, f, extent, metres);
                    let rgb: Vec<u8> = c.px.iter().flatten().copied().collect();
                    let mut g = gif::Frame::from_rgb_speed(c.w as u16, c.h as u16, &rgb, 20);
                    g.delay = delays[k];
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
                .map(|(f, input)| frame_canvas(input, &bounds, f, extent, metres))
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
    let (picks, step) = frames_shown(out, l.poses.len(), max_frames, fps)?;
    let mut bounds = ViewBounds::new(views.len());
    let n = views.iter().map(Vec::len).max().unwrap_or(0);
    let input =
        |t: usize| -> Vec<Frame2d> { views.iter().map(|s| s.get(t).copied().flatten()).collect() };
    for t in 0..n {
        bounds.add(&input(t));
    }
    // In metres, as the outputs.
    let shown: Vec<(PoseFrame, Vec<Frame2d>)> = picks
        .iter()
        .map(|&t| {
            let mut f = l.frame(t);
            f.pose = l.pose_m(t);
            (f, input(t))
        })
        .collect();
    render_frames(out, &bounds, &shown, fps, step, true)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gifs_keep_the_clips_pace_with_delays_of_at_least_2_cs() {
        // 50 fps is exactly 2 cs a frame; faster clips skip frames.
        assert_eq!(
            [30.0, 50.0, 59.94, 60.0, 120.0, 240.0].map(gif_step),
            [1, 1, 2, 2, 3, 5]
        );
        // 60 fps, every 2nd frame: 3.33 cs a frame as 3, 4, 3, ...
        assert_eq!(gif_delays(6, 60.0, 2), [3, 4, 3, 3, 4, 3]);
        // The bundled sample: 100 frames at 60 fps = 1.667 s; 50 GIF frames that add up to it.
        let d = gif_delays(50, 60.0, 2);
        assert_eq!(d.iter().map(|&x| x as u32).sum::<u32>(), 167);
        assert!(d.iter().all(|&x| x >= 2));
        // 25 fps needs no rounding.
        assert_eq!(gif_delays(3, 25.0, 1), [4, 4, 4]);
        assert_eq!(
            gif_timing(60.0, 2),
            "every 2nd frame, 30 a second, in the clip's time (60 fps; GIF delays are whole 1/100 s: 3, 4, 3, ... cs)"
        );
        let (picks, step) = frames_shown(Path::new("a.gif"), 100, 120, 60.0).unwrap();
        assert_eq!((picks.len(), step), (50, 2));
    }

    #[test]
    fn frames_have_borders_a_scale_bar_and_a_legend() {
        let person: [[f32; 3]; J] =
            std::array::from_fn(|j| [100.0 + 10.0 * j as f32, 50.0 + 20.0 * j as f32, 0.9]);
        let pose: [[f32; 3]; J] = std::array::from_fn(|j| [0.0, 0.02 * j as f32, 0.1 * j as f32]);
        let f = PoseFrame {
            index: 3,
            pose,
            confidence: 0.9,
            joint_confidence: [0.9; J],
            views: 2,
            state: crate::infer::PoseState::Lifted,
        };
        let bounds = [[100.0, 50.0, 300.0, 400.0]; 2];
        let c = frame_canvas(&[Some(person), Some(person)], &bounds, &f, 1.0, true);
        assert_eq!((c.w, c.h), (4 * PANEL, PANEL + FOOTER));
        let px = |x: usize, y: usize| c.px[y * c.w + x];
        // Every panel's border is grey on all four sides.
        for k in 0..4 {
            for (x, y) in [
                (k * PANEL + PANEL / 2, 0),
                (k * PANEL, PANEL / 2),
                (k * PANEL + PANEL - 1, PANEL / 2),
                (k * PANEL + PANEL / 2, PANEL - 1),
            ] {
                assert_eq!(px(x, y), viz::GREY, "panel {k} at ({x}, {y})");
            }
        }
        // The scale bar of the first 3D panel: a black line near its bottom-left corner.
        let bar_y = PANEL - 10;
        assert!((2 * PANEL + 10..2 * PANEL + 30).all(|x| px(x, bar_y) != viz::WHITE));
        // The legend's swatches in the footer, right of the caption.
        let row = PANEL + 8;
        for col in [viz::BLUE, viz::RED, viz::GREEN] {
            assert!((0..c.w).any(|x| px(x, row) == col), "legend lacks {col:?}");
        }
    }
}
