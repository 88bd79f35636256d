//! Model configurations and presets, written into weights metadata as
//! string key/values (the convention of the shared MotionBERT fixtures), so a
//! weights file is self-describing.

use crate::error::{Error, Result};
use std::collections::HashMap;

/// How DSTformer's temp_embed [1, maxlen, 1, C] is fitted to T < maxlen frames.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum TemporalEmbedding {
    /// The first T rows (MotionBERT's behaviour).
    Slice,
    /// Linear interpolation of the maxlen rows down to T (PyTorch's
    /// `F.interpolate(mode="linear", align_corners=False)` rule), as the
    /// STA-TFM paper does for 36-frame windows.
    Interpolate,
}

impl TemporalEmbedding {
    fn as_str(self) -> &'static str {
        match self {
            TemporalEmbedding::Slice => "slice",
            TemporalEmbedding::Interpolate => "interpolate",
        }
    }
}

/// MotionBERT's DSTformer.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DstformerConfig {
    pub dim_in: usize,
    pub dim_out: usize,
    pub dim_feat: usize,
    pub dim_rep: usize,
    pub depth: usize,
    pub num_heads: usize,
    pub mlp_ratio: f64,
    pub num_joints: usize,
    pub maxlen: usize,
    pub qkv_bias: bool,
    pub ln_eps: f32,
    pub temporal_embedding: TemporalEmbedding,
}

impl DstformerConfig {
    /// MotionBERT: dim_feat 512, mlp_ratio 2, depth 5, 8 heads, dim_rep 512 (42,466,317 parameters).
    pub fn mb() -> Self {
        DstformerConfig { dim_feat: 512, mlp_ratio: 2.0, ..Self::mb_lite() }
    }
    /// MotionBERT-Lite: dim_feat 256, mlp_ratio 4 (16,001,549 parameters).
    pub fn mb_lite() -> Self {
        DstformerConfig {
            dim_in: 3,
            dim_out: 3,
            dim_feat: 256,
            dim_rep: 512,
            depth: 5,
            num_heads: 8,
            mlp_ratio: 4.0,
            num_joints: 17,
            maxlen: 243,
            qkv_bias: true,
            ln_eps: 1e-6,
            temporal_embedding: TemporalEmbedding::Slice,
        }
    }
    /// A backbone small enough to train on a 2-core CPU.
    pub fn small() -> Self {
        DstformerConfig { dim_feat: 64, dim_rep: 128, depth: 2, num_heads: 4, mlp_ratio: 2.0, maxlen: 243, ..Self::mb_lite() }
    }
    /// For tests.
    pub fn tiny() -> Self {
        DstformerConfig { dim_feat: 16, dim_rep: 24, depth: 1, num_heads: 2, mlp_ratio: 2.0, maxlen: 27, ..Self::mb_lite() }
    }
    /// A preset by name: mb, mb-lite, small, tiny.
    ///
    /// # Errors
    /// For an unknown name.
    pub fn preset(name: &str) -> Result<Self> {
        match name {
            "mb" => Ok(Self::mb()),
            "mb-lite" => Ok(Self::mb_lite()),
            "small" => Ok(Self::small()),
            "tiny" => Ok(Self::tiny()),
            _ => Err(Error::Invalid(format!("unknown dstformer preset {name:?} (mb, mb-lite, small, tiny)"))),
        }
    }
    /// MLP hidden width, int(dim * mlp_ratio) as in MotionBERT.
    pub fn mlp_hidden(&self) -> usize {
        (self.dim_feat as f64 * self.mlp_ratio) as usize
    }

    /// Metadata entries (strings, one per field, plus `arch`).
    pub fn to_metadata(&self) -> HashMap<String, String> {
        let mut m = HashMap::new();
        m.insert("arch".into(), "dstformer".into());
        for (k, v) in [
            ("dim_in", self.dim_in.to_string()),
            ("dim_out", self.dim_out.to_string()),
            ("dim_feat", self.dim_feat.to_string()),
            ("dim_rep", self.dim_rep.to_string()),
            ("depth", self.depth.to_string()),
            ("num_heads", self.num_heads.to_string()),
            ("mlp_ratio", self.mlp_ratio.to_string()),
            ("num_joints", self.num_joints.to_string()),
            ("maxlen", self.maxlen.to_string()),
            ("qkv_bias", self.qkv_bias.to_string()),
            ("ln_eps", self.ln_eps.to_string()),
            ("temporal_embedding", self.temporal_embedding.as_str().to_string()),
        ] {
            m.insert(k.to_string(), v);
        }
        m
    }

    /// Read from metadata; fields a file leaves out take MotionBERT's values
    /// (the shared fixtures carry only the sizes).
    ///
    /// # Errors
    /// On a value that does not parse.
    pub fn from_metadata(m: &HashMap<String, String>, prefix: &str) -> Result<Self> {
        let d = Self::mb_lite();
        let get = |k: &str| m.get(&format!("{prefix}{k}"));
        fn num<T: std::str::FromStr>(k: &str, v: Option<&String>, default: T) -> Result<T> {
            match v {
                None => Ok(default),
                Some(s) => s.trim().parse().map_err(|_| Error::Invalid(format!("weights metadata: {k} = {s:?} is not a number"))),
            }
        }
        let temporal_embedding = match get("temporal_embedding").map(|s| s.as_str()) {
            None | Some("slice") => TemporalEmbedding::Slice,
            Some("interpolate") => TemporalEmbedding::Interpolate,
            Some(o) => return Err(Error::Invalid(format!("weights metadata: temporal_embedding = {o:?} (slice or interpolate)"))),
        };
        let qkv_bias = match get("qkv_bias").map(|s| s.as_str()) {
            None | Some("true") | Some("True") => true,
            Some("false") | Some("False") => false,
            Some(o) => return Err(Error::Invalid(format!("weights metadata: qkv_bias = {o:?}"))),
        };
        Ok(DstformerConfig {
            dim_in: num("dim_in", get("dim_in"), d.dim_in)?,
            dim_out: num("dim_out", get("dim_out"), d.dim_out)?,
            dim_feat: num("dim_feat", get("dim_feat"), d.dim_feat)?,
            dim_rep: num("dim_rep", get("dim_rep"), d.dim_rep)?,
            depth: num("depth", get("depth"), d.depth)?,
            num_heads: num("num_heads", get("num_heads"), d.num_heads)?,
            mlp_ratio: num("mlp_ratio", get("mlp_ratio"), d.mlp_ratio)?,
            num_joints: num("num_joints", get("num_joints"), d.num_joints)?,
            maxlen: num("maxlen", get("maxlen"), d.maxlen)?,
            qkv_bias,
            ln_eps: num("ln_eps", get("ln_eps"), d.ln_eps)?,
            temporal_embedding,
        })
    }
}
