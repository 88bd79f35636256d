//! MotionBERT's DSTformer (Zhu et al., "MotionBERT", ICCV 2023), numerically
//! equal to its `lib/model/DSTformer.py` for the same weights (tested against
//! fixtures produced by that code).
//!
//! x: [B, T, J, 3] (x, y, confidence) -> joints_embed -> + pos_embed [1, J, C]
//! -> + temp_embed[:, :T] -> depth x (blocks_st[i] || blocks_ts[i], mixed per
//! frame and joint by softmax(ts_attn[i](cat))) -> norm -> pre_logits.fc + tanh
//! (the representation [B, T, J, dim_rep]) -> head -> [B, T, J, 3].
//! Legend: B batch, T frames, J joints, C = dim_feat.

use crate::autograd::Var;
use crate::data::rig::Window;
use crate::data::skeleton::J;
use crate::error::{Error, Result};
use crate::model::batch::{Batch, Input};
use crate::model::config::{limits, metadata_struct, Check, MetaEnum, MetaValue};
use crate::model::interface::{Kind, Meta, ModelConfig, PoseModel, TrainSetup};
use crate::nn::layers::{join, Attention, AttnAxis, Builder, Fwd, Init, LayerNorm, Linear, Mlp};
use crate::nn::params::{ParamId, ParamStore};
use crate::tensor::{Device, Tensor};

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

/// In metadata: `slice` or `interpolate`, always written.
impl MetaEnum for TemporalEmbedding {
    const NAMES: &'static [(Self, &'static str)] = &[
        (TemporalEmbedding::Slice, "slice"),
        (TemporalEmbedding::Interpolate, "interpolate"),
    ];
    const UNWRITTEN: Option<Self> = None;
}

metadata_struct! {
    /// MotionBERT's DSTformer. In metadata, fields a file leaves out take
    /// MotionBERT-Lite's values (the shared fixtures carry only the sizes).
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
    pub(crate) fn check(&self, c: &mut Check, prefix: &str) {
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
}

/// Which sub-block runs first.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BlockOrder {
    /// Spatial then temporal (`blocks_st`, MotionBERT's stage_st).
    SpatialFirst,
    /// Temporal then spatial (`blocks_ts`, stage_ts).
    TemporalFirst,
}

/// One DSTformer block: pre-norm attention + MLP over joints and over time.
#[derive(Clone, Debug)]
pub struct Block {
    pub order: BlockOrder,
    pub norm1_s: LayerNorm,
    pub attn_s: Attention,
    pub norm2_s: LayerNorm,
    pub mlp_s: Mlp,
    pub norm1_t: LayerNorm,
    pub attn_t: Attention,
    pub norm2_t: LayerNorm,
    pub mlp_t: Mlp,
}

impl Block {
    fn new(b: &mut Builder, p: &str, cfg: &DstformerConfig, order: BlockOrder) -> Result<Block> {
        let (c, h, eps) = (cfg.dim_feat, cfg.num_heads, cfg.ln_eps);
        Ok(Block {
            order,
            norm1_s: LayerNorm::new(b, &join(p, "norm1_s"), c, eps)?,
            norm1_t: LayerNorm::new(b, &join(p, "norm1_t"), c, eps)?,
            attn_s: Attention::new(b, &join(p, "attn_s"), c, h, cfg.qkv_bias, AttnAxis::Joint)?,
            attn_t: Attention::new(b, &join(p, "attn_t"), c, h, cfg.qkv_bias, AttnAxis::Time)?,
            norm2_s: LayerNorm::new(b, &join(p, "norm2_s"), c, eps)?,
            norm2_t: LayerNorm::new(b, &join(p, "norm2_t"), c, eps)?,
            mlp_s: Mlp::new(b, &join(p, "mlp_s"), c, cfg.mlp_hidden())?,
            mlp_t: Mlp::new(b, &join(p, "mlp_t"), c, cfg.mlp_hidden())?,
        })
    }

    fn attn_step(f: &mut Fwd, x: Var, norm: &LayerNorm, attn: &Attention) -> Result<Var> {
        let h = norm.forward(f, x)?;
        let h = attn.forward(f, h, None)?;
        f.tape.add(x, h)
    }

    fn mlp_step(f: &mut Fwd, x: Var, norm: &LayerNorm, mlp: &Mlp) -> Result<Var> {
        let h = norm.forward(f, x)?;
        let h = mlp.forward(f, h)?;
        f.tape.add(x, h)
    }

    /// x: [B, T, J, C] -> [B, T, J, C].
    fn forward(&self, f: &mut Fwd, x: Var) -> Result<Var> {
        let spatial = |f: &mut Fwd, x: Var| -> Result<Var> {
            let x = Self::attn_step(f, x, &self.norm1_s, &self.attn_s)?;
            Self::mlp_step(f, x, &self.norm2_s, &self.mlp_s)
        };
        let temporal = |f: &mut Fwd, x: Var| -> Result<Var> {
            let x = Self::attn_step(f, x, &self.norm1_t, &self.attn_t)?;
            Self::mlp_step(f, x, &self.norm2_t, &self.mlp_t)
        };
        match self.order {
            BlockOrder::SpatialFirst => {
                let x = spatial(f, x)?;
                temporal(f, x)
            }
            BlockOrder::TemporalFirst => {
                let x = temporal(f, x)?;
                spatial(f, x)
            }
        }
    }
}

/// The DSTformer's parameters (ids into a `ParamStore`) and config.
#[derive(Clone, Debug)]
pub struct Dstformer {
    pub cfg: DstformerConfig,
    pub joints_embed: Linear,
    pub pos_embed: ParamId,
    pub temp_embed: ParamId,
    pub blocks_st: Vec<Block>,
    pub blocks_ts: Vec<Block>,
    pub ts_attn: Vec<Linear>,
    pub norm: LayerNorm,
    pub pre_logits: Linear,
    pub head: Linear,
}

/// Outputs of a forward pass.
#[derive(Clone, Copy, Debug)]
pub struct DstformerOut {
    /// rep: [B, T, J, dim_rep] (after tanh)
    pub rep: Var,
    /// out: [B, T, J, dim_out]
    pub out: Var,
}

impl Dstformer {
    /// Register the parameters under `prefix` ("" for a bare DSTformer,
    /// "backbone" inside STA-TFM), with MotionBERT's initialisation.
    ///
    /// # Errors
    /// When a name is taken.
    pub fn new(b: &mut Builder, prefix: &str, cfg: &DstformerConfig) -> Result<Dstformer> {
        let c = cfg.dim_feat;
        let p = |n: &str| join(prefix, n);
        let joints_embed = Linear::new(b, &p("joints_embed"), cfg.dim_in, c, true)?;
        let pos_embed = b.param(
            &p("pos_embed"),
            &[1, cfg.num_joints, c],
            Init::TruncNormal(0.02),
        )?;
        let temp_embed = b.param(
            &p("temp_embed"),
            &[1, cfg.maxlen, 1, c],
            Init::TruncNormal(0.02),
        )?;
        let mut blocks_st = Vec::new();
        let mut blocks_ts = Vec::new();
        let mut ts_attn = Vec::new();
        for i in 0..cfg.depth {
            blocks_st.push(Block::new(
                b,
                &p(&format!("blocks_st.{i}")),
                cfg,
                BlockOrder::SpatialFirst,
            )?);
            blocks_ts.push(Block::new(
                b,
                &p(&format!("blocks_ts.{i}")),
                cfg,
                BlockOrder::TemporalFirst,
            )?);
        }
        for i in 0..cfg.depth {
            // MotionBERT fills ts_attn weights with 0 and biases with 0.5 (equal mixing at start).
            let w = b.param(&p(&format!("ts_attn.{i}.weight")), &[2, 2 * c], Init::Zeros)?;
            let bias = b.param(&p(&format!("ts_attn.{i}.bias")), &[2], Init::Constant(0.5))?;
            ts_attn.push(Linear {
                weight: w,
                bias: Some(bias),
            });
        }
        let norm = LayerNorm::new(b, &p("norm"), c, cfg.ln_eps)?;
        let pre_logits = Linear::new(b, &p("pre_logits.fc"), c, cfg.dim_rep, true)?;
        let head = Linear::new(b, &p("head"), cfg.dim_rep, cfg.dim_out, true)?;
        Ok(Dstformer {
            cfg: cfg.clone(),
            joints_embed,
            pos_embed,
            temp_embed,
            blocks_st,
            blocks_ts,
            ts_attn,
            norm,
            pre_logits,
            head,
        })
    }

    /// Run on x: [B, T, J, dim_in].
    ///
    /// # Errors
    /// On a wrong input shape or T > maxlen.
    pub fn forward(&self, f: &mut Fwd, x: Var) -> Result<DstformerOut> {
        let rep = self.representation(f, x)?;
        let out = self.head.forward(f, rep)?;
        Ok(DstformerOut { rep, out })
    }

    /// The representation only: x: [B, T, J, dim_in] -> [B, T, J, dim_rep].
    ///
    /// # Errors
    /// On a wrong input shape or T > maxlen.
    pub fn representation(&self, f: &mut Fwd, x: Var) -> Result<Var> {
        let cfg = &self.cfg;
        let s = f.tape.value(x).shape().to_vec();
        if s.len() != 4 || s[2] != cfg.num_joints || s[3] != cfg.dim_in {
            return Err(Error::shape(
                "dstformer",
                format!(
                    "input must be [B, T, {}, {}], got {s:?}",
                    cfg.num_joints, cfg.dim_in
                ),
            ));
        }
        let t = s[1];
        if t > cfg.maxlen || t == 0 {
            return Err(Error::shape(
                "dstformer",
                format!("T = {t} frames; this model takes 1..={}", cfg.maxlen),
            ));
        }
        let mut h = self.joints_embed.forward(f, x)?; // [B, T, J, C]
        let pos = f.p(self.pos_embed);
        h = f.tape.add(h, pos)?;
        let temp = self.temporal_embedding(f, t)?; // [1, T, 1, C]
        h = f.tape.add(h, temp)?;
        for i in 0..cfg.depth {
            let x_st = self.blocks_st[i].forward(f, h)?;
            let x_ts = self.blocks_ts[i].forward(f, h)?;
            let both = f.tape.concat(&[x_st, x_ts], 3)?;
            let logits = self.ts_attn[i].forward(f, both)?; // [B, T, J, 2]
            h = f.tape.mix2(logits, x_st, x_ts)?;
        }
        h = self.norm.forward(f, h)?;
        let r = self.pre_logits.forward(f, h)?;
        f.tape.tanh(r)
    }

    fn temporal_embedding(&self, f: &mut Fwd, t: usize) -> Result<Var> {
        let te = f.p(self.temp_embed);
        let (maxlen, c) = (self.cfg.maxlen, self.cfg.dim_feat);
        match self.cfg.temporal_embedding {
            TemporalEmbedding::Slice => f.tape.slice(te, 1, 0, t),
            TemporalEmbedding::Interpolate => {
                let dev = f.tape.value(te).device();
                let w = Tensor::from_vec(&dev, &[t, maxlen], interpolation_matrix(maxlen, t))?;
                let w = f.tape.leaf(w, false);
                let flat = f.tape.reshape(te, &[maxlen, c])?;
                let r = f.tape.matmul(w, flat, None, false, false)?;
                f.tape.reshape(r, &[1, t, 1, c])
            }
        }
    }
}

impl ModelConfig for DstformerConfig {
    const ARCH: &'static str = "dstformer";
    const PRESETS: &'static [&'static str] = &["mb-lite", "mb", "small", "tiny"];

    fn preset(name: &str) -> Result<Self> {
        DstformerConfig::preset(name)
    }
    fn from_metadata(m: &Meta) -> Result<Self> {
        Self::read(m, "", Self::mb_lite())
    }
    fn validate(&self) -> Result<()> {
        DstformerConfig::validate(self)
    }
    fn build(&self, b: &mut Builder) -> Result<Box<dyn PoseModel>> {
        Ok(Box::new(Dstformer::new(b, "", self)?))
    }
}

impl PoseModel for Dstformer {
    fn arch(&self) -> &'static str {
        DstformerConfig::ARCH
    }
    fn metadata(&self) -> Meta {
        self.cfg.to_metadata()
    }
    fn kind(&self) -> Kind {
        Kind::Monocular
    }
    /// Pretrained on the dataset's windows, the temporal embedding is
    /// interpolated to them (as STA-TFM uses its backbone); a model given by
    /// file keeps its own rule.
    fn prepare_training(&mut self, _store: &mut ParamStore, setup: &TrainSetup) -> Result<()> {
        if setup.fresh {
            self.cfg.temporal_embedding = TemporalEmbedding::Interpolate;
        }
        Ok(())
    }
    fn batch(&self, ws: &[&Window], views: usize, frames: usize) -> Batch {
        Batch::views_as_rows(ws, views, frames)
    }
    fn predict(&self, f: &mut Fwd, input: &Input, dev: &Device) -> Result<Var> {
        let x = Tensor::from_vec(
            dev,
            &[input.n * input.views, input.frames, J, 3],
            input.x.clone(),
        )?;
        let x = f.tape.leaf(x, false);
        Ok(self.forward(f, x)?.out)
    }
    fn forward_outputs(
        &self,
        f: &mut Fwd,
        x: Var,
        _mask: Option<&[f32]>,
    ) -> Result<Vec<(&'static str, Var)>> {
        let o = self.forward(f, x)?;
        Ok(vec![("rep", o.rep), ("out", o.out)])
    }
    fn raw_layout(&self) -> &'static str {
        "input [B, T, 17, 3] -> rep [B, T, 17, dim_rep], out [B, T, 17, 3]"
    }
}

/// Rows of the [out, inp] matrix of linear interpolation with PyTorch's
/// `align_corners=False` rule: source position (i + 0.5) * inp / out - 0.5,
/// clamped at 0, blending the two nearest rows.
pub fn interpolation_matrix(inp: usize, out: usize) -> Vec<f32> {
    let mut w = vec![0.0f32; out * inp];
    let scale = inp as f64 / out as f64;
    for i in 0..out {
        let src = ((i as f64 + 0.5) * scale - 0.5).max(0.0);
        let i0 = (src.floor() as usize).min(inp - 1);
        let i1 = (i0 + 1).min(inp - 1);
        let frac = (src - i0 as f64) as f32;
        w[i * inp + i0] += 1.0 - frac;
        w[i * inp + i1] += frac;
    }
    w
}
