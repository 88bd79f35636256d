//! What a training run trains and how: [`TrainConfig`] (defaults: the
//! paper's recipe) and its [`Precision`]. Written into every checkpoint, so a
//! resumed run continues with the same settings.

pub use crate::data::rig::ViewOrder;
pub use crate::model::batch::TargetYaw;
pub use crate::model::fusion::ViewSlots;
pub use crate::model::sta_tfm::{InputConfidence, Skip2d};
pub use crate::train::cache::CachePrecision;
use crate::train::select::SelectBy;
use std::path::PathBuf;

/// What to train and how (defaults: the paper's recipe).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrainConfig {
    /// dstformer (monocular backbone pretraining), sta-tfm or mpl.
    pub arch: String,
    pub preset: String,
    pub epochs: usize,
    pub batch: usize,
    pub lr: f32,
    pub min_lr: f32,
    pub weight_decay: f32,
    /// Global gradient-norm clipping.
    pub clip: Option<f32>,
    /// Weight of MPJVE in the loss (0: the MPJPE-only ablation). Ignored for MPL (single frames).
    pub lambda: f32,
    pub seed: u64,
    /// A DSTformer weights file for STA-TFM's backbone.
    pub backbone: Option<PathBuf>,
    /// Train the backbone too (default: frozen, as the paper).
    pub finetune_backbone: bool,
    /// Use at most this many training / validation windows (quick runs).
    pub max_train: Option<usize>,
    pub max_val: Option<usize>,
    /// STA-TFM with a frozen backbone: compute the backbone's representation
    /// of every window once and train the fusion stage from it, when the cache
    /// fits in this many GiB (0 disables). A frozen backbone's output does
    /// not change during training.
    #[serde(default = "default_cache_gib")]
    pub cache_backbone_gib: f64,
    /// How the cache holds its values (`train::cache::CachePrecision`): f16 for new
    /// runs (half the memory, at most 2^-12 off); checkpoints from before it: f32.
    #[serde(default)]
    pub cache_precision: CachePrecision,
    /// f32, or mixed precision on a GPU with SHADER_F16.
    #[serde(default)]
    pub precision: Precision,
    /// Mixed precision: the first loss scale (halved on each overflow, doubled
    /// after `LOSS_SCALE_GROWTH` good steps).
    #[serde(default = "default_loss_scale")]
    pub loss_scale: f32,
    /// Start from this trained model of the same arch (its config, not the
    /// preset's, and its weights; a fresh optimizer), e.g. to fine-tune the
    /// backbone of a trained STA-TFM.
    #[serde(default)]
    pub init: Option<PathBuf>,
    /// The order each training window's views are handed to the model in
    /// (`data::rig::order`): shuffled for new runs, so the model cannot depend
    /// on an order the user cannot know; checkpoints without it were `given`.
    #[serde(default)]
    pub view_order: ViewOrder,
    /// What `best.safetensors` is chosen by (checkpoints from before it: both,
    /// which is the synthetic validation when a run has no other check).
    #[serde(default)]
    pub select_by: SelectBy,
    /// The multi-view target's yaw: `anchored` (the first view's camera on +X; every
    /// checkpoint from before it) or `free` (each window's target turned about Z onto
    /// the prediction before the loss, see `model::batch::best_yaw`). `None`: the one
    /// recorded in the `init` model's weights, else anchored; a run's checkpoints hold
    /// the value it resolved to ([`TrainConfig::target_yaw`]).
    #[serde(default)]
    pub target_yaw: Option<TargetYaw>,
    /// STA-TFM's fusion parameters per view slot (`model::fusion::ViewSlots`) for a
    /// model created fresh; `None`: the preset's (`per-slot`). With `init` or a resumed
    /// checkpoint the weights' config rules, and a different value here is refused.
    /// `shared` needs `target_yaw: free`.
    #[serde(default)]
    pub view_slots: Option<ViewSlots>,
    /// What a model created fresh reads from the 2D confidences
    /// (`model::sta_tfm::InputConfidence`); `None`: the preset's (`as-given`). As
    /// `view_slots`, refused when it differs from an `init` or resumed model's.
    #[serde(default)]
    pub input_confidence: Option<InputConfidence>,
    /// Whether a model created fresh adds a linear map of the 2D input to its fusion
    /// tokens (`model::sta_tfm::Skip2d`); `None`: the preset's (`off`). As `view_slots`.
    #[serde(default)]
    pub skip_2d: Option<Skip2d>,
    /// When the run also writes `latest.safetensors` inside an epoch, so a crash or a
    /// kill loses at most that much work (`--resume` continues from the step it was
    /// written at, bit for bit). Not part of the run's recipe: not saved in checkpoints,
    /// and a resumed run uses the value it is given.
    #[serde(skip)]
    pub mid_epoch: MidEpoch,
    /// End this invocation early, once this much of it has run, with a checkpoint
    /// (`latest.safetensors`) to `--resume` from: a run time-boxed to a session or a
    /// machine lease. Counted from this invocation's start; not saved in checkpoints.
    #[serde(skip)]
    pub stop_after: Option<RunBudget>,
    /// With `--resume`: the run's new length in epochs, when it should differ from
    /// the checkpoint's (a run lengthened, or shortened to no less than it has done).
    /// The cosine is then taken over the new total from the checkpoint's step on, so
    /// the rate moves at once to the new curve's value there. Not saved: the
    /// checkpoints written after it hold the new `epochs`.
    #[serde(skip)]
    pub resume_epochs: Option<usize>,
}

/// An amount of one invocation's work.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RunBudget {
    /// Wall-clock minutes (checked after every optimizer step).
    Minutes(f64),
    /// Optimizer steps.
    Steps(u64),
}

/// Checkpoints written between a run's epoch-end checkpoints.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum MidEpoch {
    /// Only after every epoch.
    Never,
    /// After the first step that ends this many minutes after the previous checkpoint
    /// (or the run's start).
    Minutes(f64),
    /// After every this many steps of an epoch (counted from the epoch's start).
    Steps(usize),
}

impl Default for MidEpoch {
    /// Every 10 minutes: an epoch of the shipped model's fine-tuning takes about 17 on 2 cores.
    fn default() -> Self {
        MidEpoch::Minutes(10.0)
    }
}

/// Arithmetic of the training run.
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
pub enum Precision {
    /// f32 everywhere (the default; the only choice on the CPU backend and on adapters without f16).
    #[default]
    F32,
    /// f16 products in every matmul (matmul_f16.wgsl) with f32 accumulation,
    /// f32 master weights, optimizer state and other kernels, and dynamic loss scaling.
    #[value(alias = "f16")]
    Mixed,
}

fn default_loss_scale() -> f32 {
    4096.0
}

fn default_cache_gib() -> f64 {
    8.0
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            arch: "sta-tfm".into(),
            preset: "small".into(),
            epochs: 5,
            batch: 16,
            lr: 1e-4,
            min_lr: 0.0,
            weight_decay: 0.01,
            clip: Some(1.0),
            lambda: 1.0,
            seed: 0,
            backbone: None,
            finetune_backbone: false,
            max_train: None,
            max_val: None,
            cache_backbone_gib: default_cache_gib(),
            cache_precision: CachePrecision::F16,
            precision: Precision::F32,
            loss_scale: default_loss_scale(),
            init: None,
            view_order: ViewOrder::Shuffle,
            select_by: SelectBy::default(),
            target_yaw: None,
            view_slots: None,
            input_confidence: None,
            skip_2d: None,
            mid_epoch: MidEpoch::default(),
            stop_after: None,
            resume_epochs: None,
        }
    }
}

impl TrainConfig {
    /// The target yaw the run trains with: the one asked for, or anchored. A fresh run
    /// from `init` without one has it filled in from the init model's weights first
    /// (`train::run`), so fine-tuning a yaw-free model keeps it yaw-free.
    pub fn target_yaw(&self) -> TargetYaw {
        self.target_yaw.unwrap_or(TargetYaw::Anchored)
    }

    /// What a config must hold for the loop to run, as a sentence naming the field.
    ///
    /// # Errors
    /// For a batch of 0 windows, and for shared view slots with an anchored target.
    pub fn check(&self) -> std::result::Result<(), String> {
        if self.batch == 0 {
            return Err("batch 0: a batch holds at least 1 window".into());
        }
        if self.view_slots == Some(ViewSlots::Shared) && self.target_yaw() == TargetYaw::Anchored {
            return Err("view_slots shared with target_yaw anchored: a shared-slot model cannot tell which view is first, so it cannot learn a target anchored to the first view's camera; use target_yaw free (--target-yaw free)".into());
        }
        Ok(())
    }
}
