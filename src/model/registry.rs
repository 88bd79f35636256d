//! The models by name: one [`Registration`] line each in [`MODELS`], and
//! where the shipped weights are found.

use crate::error::{Error, Result};
use crate::model::interface::{Meta, ModelConfig, PoseModel};
use crate::model::{DstformerConfig, MplConfig, StaTfmConfig};
use crate::nn::layers::Plan;
use crate::nn::Builder;
use std::path::{Path, PathBuf};

/// Every model the library knows. Adding one: its file, its config, one line here.
pub const MODELS: &[Registration] = &[
    Registration::of::<DstformerConfig>(),
    Registration::of::<StaTfmConfig>(),
    Registration::of::<MplConfig>(),
];

/// The model `infer` and `eval` use when no weights are named.
pub const DEFAULT_ARCH: &str = StaTfmConfig::ARCH;

/// A model's name, presets and constructors.
#[derive(Clone, Copy, Debug)]
pub struct Registration {
    pub arch: &'static str,
    pub presets: &'static [&'static str],
    /// Its shipped weights file under `weights/`.
    pub shipped: Option<&'static str>,
    pub(crate) init: fn(&str, &mut Builder) -> Result<Box<dyn PoseModel>>,
    pub(crate) load: fn(&Meta, &mut Builder) -> Result<Box<dyn PoseModel>>,
    /// The parameters the metadata's config defines, (name, shape), found
    /// without allocating them (the config is validated first).
    pub(crate) plan: fn(&Meta) -> Result<Plan>,
}

fn init<C: ModelConfig>(preset: &str, b: &mut Builder) -> Result<Box<dyn PoseModel>> {
    let c = C::preset(preset)?;
    c.validate()?;
    c.build(b)
}

fn load<C: ModelConfig>(meta: &Meta, b: &mut Builder) -> Result<Box<dyn PoseModel>> {
    let c = C::from_metadata(meta)?;
    c.validate()?;
    c.build(b)
}

fn plan<C: ModelConfig>(meta: &Meta) -> Result<Plan> {
    let c = C::from_metadata(meta)?;
    c.validate()?;
    let mut store = crate::nn::ParamStore::new();
    let mut b = Builder::for_planning(&mut store);
    c.build(&mut b)?;
    Ok(b.take_plan())
}

impl Registration {
    /// The registration of the model configured by `C`.
    pub const fn of<C: ModelConfig>() -> Registration {
        Registration {
            arch: C::ARCH,
            presets: C::PRESETS,
            shipped: C::SHIPPED,
            init: init::<C>,
            load: load::<C>,
            plan: plan::<C>,
        }
    }
}

/// The names of all models, for messages.
pub fn archs() -> String {
    MODELS.iter().map(|r| r.arch).collect::<Vec<_>>().join(", ")
}

/// The registration of `arch`.
///
/// # Errors
/// For an unknown name.
pub fn find(arch: &str) -> Result<&'static Registration> {
    MODELS
        .iter()
        .find(|r| r.arch == arch)
        .ok_or_else(|| Error::Invalid(format!("unknown arch {arch:?} (one of {})", archs())))
}

/// The shipped weights of the default model: `STA_TFM_WEIGHTS`, else its file
/// under `weights/` in the source tree or beside the executable's project.
pub fn default_weights() -> Option<PathBuf> {
    if let Ok(p) = std::env::var("STA_TFM_WEIGHTS") {
        return Some(PathBuf::from(p));
    }
    let name = find(DEFAULT_ARCH).ok()?.shipped?;
    let mut cands = vec![Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("weights")
        .join(name)];
    if let Ok(exe) = std::env::current_exe() {
        for up in exe.ancestors().skip(1).take(4) {
            cands.push(up.join("weights").join(name));
        }
    }
    cands.into_iter().find(|p| p.exists())
}

/// [`default_weights`], or an error that says how to get a model.
///
/// # Errors
/// When there are no shipped weights.
pub fn require_default_weights() -> Result<PathBuf> {
    default_weights().ok_or_else(|| {
        Error::Invalid(format!(
            "no --weights given and no shipped model found (weights/{}); train one with `sta-tfm train`",
            find(DEFAULT_ARCH).ok().and_then(|r| r.shipped).unwrap_or("?")
        ))
    })
}

/// `--arch` for clap: the registered names, listed by `--help`, anything else refused at parse time.
pub fn arch_parser() -> clap::builder::PossibleValuesParser {
    clap::builder::PossibleValuesParser::new(MODELS.iter().map(|r| r.arch))
}

/// `--preset` for clap: every registered model's presets (which of them an
/// arch has is checked when the model is built; [`preset_help`] says it).
pub fn preset_parser() -> clap::builder::PossibleValuesParser {
    let mut names: Vec<&'static str> = Vec::new();
    for p in MODELS.iter().flat_map(|r| r.presets) {
        if !names.contains(p) {
            names.push(p);
        }
    }
    clap::builder::PossibleValuesParser::new(names)
}

/// The presets of each model, for `--preset`'s help: `dstformer: mb-lite, mb, ...; sta-tfm: ...`.
pub fn preset_help() -> String {
    let per_arch: Vec<String> = MODELS
        .iter()
        .map(|r| format!("{}: {}", r.arch, r.presets.join(", ")))
        .collect();
    format!("Model size preset ({})", per_arch.join("; "))
}
