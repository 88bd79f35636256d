//! STA-TFM (Kamel et al., "Spatio-Temporal Aggregation Across Views
//! TransForMer for Pose Estimation"): multi-view 2D keypoint sequences to a
//! root-relative 3D pose sequence without camera calibration.
//!
//! x: [B, V, T, J, 3] with mask [B, V, T]
//! 1. the shared DSTformer backbone on every view: [B*V, T, J, R] (frozen by default)
//! 2. bottleneck Linear(R -> C_b) per joint
//! 3. tokens [B, T, V, J*C_b] + a learned embedding per view slot (none with
//!    `view_slots: shared`, which has no per-slot parameters at all)
//! 4. Fusion Pose Transformer: pre-norm blocks attending over views; invalid
//!    views are masked keys, so they never contribute
//! 5. LayerNorm, then the mask-aware weighted mean over views
//! 6. [B, T, J, C_b] -> head (fc1, GELU, fc2) -> [B, T, J, 3]
//!
//! Legend: B batch, V views, T frames, J joints, R dim_rep, C_b bottleneck.

use crate::autograd::{Tape, Var};
use crate::data::skeleton::J;
use crate::error::{Error, Result};
use crate::model::batch::Input;
use crate::model::config::{limits, metadata_struct, Check, MetaEnum, MetaValue};
use crate::model::dstformer::{Dstformer, DstformerConfig, TemporalEmbedding};
use crate::model::fusion::{MaskedViewMean, ViewSlots};
use crate::model::interface::{FrozenBackbone, Kind, Meta, ModelConfig, PoseModel, TrainSetup};
use crate::nn::layers::{AttnAxis, Builder, Fwd, Init, LayerNorm, Linear, Mlp, TransformerBlock};
use crate::nn::params::{ParamId, ParamStore};
use crate::ops::copy;
use crate::tensor::{Device, Tensor};

metadata_struct! {
    /// STA-TFM: a DSTformer backbone per view, a bottleneck, the Fusion Pose
    /// Transformer over views with mask-aware attention, a mask-aware weighted
    /// mean over views and a regression head. In metadata, fields a file
    /// leaves out take the `paper` values, the backbone's (under `backbone.`)
    /// MotionBERT-Lite's.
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
        /// `per-slot` (a view embedding and a mean log-weight per slot; written as
        /// no entry, as in every file from before it) or `shared` (neither: permutation-equivariant
        /// over views, for a yaw-free target).
        #[serde(default)]
        pub view_slots: ViewSlots,
        /// `as-given` (the 2D confidences as the detector gives them; written as no
        /// entry, as in every file from before it) or `visible` (every keypoint with a
        /// confidence above 0 enters with 1: only seen or missing reaches the model).
        #[serde(default)]
        pub input_confidence: InputConfidence,
        /// `off` (the fusion reads the backbone's representation only, the paper's;
        /// written as no entry) or `linear` (a linear map of each view's normalised 2D
        /// keypoint, x, y and confidence, added to the bottleneck's output per joint, so
        /// the fusion sees the geometry the frozen backbone may not carry).
        #[serde(default)]
        pub skip_2d: Skip2d,
    }
}

/// What the fusion reads beside the backbone's representation.
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    Eq,
    serde::Serialize,
    serde::Deserialize,
    clap::ValueEnum,
)]
#[serde(rename_all = "kebab-case")]
pub enum Skip2d {
    /// Nothing: tokens are the bottleneck of the representation (the paper's; every
    /// checkpoint from before this option).
    #[default]
    Off,
    /// `skip_2d` Linear(3 -> C_b) of each joint's 2D input added to its bottleneck output.
    Linear,
}

/// Metadata key of [`Skip2d`] (absent: `off`).
pub const SKIP_2D_KEY: &str = "skip_2d";

/// In metadata: `linear`, or nothing for `off`.
impl MetaEnum for Skip2d {
    const NAMES: &'static [(Self, &'static str)] =
        &[(Skip2d::Off, "off"), (Skip2d::Linear, "linear")];
    const UNWRITTEN: Option<Self> = Some(Skip2d::Off);
}

/// What the model reads from the 2D confidence channel.
#[derive(
    Clone,
    Copy,
    Debug,
    Default,
    PartialEq,
    Eq,
    serde::Serialize,
    serde::Deserialize,
    clap::ValueEnum,
)]
#[serde(rename_all = "kebab-case")]
pub enum InputConfidence {
    /// The confidence as given (the paper's; every checkpoint from before this option).
    #[default]
    AsGiven,
    /// Only whether a keypoint was seen: a confidence above 0 enters as 1, 0 stays 0.
    /// Detectors' confidences are on scales of their own (OpenPose's mostly 0.4-0.7,
    /// others near 1) and track their errors more weakly than a rig's can, so a model
    /// that reads them learns a relation real detectors do not share.
    Visible,
}

/// Metadata key of [`InputConfidence`] (absent: `as-given`).
pub const INPUT_CONFIDENCE_KEY: &str = "input_confidence";

impl InputConfidence {
    /// The model's input from `x` ([..., 3] keypoints: x, y, confidence).
    pub fn apply(self, x: &[f32]) -> Vec<f32> {
        let mut v = x.to_vec();
        if self == InputConfidence::Visible {
            for c in v.iter_mut().skip(2).step_by(3) {
                *c = if *c > 0.0 { 1.0 } else { 0.0 };
            }
        }
        v
    }
}

/// In metadata: `visible`, or nothing for `as-given`, so such a model's file holds
/// exactly the entries every file from before the option does.
impl MetaEnum for InputConfidence {
    const NAMES: &'static [(Self, &'static str)] = &[
        (InputConfidence::AsGiven, "as-given"),
        (InputConfidence::Visible, "visible"),
    ];
    const UNWRITTEN: Option<Self> = Some(InputConfidence::AsGiven);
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
            view_slots: ViewSlots::PerSlot,
            input_confidence: InputConfidence::AsGiven,
            skip_2d: Skip2d::Off,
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
    /// `small`'s backbone under a wider and deeper fusion: C_b = 32 (tokens of
    /// 17 x 32 = 544), 4 fusion blocks, 8 heads. For a frozen backbone whose
    /// output is cached, the fusion is what a training step costs: twice the
    /// width and twice the depth make about 8x `small`'s fusion arithmetic.
    pub fn medium() -> Self {
        StaTfmConfig {
            bottleneck: 32,
            fusion_depth: 4,
            fusion_heads: 8,
            ..Self::small()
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
    /// A preset by name: paper, small, medium, tiny.
    ///
    /// # Errors
    /// For an unknown name.
    pub fn preset(name: &str) -> Result<Self> {
        match name {
            "paper" => Ok(Self::paper()),
            "small" => Ok(Self::small()),
            "medium" => Ok(Self::medium()),
            "tiny" => Ok(Self::tiny()),
            _ => Err(Error::Invalid(format!(
                "unknown sta-tfm preset {name:?} (paper, small, medium, tiny)"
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
}

/// Prefix of the backbone's parameters inside STA-TFM.
pub const BACKBONE: &str = "backbone";

/// Tokens (sequences x frames x joints) per chunk of a frozen backbone's
/// forward: one `paper` instance, 4 views x 36 frames x 17 joints. Enough
/// rows for every op to split over the threads, few enough that a chunk's
/// activations (about 1 GB for MotionBERT-Lite) stay in the CPU buffer pool.
pub const BACKBONE_CHUNK_TOKENS: usize = 4 * 36 * 17;

/// The STA-TFM parameters and config.
#[derive(Clone, Debug)]
pub struct StaTfm {
    pub cfg: StaTfmConfig,
    pub backbone: Dstformer,
    pub bottleneck: Linear,
    /// [V, D]; none with `view_slots: shared`.
    pub view_embed: Option<ParamId>,
    /// Linear(3 -> C_b) of the 2D input per joint (`skip_2d: linear`).
    pub skip_2d: Option<Linear>,
    pub blocks: Vec<TransformerBlock>,
    pub norm: LayerNorm,
    pub weighted_mean: MaskedViewMean,
    pub head: Mlp,
}

impl StaTfm {
    /// Register every parameter; the backbone is frozen when the config says so.
    ///
    /// # Errors
    /// When a name is taken or the config is inconsistent.
    pub fn new(b: &mut Builder, cfg: &StaTfmConfig) -> Result<StaTfm> {
        let d = cfg.token_dim();
        if cfg.fusion_heads == 0 || d % cfg.fusion_heads != 0 {
            return Err(Error::Invalid(format!(
                "sta-tfm: token width {d} (17 x {}) is not divisible by {} heads",
                cfg.bottleneck, cfg.fusion_heads
            )));
        }
        let backbone = Dstformer::new(b, BACKBONE, &cfg.backbone)?;
        let bottleneck = Linear::new(b, "bottleneck", cfg.backbone.dim_rep, cfg.bottleneck, true)?;
        let skip_2d = match cfg.skip_2d {
            Skip2d::Off => None,
            Skip2d::Linear => Some(Linear::new(b, "skip_2d", 3, cfg.bottleneck, true)?),
        };
        let view_embed = match cfg.view_slots {
            ViewSlots::PerSlot => {
                Some(b.param("view_embed", &[cfg.views, d], Init::TruncNormal(0.02))?)
            }
            ViewSlots::Shared => None,
        };
        let hidden = (d as f64 * cfg.fusion_mlp_ratio) as usize;
        let blocks = (0..cfg.fusion_depth)
            .map(|i| {
                TransformerBlock::new(
                    b,
                    &format!("fusion.{i}"),
                    d,
                    cfg.fusion_heads,
                    hidden,
                    cfg.ln_eps,
                    AttnAxis::View,
                )
            })
            .collect::<Result<Vec<_>>>()?;
        let norm = LayerNorm::new(b, "norm", d, cfg.ln_eps)?;
        let weighted_mean = MaskedViewMean::new(b, "weighted_mean", cfg.views, cfg.view_slots)?;
        let head = Mlp {
            fc1: Linear::new(b, "head.fc1", cfg.bottleneck, cfg.bottleneck, true)?,
            fc2: Linear::new(b, "head.fc2", cfg.bottleneck, 3, true)?,
        };
        let m = StaTfm {
            cfg: cfg.clone(),
            backbone,
            bottleneck,
            view_embed,
            skip_2d,
            blocks,
            norm,
            weighted_mean,
            head,
        };
        m.apply_freezing(b.store);
        Ok(m)
    }

    /// Set requires_grad of the backbone from `cfg.freeze_backbone`.
    pub fn apply_freezing(&self, store: &mut ParamStore) {
        store.set_requires_grad(&format!("{BACKBONE}."), !self.cfg.freeze_backbone);
    }

    /// x: [B, V, T, J, 3], mask: [B, V, T] host values (1 valid, 0 missing,
    /// dropped or flickered) -> [B, T, J, 3].
    ///
    /// # Errors
    /// On shape mismatch.
    pub fn forward(&self, f: &mut Fwd, x: Var, mask: &[f32]) -> Result<Var> {
        let s = f.tape.value(x).shape().to_vec();
        let j = self.cfg.backbone.num_joints;
        if s.len() != 5 || s[1] != self.cfg.views || s[3] != j || s[4] != 3 {
            return Err(Error::shape(
                "sta-tfm",
                format!(
                    "input must be [B, {}, T, {j}, 3], got {s:?}",
                    self.cfg.views
                ),
            ));
        }
        let (b, v, t) = (s[0], s[1], s[2]);
        if mask.len() != b * v * t {
            return Err(Error::shape(
                "sta-tfm",
                format!(
                    "mask needs B*V*T = {} values, got {}",
                    b * v * t,
                    mask.len()
                ),
            ));
        }
        // 1. backbone per view.
        let xv = f.tape.reshape(x, &[b * v, t, j, 3])?;
        let rep = self.backbone_representation(f, xv)?; // [B*V, T, J, R]
        self.fuse(f, rep, Some(xv), mask, b)
    }

    /// The backbone on every sequence: x: [N, T, J, 3] -> [N, T, J, R].
    ///
    /// A frozen backbone on an input that needs no gradient runs in chunks of
    /// about [`BACKBONE_CHUNK_TOKENS`] tokens, each on a scratch tape that is
    /// dropped after its chunk, and only the representation goes on `f`'s
    /// tape (as a leaf: no gradient flows there anyway). Recorded whole, the
    /// graph keeps every layer's activations until the forward ends: 16 GB
    /// for the `paper` model at B = 16, fresh pages that the kernel had to
    /// zero (a quarter of the CPU time in `perf`); chunk by chunk the same
    /// buffers come back from the CPU pool. Every op of the backbone works
    /// per sequence, so the chunks compute what the whole batch would.
    fn backbone_representation(&self, f: &mut Fwd, x: Var) -> Result<Var> {
        let s = f.tape.value(x).shape().to_vec();
        let per_seq = s.iter().skip(1).take(2).product::<usize>().max(1);
        let chunk = (BACKBONE_CHUNK_TOKENS / per_seq).max(1);
        let n = s.first().copied().unwrap_or(0);
        if !self.cfg.freeze_backbone || f.tape.requires_grad(x) || n <= chunk {
            return self.backbone.representation(f, x);
        }
        let xs = f.tape.value(x).clone();
        let mut parts = Vec::with_capacity(n.div_ceil(chunk));
        for s0 in (0..n).step_by(chunk) {
            let mut scratch = Tape::new();
            let mut g = f.rebind(&mut scratch);
            let piece = copy::slice(&xs, 0, s0, chunk.min(n - s0))?;
            let piece = g.tape.leaf(piece, false);
            let r = self.backbone.representation(&mut g, piece)?;
            if g.tape.requires_grad(r) {
                // The store trains a backbone parameter although the config
                // says frozen: record the whole graph so its gradient flows.
                return self.backbone.representation(f, x);
            }
            parts.push(g.tape.value(r).clone());
        }
        let parts: Vec<&Tensor> = parts.iter().collect();
        let rep = copy::concat(&parts, 0)?;
        Ok(f.tape.leaf(rep, false))
    }

    /// Stages 2-6 from the backbone's representation rep: [B*V, T, J, R]
    /// (what `forward` computes first; a frozen backbone's output can be
    /// computed once and cached), mask: [B, V, T] -> [B, T, J, 3].
    ///
    /// # Errors
    /// On shape mismatch.
    pub fn forward_from_rep(&self, f: &mut Fwd, rep: Var, mask: &[f32], b: usize) -> Result<Var> {
        self.fuse(f, rep, None, mask, b)
    }

    /// [`Self::forward_from_rep`] with the 2D input x2d: [B*V, T, J, 3] beside the
    /// representation, which a model with `skip_2d` needs.
    ///
    /// # Errors
    /// On shape mismatch, and for a `skip_2d` model without x2d.
    pub fn fuse(
        &self,
        f: &mut Fwd,
        rep: Var,
        x2d: Option<Var>,
        mask: &[f32],
        b: usize,
    ) -> Result<Var> {
        let s = f.tape.value(rep).shape().to_vec();
        let (j, v, r) = (
            self.cfg.backbone.num_joints,
            self.cfg.views,
            self.cfg.backbone.dim_rep,
        );
        if s.len() != 4 || b == 0 || s[0] != b * v || s[2] != j || s[3] != r {
            return Err(Error::shape(
                "sta-tfm",
                format!("representation must be [B*{v}, T, {j}, {r}] with B = {b}, got {s:?}"),
            ));
        }
        let t = s[1];
        if mask.len() != b * v * t {
            return Err(Error::shape(
                "sta-tfm",
                format!(
                    "mask needs B*V*T = {} values, got {}",
                    b * v * t,
                    mask.len()
                ),
            ));
        }
        let dev = f.tape.value(rep).device();
        let cb = self.cfg.bottleneck;
        let d = j * cb;
        // 2. bottleneck.
        let mut z = self.bottleneck.forward(f, rep)?; // [B*V, T, J, C_b]
        if let Some(skip) = &self.skip_2d {
            let x = x2d.ok_or_else(|| {
                Error::Invalid(
                    "sta-tfm: a model with skip_2d reads the 2D input beside the representation; none was given".into(),
                )
            })?;
            let xs = f.tape.value(x).shape().to_vec();
            if xs != [s[0], s[1], j, 3] {
                return Err(Error::shape(
                    "sta-tfm",
                    format!("2D input must be [{}, {}, {j}, 3], got {xs:?}", s[0], s[1]),
                ));
            }
            let k = skip.forward(f, x)?; // [B*V, T, J, C_b]
            z = f.tape.add(z, k)?;
        }
        // 3. tokens [B, T, V, J*C_b] + view embedding.
        let z = f.tape.reshape(z, &[b, v, t, d])?;
        let z = f.tape.permute(z, &[0, 2, 1, 3])?;
        let mut h = match self.view_embed {
            Some(ve) => {
                let ve = f.p(ve);
                f.tape.add(z, ve)?
            }
            None => z,
        };
        // 4. fusion over views with the validity mask as key mask, token order [B, T, V].
        let mask_btv = permute_mask(mask, b, v, t);
        let mask_t = Tensor::from_vec(&dev, &[b * t * v], mask_btv.clone())?;
        for blk in &self.blocks {
            h = blk.forward(f, h, Some(&mask_t))?;
        }
        // 5. norm, weighted mean over valid views.
        h = self.norm.forward(f, h)?;
        let h = f.tape.reshape(h, &[b * t, v, d])?;
        let mask_rv = Tensor::from_vec(&dev, &[b * t, v], mask_btv)?;
        let h = self.weighted_mean.forward(f, h, &mask_rv)?; // [B*T, D]
                                                             // 6. head.
        let h = f.tape.reshape(h, &[b, t, j, cb])?;
        self.head.forward(f, h)
    }
}

impl ModelConfig for StaTfmConfig {
    const ARCH: &'static str = "sta-tfm";
    const PRESETS: &'static [&'static str] = &["paper", "small", "medium", "tiny"];
    const SHIPPED: Option<&'static str> = Some("sta-tfm-small.safetensors");

    fn preset(name: &str) -> Result<Self> {
        StaTfmConfig::preset(name)
    }
    fn from_metadata(m: &Meta) -> Result<Self> {
        // The backbone's missing fields take MotionBERT-Lite's, as in a backbone's own file.
        let defaults = StaTfmConfig {
            backbone: DstformerConfig::mb_lite(),
            ..Self::paper()
        };
        Self::read(m, "", defaults)
    }
    fn validate(&self) -> Result<()> {
        StaTfmConfig::validate(self)
    }
    fn build(&self, b: &mut Builder) -> Result<Box<dyn PoseModel>> {
        Ok(Box::new(StaTfm::new(b, self)?))
    }
}

impl PoseModel for StaTfm {
    fn arch(&self) -> &'static str {
        StaTfmConfig::ARCH
    }
    fn metadata(&self) -> Meta {
        self.cfg.to_metadata()
    }
    fn kind(&self) -> Kind {
        Kind::MultiViewWindow {
            views: self.cfg.views,
            frames: self.cfg.frames,
        }
    }
    fn apply_freezing(&self, store: &mut ParamStore) {
        StaTfm::apply_freezing(self, store);
    }
    /// Trained on the dataset's window length; the backbone frozen unless fine-tuned.
    fn prepare_training(&mut self, store: &mut ParamStore, setup: &TrainSetup) -> Result<()> {
        self.cfg.frames = setup.frames;
        self.cfg.freeze_backbone = !setup.finetune_backbone;
        StaTfm::apply_freezing(self, store);
        Ok(())
    }
    /// The backbone file fixes the backbone config: rebuilt with it (the
    /// same seed), then its weights copied in. The file is a DSTformer's, or
    /// an STA-TFM model's, whose backbone is taken (the rest of it is not used).
    fn with_backbone(
        &self,
        backbone: &dyn PoseModel,
        backbone_store: &ParamStore,
        device: &Device,
        seed: u64,
    ) -> Result<Option<(Box<dyn PoseModel>, ParamStore)>> {
        let any = crate::model::interface::AsAny::as_any(backbone);
        // The backbone's config, and the prefix of its tensors in that file.
        let (backbone_cfg, prefix) = if let Some(d) = any.downcast_ref::<Dstformer>() {
            (d.cfg.clone(), String::new())
        } else if let Some(m) = any.downcast_ref::<StaTfm>() {
            (m.cfg.backbone.clone(), format!("{BACKBONE}."))
        } else {
            return Err(Error::Invalid(format!(
                "--backbone must be a dstformer weights file or an sta-tfm model (its backbone is taken), this is {}",
                backbone.arch()
            )));
        };
        let mut cfg = self.cfg.clone();
        cfg.backbone = backbone_cfg;
        let mut store = ParamStore::new();
        let model = StaTfm::new(&mut Builder::new(&mut store, device, seed), &cfg)?;
        for (_, p) in backbone_store.iter() {
            let Some(name) = p.name.strip_prefix(prefix.as_str()) else {
                continue;
            };
            let id = store.id(&format!("{BACKBONE}.{name}")).ok_or_else(|| {
                Error::Invalid(format!(
                    "backbone tensor {} has no place in sta-tfm",
                    p.name
                ))
            })?;
            store.get_mut(id).value = p.value.clone();
        }
        Ok(Some((Box::new(model), store)))
    }
    fn predict(&self, f: &mut Fwd, input: &Input, dev: &Device) -> Result<Var> {
        let x = f.tape.leaf(
            Tensor::from_vec(
                dev,
                &input.shape(),
                self.cfg.input_confidence.apply(&input.x),
            )?,
            false,
        );
        self.forward(f, x, &input.mask)
    }
    fn forward_outputs(
        &self,
        f: &mut Fwd,
        x: Var,
        mask: Option<&[f32]>,
    ) -> Result<Vec<(&'static str, Var)>> {
        let s = f.tape.value(x).shape().to_vec();
        let ones;
        let mask = match mask {
            Some(m) => m,
            None => {
                ones = vec![1.0; if s.len() == 5 { s[0] * s[1] * s[2] } else { 0 }];
                &ones
            }
        };
        let x = match self.cfg.input_confidence {
            InputConfidence::AsGiven => x,
            c => {
                let v = f.tape.value(x);
                let t = Tensor::from_vec(&v.device(), &s, c.apply(&v.to_vec()?))?;
                f.tape.leaf(t, false)
            }
        };
        Ok(vec![("pose3d", self.forward(f, x, mask)?)])
    }
    fn raw_layout(&self) -> &'static str {
        "input [B, V, T, 17, 3] with optional mask [B, V, T] -> pose3d [B, T, 17, 3]"
    }
    fn frozen_backbone(&self) -> Option<&dyn FrozenBackbone> {
        self.cfg
            .freeze_backbone
            .then_some(self as &dyn FrozenBackbone)
    }
}

impl FrozenBackbone for StaTfm {
    fn rep_len(&self, views: usize, frames: usize) -> usize {
        views * frames * J * self.cfg.backbone.dim_rep
    }
    fn representation(&self, f: &mut Fwd, input: &Input, dev: &Device) -> Result<Var> {
        let x = f.tape.leaf(
            Tensor::from_vec(
                dev,
                &[input.n * input.views, input.frames, J, 3],
                self.cfg.input_confidence.apply(&input.x),
            )?,
            false,
        );
        self.backbone_representation(f, x)
    }
    fn predict_from_rep(
        &self,
        f: &mut Fwd,
        rep: Vec<f32>,
        input: &Input,
        dev: &Device,
    ) -> Result<Var> {
        let (n, v, t) = (input.n, input.views, input.frames);
        let r = f.tape.leaf(
            Tensor::from_vec(dev, &[n * v, t, J, self.cfg.backbone.dim_rep], rep)?,
            false,
        );
        let x = match self.cfg.skip_2d {
            Skip2d::Off => None,
            Skip2d::Linear => Some(f.tape.leaf(
                Tensor::from_vec(
                    dev,
                    &[n * v, t, J, 3],
                    self.cfg.input_confidence.apply(&input.x),
                )?,
                false,
            )),
        };
        self.fuse(f, r, x, &input.mask, n)
    }
}

/// [B, V, T] -> [B, T, V].
pub fn permute_mask(mask: &[f32], b: usize, v: usize, t: usize) -> Vec<f32> {
    let mut out = vec![0.0; b * v * t];
    for bi in 0..b {
        for vi in 0..v {
            for ti in 0..t {
                out[(bi * t + ti) * v + vi] = mask[(bi * v + vi) * t + ti];
            }
        }
    }
    out
}
