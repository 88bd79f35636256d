//! MPL (Ghasemzadeh et al. 2024; public code aghasemzadeh/OpenMPL), the
//! paper's main baseline: a single-frame multi-view lifter.
//!
//! x: [B, V, J, 3] (x, y, confidence) per view:
//!   Spatial_patch_to_embedding (3 -> dim) + Spatial_pos_embed [1, J, dim]
//!   -> spatial transformer blocks over joints -> Spatial_norm -> + pos_3d_embed
//!   -> one token of J*dim per view -> blocks over views -> View_norm
//!   -> weighted_mean Conv1d(V -> 1) -> head (LayerNorm, Linear(J*dim -> J*3)) -> [B, J, 3]
//! Names follow OpenMPL's MultiView_MPL. Missing views are given as zeros (as
//! OpenMPL's training data presents dropped views); MPL has no view mask.
//! Legend: B batch (frames), V views, J joints.

use crate::autograd::Var;
use crate::data::rig::Window;
use crate::data::skeleton::J;
use crate::error::{Error, Result};
use crate::model::batch::{Batch, Input};
use crate::model::config::{limits, metadata_struct, Check, MetaValue};
use crate::model::interface::{Kind, Meta, ModelConfig, PoseModel};
use crate::nn::layers::{AttnAxis, Builder, Fwd, Init, LayerNorm, Linear, TransformerBlock};
use crate::nn::params::ParamId;
use crate::tensor::{Device, Tensor};

metadata_struct! {
    /// MPL (Ghasemzadeh et al. 2024, public code aghasemzadeh/OpenMPL): a
    /// single-frame multi-view lifter, in the configuration of OpenMPL's published
    /// configs (confidence as third input channel, one spatial transformer per
    /// view, learned 3D embedding, Conv1d weighted mean). In metadata, fields
    /// a file leaves out take OpenMPL's values.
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
}

/// The MPL parameters and config.
#[derive(Clone, Debug)]
pub struct Mpl {
    pub cfg: MplConfig,
    /// One per view (or one shared).
    pub patch_embed: Vec<Linear>,
    pub spatial_pos: Vec<ParamId>,
    pub spatial_blocks: Vec<Vec<TransformerBlock>>,
    pub spatial_norm: LayerNorm,
    pub pos_3d_embed: ParamId,
    pub blocks: Vec<TransformerBlock>,
    pub view_norm: LayerNorm,
    pub weighted_mean_w: ParamId,
    pub weighted_mean_b: ParamId,
    pub head_norm: LayerNorm,
    pub head: Linear,
}

impl Mpl {
    /// Register every parameter.
    ///
    /// # Errors
    /// When a name is taken or heads do not divide the widths.
    pub fn new(b: &mut Builder, cfg: &MplConfig) -> Result<Mpl> {
        let (c, j, v) = (cfg.dim, cfg.num_joints, cfg.views);
        let d = c * j;
        if c % cfg.heads != 0 || d % cfg.heads != 0 {
            return Err(Error::Invalid(format!(
                "mpl: widths {c} and {d} must be divisible by {} heads",
                cfg.heads
            )));
        }
        let hidden = |w: usize| (w as f64 * cfg.mlp_ratio) as usize;
        let n_spatial = if cfg.per_view_spatial { v } else { 1 };
        let name = |base: &str, i: usize| {
            if cfg.per_view_spatial {
                format!("{base}.{i}")
            } else {
                base.to_string()
            }
        };
        let mut patch_embed = Vec::new();
        let mut spatial_pos = Vec::new();
        let mut spatial_blocks = Vec::new();
        for i in 0..n_spatial {
            patch_embed.push(Linear::new(
                b,
                &name("Spatial_patch_to_embedding", i),
                3,
                c,
                true,
            )?);
            spatial_pos.push(b.param(&name("Spatial_pos_embed", i), &[1, j, c], Init::Zeros)?);
            spatial_blocks.push(
                (0..cfg.depth)
                    .map(|k| {
                        TransformerBlock::new(
                            b,
                            &format!("{}.{k}", name("Spatial_blocks", i)),
                            c,
                            cfg.heads,
                            hidden(c),
                            cfg.ln_eps,
                            AttnAxis::Joint,
                        )
                    })
                    .collect::<Result<Vec<_>>>()?,
            );
        }
        Ok(Mpl {
            cfg: cfg.clone(),
            patch_embed,
            spatial_pos,
            spatial_blocks,
            spatial_norm: LayerNorm::new(b, "Spatial_norm", c, cfg.ln_eps)?,
            pos_3d_embed: b.param("pos_3d_embed", &[1, j, c], Init::Zeros)?,
            blocks: (0..cfg.depth)
                .map(|k| {
                    TransformerBlock::new(
                        b,
                        &format!("blocks.{k}"),
                        d,
                        cfg.heads,
                        hidden(d),
                        cfg.ln_eps,
                        AttnAxis::View,
                    )
                })
                .collect::<Result<Vec<_>>>()?,
            view_norm: LayerNorm::new(b, "View_norm", d, cfg.ln_eps)?,
            // PyTorch's Conv1d default init is uniform(+-1/sqrt(V)); the plain mean is a neutral start.
            weighted_mean_w: b.param(
                "weighted_mean.weight",
                &[1, v, 1],
                Init::Constant(1.0 / v as f32),
            )?,
            weighted_mean_b: b.param("weighted_mean.bias", &[1], Init::Zeros)?,
            // The head's LayerNorm is nn.LayerNorm with PyTorch's default eps.
            head_norm: LayerNorm::new(b, "head.0", d, 1e-5)?,
            head: Linear::new(b, "head.1", d, j * 3, true)?,
        })
    }

    fn run_blocks(&self, f: &mut Fwd, blocks: &[TransformerBlock], mut x: Var) -> Result<Var> {
        for (k, blk) in blocks.iter().enumerate() {
            if self.cfg.repeat_last_block && k + 1 == blocks.len() {
                x = blk.forward(f, x, None)?;
            }
            x = blk.forward(f, x, None)?;
        }
        Ok(x)
    }

    /// x: [B, V, J, 3]; `view_mask` [B, V] host values zero the input of missing views.
    ///
    /// # Errors
    /// On shape mismatch.
    pub fn forward(&self, f: &mut Fwd, x: Var, view_mask: Option<&[f32]>) -> Result<Var> {
        let s = f.tape.value(x).shape().to_vec();
        let (v, j, c) = (self.cfg.views, self.cfg.num_joints, self.cfg.dim);
        if s.len() != 4 || s[1] != v || s[2] != j || s[3] != 3 {
            return Err(Error::shape(
                "mpl",
                format!("input must be [B, {v}, {j}, 3], got {s:?}"),
            ));
        }
        let b = s[0];
        let dev = f.tape.value(x).device();
        let x = match view_mask {
            None => x,
            Some(m) if m.len() == b * v => {
                let mt = f
                    .tape
                    .leaf(Tensor::from_vec(&dev, &[b, v, 1, 1], m.to_vec())?, false);
                f.tape.mul(x, mt)?
            }
            Some(m) => {
                return Err(Error::shape(
                    "mpl",
                    format!("view mask needs B*V = {} values, got {}", b * v, m.len()),
                ))
            }
        };
        let mut tokens = Vec::with_capacity(v);
        for vi in 0..v {
            let k = if self.cfg.per_view_spatial { vi } else { 0 };
            let xv = f.tape.slice(x, 1, vi, 1)?; // [B, 1, J, 3]
            let mut h = self.patch_embed[k].forward(f, xv)?;
            let pos = f.p(self.spatial_pos[k]);
            h = f.tape.add(h, pos)?;
            h = self.run_blocks(f, &self.spatial_blocks[k], h)?;
            h = self.spatial_norm.forward(f, h)?;
            let p3 = f.p(self.pos_3d_embed);
            h = f.tape.add(h, p3)?; // [B, 1, J, C]
            tokens.push(f.tape.reshape(h, &[b, 1, 1, j * c])?);
        }
        let mut h = f.tape.concat(&tokens, 2)?; // [B, 1, V, J*C]
        h = self.run_blocks(f, &self.blocks, h)?;
        h = self.view_norm.forward(f, h)?;
        // Conv1d(V -> 1, kernel 1): out[b, :] = sum_v w[v] x[b, v, :] + bias.
        let h = f.tape.reshape(h, &[b, v, j * c])?;
        let w = f.p(self.weighted_mean_w);
        let w = f.tape.reshape(w, &[v, 1])?;
        let h = f.tape.matmul(h, w, None, true, false)?; // [B, J*C, 1]
        let h = f.tape.reshape(h, &[b, j * c])?;
        let bias = f.p(self.weighted_mean_b);
        let h = f.tape.add(h, bias)?;
        let h = self.head_norm.forward(f, h)?;
        let h = self.head.forward(f, h)?;
        f.tape.reshape(h, &[b, j, 3])
    }
}

impl ModelConfig for MplConfig {
    const ARCH: &'static str = "mpl";
    const PRESETS: &'static [&'static str] = &["openmpl", "small", "tiny"];

    fn preset(name: &str) -> Result<Self> {
        MplConfig::preset(name)
    }
    fn from_metadata(m: &Meta) -> Result<Self> {
        Self::read(m, "", Self::openmpl())
    }
    fn validate(&self) -> Result<()> {
        MplConfig::validate(self)
    }
    fn build(&self, b: &mut Builder) -> Result<Box<dyn PoseModel>> {
        Ok(Box::new(Mpl::new(b, self)?))
    }
}

impl PoseModel for Mpl {
    fn arch(&self) -> &'static str {
        MplConfig::ARCH
    }
    fn metadata(&self) -> Meta {
        self.cfg.to_metadata()
    }
    fn kind(&self) -> Kind {
        Kind::MultiViewFrame {
            views: self.cfg.views,
        }
    }
    /// Frame by frame: the target is [B*T, 1, J, 3], so the loss has no velocity term.
    fn batch(&self, ws: &[&Window], views: usize, frames: usize) -> Batch {
        let mut b = Batch::windows(ws, views, frames);
        b.target_shape = vec![ws.len() * frames, 1, J, 3];
        b
    }
    fn predict(&self, f: &mut Fwd, input: &Input, dev: &Device) -> Result<Var> {
        let (x, mask) = input.by_frame();
        let rows = input.n * input.frames;
        let x = f
            .tape
            .leaf(Tensor::from_vec(dev, &[rows, input.views, J, 3], x)?, false);
        let y = self.forward(f, x, Some(&mask))?; // [N*T, J, 3]
        f.tape.reshape(y, &[input.n, input.frames, J, 3])
    }
    fn forward_outputs(
        &self,
        f: &mut Fwd,
        x: Var,
        mask: Option<&[f32]>,
    ) -> Result<Vec<(&'static str, Var)>> {
        Ok(vec![("pose3d", self.forward(f, x, mask)?)])
    }
    fn raw_layout(&self) -> &'static str {
        "input [B, V, 17, 3] with optional mask [B, V] -> pose3d [B, 17, 3]"
    }
}
