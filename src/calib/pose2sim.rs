//! Pose2Sim's `Calib.toml`: one table per camera and a `[metadata]` table.
//!
//! Layout (as Pose2Sim writes it and reads it in `common.computeP`): a camera
//! table holds `name`, `size = [width, height]` (pixels), `matrix` (the 3x3
//! intrinsics K), `distortions` (OpenCV k1, k2, p1, p2; or k1..k4 with
//! `fisheye = true`), `rotation` (a Rodrigues vector: axis times angle, world
//! to camera) and `translation` (metres, world to camera), and Pose2Sim forms
//! P = K [R | t] with R = Rodrigues(rotation). Tables named `metadata`,
//! `capture_volume`, `charuco` and `checkerboard` are not cameras; cameras keep
//! the file's order. `[metadata]` holds `adjusted` (bool) and `error` (the
//! calibration's reprojection error, pixels).
//!
//! Distortion is carried through but not applied by this project (its
//! projections and triangulation are distortion-free), as for Qualisys files.

use crate::calib::geom::{rotation_from_vector, vector_from_rotation};
use crate::data::camera::Camera;
use crate::error::{Error, Result};
use glam::DVec3;
use std::fmt::Write;
use std::path::Path;

/// Tables of a Calib.toml that are not cameras (Pose2Sim skips the same names).
pub const NOT_CAMERAS: [&str; 4] = ["metadata", "capture_volume", "charuco", "checkerboard"];

/// One camera of a calibration file.
#[derive(Clone, Debug, PartialEq)]
pub struct CalibCamera {
    /// The table's `name` (Pose2Sim writes the table name there too).
    pub name: String,
    pub camera: Camera,
    /// Lens distortion as stored (not applied by this project).
    pub distortions: Vec<f64>,
    pub fisheye: bool,
}

/// A whole calibration: cameras in file order and the `[metadata]` values.
#[derive(Clone, Debug, PartialEq)]
pub struct Calibration {
    pub cameras: Vec<CalibCamera>,
    /// `metadata.adjusted`.
    pub adjusted: bool,
    /// `metadata.error`: reprojection error in pixels (0 when unknown).
    pub error_px: f64,
}

impl Calibration {
    /// Wrap cameras named `cam_01`, `cam_02`, ... with zero distortion.
    pub fn from_cameras(cams: &[Camera], error_px: f64) -> Calibration {
        Calibration {
            cameras: cams
                .iter()
                .enumerate()
                .map(|(i, c)| CalibCamera {
                    name: format!("cam_{:02}", i + 1),
                    camera: *c,
                    distortions: vec![0.0; 4],
                    fisheye: false,
                })
                .collect(),
            adjusted: false,
            error_px,
        }
    }

    /// The cameras alone.
    pub fn cams(&self) -> Vec<Camera> {
        self.cameras.iter().map(|c| c.camera).collect()
    }
}

/// Read a Calib.toml file.
///
/// # Errors
/// When the file cannot be read, is not TOML, or a camera table lacks a field
/// or holds a value of the wrong shape (the error names the table and field).
pub fn read(path: &Path) -> Result<Calibration> {
    let text = std::fs::read_to_string(path).map_err(|err| Error::Io {
        path: path.to_path_buf(),
        err,
    })?;
    parse(&text, path)
}

/// 1-based line of byte offset `at` in `text`.
fn line_of(text: &str, at: usize) -> usize {
    text[..at.min(text.len())].matches('\n').count() + 1
}

/// Parse Calib.toml text (`path` names the file in errors).
///
/// # Errors
/// As [`read`].
pub fn parse(text: &str, path: &Path) -> Result<Calibration> {
    let table: toml::Table = text.parse().map_err(|e: toml::de::Error| Error::Parse {
        path: path.to_path_buf(),
        position: match e.span() {
            Some(s) => format!("line {}", line_of(text, s.start)),
            None => "top level".into(),
        },
        msg: format!("not valid TOML: {}", e.message()),
    })?;
    let mut cameras = Vec::new();
    for (key, value) in &table {
        let toml::Value::Table(t) = value else {
            continue;
        };
        if NOT_CAMERAS.contains(&key.as_str()) {
            continue;
        }
        let line = text
            .find(&format!("[{key}]"))
            .map(|at| format!("line {}, ", line_of(text, at)))
            .unwrap_or_default();
        let perr = |field: &str, msg: String| Error::Parse {
            path: path.to_path_buf(),
            position: format!("{line}camera [{key}] `{field}`"),
            msg,
        };
        cameras.push(camera(key, t, &perr)?);
    }
    if cameras.is_empty() {
        return Err(Error::Parse {
            path: path.to_path_buf(),
            position: "top level".into(),
            msg: "no camera tables (a Pose2Sim Calib.toml has one table per camera with size, matrix, rotation and translation)".into(),
        });
    }
    let meta = table.get("metadata").and_then(|m| m.as_table());
    let adjusted = meta
        .and_then(|m| m.get("adjusted"))
        .and_then(|v| v.as_bool())
        .unwrap_or(false);
    let error_px = meta
        .and_then(|m| m.get("error"))
        .and_then(number)
        .unwrap_or(0.0);
    Ok(Calibration {
        cameras,
        adjusted,
        error_px,
    })
}

fn number(v: &toml::Value) -> Option<f64> {
    match v {
        toml::Value::Float(x) => Some(*x),
        toml::Value::Integer(i) => Some(*i as f64),
        _ => None,
    }
}

/// A flat array of `n` finite numbers.
fn numbers(v: Option<&toml::Value>, n: Option<usize>) -> std::result::Result<Vec<f64>, String> {
    let v = v.ok_or_else(|| "missing".to_string())?;
    let a = v
        .as_array()
        .ok_or_else(|| format!("expected an array of numbers, found {}", v.type_str()))?;
    let xs: Vec<f64> = a
        .iter()
        .map(|x| number(x).filter(|f| f.is_finite()))
        .collect::<Option<_>>()
        .ok_or_else(|| "expected finite numbers".to_string())?;
    if let Some(n) = n {
        if xs.len() != n {
            return Err(format!("expected {n} numbers, found {}", xs.len()));
        }
    }
    Ok(xs)
}

fn camera(key: &str, t: &toml::Table, perr: &dyn Fn(&str, String) -> Error) -> Result<CalibCamera> {
    let get = |f: &str, n: Option<usize>| numbers(t.get(f), n).map_err(|m| perr(f, m));
    let size = get("size", Some(2))?;
    if size.iter().any(|s| *s <= 0.0) {
        return Err(perr(
            "size",
            format!("expected a positive [width, height], found {size:?}"),
        ));
    }
    let rows = t
        .get("matrix")
        .and_then(|m| m.as_array())
        .ok_or_else(|| perr("matrix", "missing or not an array of 3 rows".into()))?;
    if rows.len() != 3 {
        let what = if rows.first().is_some_and(|r| {
            r.as_array()
                .is_some_and(|r| r.first().is_some_and(|x| x.is_array()))
        }) {
            "one matrix per frame (a zooming camera) is not supported".to_string()
        } else {
            format!("expected 3 rows, found {}", rows.len())
        };
        return Err(perr("matrix", what));
    }
    let k: Vec<Vec<f64>> = rows
        .iter()
        .map(|r| numbers(Some(r), Some(3)))
        .collect::<std::result::Result<_, _>>()
        .map_err(|m| perr("matrix", format!("each row: {m}")))?;
    let (fx, fy, cx, cy) = (k[0][0], k[1][1], k[0][2], k[1][2]);
    if k[1][0] != 0.0 || k[2] != [0.0, 0.0, 1.0] {
        return Err(perr(
            "matrix",
            format!("expected [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], found {k:?}"),
        ));
    }
    if k[0][1].abs() > 1e-9 * fx.abs() {
        return Err(perr(
            "matrix",
            format!(
                "skew {} is not supported (pinhole cameras without skew only)",
                k[0][1]
            ),
        ));
    }
    if !(fx > 0.0 && fy > 0.0) {
        return Err(perr(
            "matrix",
            format!("focal lengths must be positive, found fx {fx}, fy {fy}"),
        ));
    }
    let rv = get("rotation", Some(3))?;
    let tv = get("translation", Some(3))?;
    let distortions = match t.get("distortions") {
        None => vec![0.0; 4],
        Some(d) => numbers(Some(d), None).map_err(|m| perr("distortions", m))?,
    };
    let fisheye = match t.get("fisheye") {
        None => false,
        Some(f) => f.as_bool().ok_or_else(|| {
            perr(
                "fisheye",
                format!("expected true or false, found {}", f.type_str()),
            )
        })?,
    };
    let name = match t.get("name") {
        None => key.to_string(),
        Some(n) => n
            .as_str()
            .ok_or_else(|| perr("name", format!("expected a string, found {}", n.type_str())))?
            .to_string(),
    };
    Ok(CalibCamera {
        name,
        camera: Camera {
            fx,
            fy,
            cx,
            cy,
            r: rotation_from_vector(DVec3::new(rv[0], rv[1], rv[2])),
            t: DVec3::new(tv[0], tv[1], tv[2]),
            size: (size[0], size[1]),
        },
        distortions,
        fisheye,
    })
}

/// A float as TOML: shortest round-trip digits, always with a `.` or an exponent.
fn float(x: f64) -> String {
    let s = format!("{x:?}");
    if s.contains(['.', 'e', 'E']) {
        s
    } else {
        format!("{s}.0")
    }
}

fn array(xs: &[f64]) -> String {
    let items: Vec<String> = xs.iter().map(|x| float(*x)).collect();
    format!("[ {}]", items.join(", "))
}

/// Calib.toml text in Pose2Sim's layout (the spacing its writer uses).
///
/// # Errors
/// When a value is not finite or a camera name is empty or not a bare TOML key.
pub fn to_string(c: &Calibration) -> Result<String> {
    let mut s = String::new();
    for cam in &c.cameras {
        let k = &cam.camera;
        let ok_name = !cam.name.is_empty()
            && cam
                .name
                .chars()
                .all(|ch| ch.is_ascii_alphanumeric() || ch == '_' || ch == '-')
            && !NOT_CAMERAS.contains(&cam.name.as_str());
        if !ok_name {
            return Err(Error::Invalid(format!(
                "camera name {:?}: expected letters, digits, '_' or '-' (a bare TOML key), not one of {NOT_CAMERAS:?}",
                cam.name
            )));
        }
        let rv = vector_from_rotation(k.r);
        let vals = [
            k.fx, k.fy, k.cx, k.cy, k.size.0, k.size.1, rv.x, rv.y, rv.z, k.t.x, k.t.y, k.t.z,
        ];
        if vals.iter().chain(&cam.distortions).any(|x| !x.is_finite()) {
            return Err(Error::Invalid(format!(
                "camera {}: non-finite calibration values",
                cam.name
            )));
        }
        let _ = writeln!(s, "[{}]", cam.name);
        let _ = writeln!(s, "name = \"{}\"", cam.name);
        let _ = writeln!(s, "size = {}", array(&[k.size.0, k.size.1]));
        let _ = writeln!(
            s,
            "matrix = [ {}, {}, {}]",
            array(&[k.fx, 0.0, k.cx]),
            array(&[0.0, k.fy, k.cy]),
            array(&[0.0, 0.0, 1.0])
        );
        let _ = writeln!(s, "distortions = {}", array(&cam.distortions));
        let _ = writeln!(s, "rotation = {}", array(&[rv.x, rv.y, rv.z]));
        let _ = writeln!(s, "translation = {}", array(&[k.t.x, k.t.y, k.t.z]));
        let _ = writeln!(s, "fisheye = {}\n", cam.fisheye);
    }
    if !c.error_px.is_finite() {
        return Err(Error::Invalid("calibration error is not finite".into()));
    }
    let _ = writeln!(
        s,
        "[metadata]\nadjusted = {}\nerror = {}",
        c.adjusted,
        float(c.error_px)
    );
    Ok(s)
}

/// Write a Calib.toml atomically.
///
/// # Errors
/// As [`to_string`], or when the file cannot be written.
pub fn write(path: &Path, c: &Calibration) -> Result<()> {
    crate::io::write_atomic(path, to_string(c)?.as_bytes())
}
