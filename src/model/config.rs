//! Model configurations and presets, written into weights metadata as
//! string key/values (the convention of the shared MotionBERT fixtures), so a
//! weights file is self-describing.

use crate::error::{Error, Result};
use std::collections::HashMap;

/// The sizes a model config may ask for. A config comes from a weights file's
/// metadata, so each size is checked before anything is built: far above
/// every published model (MotionBERT: width 512, depth 5, 243 frames; the
/// paper's STA-TFM: tokens of 1088, 4 views; OpenMPL: depth 12), low enough
/// that no single size makes an allocation absurd. The total is bounded by
/// [`max_params`].
pub mod limits {
    /// Any layer width: dim_feat, dim_rep, bottleneck, token and view widths.
    pub const WIDTH: usize = 16_384;
    /// Input and output channels per joint (3 for every model here).
    pub const CHANNELS: usize = 16;
    /// Blocks of a transformer stack.
    pub const DEPTH: usize = 64;
    /// Joints per pose.
    pub const JOINTS: usize = 256;
    /// View slots.
    pub const VIEWS: usize = 64;
    /// Frames: the temporal embedding's maxlen and a training window.
    pub const FRAMES: usize = 10_000;
    /// MLP hidden width over block width.
    pub const MLP_RATIO: f64 = 64.0;
    /// Default cap on a model's parameter count (10x the paper's 51.6 M
    /// parameters; 2 GB of float32). `STA_TFM_MAX_PARAMS` raises it.
    pub const MAX_PARAMS: u64 = 500_000_000;
}

/// The environment variable that sets the parameter cap (see [`max_params`]).
pub const MAX_PARAMS_ENV: &str = "STA_TFM_MAX_PARAMS";

/// The largest parameter count a model may have: `STA_TFM_MAX_PARAMS` if
/// set, else [`limits::MAX_PARAMS`].
///
/// # Errors
/// When the variable is set but not a positive whole number.
pub fn max_params() -> Result<u64> {
    match std::env::var(MAX_PARAMS_ENV) {
        Err(_) => Ok(limits::MAX_PARAMS),
        Ok(v) => v
            .trim()
            .parse::<u64>()
            .ok()
            .filter(|&n| n > 0)
            .ok_or_else(|| {
                Error::Invalid(format!(
                    "{MAX_PARAMS_ENV}={v:?}: expected a positive whole number of parameters"
                ))
            }),
    }
}

/// Collects what is wrong with a config, to report it all at once.
struct Check {
    arch: &'static str,
    problems: Vec<String>,
}

impl Check {
    fn new(arch: &'static str) -> Check {
        Check {
            arch,
            problems: Vec::new(),
        }
    }
    fn size(&mut self, key: &str, v: usize, lo: usize, hi: usize) {
        if !(lo..=hi).contains(&v) {
            self.problems
                .push(format!("{key} = {v} (expected {lo} to {hi})"));
        }
    }
    fn ratio(&mut self, key: &str, v: f64, width: usize) {
        if !(v.is_finite() && v > 0.0 && v <= limits::MLP_RATIO) {
            let shown = if v.abs() >= 1e6 {
                format!("{v:e}")
            } else {
                format!("{v}")
            };
            self.problems.push(format!(
                "{key} = {shown} (expected a number above 0, at most {})",
                limits::MLP_RATIO
            ));
        } else if (width as f64 * v) < 1.0 {
            self.problems.push(format!(
                "{key} = {v} gives an MLP of no units at width {width}"
            ));
        }
    }
    /// `heads` attention heads over `width` channels (named by the keys).
    fn heads(&mut self, key: &str, heads: usize, width_key: &str, width: usize) {
        if heads == 0 || width == 0 || width % heads != 0 {
            self.problems.push(format!(
                "{key} = {heads} (expected a positive number of heads that divides {width_key} = {width})"
            ));
        }
    }
    fn eps(&mut self, key: &str, v: f32) {
        if !(v.is_finite() && v > 0.0 && v < 1.0) {
            self.problems.push(format!(
                "{key} = {v} (expected a small positive number, e.g. 1e-6)"
            ));
        }
    }
    /// `a * b`, or None with a problem noted when it exceeds `hi`.
    fn product(&mut self, what: &str, a: usize, b: usize, hi: usize) -> Option<usize> {
        match a.checked_mul(b).filter(|&p| p <= hi) {
            Some(p) => Some(p),
            None => {
                self.problems
                    .push(format!("{what} = {a} x {b} (expected at most {hi})"));
                None
            }
        }
    }
    fn finish(self) -> Result<()> {
        if self.problems.is_empty() {
            Ok(())
        } else {
            Err(Error::Invalid(format!(
                "{} config: {}",
                self.arch,
                self.problems.join("; ")
            )))
        }
    }
}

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
        DstformerConfig {
            dim_feat: 512,
            mlp_ratio: 2.0,
            ..Self::mb_lite()
        }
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
        DstformerConfig {
            dim_feat: 64,
            dim_rep: 128,
            depth: 2,
            num_heads: 4,
            mlp_ratio: 2.0,
            maxlen: 243,
            ..Self::mb_lite()
        }
    }
    /// For tests.
    pub fn tiny() -> Self {
        DstformerConfig {
            dim_feat: 16,
            dim_rep: 24,
            depth: 1,
            num_heads: 2,
            mlp_ratio: 2.0,
            maxlen: 243,
            ..Self::mb_lite()
        }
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
            _ => Err(Error::Invalid(format!(
                "unknown dstformer preset {name:?} (mb, mb-lite, small, tiny)"
            ))),
        }
    }
    /// Check every size against [`limits`] (keys named with `prefix`, as in metadata).
    fn check(&self, c: &mut Check, prefix: &str) {
        use limits::*;
        let k = |n: &str| format!("{prefix}{n}");
        c.size(&k("dim_in"), self.dim_in, 1, CHANNELS);
        c.size(&k("dim_out"), self.dim_out, 1, CHANNELS);
        c.size(&k("dim_feat"), self.dim_feat, 1, WIDTH);
        c.size(&k("dim_rep"), self.dim_rep, 1, WIDTH);
        c.size(&k("depth"), self.depth, 1, DEPTH);
        c.heads(
            &k("num_heads"),
            self.num_heads,
            &k("dim_feat"),
            self.dim_feat,
        );
        c.ratio(&k("mlp_ratio"), self.mlp_ratio, self.dim_feat);
        c.size(&k("num_joints"), self.num_joints, 1, JOINTS);
        c.size(&k("maxlen"), self.maxlen, 1, FRAMES);
        c.eps(&k("ln_eps"), self.ln_eps);
    }

    /// Check the sizes against [`limits`] and the heads against the width.
    ///
    /// # Errors
    /// Listing every size out of range.
    pub fn validate(&self) -> Result<()> {
        let mut c = Check::new("dstformer");
        self.check(&mut c, "");
        c.finish()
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
            (
                "temporal_embedding",
                self.temporal_embedding.as_str().to_string(),
            ),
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
                Some(s) => s.trim().parse().map_err(|_| {
                    Error::Invalid(format!("weights metadata: {k} = {s:?} is not a number"))
                }),
            }
        }
        let temporal_embedding = match get("temporal_embedding").map(|s| s.as_str()) {
            None | Some("slice") => TemporalEmbedding::Slice,
            Some("interpolate") => TemporalEmbedding::Interpolate,
            Some(o) => {
                return Err(Error::Invalid(format!(
                    "weights metadata: temporal_embedding = {o:?} (slice or interpolate)"
                )))
            }
        };
        let qkv_bias = match get("qkv_bias").map(|s| s.as_str()) {
            None | Some("true") | Some("True") => true,
            Some("false") | Some("False") => false,
            Some(o) => {
                return Err(Error::Invalid(format!(
                    "weights metadata: qkv_bias = {o:?}"
                )))
            }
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

fn parse_num<T: std::str::FromStr>(m: &HashMap<String, String>, k: &str, default: T) -> Result<T> {
    match m.get(k) {
        None => Ok(default),
        Some(s) => s
            .trim()
            .parse()
            .map_err(|_| Error::Invalid(format!("weights metadata: {k} = {s:?} is not a number"))),
    }
}

fn parse_bool(m: &HashMap<String, String>, k: &str, default: bool) -> Result<bool> {
    match m.get(k).map(|s| s.as_str()) {
        None => Ok(default),
        Some("true") | Some("True") | Some("1") => Ok(true),
        Some("false") | Some("False") | Some("0") => Ok(false),
        Some(o) => Err(Error::Invalid(format!(
            "weights metadata: {k} = {o:?} is not a boolean"
        ))),
    }
}

/// STA-TFM: a DSTformer backbone per view, a bottleneck, the Fusion Pose
/// Transformer over views with mask-aware attention, a mask-aware weighted
/// mean over views and a regression head.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StaTfmConfig {
    pub backbone: DstformerConfig,
    /// View slots V (cameras; fewer may be valid in any frame).
    pub views: usize,
    /// Bottleneck width C_b per joint; fusion tokens have J * C_b channels.
    pub bottleneck: usize,
    pub fusion_depth: usize,
    pub fusion_heads: usize,
    pub fusion_mlp_ratio: f64,
    /// Window length T the model is trained on (inference slides windows of this length).
    pub frames: usize,
    /// Keep the backbone frozen (the paper's default).
    pub freeze_backbone: bool,
    pub ln_eps: f32,
}

impl StaTfmConfig {
    /// The paper's size: MotionBERT-Lite backbone (16.0M, frozen), C_b = 64
    /// (tokens of 17*64 = 1088), 4 fusion blocks, 8 heads, MLP ratio 1.75:
    /// 51,604,373 parameters, 35,602,824 trainable (the paper reports about 51M / 35M).
    pub fn paper() -> Self {
        StaTfmConfig {
            backbone: DstformerConfig {
                temporal_embedding: TemporalEmbedding::Interpolate,
                ..DstformerConfig::mb_lite()
            },
            views: 4,
            bottleneck: 64,
            fusion_depth: 4,
            fusion_heads: 8,
            fusion_mlp_ratio: 1.75,
            frames: 36,
            freeze_backbone: true,
            ln_eps: 1e-6,
        }
    }
    /// Sized to train on a 2-core CPU: the `small` backbone, C_b = 16, 2 fusion blocks.
    pub fn small() -> Self {
        StaTfmConfig {
            backbone: DstformerConfig {
                temporal_embedding: TemporalEmbedding::Interpolate,
                ..DstformerConfig::small()
            },
            bottleneck: 16,
            fusion_depth: 2,
            fusion_heads: 4,
            fusion_mlp_ratio: 2.0,
            ..Self::paper()
        }
    }
    /// For tests.
    pub fn tiny() -> Self {
        StaTfmConfig {
            backbone: DstformerConfig::tiny(),
            bottleneck: 4,
            fusion_depth: 1,
            fusion_heads: 2,
            fusion_mlp_ratio: 2.0,
            frames: 9,
            ..Self::paper()
        }
    }
    /// A preset by name: paper, small, tiny.
    ///
    /// # Errors
    /// For an unknown name.
    pub fn preset(name: &str) -> Result<Self> {
        match name {
            "paper" => Ok(Self::paper()),
            "small" => Ok(Self::small()),
            "tiny" => Ok(Self::tiny()),
            _ => Err(Error::Invalid(format!(
                "unknown sta-tfm preset {name:?} (paper, small, tiny)"
            ))),
        }
    }
    /// Check the sizes against [`limits`] and the heads against the widths.
    ///
    /// # Errors
    /// Listing every size out of range.
    pub fn validate(&self) -> Result<()> {
        use limits::*;
        let mut c = Check::new("sta-tfm");
        self.backbone.check(&mut c, "backbone.");
        c.size("views", self.views, 1, VIEWS);
        c.size("bottleneck", self.bottleneck, 1, WIDTH);
        c.size("fusion_depth", self.fusion_depth, 1, DEPTH);
        let token = c.product(
            "token width backbone.num_joints x bottleneck",
            self.backbone.num_joints,
            self.bottleneck,
            WIDTH,
        );
        if let Some(d) = token {
            c.heads("fusion_heads", self.fusion_heads, "the token width", d);
            c.ratio("fusion_mlp_ratio", self.fusion_mlp_ratio, d);
        }
        c.size("frames", self.frames, 1, FRAMES);
        c.eps("ln_eps", self.ln_eps);
        c.finish()
    }

    /// Fusion token width J * C_b.
    pub fn token_dim(&self) -> usize {
        self.backbone.num_joints * self.bottleneck
    }
    /// Metadata: `arch`, the fusion fields, and the backbone's fields under `backbone.`.
    pub fn to_metadata(&self) -> HashMap<String, String> {
        let mut m: HashMap<String, String> = self
            .backbone
            .to_metadata()
            .into_iter()
            .filter(|(k, _)| k != "arch")
            .map(|(k, v)| (format!("backbone.{k}"), v))
            .collect();
        m.insert("arch".into(), "sta-tfm".into());
        for (k, v) in [
            ("views", self.views.to_string()),
            ("bottleneck", self.bottleneck.to_string()),
            ("fusion_depth", self.fusion_depth.to_string()),
            ("fusion_heads", self.fusion_heads.to_string()),
            ("fusion_mlp_ratio", self.fusion_mlp_ratio.to_string()),
            ("frames", self.frames.to_string()),
            ("freeze_backbone", self.freeze_backbone.to_string()),
            ("ln_eps", self.ln_eps.to_string()),
        ] {
            m.insert(k.into(), v);
        }
        m
    }
    /// Read from metadata (missing fields take the `paper` values).
    ///
    /// # Errors
    /// On a value that does not parse.
    pub fn from_metadata(m: &HashMap<String, String>) -> Result<Self> {
        let d = Self::paper();
        Ok(StaTfmConfig {
            backbone: DstformerConfig::from_metadata(m, "backbone.")?,
            views: parse_num(m, "views", d.views)?,
            bottleneck: parse_num(m, "bottleneck", d.bottleneck)?,
            fusion_depth: parse_num(m, "fusion_depth", d.fusion_depth)?,
            fusion_heads: parse_num(m, "fusion_heads", d.fusion_heads)?,
            fusion_mlp_ratio: parse_num(m, "fusion_mlp_ratio", d.fusion_mlp_ratio)?,
            frames: parse_num(m, "frames", d.frames)?,
            freeze_backbone: parse_bool(m, "freeze_backbone", d.freeze_backbone)?,
            ln_eps: parse_num(m, "ln_eps", d.ln_eps)?,
        })
    }
}

/// MPL (Ghasemzadeh et al. 2024, public code aghasemzadeh/OpenMPL): a
/// single-frame multi-view lifter, in the configuration of OpenMPL's published
/// configs (confidence as third input channel, one spatial transformer per
/// view, learned 3D embedding, Conv1d weighted mean).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MplConfig {
    pub views: usize,
    pub num_joints: usize,
    /// Per-joint width (OpenMPL's embed_dim_ratio); view tokens have J * dim channels.
    pub dim: usize,
    pub depth: usize,
    pub heads: usize,
    pub mlp_ratio: f64,
    /// One spatial transformer per view (OpenMPL's MULTIPLE_SPATIAL_BLOCKS) or one shared.
    pub per_view_spatial: bool,
    /// OpenMPL's forward applies the last block of each transformer twice; kept for fidelity.
    pub repeat_last_block: bool,
    pub ln_eps: f32,
}

impl MplConfig {
    /// OpenMPL's defaults: width 32, depth 12, 8 heads, MLP ratio 2, 4 views.
    pub fn openmpl() -> Self {
        MplConfig {
            views: 4,
            num_joints: 17,
            dim: 32,
            depth: 12,
            heads: 8,
            mlp_ratio: 2.0,
            per_view_spatial: true,
            repeat_last_block: true,
            ln_eps: 1e-6,
        }
    }
    /// Sized for CPU training: 4 blocks instead of 12 (one spatial transformer per view kept).
    pub fn small() -> Self {
        MplConfig {
            depth: 4,
            ..Self::openmpl()
        }
    }
    /// For tests.
    pub fn tiny() -> Self {
        MplConfig {
            dim: 8,
            depth: 1,
            heads: 2,
            ..Self::openmpl()
        }
    }
    /// A preset by name: openmpl (alias default), tiny.
    ///
    /// # Errors
    /// For an unknown name.
    pub fn preset(name: &str) -> Result<Self> {
        match name {
            "openmpl" | "default" => Ok(Self::openmpl()),
            "small" => Ok(Self::small()),
            "tiny" => Ok(Self::tiny()),
            _ => Err(Error::Invalid(format!(
                "unknown mpl preset {name:?} (openmpl, small, tiny)"
            ))),
        }
    }
    /// Check the sizes against [`limits`] and the heads against the widths.
    ///
    /// # Errors
    /// Listing every size out of range.
    pub fn validate(&self) -> Result<()> {
        use limits::*;
        let mut c = Check::new("mpl");
        c.size("views", self.views, 1, VIEWS);
        c.size("num_joints", self.num_joints, 1, JOINTS);
        c.size("dim", self.dim, 1, WIDTH);
        c.size("depth", self.depth, 1, DEPTH);
        let view = c.product(
            "view token width num_joints x dim",
            self.num_joints,
            self.dim,
            WIDTH,
        );
        c.heads("heads", self.heads, "dim", self.dim);
        if let Some(d) = view {
            c.heads("heads", self.heads, "the view token width", d);
        }
        c.ratio("mlp_ratio", self.mlp_ratio, self.dim);
        c.eps("ln_eps", self.ln_eps);
        c.finish()
    }

    /// Metadata entries.
    pub fn to_metadata(&self) -> HashMap<String, String> {
        let mut m = HashMap::new();
        m.insert("arch".into(), "mpl".into());
        for (k, v) in [
            ("views", self.views.to_string()),
            ("num_joints", self.num_joints.to_string()),
            ("dim", self.dim.to_string()),
            ("depth", self.depth.to_string()),
            ("heads", self.heads.to_string()),
            ("mlp_ratio", self.mlp_ratio.to_string()),
            ("per_view_spatial", self.per_view_spatial.to_string()),
            ("repeat_last_block", self.repeat_last_block.to_string()),
            ("ln_eps", self.ln_eps.to_string()),
        ] {
            m.insert(k.into(), v);
        }
        m
    }
    /// Read from metadata (missing fields take OpenMPL's values).
    ///
    /// # Errors
    /// On a value that does not parse.
    pub fn from_metadata(m: &HashMap<String, String>) -> Result<Self> {
        let d = Self::openmpl();
        Ok(MplConfig {
            views: parse_num(m, "views", d.views)?,
            num_joints: parse_num(m, "num_joints", d.num_joints)?,
            dim: parse_num(m, "dim", d.dim)?,
            depth: parse_num(m, "depth", d.depth)?,
            heads: parse_num(m, "heads", d.heads)?,
            mlp_ratio: parse_num(m, "mlp_ratio", d.mlp_ratio)?,
            per_view_spatial: parse_bool(m, "per_view_spatial", d.per_view_spatial)?,
            repeat_last_block: parse_bool(m, "repeat_last_block", d.repeat_last_block)?,
            ln_eps: parse_num(m, "ln_eps", d.ln_eps)?,
        })
    }
}
