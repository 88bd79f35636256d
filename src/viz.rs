//! Pictures: a small RGB canvas with anti-aliased thick lines, discs and a
//! 5x7 bitmap font, PNG output, skeleton drawing for 2D views and 3D poses,
//! line plots (loss curves) and grouped bar charts (the experiment grid). No
//! external graphics stack.

use crate::data::skeleton::{BONES, J, LEFT_RIGHT};
use crate::error::{Error, Result};
use std::path::Path;

/// An RGB image.
#[derive(Clone, Debug)]
pub struct Canvas {
    pub w: usize,
    pub h: usize,
    pub px: Vec<[u8; 3]>,
}

pub const WHITE: [u8; 3] = [255, 255, 255];
pub const BLACK: [u8; 3] = [20, 20, 20];
pub const GREY: [u8; 3] = [170, 170, 170];
pub const LIGHT: [u8; 3] = [232, 232, 232];
/// Left side of the body.
pub const BLUE: [u8; 3] = [40, 110, 220];
/// Right side of the body.
pub const RED: [u8; 3] = [220, 60, 50];
/// Centre line.
pub const GREEN: [u8; 3] = [40, 160, 80];
pub const ORANGE: [u8; 3] = [240, 150, 30];

impl Canvas {
    /// A canvas filled with `bg`.
    pub fn new(w: usize, h: usize, bg: [u8; 3]) -> Canvas {
        Canvas {
            w,
            h,
            px: vec![bg; w * h],
        }
    }

    /// Blend `c` into pixel (x, y) with coverage `a` in [0, 1].
    pub fn blend(&mut self, x: i64, y: i64, c: [u8; 3], a: f32) {
        if x < 0 || y < 0 || x as usize >= self.w || y as usize >= self.h || a <= 0.0 {
            return;
        }
        let p = &mut self.px[y as usize * self.w + x as usize];
        let a = a.min(1.0);
        for k in 0..3 {
            p[k] = (p[k] as f32 * (1.0 - a) + c[k] as f32 * a).round() as u8;
        }
    }

    /// A line of width `width` with soft edges (distance-to-segment coverage).
    pub fn line(&mut self, x0: f32, y0: f32, x1: f32, y1: f32, width: f32, c: [u8; 3]) {
        if !(x0.is_finite() && y0.is_finite() && x1.is_finite() && y1.is_finite()) {
            return;
        }
        let r = width * 0.5;
        let (minx, maxx) = (
            (x0.min(x1) - r - 1.0).floor() as i64,
            (x0.max(x1) + r + 1.0).ceil() as i64,
        );
        let (miny, maxy) = (
            (y0.min(y1) - r - 1.0).floor() as i64,
            (y0.max(y1) + r + 1.0).ceil() as i64,
        );
        let (dx, dy) = (x1 - x0, y1 - y0);
        let len2 = (dx * dx + dy * dy).max(1e-12);
        for y in miny.max(0)..=maxy.min(self.h as i64 - 1) {
            for x in minx.max(0)..=maxx.min(self.w as i64 - 1) {
                let (px, py) = (x as f32 + 0.5, y as f32 + 0.5);
                let t = (((px - x0) * dx + (py - y0) * dy) / len2).clamp(0.0, 1.0);
                let (qx, qy) = (x0 + t * dx - px, y0 + t * dy - py);
                let d = (qx * qx + qy * qy).sqrt();
                self.blend(x, y, c, r + 0.5 - d);
            }
        }
    }

    /// A filled disc.
    pub fn disc(&mut self, x: f32, y: f32, r: f32, c: [u8; 3]) {
        self.line(x, y, x, y, 2.0 * r, c);
    }

    /// An axis-aligned filled rectangle.
    pub fn rect(&mut self, x: usize, y: usize, w: usize, h: usize, c: [u8; 3]) {
        for yy in y..(y + h).min(self.h) {
            for xx in x..(x + w).min(self.w) {
                self.px[yy * self.w + xx] = c;
            }
        }
    }

    /// A one-pixel rectangle outline (a panel's border).
    pub fn outline(&mut self, x: usize, y: usize, w: usize, h: usize, c: [u8; 3]) {
        if w == 0 || h == 0 {
            return;
        }
        self.rect(x, y, w, 1, c);
        self.rect(x, y + h - 1, w, 1, c);
        self.rect(x, y, 1, h, c);
        self.rect(x + w - 1, y, 1, h, c);
    }

    /// Text in a 5x7 bitmap font at integer `scale`; unknown characters draw as a box.
    pub fn text(&mut self, x: usize, y: usize, s: &str, scale: usize, c: [u8; 3]) {
        let mut cx = x;
        for ch in s.chars() {
            let g = glyph(ch.to_ascii_uppercase());
            for (row, bits) in g.iter().enumerate() {
                for col in 0..5 {
                    if bits & (0x10 >> col) != 0 {
                        self.rect(cx + col * scale, y + row * scale, scale, scale, c);
                    }
                }
            }
            cx += 6 * scale;
        }
    }

    /// Paste another canvas at (x, y).
    pub fn paste(&mut self, other: &Canvas, x: usize, y: usize) {
        for yy in 0..other.h.min(self.h.saturating_sub(y)) {
            for xx in 0..other.w.min(self.w.saturating_sub(x)) {
                self.px[(y + yy) * self.w + x + xx] = other.px[yy * other.w + xx];
            }
        }
    }

    /// Encode as PNG bytes.
    ///
    /// # Errors
    /// When encoding fails.
    pub fn png_bytes(&self) -> Result<Vec<u8>> {
        let mut out = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut out, self.w as u32, self.h as u32);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            let mut wr = enc
                .write_header()
                .map_err(|e| Error::Invalid(format!("png: {e}")))?;
            let flat: Vec<u8> = self.px.iter().flatten().copied().collect();
            wr.write_image_data(&flat)
                .map_err(|e| Error::Invalid(format!("png: {e}")))?;
        }
        Ok(out)
    }

    /// Write a PNG file atomically.
    ///
    /// # Errors
    /// When encoding or writing fails.
    pub fn save_png(&self, path: &Path) -> Result<()> {
        crate::io::write_atomic(path, &self.png_bytes()?)
    }
}

fn bone_colour(a: usize, b: usize) -> [u8; 3] {
    let left = LEFT_RIGHT.iter().any(|&(l, _)| l == a || l == b);
    let right = LEFT_RIGHT.iter().any(|&(_, r)| r == a || r == b);
    if left {
        BLUE
    } else if right {
        RED
    } else {
        GREEN
    }
}

/// Draw a skeleton given per-joint canvas coordinates and visibility.
pub fn draw_skeleton(c: &mut Canvas, pts: &[[f32; 2]; J], visible: &[bool; J], width: f32) {
    for &(a, b) in &BONES {
        if visible[a] && visible[b] {
            c.line(
                pts[a][0],
                pts[a][1],
                pts[b][0],
                pts[b][1],
                width,
                bone_colour(a, b),
            );
        }
    }
    for j in 0..J {
        if visible[j] {
            c.disc(pts[j][0], pts[j][1], width * 0.9, BLACK);
        }
    }
}

/// The strip at the top of a panel kept for its title (scale-2 text and margins),
/// so no skeleton is drawn under it.
pub const TITLE_BAND: usize = 22;

/// A 2D pose (x, y, confidence) fitted below the title of a `size`-square panel
/// (y down, as images). `bounds` = (min x, min y, max x, max y) fixes the view
/// across frames.
pub fn panel_2d(kp: &[[f32; 3]; J], size: usize, bounds: [f32; 4], title: &str) -> Canvas {
    let mut c = Canvas::new(size, size, WHITE);
    let (s, ox, oy) = fit_2d(size, bounds);
    let pts: [[f32; 2]; J] = std::array::from_fn(|j| [ox + s * kp[j][0], oy + s * kp[j][1]]);
    let vis: [bool; J] = std::array::from_fn(|j| kp[j][2] > 0.0);
    draw_skeleton(&mut c, &pts, &vis, (size as f32 / 80.0).max(1.5));
    c.text(4, 4, title, 2, BLACK);
    c
}

/// How [`panel_2d`] maps image points into the panel: pixel (x, y) goes to
/// (ox + s x, oy + s y); returns (s, ox, oy).
pub fn fit_2d(size: usize, bounds: [f32; 4]) -> (f32, f32, f32) {
    let (w, h) = (
        (bounds[2] - bounds[0]).max(1e-6),
        (bounds[3] - bounds[1]).max(1e-6),
    );
    let area = (size - TITLE_BAND) as f32;
    let s = 0.9 * area / w.max(h);
    (
        s,
        size as f32 * 0.5 - s * (bounds[0] + bounds[2]) * 0.5,
        TITLE_BAND as f32 + area * 0.5 - s * (bounds[1] + bounds[3]) * 0.5,
    )
}

/// Pixels per pose unit in a [`panel_3d`] of `size` with half-extent `extent`.
fn scale_3d(size: usize, extent: f32) -> f32 {
    0.47 * (size - TITLE_BAND) as f32 / extent.max(1e-6)
}

/// A 3D pose (Z up) seen from azimuth `az_deg` (orthographic), below the title
/// of a square panel, scaled by `extent` (the half-size of the view volume).
pub fn panel_3d(p: &[[f32; 3]; J], size: usize, az_deg: f32, extent: f32, title: &str) -> Canvas {
    let mut c = Canvas::new(size, size, WHITE);
    let (sa, ca) = az_deg.to_radians().sin_cos();
    let s = scale_3d(size, extent);
    let cy = TITLE_BAND as f32 + (size - TITLE_BAND) as f32 * 0.5;
    let proj = |q: [f32; 3]| {
        [
            size as f32 * 0.5 + s * (ca * q[0] + sa * q[1]),
            cy - s * q[2],
        ]
    };
    // Ground line at the lowest joint.
    let floor = p.iter().map(|q| q[2]).fold(f32::MAX, f32::min);
    let y = cy - s * floor;
    c.line(size as f32 * 0.1, y, size as f32 * 0.9, y, 1.0, GREY);
    let pts: [[f32; 2]; J] = std::array::from_fn(|j| proj(p[j]));
    draw_skeleton(&mut c, &pts, &[true; J], (size as f32 / 80.0).max(1.5));
    c.text(4, 4, title, 2, BLACK);
    c
}

/// A scale bar in the bottom-left corner of a [`panel_3d`] drawn with
/// `extent`: the roundest length (1, 2 or 5 times a power of ten) of about a
/// quarter of the panel, labelled with `unit` (`M`; empty for model units).
pub fn scale_bar_3d(c: &mut Canvas, extent: f32, unit: &str) {
    let s = scale_3d(c.w.min(c.h), extent);
    let want = 0.25 * c.w as f32 / s;
    let p10 = 10f32.powf(want.log10().floor());
    let len = [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * p10)
        .min_by(|a, b| (a - want).abs().total_cmp(&(b - want).abs()))
        .unwrap_or(p10);
    let (x0, y) = (8.0, c.h as f32 - 10.0);
    let x1 = x0 + len * s;
    c.line(x0, y, x1, y, 2.0, BLACK);
    c.line(x0, y - 4.0, x0, y + 3.0, 1.5, BLACK);
    c.line(x1, y - 4.0, x1, y + 3.0, 1.5, BLACK);
    let label = format!("{} {unit}", trim_number(len));
    c.text(x1 as usize + 6, c.h - 14, label.trim_end(), 1, BLACK);
}

/// `0.5`, `1`, `20`: a round length without trailing zeros.
fn trim_number(v: f32) -> String {
    let t = format!("{v:.3}");
    t.trim_end_matches('0').trim_end_matches('.').to_string()
}

const LEGEND: [(&str, [u8; 3]); 3] = [("LEFT", BLUE), ("RIGHT", RED), ("CENTRE", GREEN)];

/// Width of [`legend`] in pixels.
pub fn legend_width() -> usize {
    LEGEND
        .iter()
        .map(|(n, _)| 16 + n.len() * 12 + 12)
        .sum::<usize>()
        - 12
}

/// The colours of the body's sides, as swatches and names, from (x, y) at text scale 2.
pub fn legend(c: &mut Canvas, x: usize, y: usize) {
    let mut cx = x;
    for (name, col) in LEGEND {
        c.rect(cx, y + 2, 12, 10, col);
        c.text(cx + 16, y, name, 2, BLACK);
        cx += 16 + name.len() * 12 + 12;
    }
}

/// `p` drawn over a reference pose `reference` (light grey, thicker) in one
/// panel, as [`panel_3d`]; with no reference, just `p`. For prediction vs
/// ground truth pictures.
pub fn panel_3d_over(
    p: &[[f32; 3]; J],
    reference: Option<&[[f32; 3]; J]>,
    size: usize,
    az_deg: f32,
    extent: f32,
    title: &str,
) -> Canvas {
    let mut c = Canvas::new(size, size, WHITE);
    let (sa, ca) = az_deg.to_radians().sin_cos();
    let s = 0.45 * size as f32 / extent.max(1e-6);
    let proj = |q: [f32; 3]| {
        [
            size as f32 * 0.5 + s * (ca * q[0] + sa * q[1]),
            size as f32 * 0.5 - s * q[2],
        ]
    };
    let width = (size as f32 / 80.0).max(1.5);
    if let Some(r) = reference {
        let pts: [[f32; 2]; J] = std::array::from_fn(|j| proj(r[j]));
        for &(a, b) in &BONES {
            c.line(
                pts[a][0],
                pts[a][1],
                pts[b][0],
                pts[b][1],
                width * 2.2,
                LIGHT,
            );
        }
    }
    let pts: [[f32; 2]; J] = std::array::from_fn(|j| proj(p[j]));
    draw_skeleton(&mut c, &pts, &[true; J], width);
    // The 5x7 font is 6 px a character at scale 1: shrink long titles to fit.
    let scale = if title.len() * 12 + 8 > size {
        1
    } else {
        2.max(size / 200)
    };
    c.text(4, 4, title, scale, BLACK);
    c
}

/// One line of a plot: its legend label, its RGB colour and its (x, y) points.
pub type Series<'a> = (&'a str, [u8; 3], Vec<(f64, f64)>);

/// A line plot of one or more series (x, y), with axis ticks labelled.
pub fn line_plot(series: &[Series], w: usize, h: usize, title: &str, log_y: bool) -> Canvas {
    let mut c = Canvas::new(w, h, WHITE);
    let (l, r, t, b) = (70usize, 20usize, 40usize, 40usize);
    let fy = |y: f64| if log_y { y.max(1e-12).log10() } else { y };
    let pts: Vec<(f64, f64)> = series
        .iter()
        .flat_map(|s| s.2.iter().map(|&(x, y)| (x, fy(y))))
        .filter(|p| p.0.is_finite() && p.1.is_finite())
        .collect();
    c.text(l, 10, title, 2, BLACK);
    if pts.is_empty() {
        return c;
    }
    let (x0, x1) = pts
        .iter()
        .fold((f64::MAX, f64::MIN), |a, p| (a.0.min(p.0), a.1.max(p.0)));
    let (y0, y1) = pts
        .iter()
        .fold((f64::MAX, f64::MIN), |a, p| (a.0.min(p.1), a.1.max(p.1)));
    let (x1, y1) = (
        if x1 > x0 { x1 } else { x0 + 1.0 },
        if y1 > y0 { y1 } else { y0 + 1.0 },
    );
    let pw = (w - l - r) as f64;
    let ph = (h - t - b) as f64;
    let mx = |x: f64| l as f32 + ((x - x0) / (x1 - x0) * pw) as f32;
    let my = |y: f64| (t as f64 + ph - (y - y0) / (y1 - y0) * ph) as f32;
    c.line(l as f32, t as f32, l as f32, (h - b) as f32, 1.0, BLACK);
    c.line(
        l as f32,
        (h - b) as f32,
        (w - r) as f32,
        (h - b) as f32,
        1.0,
        BLACK,
    );
    // Gridlines and labels at round values (a log axis: at its 5 even steps).
    let y_ticks: Vec<(f64, String)> = if log_y {
        (0..=4)
            .map(|k| {
                let yv = y0 + (y1 - y0) * k as f64 / 4.0;
                (yv, format!("{:.3}", 10f64.powf(yv)))
            })
            .collect()
    } else {
        round_ticks(y0, y1, false)
    };
    for (yv, label) in &y_ticks {
        let yy = my(*yv);
        c.line(l as f32 - 4.0, yy, (w - r) as f32, yy, 1.0, LIGHT);
        c.text(2, (yy as usize).saturating_sub(3), label, 1, BLACK);
    }
    // Whole-number x data (epochs, steps) get whole-number ticks.
    let whole = pts.iter().all(|p| p.0.fract() == 0.0);
    for (xv, label) in round_ticks(x0, x1, whole) {
        let x = mx(xv) as usize;
        c.rect(x, h - b, 1, 4, BLACK);
        c.text(
            x.saturating_sub(3 * label.len()),
            h - b + 8,
            &label,
            1,
            BLACK,
        );
    }
    for (i, (name, col, s)) in series.iter().enumerate() {
        let s: Vec<(f64, f64)> = s
            .iter()
            .map(|&(x, y)| (x, fy(y)))
            .filter(|p| p.0.is_finite() && p.1.is_finite())
            .collect();
        for p in s.windows(2) {
            c.line(mx(p[0].0), my(p[0].1), mx(p[1].0), my(p[1].1), 2.0, *col);
        }
        if s.len() == 1 {
            c.disc(mx(s[0].0), my(s[0].1), 3.0, *col);
        }
        c.rect(w - r - 150, t + 10 + 14 * i, 10, 8, *col);
        c.text(w - r - 135, t + 10 + 14 * i, name, 1, BLACK);
    }
    c
}

/// Ticks at the multiples of [`round_step`] within [lo, hi], labelled with as many decimals
/// as the step needs (`whole`: a step of at least 1, for whole-number data).
fn round_ticks(lo: f64, hi: f64, whole: bool) -> Vec<(f64, String)> {
    let mut step = round_step(hi - lo);
    if whole {
        step = step.max(1.0);
    }
    if step <= 0.0 || !lo.is_finite() || !hi.is_finite() {
        return vec![];
    }
    let decimals = if step >= 1.0 {
        0
    } else {
        (-step.log10().floor()) as usize
    };
    // Multiples of the step (not a running sum, whose rounding drifts).
    let first = (lo / step - 1e-9).ceil() as i64;
    (first..)
        .map(|k| k as f64 * step)
        .take_while(|&v| v <= hi + step * 1e-9)
        .take(50)
        .map(|v| {
            // -0.0 prints as "-0".
            let shown = if v.abs() < step * 1e-9 { 0.0 } else { v };
            (v, format!("{shown:.decimals$}"))
        })
        .collect()
}

/// A bar chart's series: its legend label and RGB colour.
pub type BarSeries<'a> = (&'a str, [u8; 3]);

/// A bar chart's group: its label under the axis and one value per series (None: no bar,
/// e.g. a model that was not run in that condition).
pub type BarGroup = (String, Vec<Option<f64>>);

/// A round gridline step for values up to `max`: 1, 2 or 5 times a power of ten, giving at
/// most 6 steps (0 for a max that is not a positive number).
pub fn round_step(max: f64) -> f64 {
    if !(max.is_finite() && max > 0.0) {
        return 0.0;
    }
    let raw = max / 6.0;
    let mag = 10f64.powf(raw.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * mag)
        .find(|&s| s >= raw * (1.0 - 1e-9))
        .unwrap_or(10.0 * mag)
}

/// A grouped bar chart: one group per label along x, one bar per series in each, the y axis
/// from 0 to a round maximum with gridlines at [`round_step`]s, each bar's value written above
/// it where the bars are wide enough for it, and the legend under the title.
pub fn bar_chart(
    series: &[BarSeries],
    groups: &[BarGroup],
    w: usize,
    h: usize,
    title: &str,
) -> Canvas {
    let mut c = Canvas::new(w, h, WHITE);
    let (l, r, t, b) = (50usize, 20usize, 56usize, 34usize);
    c.text(l, 8, title, 2, BLACK);
    let mut lx = l;
    for (name, col) in series {
        c.rect(lx, 32, 10, 8, *col);
        c.text(lx + 14, 32, name, 1, BLACK);
        lx += 14 + 6 * name.len() + 18;
    }
    let vmax = groups
        .iter()
        .flat_map(|g| g.1.iter().flatten())
        .copied()
        .filter(|v| v.is_finite())
        .fold(0.0f64, f64::max);
    if groups.is_empty() || series.is_empty() || w < l + r + groups.len() || h < t + b + 10 {
        return c;
    }
    // The axis tops at a whole number of steps (at most 6, so its ticks have the same step).
    let step = round_step(vmax);
    let top = if step > 0.0 {
        (vmax / step).ceil().max(1.0) * step
    } else {
        1.0
    };
    let (pw, ph) = ((w - l - r) as f64, (h - t - b) as f64);
    let base = (h - b) as f64;
    let my = |v: f64| base - v.clamp(0.0, top) / top * ph;
    for (k, label) in round_ticks(0.0, top, false) {
        let y = my(k).round() as usize;
        c.rect(l, y, w - l - r, 1, LIGHT);
        c.text(
            l.saturating_sub(6 * label.len() + 6),
            y.saturating_sub(3),
            &label,
            1,
            BLACK,
        );
    }
    let gw = pw / groups.len() as f64;
    let bw = (gw * 0.8 / series.len() as f64).floor().max(1.0);
    for (gi, (label, values)) in groups.iter().enumerate() {
        let gx = l as f64 + gi as f64 * gw + (gw - bw * series.len() as f64) / 2.0;
        for (si, v) in values.iter().enumerate().take(series.len()) {
            let Some(v) = v.filter(|v| v.is_finite()) else {
                continue;
            };
            let x = (gx + si as f64 * bw).round() as usize;
            let y = my(v).round() as usize;
            let bh = (base.round() as usize).saturating_sub(y);
            c.rect(x + 1, y, bw as usize - 1, bh, series[si].1);
            let text = if v < 100.0 {
                format!("{v:.1}")
            } else {
                format!("{v:.0}")
            };
            let tw = 6 * text.len() - 1;
            if tw <= bw as usize + 2 {
                let tx = (x + 1 + (bw as usize - 1) / 2).saturating_sub(tw / 2);
                c.text(tx, y.saturating_sub(10), &text, 1, BLACK);
            }
        }
        // The label under its group, on two lines where one is too long for the group.
        let centre = l as f64 + (gi as f64 + 0.5) * gw;
        let fits = |s: &str| (6 * s.len()) as f64 <= gw - 4.0;
        let lines: Vec<&str> = match label.rsplit_once(' ') {
            Some((a, z)) if !fits(label) => vec![a, z],
            _ => vec![label.as_str()],
        };
        for (li, line) in lines.iter().enumerate() {
            let x = (centre - (6 * line.len()) as f64 / 2.0).max(0.0) as usize;
            c.text(x, h - b + 6 + 10 * li, line, 1, BLACK);
        }
    }
    c.rect(l, base as usize, w - l - r, 1, BLACK);
    c.rect(l, t, 1, h - t - b, BLACK);
    c
}

/// 5x7 glyphs (rows top to bottom, 5 bits each, MSB left).
fn glyph(ch: char) -> [u8; 7] {
    match ch {
        '0' => [0x0E, 0x11, 0x13, 0x15, 0x19, 0x11, 0x0E],
        '1' => [0x04, 0x0C, 0x04, 0x04, 0x04, 0x04, 0x0E],
        '2' => [0x0E, 0x11, 0x01, 0x02, 0x04, 0x08, 0x1F],
        '3' => [0x1F, 0x02, 0x04, 0x02, 0x01, 0x11, 0x0E],
        '4' => [0x02, 0x06, 0x0A, 0x12, 0x1F, 0x02, 0x02],
        '5' => [0x1F, 0x10, 0x1E, 0x01, 0x01, 0x11, 0x0E],
        '6' => [0x06, 0x08, 0x10, 0x1E, 0x11, 0x11, 0x0E],
        '7' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x08, 0x08],
        '8' => [0x0E, 0x11, 0x11, 0x0E, 0x11, 0x11, 0x0E],
        '9' => [0x0E, 0x11, 0x11, 0x0F, 0x01, 0x02, 0x0C],
        'A' => [0x0E, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11],
        'B' => [0x1E, 0x11, 0x11, 0x1E, 0x11, 0x11, 0x1E],
        'C' => [0x0E, 0x11, 0x10, 0x10, 0x10, 0x11, 0x0E],
        'D' => [0x1C, 0x12, 0x11, 0x11, 0x11, 0x12, 0x1C],
        'E' => [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x1F],
        'F' => [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x10],
        'G' => [0x0E, 0x11, 0x10, 0x17, 0x11, 0x11, 0x0F],
        'H' => [0x11, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11],
        'I' => [0x0E, 0x04, 0x04, 0x04, 0x04, 0x04, 0x0E],
        'J' => [0x07, 0x02, 0x02, 0x02, 0x02, 0x12, 0x0C],
        'K' => [0x11, 0x12, 0x14, 0x18, 0x14, 0x12, 0x11],
        'L' => [0x10, 0x10, 0x10, 0x10, 0x10, 0x10, 0x1F],
        'M' => [0x11, 0x1B, 0x15, 0x15, 0x11, 0x11, 0x11],
        'N' => [0x11, 0x11, 0x19, 0x15, 0x13, 0x11, 0x11],
        'O' => [0x0E, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E],
        'P' => [0x1E, 0x11, 0x11, 0x1E, 0x10, 0x10, 0x10],
        'Q' => [0x0E, 0x11, 0x11, 0x11, 0x15, 0x12, 0x0D],
        'R' => [0x1E, 0x11, 0x11, 0x1E, 0x14, 0x12, 0x11],
        'S' => [0x0F, 0x10, 0x10, 0x0E, 0x01, 0x01, 0x1E],
        'T' => [0x1F, 0x04, 0x04, 0x04, 0x04, 0x04, 0x04],
        'U' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E],
        'V' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x0A, 0x04],
        'W' => [0x11, 0x11, 0x11, 0x15, 0x15, 0x15, 0x0A],
        'X' => [0x11, 0x11, 0x0A, 0x04, 0x0A, 0x11, 0x11],
        'Y' => [0x11, 0x11, 0x11, 0x0A, 0x04, 0x04, 0x04],
        'Z' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x10, 0x1F],
        ' ' => [0; 7],
        '.' => [0, 0, 0, 0, 0, 0x0C, 0x0C],
        ',' => [0, 0, 0, 0, 0x0C, 0x04, 0x08],
        ':' => [0, 0x0C, 0x0C, 0, 0x0C, 0x0C, 0],
        '-' => [0, 0, 0, 0x1F, 0, 0, 0],
        '+' => [0, 0x04, 0x04, 0x1F, 0x04, 0x04, 0],
        '_' => [0, 0, 0, 0, 0, 0, 0x1F],
        '/' => [0x01, 0x01, 0x02, 0x04, 0x08, 0x10, 0x10],
        '(' => [0x02, 0x04, 0x08, 0x08, 0x08, 0x04, 0x02],
        ')' => [0x08, 0x04, 0x02, 0x02, 0x02, 0x04, 0x08],
        '=' => [0, 0, 0x1F, 0, 0x1F, 0, 0],
        '%' => [0x18, 0x19, 0x02, 0x04, 0x08, 0x13, 0x03],
        '#' => [0x0A, 0x0A, 0x1F, 0x0A, 0x1F, 0x0A, 0x0A],
        _ => [0x1F, 0x11, 0x11, 0x11, 0x11, 0x11, 0x1F],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn count(c: &Canvas, col: [u8; 3]) -> usize {
        c.px.iter().filter(|&&p| p == col).count()
    }

    #[test]
    fn round_steps_are_1_2_or_5_times_a_power_of_ten() {
        assert_eq!(round_step(31.9), 10.0);
        assert_eq!(round_step(88.0), 20.0);
        assert_eq!(round_step(6.0), 1.0);
        assert!((round_step(0.9) - 0.2).abs() < 1e-12);
        assert_eq!(round_step(0.0), 0.0);
        assert_eq!(round_step(f64::NAN), 0.0);
    }

    #[test]
    fn ticks_sit_at_round_values() {
        let labels = |lo, hi, whole| -> Vec<String> {
            round_ticks(lo, hi, whole)
                .into_iter()
                .map(|t| t.1)
                .collect()
        };
        // The validation curve of a 4-epoch run: 5 mm steps, and epochs as whole numbers.
        assert_eq!(
            labels(34.157, 56.295, false),
            ["35", "40", "45", "50", "55"]
        );
        assert_eq!(labels(1.0, 4.0, true), ["1", "2", "3", "4"]);
        assert_eq!(
            labels(1.0, 4.0, false),
            ["1.0", "1.5", "2.0", "2.5", "3.0", "3.5", "4.0"]
        );
        assert_eq!(
            labels(-0.3, 0.3, false),
            ["-0.3", "-0.2", "-0.1", "0.0", "0.1", "0.2", "0.3"]
        );
        assert!(labels(1.0, f64::NAN, false).is_empty());
    }

    #[test]
    fn bars_are_as_tall_as_their_values_and_a_missing_one_is_not_drawn() {
        let series = [("a", BLUE), ("b", ORANGE)];
        // The legend draws a 10x8 swatch of each colour.
        let swatch = 80;
        let groups = vec![("4 cams".to_string(), vec![Some(10.0), Some(20.0)])];
        let c = bar_chart(&series, &groups, 400, 400, "T");
        let (a, b) = (count(&c, BLUE) - swatch, count(&c, ORANGE) - swatch);
        // Same width, heights rounded to the pixel: the ratio within 1%.
        assert!(
            a > 0 && ((b as f64 / a as f64) - 2.0).abs() < 0.02,
            "{a} {b}"
        );
        // The axis tops at the round maximum 20, so the taller bar fills the plot's height.
        let ph = 400 - 56 - 34;
        assert_eq!(
            b % ph,
            0,
            "{b} is not whole columns of the plot's {ph} rows"
        );
        let groups = vec![("x".to_string(), vec![Some(10.0), None])];
        let c = bar_chart(&series, &groups, 400, 400, "T");
        assert_eq!(count(&c, ORANGE), swatch, "a missing value drew a bar");
        assert!(count(&c, BLUE) > swatch);
    }
}
