//! The experiment grid's plots (`experiments --replot`): redrawn from a results.json alone,
//! a bar per method and condition, and bad files refused by name.

use sta_tfm::eval::experiments::{self, CAMERAS_SECTION, NOISE_SECTION};
use sta_tfm::eval::metrics::{Stat, Summary};
use sta_tfm::eval::run::{to_json, Row};
use std::path::Path;

fn row(model: &str, cond: &str, p_mpjpe: f64, p_mpjve: f64) -> Row {
    let s = |m: f64| Stat { mean: m, std: 1.0 };
    Row {
        model: format!("{model} [{cond}]"),
        views: 4,
        summary: Summary {
            p_mpjpe: s(p_mpjpe),
            p_mpjve: s(p_mpjve),
            // A metric that had nothing to measure is NaN, written as null.
            map: s(f64::NAN),
            ..Default::default()
        },
    }
}

/// The picture's pixels, RGB.
fn pixels(p: &Path) -> (u32, u32, Vec<[u8; 3]>) {
    let mut d = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(p).unwrap()))
        .read_info()
        .unwrap();
    let mut buf = vec![0; d.output_buffer_size().unwrap()];
    let info = d.next_frame(&mut buf).unwrap();
    assert_eq!(info.color_type, png::ColorType::Rgb, "{}", p.display());
    let px = buf[..info.buffer_size()]
        .chunks(3)
        .map(|c| [c[0], c[1], c[2]])
        .collect();
    (info.width, info.height, px)
}

#[test]
fn a_finished_grid_is_replotted_from_its_results_json() {
    let dir = std::env::temp_dir().join(format!("sta-replot-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cams: Vec<Row> = ["4 cams, Ordered", "3 cams, Ordered"]
        .iter()
        .flat_map(|c| {
            [
                row("sta-tfm (yaw-free)", c, 30.0, 7.0),
                row("triangulation", c, 28.0, 31.0),
            ]
        })
        .collect();
    let noise = vec![row("sta-tfm (yaw-free)", "noise 0%", 29.0, 6.0)];
    let all =
        serde_json::json!({ CAMERAS_SECTION: to_json(&cams), NOISE_SECTION: to_json(&noise) });
    std::fs::write(dir.join("results.json"), all.to_string()).unwrap();
    let files = experiments::replot(&dir).unwrap();
    assert_eq!(files, vec![dir.join("cameras.png"), dir.join("noise.png")]);
    let (w, h, px) = pixels(&files[0]);
    assert_eq!((w, h), (900, 720), "two 900x360 panels");
    let n = |c: [u8; 3]| px.iter().filter(|&&p| p == c).count();
    // Bars of both methods present, none of MPL's (not in the file, so not in the legend either).
    let swatch = 80;
    assert!(n(sta_tfm::viz::BLUE) > 2 * swatch, "no STA-TFM bars");
    assert!(n(sta_tfm::viz::GREEN) > 2 * swatch, "no triangulation bars");
    assert_eq!(n(sta_tfm::viz::ORANGE), 0, "MPL drawn without MPL rows");
    let (_, _, px) = pixels(&files[1]);
    assert_eq!(px.iter().filter(|&&p| p == sta_tfm::viz::GREEN).count(), 0);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_file_that_is_not_a_grids_results_is_refused_by_name() {
    let dir = std::env::temp_dir().join(format!("sta-replot-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let e = experiments::replot(&dir).unwrap_err().to_string();
    assert!(e.contains("results.json"), "{e}");
    std::fs::write(dir.join("results.json"), "{\"rows\": [1, 2").unwrap();
    let e = experiments::replot(&dir).unwrap_err().to_string();
    assert!(e.contains("results.json") && e.contains("line 1"), "{e}");
    std::fs::write(dir.join("results.json"), "{}").unwrap();
    let e = experiments::replot(&dir).unwrap_err().to_string();
    assert!(
        e.contains("Number of cameras") && e.contains("missing"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
