//! safetensors files: reading with clear errors (truncated files, wrong
//! dtypes, bad headers) and writing through [`crate::io::atomic`].

use crate::error::{Error, Result};
use std::collections::{BTreeMap, HashMap};
use std::path::Path;

/// A named tensor to be written: its name, its shape and its values.
pub type NamedTensor = (String, Vec<usize>, Vec<f32>);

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
                .map(|c| half::f16::from_bits(u16::from_le_bytes([c[0], c[1]])).to_f32())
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
    crate::io::atomic::write_atomic(path, &bytes)
}
