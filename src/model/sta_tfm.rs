//! STA-TFM (Kamel et al., "Spatio-Temporal Aggregation Across Views
//! TransForMer for Pose Estimation"): multi-view 2D keypoint sequences to a
//! root-relative 3D pose sequence without camera calibration.
//!
//! x: [B, V, T, J, 3] with mask [B, V, T]
//! 1. the shared DSTformer backbone on every view: [B*V, T, J, R] (frozen by default)
//! 2. bottleneck Linear(R -> C_b) per joint
//! 3. tokens [B, T, V, J*C_b] + a learned embedding per view slot
//! 4. Fusion Pose Transformer: pre-norm blocks attending over views; invalid
//!    views are masked keys, so they never contribute
//! 5. LayerNorm, then the mask-aware weighted mean over views
//! 6. [B, T, J, C_b] -> head (fc1, GELU, fc2) -> [B, T, J, 3]
//!
//! Legend: B batch, V views, T frames, J joints, R dim_rep, C_b bottleneck.

use crate::autograd::Var;
use crate::error::{Error, Result};
use crate::model::config::StaTfmConfig;
use crate::model::dstformer::Dstformer;
use crate::model::fusion::MaskedViewMean;
use crate::nn::layers::{AttnAxis, Builder, Fwd, Init, LayerNorm, Linear, Mlp, TransformerBlock};
use crate::nn::params::{ParamId, ParamStore};
use crate::tensor::{Device, Tensor};

/// Prefix of the backbone's parameters inside STA-TFM.
pub const BACKBONE: &str = "backbone";

/// The STA-TFM parameters and config.
#[derive(Clone, Debug)]
pub struct StaTfm {
    pub cfg: StaTfmConfig,
    pub backbone: Dstformer,
    pub bottleneck: Linear,
    pub view_embed: ParamId,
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
        let view_embed = b.param("view_embed", &[cfg.views, d], Init::TruncNormal(0.02))?;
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
        let weighted_mean = MaskedViewMean::new(b, "weighted_mean", cfg.views)?;
        let head = Mlp {
            fc1: Linear::new(b, "head.fc1", cfg.bottleneck, cfg.bottleneck, true)?,
            fc2: Linear::new(b, "head.fc2", cfg.bottleneck, 3, true)?,
        };
        let m = StaTfm {
            cfg: cfg.clone(),
            backbone,
            bottleneck,
            view_embed,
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
        let rep = self.backbone.representation(f, xv)?; // [B*V, T, J, R]
        self.forward_from_rep(f, rep, mask, b)
    }

    /// Stages 2-6 from the backbone's representation rep: [B*V, T, J, R]
    /// (what `forward` computes first; a frozen backbone's output can be
    /// computed once and cached), mask: [B, V, T] -> [B, T, J, 3].
    ///
    /// # Errors
    /// On shape mismatch.
    pub fn forward_from_rep(&self, f: &mut Fwd, rep: Var, mask: &[f32], b: usize) -> Result<Var> {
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
        let z = self.bottleneck.forward(f, rep)?; // [B*V, T, J, C_b]
                                                  // 3. tokens [B, T, V, J*C_b] + view embedding.
        let z = f.tape.reshape(z, &[b, v, t, d])?;
        let z = f.tape.permute(z, &[0, 2, 1, 3])?;
        let ve = f.p(self.view_embed);
        let mut h = f.tape.add(z, ve)?;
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

/// Convenience: a fresh model with its store on `device`.
///
/// # Errors
/// As [`StaTfm::new`].
pub fn init(cfg: &StaTfmConfig, device: &Device, seed: u64) -> Result<(StaTfm, ParamStore)> {
    let mut store = ParamStore::new();
    let m = StaTfm::new(&mut Builder::new(&mut store, device, seed), cfg)?;
    Ok((m, store))
}
