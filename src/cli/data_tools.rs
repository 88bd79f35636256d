//! The data commands' work (`motions`, `synth`, `render-sample`): clip
//! summaries, dataset synthesis with progress, and a picture of one sample.
//! Beside the other commands, above data and viz, which it uses.

use crate::data::augment::AugmentConfig;
use crate::data::dataset::{self, Dataset, Split, SplitConfig};
use crate::data::motion::{self, LoadOptions, Motion3d};
use crate::data::rig::{RigConfig, Window};
use crate::data::skeleton::J;
use crate::error::{Error, Result};
use crate::progress::Progress;
use crate::viz::{self, Canvas};
use std::fmt::Write;
use std::path::{Path, PathBuf};

/// A table of what was found: per clip and per source folder.
pub fn summary(clips: &[Motion3d]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:<28} {:>7} {:>7} {:>8}  {:<34} notes",
        "clip", "frames", "fps", "seconds", "source"
    );
    let mut by_dir: std::collections::BTreeMap<String, (usize, usize, f64)> = Default::default();
    for c in clips {
        let secs = c.joints.len() as f64 / c.fps;
        let _ = writeln!(
            s,
            "{:<28} {:>7} {:>7.2} {:>8.1}  {:<34} {}",
            c.name,
            c.joints.len(),
            c.fps,
            secs,
            c.source,
            c.notes.join("; ")
        );
        if !c.unmapped.is_empty() {
            let _ = writeln!(s, "{:<28} unmapped joints: {}", "", c.unmapped.join(", "));
        }
        let dir = c
            .path
            .parent()
            .map(|p| p.display().to_string())
            .unwrap_or_default();
        let e = by_dir.entry(dir).or_default();
        e.0 += 1;
        e.1 += c.joints.len();
        e.2 += secs;
    }
    let _ = writeln!(s, "\nper folder:");
    for (d, (n, f, sec)) in &by_dir {
        let _ = writeln!(s, "  {d}: {n} clips, {f} frames, {:.1} min", sec / 60.0);
    }
    // The joint maps used, each once, with the clips that used it.
    let mut maps: Vec<(&crate::data::motion::JointMap, Vec<&str>)> = Vec::new();
    for c in clips {
        match maps.iter_mut().find(|(m, _)| m.sources == c.map.sources) {
            Some((_, names)) => names.push(&c.name),
            None => maps.push((&c.map, vec![&c.name])),
        }
    }
    let _ = writeln!(s, "\njoint maps (H36M joint = source joints):");
    for (m, names) in &maps {
        let shown: Vec<&str> = names.iter().take(6).copied().collect();
        let more = if names.len() > 6 {
            format!(" and {} more", names.len() - 6)
        } else {
            String::new()
        };
        let _ = writeln!(
            s,
            "  {} ({} clips: {}{more}):",
            m.name,
            names.len(),
            shown.join(", ")
        );
        let pairs: Vec<String> = crate::data::skeleton::H36M_NAMES
            .iter()
            .zip(&m.sources)
            .map(|(h, src)| format!("{h}={}", src.join("+")))
            .collect();
        for chunk in pairs.chunks(6) {
            let _ = writeln!(s, "    {}", chunk.join("  "));
        }
    }
    let total: f64 = clips.iter().map(|c| c.joints.len() as f64 / c.fps).sum();
    let _ = writeln!(
        s,
        "total: {} clips, {:.1} min; joints mapped to H36M-17 (metres, Z up)",
        clips.len(),
        total / 60.0
    );
    s
}

/// Load clips, drop takes found twice ([`dataset::drop_duplicate_takes`]),
/// augment the training clips, rig them and write the dataset, with a progress line; returns the manifest
/// and a line per dropped clip.
///
/// # Errors
/// When a clip cannot be read or the dataset cannot be written.
pub fn synth(
    paths: &[PathBuf],
    load: &LoadOptions,
    rig: &RigConfig,
    split: &SplitConfig,
    augment: &AugmentConfig,
    out: &Path,
) -> Result<(dataset::Manifest, Vec<String>)> {
    let (clips, dropped) = dataset::drop_duplicate_takes(motion::load_paths(paths, load)?);
    if clips.is_empty() {
        return Err(Error::Invalid(format!(
            "no motion files (.bvh, .amc) found under {}",
            paths
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        )));
    }
    // The total (clips and copies) is known once the clips are split.
    let mut p: Option<Progress> = None;
    let m = dataset::write_augmented(out, &clips, rig, split, augment, &mut |d, total| {
        p.get_or_insert_with(|| Progress::new("synth", total, "clips"))
            .set(d)
    })?;
    Ok((m, dropped))
}

/// Per split: its windows and clips, and its subjects when split by subject.
pub fn split_summary(m: &dataset::Manifest) -> String {
    let mut s = String::new();
    for (split, n) in &m.windows {
        let clips: Vec<&dataset::ClipInfo> = m.clips.iter().filter(|c| c.split == *split).collect();
        let copies = clips.iter().filter(|c| c.augment.is_some()).count();
        let _ = write!(
            s,
            "{:>5}: {n} windows, {} clips",
            split.name(),
            clips.len() - copies
        );
        if copies > 0 {
            let _ = write!(s, " + {copies} augmented copies");
        }
        if m.split.by_subject {
            let mut subjects: Vec<&str> = clips.iter().map(|c| c.subject.as_str()).collect();
            subjects.sort_unstable();
            subjects.dedup();
            let _ = write!(s, ", subjects {}", subjects.join(" "));
        }
        s.push('\n');
    }
    s
}

fn kp_at(w: &Window, window: usize, v: usize, t: usize, px: bool) -> [[f32; 3]; J] {
    let src = if px { &w.x2d_px } else { &w.x2d };
    let base = (v * window + t) * J * 3;
    std::array::from_fn(|j| {
        [
            src[base + 3 * j],
            src[base + 3 * j + 1],
            src[base + 3 * j + 2],
        ]
    })
}

/// Draw sample `index` of `split`: each view's 2D input at frame `frame`
/// (pixels, in the camera's image frame), then the 3D target from the front and the side.
///
/// # Errors
/// When the index is out of range or the picture cannot be written.
pub fn render_sample(
    ds: &Dataset,
    split: Split,
    index: usize,
    frame: Option<usize>,
    out: &Path,
) -> Result<()> {
    let ws = ds.load(split)?;
    let w = ws.get(index).ok_or_else(|| {
        Error::Invalid(format!(
            "{}: the {} split has {} samples; --index {index} is out of range",
            ds.dir.display(),
            split.name(),
            ws.len()
        ))
    })?;
    let cfg = &ds.manifest.rig;
    let (v_n, t_n) = (cfg.views, cfg.window);
    let t = frame.unwrap_or(t_n / 2).min(t_n - 1);
    let size = 320;
    let mut canvas = Canvas::new(size * (v_n + 2), size + 30, viz::WHITE);
    for v in 0..v_n {
        let valid = w.mask[v * t_n + t] > 0.0;
        let kp = kp_at(w, t_n, v, t, true);
        let (iw, ih) = (w.cameras[v * 18 + 16], w.cameras[v * 18 + 17]);
        let title = if valid {
            format!("VIEW {v}")
        } else {
            format!("VIEW {v} MASKED")
        };
        // Fit the image frame's aspect into the square panel.
        let m = iw.max(ih);
        let bounds = [
            (iw - m) * 0.5,
            (ih - m) * 0.5,
            (iw + m) * 0.5,
            (ih + m) * 0.5,
        ];
        let mut p = viz::panel_2d(&kp, size, bounds, &title);
        // Frame outline of the image, mapped as the skeleton is.
        let (s, ox, oy) = viz::fit_2d(size, bounds);
        for (a, b) in [
            ((0.0, 0.0), (iw, 0.0)),
            ((iw, 0.0), (iw, ih)),
            ((iw, ih), (0.0, ih)),
            ((0.0, ih), (0.0, 0.0)),
        ] {
            p.line(
                ox + s * a.0,
                oy + s * a.1,
                ox + s * b.0,
                oy + s * b.1,
                1.0,
                viz::GREY,
            );
        }
        canvas.paste(&p, v * size, 0);
    }
    let p3: [[f32; 3]; J] = std::array::from_fn(|j| {
        [
            w.target[(t * J + j) * 3],
            w.target[(t * J + j) * 3 + 1],
            w.target[(t * J + j) * 3 + 2],
        ]
    });
    canvas.paste(
        &viz::panel_3d(&p3, size, 0.0, 0.7, "3D FRONT"),
        v_n * size,
        0,
    );
    canvas.paste(
        &viz::panel_3d(&p3, size, 90.0, 0.7, "3D SIDE"),
        (v_n + 1) * size,
        0,
    );
    let clip = ds
        .manifest
        .clips
        .get(w.clip)
        .map(|c| c.name.clone())
        .unwrap_or_default();
    canvas.text(
        6,
        size + 8,
        &format!(
            "{} #{index} CLIP {clip} START {} FRAME {t}",
            split.name(),
            w.start
        ),
        2,
        viz::BLACK,
    );
    canvas.save_png(out)
}
