//! Shared by the fuzz targets: each input is written to a file (the loaders
//! read paths, and the error must name the file) in a per-process folder.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// The per-process scratch folder.
pub fn dir() -> &'static Path {
    static D: OnceLock<PathBuf> = OnceLock::new();
    D.get_or_init(|| {
        let d = std::env::temp_dir().join(format!("sta-tfm-fuzz-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    })
}

/// A project fixture.
pub fn fixture(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures").join(rel)
}

/// Write `data` as `name` in the scratch folder and run `f` on it; an error
/// must name the file (the parsers' contract), anything else is a finding.
pub fn run(name: &str, data: &[u8], f: impl FnOnce(&Path) -> sta_tfm::Result<()>) {
    let p = dir().join(name);
    std::fs::write(&p, data).unwrap();
    if let Err(e) = f(&p) {
        let msg = e.to_string();
        let stem = Path::new(name).file_stem().unwrap().to_string_lossy().into_owned();
        assert!(
            msg.contains(&stem) || msg.contains(&*dir().to_string_lossy()),
            "error without the file name: {msg}"
        );
    }
}

/// Motion loading with default options.
pub fn load(p: &Path) -> sta_tfm::Result<()> {
    sta_tfm::data::motion::load_file(p, &Default::default()).map(|_| ())
}

/// A 2D view read as `infer --format auto` reads it.
pub fn view(p: &Path) -> sta_tfm::Result<()> {
    sta_tfm::infer::source::read_view(p, &Default::default()).map(|_| ())
}

/// For folder formats: a subfolder `name` of the scratch folder holding the
/// fixture folder's frame files (copied once per process); the input is
/// then written as its first frame file (the one detection reads).
pub fn frame_folder(name: &str, fixture_folder: &str) -> PathBuf {
    let d = dir().join(name);
    if !d.exists() {
        std::fs::create_dir_all(&d).unwrap();
        for e in std::fs::read_dir(fixture(fixture_folder)).unwrap() {
            let p = e.unwrap().path();
            std::fs::copy(&p, d.join(p.file_name().unwrap())).unwrap();
        }
    }
    d
}
