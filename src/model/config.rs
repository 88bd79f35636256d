//! What every model's config shares: the limits its sizes are checked
//! against ([`limits`], [`Check`]) and its form in weights metadata, string
//! key/values (the convention of the shared MotionBERT fixtures), so a weights
//! file is self-describing. Each config lives beside its model
//! (`dstformer.rs`, `sta_tfm.rs`, `mpl.rs`), declared with
//! [`metadata_struct!`]: a field is one line, and its metadata key is its name
//! (a nested config's fields under `name.`).

use crate::error::{Error, Result};
use std::collections::HashMap;

/// Weights metadata: string keys and values.
pub type Meta = HashMap<String, String>;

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
pub(crate) struct Check {
    arch: &'static str,
    problems: Vec<String>,
}

impl Check {
    pub(crate) fn new(arch: &'static str) -> Check {
        Check {
            arch,
            problems: Vec::new(),
        }
    }
    pub(crate) fn size(&mut self, key: &str, v: usize, lo: usize, hi: usize) {
        if !(lo..=hi).contains(&v) {
            self.problems
                .push(format!("{key} = {v} (expected {lo} to {hi})"));
        }
    }
    pub(crate) fn ratio(&mut self, key: &str, v: f64, width: usize) {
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
    pub(crate) fn heads(&mut self, key: &str, heads: usize, width_key: &str, width: usize) {
        if heads == 0 || width == 0 || width % heads != 0 {
            self.problems.push(format!(
                "{key} = {heads} (expected a positive number of heads that divides {width_key} = {width})"
            ));
        }
    }
    pub(crate) fn eps(&mut self, key: &str, v: f32) {
        if !(v.is_finite() && v > 0.0 && v < 1.0) {
            self.problems.push(format!(
                "{key} = {v} (expected a small positive number, e.g. 1e-6)"
            ));
        }
    }
    /// `a * b`, or None with a problem noted when it exceeds `hi`.
    pub(crate) fn product(&mut self, what: &str, a: usize, b: usize, hi: usize) -> Option<usize> {
        match a.checked_mul(b).filter(|&p| p <= hi) {
            Some(p) => Some(p),
            None => {
                self.problems
                    .push(format!("{what} = {a} x {b} (expected at most {hi})"));
                None
            }
        }
    }
    pub(crate) fn finish(self) -> Result<()> {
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

/// A config value as weights metadata: one string under its key; a nested
/// config writes its fields under `key.`.
pub trait MetaValue: Sized {
    /// Add `self` under `key` (`""`: at the top level).
    fn write(&self, key: &str, m: &mut Meta);
    /// The value under `key`, or `default` where the file leaves it out.
    ///
    /// # Errors
    /// On a value that does not parse, naming the key.
    fn read(m: &Meta, key: &str, default: Self) -> Result<Self>;
}

/// The key of `field` inside the config written under `prefix`.
pub(crate) fn key(prefix: &str, field: &str) -> String {
    if prefix.is_empty() {
        field.to_string()
    } else {
        format!("{prefix}.{field}")
    }
}

fn bad(key: &str, s: &str, expected: &str) -> Error {
    Error::Invalid(format!("weights metadata: {key} = {s:?} {expected}"))
}

/// Numbers are written as Rust prints them (`2`, `0.000001`), which is what
/// every weights file so far holds.
macro_rules! number_meta_value {
    ($($t:ty),*) => {$(
        impl MetaValue for $t {
            fn write(&self, key: &str, m: &mut Meta) {
                m.insert(key.to_string(), self.to_string());
            }
            fn read(m: &Meta, key: &str, default: Self) -> Result<Self> {
                match m.get(key) {
                    None => Ok(default),
                    Some(s) => s.trim().parse().map_err(|_| bad(key, s, "is not a number")),
                }
            }
        }
    )*};
}
number_meta_value!(usize, f32, f64);

/// An enum whose metadata entry is one of its names: the table of names is the one
/// definition, and its [`MetaValue`] (and the names on the command line) follow from it.
pub trait MetaEnum: Copy + PartialEq + Sized + 'static {
    /// Every variant with its name, in the order an error lists them.
    const NAMES: &'static [(Self, &'static str)];
    /// The variant left out of metadata, so that a file with it holds exactly the entries
    /// of every file from before the option; `None`: always written.
    const UNWRITTEN: Option<Self>;

    /// The name in metadata, configs and on the command line.
    fn name(self) -> &'static str {
        Self::NAMES
            .iter()
            .find(|(v, _)| *v == self)
            .map_or("?", |(_, n)| n)
    }
}

/// "a or b", "a, b or c": the names an entry may hold.
fn alternatives(names: &[&str]) -> String {
    match names.split_last() {
        None => String::new(),
        Some((last, [])) => last.to_string(),
        Some((last, rest)) => format!("{} or {last}", rest.join(", ")),
    }
}

impl<T: MetaEnum> MetaValue for T {
    fn write(&self, key: &str, m: &mut Meta) {
        if T::UNWRITTEN != Some(*self) {
            m.insert(key.to_string(), self.name().to_string());
        }
    }
    fn read(m: &Meta, key: &str, default: Self) -> Result<Self> {
        let Some(s) = m.get(key) else {
            return Ok(default);
        };
        T::NAMES
            .iter()
            .find(|(_, n)| *n == s.as_str())
            .map(|(v, _)| *v)
            .ok_or_else(|| {
                let names: Vec<&str> = T::NAMES.iter().map(|(_, n)| *n).collect();
                Error::Invalid(format!(
                    "weights metadata: {key} = {s:?} ({})",
                    alternatives(&names)
                ))
            })
    }
}

/// `true` / `false` (also PyTorch's `True` / `False` and `1` / `0` on reading).
impl MetaValue for bool {
    fn write(&self, key: &str, m: &mut Meta) {
        m.insert(key.to_string(), self.to_string());
    }
    fn read(m: &Meta, key: &str, default: Self) -> Result<Self> {
        match m.get(key).map(|s| s.as_str()) {
            None => Ok(default),
            Some("true" | "True" | "1") => Ok(true),
            Some("false" | "False" | "0") => Ok(false),
            Some(s) => Err(bad(key, s, "is not a boolean (true or false)")),
        }
    }
}

/// A config struct whose every field is a metadata entry under the field's
/// name: the struct's field list is the one definition, and its
/// [`MetaValue`] (writing every field, reading each with its default) is
/// made from it. Field types are [`MetaValue`]s: numbers, booleans, enums
/// with a `MetaValue`, or another such config (nested under `name.`).
macro_rules! metadata_struct {
    (
        $(#[$attr:meta])*
        pub struct $name:ident {
            $($(#[$field_attr:meta])* pub $field:ident: $ty:ty,)*
        }
    ) => {
        $(#[$attr])*
        pub struct $name {
            $($(#[$field_attr])* pub $field: $ty,)*
        }

        impl $crate::model::config::MetaValue for $name {
            fn write(&self, key: &str, m: &mut $crate::model::config::Meta) {
                $($crate::model::config::MetaValue::write(
                    &self.$field,
                    &$crate::model::config::key(key, stringify!($field)),
                    m,
                );)*
            }
            fn read(
                m: &$crate::model::config::Meta,
                key: &str,
                default: Self,
            ) -> $crate::error::Result<Self> {
                Ok($name {
                    $($field: $crate::model::config::MetaValue::read(
                        m,
                        &$crate::model::config::key(key, stringify!($field)),
                        default.$field,
                    )?,)*
                })
            }
        }
    };
}
pub(crate) use metadata_struct;
