//! safetensors files: reading with clear errors (truncated files, wrong
//! dtypes, bad headers), and atomic writing (temporary file, then rename), so
//! a crash never leaves a half-written file under the real name.

use crate::error::{Error, Result};
use std::collections::{BTreeMap, HashMap};
use std::path::Path;

/// One tensor read from a file.
#[derive(Clone, Debug)]
pub struct RawTensor {
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

/// The tensors (by name, sorted) and the metadata of a safetensors file.
#[derive(Clone, Debug, Default)]
pub struct TensorFile {
    pub tensors: BTreeMap<String, RawTensor>,
    pub metadata: HashMap<String, String>,
}

fn parse_err(path: &Path, position: impl Into<String>, msg: impl Into<String>) -> Error {
    Error::Parse {
        path: path.to_path_buf(),
        position: position.into(),
        msg: msg.into(),
    }
}

/// Read a safetensors file; F32 tensors are taken as they are, F16/BF16/F64 converted to f32.
///
/// # Errors
/// When the file cannot be read, is truncated or malformed, or holds a tensor of another dtype.
pub fn read(path: &Path) -> Result<TensorFile> {
    let bytes = std::fs::read(path).map_err(|source| Error::Io {
        path: path.to_path_buf(),
        err: source,
    })?;
    parse(path, &bytes)
}

/// Parse safetensors bytes (`path` names the source in errors).
///
/// # Errors
/// As [`read`].
pub fn parse(path: &Path, bytes: &[u8]) -> Result<TensorFile> {
    use safetensors::{Dtype, SafeTensors};
    if bytes.len() < 8 {
        return Err(parse_err(
            path,
            "header",
            format!(
                "file is {} bytes long; a safetensors file starts with an 8-byte header length",
                bytes.len()
            ),
        ));
    }
    let st = SafeTensors::deserialize(bytes).map_err(|e| {
        parse_err(
            path,
            "header",
            format!("not a valid safetensors file ({e}); truncated or corrupt?"),
        )
    })?;
    let (_, meta) =
        SafeTensors::read_metadata(bytes).map_err(|e| parse_err(path, "header", e.to_string()))?;
    let mut out = TensorFile {
        metadata: meta.metadata().clone().unwrap_or_default(),
        ..Default::default()
    };
    for (name, view) in st.tensors() {
        let raw = view.data();
        let data: Vec<f32> = match view.dtype() {
            Dtype::F32 => raw
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect(),
            Dtype::F64 => raw
                .chunks_exact(8)
                .map(|c| f64::from_le_bytes(c.try_into().unwrap()) as f32)
                .collect(),
            Dtype::F16 => raw
                .chunks_exact(2)
                .map(|c| f16_to_f32(u16::from_le_bytes([c[0], c[1]])))
                .collect(),
            Dtype::BF16 => raw
                .chunks_exact(2)
                .map(|c| f32::from_bits((u16::from_le_bytes([c[0], c[1]]) as u32) << 16))
                .collect(),
            other => {
                return Err(parse_err(
                    path,
                    format!("tensor {name}"),
                    format!("dtype {other:?}; expected a float type (F32, F16, BF16, F64)"),
                ))
            }
        };
        if let Some(i) = data.iter().position(|v| !v.is_finite()) {
            return Err(parse_err(
                path,
                format!("tensor {name}, element {i}"),
                format!("value {} is not finite", data[i]),
            ));
        }
        out.tensors.insert(
            name,
            RawTensor {
                shape: view.shape().to_vec(),
                data,
            },
        );
    }
    Ok(out)
}

fn f16_to_f32(h: u16) -> f32 {
    let sign = ((h >> 15) as u32) << 31;
    let exp = ((h >> 10) & 0x1f) as i32;
    let frac = (h & 0x3ff) as u32;
    let bits = if exp == 0 {
        if frac == 0 {
            sign
        } else {
            // subnormal: value = frac * 2^-24
            return f32::from_bits(sign)
                + (if sign != 0 { -1.0 } else { 1.0 }) * frac as f32 * 2f32.powi(-24);
        }
    } else if exp == 31 {
        sign | 0x7f80_0000 | (frac << 13)
    } else {
        sign | (((exp - 15 + 127) as u32) << 23) | (frac << 13)
    };
    f32::from_bits(bits)
}

struct F32View<'a> {
    shape: &'a [usize],
    bytes: &'a [u8],
}

impl safetensors::View for F32View<'_> {
    fn dtype(&self) -> safetensors::Dtype {
        safetensors::Dtype::F32
    }
    fn shape(&self) -> &[usize] {
        self.shape
    }
    fn data(&self) -> std::borrow::Cow<'_, [u8]> {
        std::borrow::Cow::Borrowed(self.bytes)
    }
    fn data_len(&self) -> usize {
        self.bytes.len()
    }
}

/// Write tensors and metadata to `path` atomically (write `path.tmp`, fsync, rename).
///
/// # Errors
/// When writing or renaming fails.
pub fn write(
    path: &Path,
    tensors: &[(String, Vec<usize>, &[f32])],
    metadata: &HashMap<String, String>,
) -> Result<()> {
    let views: Vec<(String, F32View)> = tensors
        .iter()
        .map(|(n, s, d)| {
            (
                n.clone(),
                F32View {
                    shape: s,
                    bytes: bytemuck::cast_slice(d),
                },
            )
        })
        .collect();
    let bytes = safetensors::serialize(views, Some(metadata.clone()))
        .map_err(|e| Error::Invalid(format!("serialising {}: {e}", path.display())))?;
    write_atomic(path, &bytes)
}

/// Write bytes to `path` through a temporary file in the same folder and a rename.
///
/// # Errors
/// When writing or renaming fails.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let mut f = AtomicFile::create(path)?;
    f.write_all(bytes)?;
    f.commit()
}

/// A file written in pieces under a temporary name beside `path` and renamed
/// onto it by [`AtomicFile::commit`]; dropped uncommitted (an error, a panic),
/// the temporary file is removed and `path` is left as it was.
#[derive(Debug)]
pub struct AtomicFile {
    path: std::path::PathBuf,
    tmp: std::path::PathBuf,
    w: Option<std::io::BufWriter<std::fs::File>>,
}

impl AtomicFile {
    /// Start writing `path` (its folder is created).
    ///
    /// # Errors
    /// When the folder or the temporary file cannot be created.
    pub fn create(path: &Path) -> Result<AtomicFile> {
        let io = |source| Error::Io {
            path: path.to_path_buf(),
            err: source,
        };
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(io)?;
        }
        let mut tmp = path.as_os_str().to_owned();
        tmp.push(format!(".tmp{}", std::process::id()));
        let tmp = std::path::PathBuf::from(tmp);
        let f = std::fs::File::create(&tmp).map_err(io)?;
        Ok(AtomicFile {
            path: path.to_path_buf(),
            tmp,
            w: Some(std::io::BufWriter::with_capacity(1 << 16, f)),
        })
    }

    /// Append bytes.
    ///
    /// # Errors
    /// On a write failure.
    pub fn write_all(&mut self, bytes: &[u8]) -> Result<()> {
        use std::io::Write;
        let w = self.w.as_mut().expect("AtomicFile used after commit");
        w.write_all(bytes).map_err(|err| Error::Io {
            path: self.path.clone(),
            err,
        })
    }

    /// Flush, sync and rename onto the final path.
    ///
    /// # Errors
    /// When flushing, syncing or renaming fails (the temporary file is then removed).
    pub fn commit(mut self) -> Result<()> {
        let io = |err| Error::Io {
            path: self.path.clone(),
            err,
        };
        let w = self.w.take().expect("AtomicFile committed twice");
        let f = w.into_inner().map_err(|e| io(e.into_error()))?;
        f.sync_all().map_err(io)?;
        drop(f);
        let r = std::fs::rename(&self.tmp, &self.path).map_err(io);
        if r.is_err() {
            let _ = std::fs::remove_file(&self.tmp);
        }
        r
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if self.w.take().is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}
