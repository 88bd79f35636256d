//! `sta-tfm experiments`: the paper's experiment grid on our data, written as
//! markdown tables and plots. Models are given in a JSON config:
//! {"data": "DATASET", "sta_tfm": "W", "sta_tfm_mpjpe_only": "W", "sta_tfm_composite": "W", "mpl": "W",
//!  "dstformer": "W", "windows": {"81": "W", "54": "W"}, "test_time": "flip"}; missing entries
//! skip their rows (`test_time`: how every model is run, `plain` or `flip`, default flip).

use crate::data::dataset::{Dataset, SplitChoice};
use crate::error::{Error, Result};
use crate::eval::run::{self, Baseline, Condition, EvalRequest, Row, ViewDrop};
use crate::model::test_time::TestTime;
use crate::tensor::Device;
use std::collections::BTreeMap;
use std::fmt::Write;
use std::path::{Path, PathBuf};

/// The experiment config.
#[derive(Clone, Debug, Default, serde::Deserialize)]
pub struct ExperimentConfig {
    pub data: PathBuf,
    pub sta_tfm: Option<PathBuf>,
    pub sta_tfm_mpjpe_only: Option<PathBuf>,
    /// The lambda = 1 model the MPJPE-only one is compared with, trained the
    /// same way (default: `sta_tfm`).
    pub sta_tfm_composite: Option<PathBuf>,
    pub mpl: Option<PathBuf>,
    pub dstformer: Option<PathBuf>,
    #[serde(default)]
    pub windows: BTreeMap<String, PathBuf>,
    /// Test windows per condition (evenly spaced; default 160).
    pub max_windows: Option<usize>,
    /// How every model is run on each window (default: flip).
    #[serde(default)]
    pub test_time: TestTime,
}

/// The data and device of one grid run, and its window budget per condition.
struct Grid<'a> {
    ds: &'a Dataset,
    dev: &'a Device,
    max_windows: usize,
    test_time: TestTime,
}

impl Grid<'_> {
    fn eval(
        &self,
        weights: Option<&Path>,
        mpl: Option<&Path>,
        baselines: &[Baseline],
        cond: Condition,
    ) -> Result<Vec<Row>> {
        let baselines: Vec<Baseline> = baselines
            .iter()
            .copied()
            .filter(|&b| b == Baseline::Triangulation || mpl.is_some())
            .collect();
        let condition = Condition {
            max_windows: Some(self.max_windows),
            ..cond
        };
        let req = EvalRequest {
            weights: weights.map(Path::to_path_buf),
            mpl_weights: mpl.map(Path::to_path_buf),
            baselines,
            condition,
            split: SplitChoice::Test,
            test_time: self.test_time,
        };
        run::evaluate(self.ds, &req, self.dev)
    }
}

/// The grid's sections that are plotted (titles as in RESULTS.md and results.json).
pub const CAMERAS_SECTION: &str = "Number of cameras (ordered and random dropout)";
pub const NOISE_SECTION: &str = "2D noise and keypoint dropout";

/// `cameras.png` and `noise.png` in `out`: per condition a bar per method (STA-TFM, MPL,
/// triangulation; those present), P-MPJPE above and P-MPJVE below.
fn write_plots(cam_rows: &[Row], noise_rows: &[Row], out: &Path) -> Result<()> {
    let methods = [
        ("sta-tfm", crate::viz::BLUE),
        ("mpl", crate::viz::ORANGE),
        ("triangulation", crate::viz::GREEN),
    ];
    let plot = |rows: &[Row], title: &str, file: &str| -> Result<()> {
        // Rows are named "MODEL [CONDITION]", in the grid's order of conditions.
        let named: Vec<(&str, &str, &Row)> = rows
            .iter()
            .filter_map(|r| {
                let (m, c) = r.model.rsplit_once(" [")?;
                Some((m, c.strip_suffix(']')?, r))
            })
            .collect();
        let mut conds: Vec<&str> = Vec::new();
        for &(_, c, _) in &named {
            if !conds.contains(&c) {
                conds.push(c);
            }
        }
        let present: Vec<(&str, [u8; 3])> = methods
            .iter()
            .copied()
            .filter(|(m, _)| named.iter().any(|n| n.0.starts_with(m)))
            .collect();
        let groups = |metric: fn(&Row) -> f64| -> Vec<crate::viz::BarGroup> {
            conds
                .iter()
                .map(|&c| {
                    let vals = present
                        .iter()
                        .map(|(m, _)| {
                            named
                                .iter()
                                .find(|n| n.0.starts_with(m) && n.1 == c)
                                .map(|n| metric(n.2))
                        })
                        .collect();
                    (c.replace(", ", " "), vals)
                })
                .collect()
        };
        let (w, h) = (900, 360);
        let top = crate::viz::bar_chart(
            &present,
            &groups(|r| r.summary.p_mpjpe.mean),
            w,
            h,
            &format!("{title}: P-MPJPE (MM)"),
        );
        let bottom = crate::viz::bar_chart(
            &present,
            &groups(|r| r.summary.p_mpjve.mean),
            w,
            h,
            &format!("{title}: P-MPJVE (MM/FRAME)"),
        );
        let mut c = crate::viz::Canvas::new(w, 2 * h, crate::viz::WHITE);
        c.paste(&top, 0, 0);
        c.paste(&bottom, 0, h);
        c.save_png(&out.join(file))
    };
    plot(cam_rows, "CAMERAS", "cameras.png")?;
    plot(noise_rows, "2D NOISE AND KEYPOINTS DROPPED", "noise.png")?;
    Ok(())
}

/// Redraw a finished grid's plots from its `results.json` (`experiments --replot`), e.g.
/// after the plots change, without evaluating anything again. Returns the files written.
///
/// # Errors
/// When `dir/results.json` cannot be read, does not parse, or lacks a plotted section.
pub fn replot(dir: &Path) -> Result<Vec<PathBuf>> {
    let path = dir.join("results.json");
    let text = std::fs::read_to_string(&path).map_err(|err| Error::Io {
        path: path.clone(),
        err,
    })?;
    #[derive(serde::Deserialize)]
    struct Section {
        rows: Vec<Row>,
    }
    let all: BTreeMap<String, Section> = serde_json::from_str(&text).map_err(|e| Error::Parse {
        path: path.clone(),
        position: format!("line {}, column {}", e.line(), e.column()),
        msg: e.to_string(),
    })?;
    let rows = |title: &str| {
        all.get(title)
            .map(|s| s.rows.as_slice())
            .ok_or_else(|| Error::Parse {
                path: path.clone(),
                position: format!("section {title:?}"),
                msg: "missing: not the results.json of an experiments run".into(),
            })
    };
    write_plots(rows(CAMERAS_SECTION)?, rows(NOISE_SECTION)?, dir)?;
    Ok(vec![dir.join("cameras.png"), dir.join("noise.png")])
}

/// Run the grid and write `DIR/RESULTS.md`, `DIR/results.json` and plots.
///
/// # Errors
/// On unreadable config, data or models.
pub fn run_grid(config: &Path, out: &Path, dev: &Device) -> Result<String> {
    let text = std::fs::read_to_string(config).map_err(|err| Error::Io {
        path: config.to_path_buf(),
        err,
    })?;
    let cfg: ExperimentConfig = serde_json::from_str(&text).map_err(|e| Error::Parse {
        path: config.to_path_buf(),
        position: format!("line {}", e.line()),
        msg: e.to_string(),
    })?;
    let base = config.parent().unwrap_or(Path::new("."));
    let abs = |p: &Path| {
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            base.join(p)
        }
    };
    let ds = Dataset::open(&abs(&cfg.data))?;
    let grid = Grid {
        ds: &ds,
        dev,
        max_windows: cfg.max_windows.unwrap_or(160),
        test_time: cfg.test_time,
    };
    std::fs::create_dir_all(out).map_err(|err| Error::Io {
        path: out.to_path_buf(),
        err,
    })?;
    let sta = cfg.sta_tfm.as_deref().map(abs);
    let mpl = cfg.mpl.as_deref().map(abs);
    let mut md = String::new();
    let mut all = serde_json::Map::new();
    let mut section = |title: &str, rows: Vec<(String, Vec<Row>)>, md: &mut String| {
        let _ = writeln!(md, "\n## {title}\n");
        let mut flat = Vec::new();
        for (cond, rs) in rows {
            for mut r in rs {
                r.model = format!("{} [{cond}]", r.model);
                flat.push(r);
            }
        }
        md.push_str(&run::table(&flat));
        all.insert(title.to_string(), run::to_json(&flat));
        flat
    };
    let mut cams = Vec::new();
    for drop in [ViewDrop::Ordered, ViewDrop::Random] {
        for v in [4usize, 3, 2] {
            let c = Condition {
                views: v,
                drop,
                ..Default::default()
            };
            cams.push((
                format!("{v} cams, {drop:?}"),
                grid.eval(
                    sta.as_deref(),
                    mpl.as_deref(),
                    &[Baseline::Mpl, Baseline::Triangulation],
                    c,
                )?,
            ));
            eprintln!("cameras: {v} {drop:?} done");
        }
    }
    let cam_rows = section(CAMERAS_SECTION, cams, &mut md);
    let mut noise = Vec::new();
    for n in [0.0, 0.01, 0.03, 0.05] {
        let c = Condition {
            noise: Some(n),
            kp_drop: Some((0, 0)),
            ..Default::default()
        };
        noise.push((
            format!("noise {}%", n * 100.0),
            grid.eval(
                sta.as_deref(),
                mpl.as_deref(),
                &[Baseline::Mpl, Baseline::Triangulation],
                c,
            )?,
        ));
    }
    for (a, b) in [(0usize, 1usize), (0, 3), (0, 5)] {
        let c = Condition {
            kp_drop: Some((a, b)),
            ..Default::default()
        };
        noise.push((
            format!("kp drop {a}-{b}"),
            grid.eval(
                sta.as_deref(),
                mpl.as_deref(),
                &[Baseline::Mpl, Baseline::Triangulation],
                c,
            )?,
        ));
    }
    eprintln!("noise done");
    let noise_rows = section(NOISE_SECTION, noise, &mut md);
    let mut loss = Vec::new();
    if let Some(w) = cfg.sta_tfm_mpjpe_only.as_deref().map(abs) {
        let mut r = grid.eval(Some(&w), None, &[], Condition::default())?;
        r[0].model = "sta-tfm, MPJPE only (lambda 0)".into();
        loss.push(("default".to_string(), r));
        if let Some(s) = cfg
            .sta_tfm_composite
            .as_deref()
            .map(abs)
            .or_else(|| sta.clone())
        {
            let mut r = grid.eval(Some(&s), None, &[], Condition::default())?;
            r[0].model = "sta-tfm, MPJPE + MPJVE (lambda 1)".into();
            loss.push(("default".to_string(), r));
        }
        section("Composite loss vs MPJPE only", loss, &mut md);
    }
    let mut win = Vec::new();
    for (t, w) in &cfg.windows {
        let t: usize = t.parse().map_err(|_| {
            Error::Invalid(format!(
                "{}: window key {t:?} is not a number",
                config.display()
            ))
        })?;
        win.push((
            format!("window {t}"),
            grid.eval(
                Some(&abs(w)),
                None,
                &[],
                Condition {
                    window: Some(t),
                    ..Default::default()
                },
            )?,
        ));
    }
    if !win.is_empty() {
        section("Window length", win, &mut md);
    }
    let main = grid.eval(
        sta.as_deref(),
        mpl.as_deref(),
        &[Baseline::Mpl, Baseline::MplSg, Baseline::Triangulation],
        Condition::default(),
    )?;
    section(
        "STA-TFM vs MPL vs MPL+SG vs triangulation (4 cameras, the dataset's noise)",
        vec![("default".into(), main)],
        &mut md,
    );
    if let Some(d) = cfg.dstformer.as_deref().map(abs) {
        let mut rows = vec![(
            "1 cam".to_string(),
            grid.eval(Some(&d), None, &[], Condition::default())?,
        )];
        for v in [4usize, 3, 2] {
            rows.push((
                format!("{v} cams"),
                grid.eval(
                    sta.as_deref(),
                    None,
                    &[],
                    Condition {
                        views: v,
                        ..Default::default()
                    },
                )?,
            ));
        }
        section("Multi-view vs single view", rows, &mut md);
    }
    write_plots(&cam_rows, &noise_rows, out)?;
    md.insert_str(0, &format!("# Experiments\n\nDataset: {} (test split, non-overlapping windows). Plots: cameras.png, noise.png.\n", ds.dir.display()));
    crate::io::write_atomic(&out.join("RESULTS.md"), md.as_bytes())?;
    crate::io::write_atomic(
        &out.join("results.json"),
        serde_json::to_string_pretty(&all)
            .unwrap_or_default()
            .as_bytes(),
    )?;
    Ok(md)
}
