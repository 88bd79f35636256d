//! JSON as the 2D tools write it, read in bounded memory: a small file (one
//! frame) parsed whole, or a single-document file whose list of frames is
//! parsed as it is read, one element at a time, on a reader thread that hands
//! entries over a bounded channel.
//!
//! Python's `json.dump` writes `NaN` and `Infinity`, which JSON does not
//! allow (Pose2Sim writes NaN keypoints for frames with nobody). Outside
//! strings `NaN` is read as null (a keypoint not detected) and `Infinity` as a
//! number out of range, which is refused with its line and column.

use crate::error::{Error, Result};
use crate::infer::source::frame::{keypoint, Entries, Entry};
use serde_json::{Map, Value};
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};

/// A parse error at `position` of `path`.
pub fn perr(path: &Path, position: impl Into<String>, msg: impl Into<String>) -> Error {
    Error::Parse {
        path: path.to_path_buf(),
        position: position.into(),
        msg: msg.into(),
    }
}

fn io_err(path: &Path, err: std::io::Error) -> Error {
    Error::Io {
        path: path.to_path_buf(),
        err,
    }
}

fn syntax(path: &Path, e: &serde_json::Error) -> Error {
    let msg = if e.to_string().contains("number out of range") {
        format!("malformed JSON: {e} (Infinity or a number too large for a coordinate)")
    } else {
        format!("malformed JSON: {e}")
    };
    perr(
        path,
        format!("line {}, column {}", e.line(), e.column()),
        msg,
    )
}

/// Rewrites Python's non-standard number tokens outside strings (see the module notes).
struct PyJson<R: BufRead> {
    inner: R,
    in_str: bool,
    escaped: bool,
    /// Bytes decided but not yet handed out.
    out: Vec<u8>,
    at: usize,
}

impl<R: BufRead> PyJson<R> {
    fn byte(&mut self) -> std::io::Result<Option<u8>> {
        let b = self.inner.fill_buf()?.first().copied();
        if b.is_some() {
            self.inner.consume(1);
        }
        Ok(b)
    }

    /// After `first`, expect the rest of `word`; on a match emit `with`, else what was read.
    fn token(&mut self, word: &[u8], with: &[u8]) -> std::io::Result<()> {
        let mut got = vec![word[0]];
        for &w in &word[1..] {
            match self.byte()? {
                Some(b) => {
                    got.push(b);
                    if b != w {
                        self.out.extend_from_slice(&got);
                        return Ok(());
                    }
                }
                None => break,
            }
        }
        if got == word {
            self.out.extend_from_slice(with);
        } else {
            self.out.extend_from_slice(&got);
        }
        Ok(())
    }
}

impl<R: BufRead> Read for PyJson<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        while self.at == self.out.len() {
            self.out.clear();
            self.at = 0;
            let Some(b) = self.byte()? else {
                return Ok(0);
            };
            if self.in_str {
                if self.escaped {
                    self.escaped = false;
                } else if b == b'\\' {
                    self.escaped = true;
                } else if b == b'"' {
                    self.in_str = false;
                }
                self.out.push(b);
            } else {
                match b {
                    b'"' => {
                        self.in_str = true;
                        self.out.push(b);
                    }
                    b'N' => self.token(b"NaN", b"null")?,
                    b'I' => self.token(b"Infinity", b"1e999")?,
                    _ => self.out.push(b),
                }
            }
        }
        let n = buf.len().min(self.out.len() - self.at);
        buf[..n].copy_from_slice(&self.out[self.at..self.at + n]);
        self.at += n;
        Ok(n)
    }
}

fn reader(path: &Path) -> Result<impl Read> {
    let file = std::fs::File::open(path).map_err(|e| io_err(path, e))?;
    if file.metadata().map(|m| m.len() == 0).unwrap_or(false) {
        return Err(perr(path, "line 1", "empty file; expected JSON"));
    }
    Ok(BufReader::with_capacity(
        1 << 16,
        PyJson {
            inner: BufReader::with_capacity(1 << 16, file),
            in_str: false,
            escaped: false,
            out: Vec::new(),
            at: 0,
        },
    ))
}

/// Parse a small JSON file (one frame's) whole.
///
/// # Errors
/// Unreadable, empty or malformed files (line and column named).
pub fn read_small(path: &Path) -> Result<Value> {
    let mut de = serde_json::Deserializer::from_reader(reader(path)?);
    let v = serde::Deserialize::deserialize(&mut de)
        .and_then(|v: Value| de.end().map(|_| v))
        .map_err(|e| syntax(path, &e))?;
    Ok(v)
}

/// Up to `max` bytes from the start of a file, as text (for format detection).
///
/// # Errors
/// When the file cannot be read.
pub fn head(path: &Path, max: u64) -> Result<String> {
    let mut b = Vec::new();
    std::fs::File::open(path)
        .and_then(|f| f.take(max).read_to_end(&mut b))
        .map_err(|e| io_err(path, e))?;
    Ok(String::from_utf8_lossy(&b).into_owned())
}

/// Walk the document: hand each element of its list (the top level, or the
/// value of the first of `keys` holding a list) to `each`, or skip the list
/// when `each` is None. Returns the top level's other scalar entries and
/// whether a list was found.
fn walk<F: FnMut(usize, Value) -> Result<()>>(
    path: &Path,
    keys: &[&str],
    each: Option<&mut F>,
) -> Result<(Map<String, Value>, bool)> {
    use serde::de::{
        self, DeserializeSeed, Deserializer, IgnoredAny, MapAccess, SeqAccess, Visitor,
    };
    struct List<'a, F> {
        each: Option<&'a mut F>,
        stop: &'a mut Option<Error>,
    }
    impl<'de, F: FnMut(usize, Value) -> Result<()>> Visitor<'de> for List<'_, F> {
        type Value = ();
        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str("a list")
        }
        fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> std::result::Result<(), A::Error> {
            let Some(each) = self.each else {
                while seq.next_element::<IgnoredAny>()?.is_some() {}
                return Ok(());
            };
            let mut i = 0;
            while let Some(v) = seq.next_element::<Value>()? {
                if let Err(e) = each(i, v) {
                    *self.stop = Some(e);
                    return Err(de::Error::custom("stopped"));
                }
                i += 1;
            }
            Ok(())
        }
    }
    impl<'de, F: FnMut(usize, Value) -> Result<()>> DeserializeSeed<'de> for List<'_, F> {
        type Value = ();
        fn deserialize<D: Deserializer<'de>>(self, d: D) -> std::result::Result<(), D::Error> {
            d.deserialize_seq(self)
        }
    }
    struct Top<'a, 'k, F> {
        keys: &'k [&'k str],
        each: Option<&'a mut F>,
        stop: &'a mut Option<Error>,
        others: &'a mut Map<String, Value>,
        found: &'a mut bool,
    }
    impl<'de, F: FnMut(usize, Value) -> Result<()>> Visitor<'de> for Top<'_, '_, F> {
        type Value = ();
        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str("a list of frames, or an object holding one")
        }
        fn visit_seq<A: SeqAccess<'de>>(self, seq: A) -> std::result::Result<(), A::Error> {
            *self.found = true;
            List {
                each: self.each,
                stop: self.stop,
            }
            .visit_seq(seq)
        }
        fn visit_map<A: MapAccess<'de>>(mut self, mut map: A) -> std::result::Result<(), A::Error> {
            while let Some(k) = map.next_key::<String>()? {
                if !*self.found && self.keys.contains(&k.as_str()) {
                    *self.found = true;
                    map.next_value_seed(List {
                        each: self.each.take(),
                        stop: &mut *self.stop,
                    })?;
                } else {
                    // Scalars are kept (MediaPipe's image size); nested values are skipped.
                    let v: Scalar = map.next_value()?;
                    self.others.insert(k, v.0);
                }
            }
            Ok(())
        }
    }
    /// A top-level value kept if it is a scalar, skipped otherwise.
    struct Scalar(Value);
    impl<'de> serde::Deserialize<'de> for Scalar {
        fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
            struct V;
            impl<'de> Visitor<'de> for V {
                type Value = Scalar;
                fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                    f.write_str("any value")
                }
                fn visit_bool<E>(self, v: bool) -> std::result::Result<Scalar, E> {
                    Ok(Scalar(Value::Bool(v)))
                }
                fn visit_i64<E>(self, v: i64) -> std::result::Result<Scalar, E> {
                    Ok(Scalar(Value::from(v)))
                }
                fn visit_u64<E>(self, v: u64) -> std::result::Result<Scalar, E> {
                    Ok(Scalar(Value::from(v)))
                }
                fn visit_f64<E>(self, v: f64) -> std::result::Result<Scalar, E> {
                    Ok(Scalar(Value::from(v)))
                }
                fn visit_str<E>(self, v: &str) -> std::result::Result<Scalar, E> {
                    Ok(Scalar(Value::from(v)))
                }
                fn visit_unit<E>(self) -> std::result::Result<Scalar, E> {
                    Ok(Scalar(Value::Null))
                }
                fn visit_seq<A: SeqAccess<'de>>(
                    self,
                    mut s: A,
                ) -> std::result::Result<Scalar, A::Error> {
                    while s.next_element::<IgnoredAny>()?.is_some() {}
                    Ok(Scalar(Value::Null))
                }
                fn visit_map<A: MapAccess<'de>>(
                    self,
                    mut m: A,
                ) -> std::result::Result<Scalar, A::Error> {
                    while m.next_entry::<IgnoredAny, IgnoredAny>()?.is_some() {}
                    Ok(Scalar(Value::Null))
                }
            }
            d.deserialize_any(V)
        }
    }
    let mut de = serde_json::Deserializer::from_reader(reader(path)?);
    let (mut stop, mut others, mut found) = (None, Map::new(), false);
    let r = de
        .deserialize_any(Top {
            keys,
            each,
            stop: &mut stop,
            others: &mut others,
            found: &mut found,
        })
        .and_then(|_| de.end());
    if let Some(e) = stop {
        return Err(e);
    }
    r.map_err(|e| syntax(path, &e))?;
    Ok((others, found))
}

/// The top level's scalar entries (the list under one of `keys` is skipped).
///
/// # Errors
/// Unreadable or malformed files.
pub fn top_level(path: &Path, keys: &[&str]) -> Result<Map<String, Value>> {
    Ok(walk::<fn(usize, Value) -> Result<()>>(path, keys, None)?.0)
}

/// The entries of a single-document file, parsed as it is read: `each` turns
/// element i of the frame list (the top level, or the value of the first of
/// `keys` that holds a list) into entries. `want` says what the file should
/// hold when no list is found.
pub fn stream<F>(
    path: &Path,
    keys: &'static [&'static str],
    want: &'static str,
    mut each: F,
) -> Entries
where
    F: FnMut(usize, Value) -> Result<Vec<Entry>> + Send + 'static,
{
    type Msg = Result<Option<Entry>>;
    let (tx, rx) = std::sync::mpsc::sync_channel::<Msg>(256);
    let p = path.to_path_buf();
    let spawned = std::thread::Builder::new()
        .name("sta-tfm-2d-reader".into())
        .spawn(move || {
            let gone = || Error::Invalid("the view was closed".into());
            let r = walk(
                &p,
                keys,
                Some(&mut |i, v| {
                    for e in each(i, v)? {
                        tx.send(Ok(Some(e))).map_err(|_| gone())?;
                    }
                    Ok(())
                }),
            )
            .and_then(|(_, found)| {
                if found {
                    Ok(())
                } else {
                    Err(perr(&p, "top level", want))
                }
            });
            let _ = tx.send(r.map(|_| None));
        });
    let reader = match spawned {
        Ok(h) => h,
        Err(e) => {
            let e = io_err(path, e);
            return Box::new(std::iter::once(Err(e)));
        }
    };
    Box::new(Channel {
        rx,
        done: false,
        path: path.to_path_buf(),
        reader: Some(reader),
    })
}

/// The receiving end of [`stream`].
struct Channel {
    rx: std::sync::mpsc::Receiver<Result<Option<Entry>>>,
    done: bool,
    path: PathBuf,
    /// The reader thread: joined when it stops early, so that a panic there
    /// (a bug) surfaces on the caller's thread instead of as a short file.
    reader: Option<std::thread::JoinHandle<()>>,
}

impl Iterator for Channel {
    type Item = Result<Entry>;
    fn next(&mut self) -> Option<Result<Entry>> {
        if self.done {
            return None;
        }
        let r = match self.rx.recv() {
            Ok(Ok(Some(e))) => return Some(Ok(e)),
            Ok(Ok(None)) => None,
            Ok(Err(e)) => Some(Err(e)),
            Err(_) => {
                if let Some(Err(panic)) = self.reader.take().map(|h| h.join()) {
                    std::panic::resume_unwind(panic);
                }
                Some(Err(perr(
                    &self.path,
                    "reading",
                    "the reader stopped before the end of the file",
                )))
            }
        };
        self.done = true;
        r
    }
}

/// A JSON number (null and non-numbers are None).
pub fn num(v: Option<&Value>) -> Option<f64> {
    v.and_then(Value::as_f64)
}

/// An identity a tool gives a person: an integer, or the first number of a list
/// (AlphaPose writes `idx` as `[3.0]`); negative ids (OpenPose's -1) mean none.
pub fn person_id(v: Option<&Value>) -> Option<i64> {
    let v = match v? {
        Value::Array(a) => a.first()?,
        v => v,
    };
    let f = v.as_f64()?;
    (f >= 0.0 && f.fract() == 0.0 && f < 9e15).then_some(f as i64)
}

/// The `.json` files of a folder of frame files, in natural name order.
///
/// # Errors
/// When the folder cannot be read.
pub fn frame_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| io_err(dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.is_file()
                && p.extension()
                    .is_some_and(|x| x.eq_ignore_ascii_case("json"))
        })
        .collect();
    files.sort_by(|a, b| {
        crate::infer::source::frame::natural_cmp(
            &a.file_name().unwrap_or_default().to_string_lossy(),
            &b.file_name().unwrap_or_default().to_string_lossy(),
        )
    });
    Ok(files)
}

/// A flat list of (x, y, confidence) triples (OpenPose's `pose_keypoints_2d`,
/// COCO's `keypoints`), each checked by [`keypoint`]; null marks a keypoint
/// not detected.
///
/// # Errors
/// When `v` is not such a list or holds a bad value (position `pos` named).
pub fn triples(path: &Path, pos: &str, v: &Value) -> Result<Vec<[f32; 3]>> {
    let a = v
        .as_array()
        .ok_or_else(|| perr(path, pos, "expected an array of numbers"))?;
    if a.len() % 3 != 0 {
        return Err(perr(
            path,
            pos,
            format!(
                "{} numbers is not a whole number of (x, y, confidence) triples",
                a.len()
            ),
        ));
    }
    let mut out = Vec::with_capacity(a.len() / 3);
    for (j, c) in a.chunks(3).enumerate() {
        let mut v = [None; 3];
        for (slot, x) in v.iter_mut().zip(c) {
            *slot = match x {
                Value::Null => None,
                Value::Number(n) => n.as_f64(),
                o => {
                    return Err(perr(
                        path,
                        pos,
                        format!("keypoint {j}: {o} is not a number"),
                    ))
                }
            };
        }
        out.push(keypoint(j, v[0], v[1], v[2]).map_err(|m| perr(path, pos, m))?);
    }
    Ok(out)
}
