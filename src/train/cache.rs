//! The backbone cache: with a frozen first stage (STA-TFM's DSTformer), its
//! output for a window never changes during training, so it is computed once
//! per window and the trainable stage runs from it (about 7x faster here),
//! when it fits the run's memory budget.
//!
//! The cache is one buffer (one allocation, not one per window) in the
//! run's [`CachePrecision`]: `f32` is exact; `f16` halves the memory, so twice
//! the training windows fit. The DSTformer's representation is the output of a
//! tanh (`model::dstformer`, pre_logits), so every value lies in [-1, 1] and f16
//! rounds it by at most 2^-12 ≈ 2.4e-4 (half a unit in the last place of [0.5, 1]),
//! far below the 2D input noise the fusion stage is trained on.

use crate::autograd::Tape;
use crate::data::rig::Window;
use crate::error::Result;
use crate::model::{Input, LoadedModel};
use crate::nn::Fwd;
use crate::progress::Progress;
use half::f16;

/// How the cached representations are stored.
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
#[serde(rename_all = "lowercase")]
pub enum CachePrecision {
    /// 4 bytes a value, exact (checkpoints from before the choice).
    #[default]
    F32,
    /// 2 bytes a value, rounded to nearest: at most 2^-12 off for the DSTformer's
    /// tanh-bounded representation.
    F16,
}

impl CachePrecision {
    /// Bytes per cached value.
    pub fn bytes(self) -> usize {
        match self {
            CachePrecision::F32 => 4,
            CachePrecision::F16 => 2,
        }
    }
}

/// The store behind a [`RepCache`].
#[derive(Debug)]
enum Values {
    F32(Vec<f32>),
    F16(Vec<f16>),
}

/// Frozen-backbone representations of a run's windows, in window order: one
/// [V, T, J, R] block of `per_window` values each, in one buffer.
#[derive(Debug)]
pub struct RepCache {
    per_window: usize,
    values: Values,
}

impl RepCache {
    /// An empty cache for windows of `per_window` values, room for `windows`.
    pub fn with_capacity(precision: CachePrecision, per_window: usize, windows: usize) -> Self {
        let n = per_window * windows;
        let values = match precision {
            CachePrecision::F32 => Values::F32(Vec::with_capacity(n)),
            CachePrecision::F16 => Values::F16(Vec::with_capacity(n)),
        };
        RepCache { per_window, values }
    }

    /// Append whole windows: `rep` holds a multiple of `per_window` values.
    ///
    /// # Panics
    /// If `rep` is not a whole number of windows (a caller's bug: the backbone's
    /// output shape is fixed by the model).
    pub fn extend(&mut self, rep: &[f32]) {
        assert_eq!(
            rep.len() % self.per_window.max(1),
            0,
            "cache: {} values are not whole windows of {}",
            rep.len(),
            self.per_window
        );
        match &mut self.values {
            Values::F32(v) => v.extend_from_slice(rep),
            Values::F16(v) => v.extend(rep.iter().map(|&x| f16::from_f32(x))),
        }
    }

    /// Windows held.
    pub fn len(&self) -> usize {
        let n = match &self.values {
            Values::F32(v) => v.len(),
            Values::F16(v) => v.len(),
        };
        n.checked_div(self.per_window).unwrap_or(0)
    }

    /// True when no window is held.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The precision values are held in.
    pub fn precision(&self) -> CachePrecision {
        match self.values {
            Values::F32(_) => CachePrecision::F32,
            Values::F16(_) => CachePrecision::F16,
        }
    }

    /// Bytes held (the buffer's length, not its capacity).
    pub fn bytes(&self) -> usize {
        self.len() * self.per_window * self.precision().bytes()
    }

    /// The representations of windows `idx`, each with its V view blocks in the
    /// order `perms[k]` (None: as cached), as f32 in one buffer: [N, V, T, J, R]
    /// for `views` = V.
    ///
    /// # Panics
    /// On an index past the cache or a permutation of the wrong length (callers'
    /// bugs: both come from the same run's windows).
    pub fn gather(&self, idx: &[usize], perms: Option<&[Vec<usize>]>, views: usize) -> Vec<f32> {
        let per = self.per_window;
        let block = per / views.max(1);
        let mut out = Vec::with_capacity(per * idx.len());
        for (k, &i) in idx.iter().enumerate() {
            let at = i * per;
            let perm = perms.map(|p| {
                assert_eq!(p[k].len(), views, "cache: a permutation of {views} views");
                &p[k]
            });
            for slot in 0..views {
                let v = perm.map_or(slot, |p| p[slot]);
                let r = at + v * block..at + (v + 1) * block;
                match &self.values {
                    Values::F32(x) => out.extend_from_slice(&x[r]),
                    Values::F16(x) => out.extend(x[r].iter().map(|h| h.to_f32())),
                }
            }
        }
        out
    }
}

/// The cache for `ws` when `m` has a frozen first stage and the cache fits
/// in `budget_gib`; None otherwise (with the reason printed).
///
/// # Errors
/// On model errors.
#[allow(clippy::too_many_arguments)]
pub fn build_rep_cache(
    m: &LoadedModel,
    ws: &[&Window],
    views: usize,
    frames: usize,
    batch_size: usize,
    budget_gib: f64,
    precision: CachePrecision,
    what: &str,
) -> Result<Option<RepCache>> {
    let Some(fb) = m.model.frozen_backbone() else {
        return Ok(None);
    };
    if budget_gib <= 0.0 || ws.is_empty() {
        return Ok(None);
    }
    let per = fb.rep_len(views, frames);
    let gib = (per * ws.len() * precision.bytes()) as f64 / (1u64 << 30) as f64;
    if gib > budget_gib {
        eprintln!("backbone cache for {what}: {gib:.1} GiB ({precision:?}) exceeds the {budget_gib} GiB budget; running the frozen backbone every step instead");
        return Ok(None);
    }
    let dev = m.device();
    let mut prog = Progress::new(
        &format!("backbone cache ({what}, {gib:.2} GiB, {precision:?})"),
        ws.len(),
        "windows",
    );
    let mut out = RepCache::with_capacity(precision, per, ws.len());
    for chunk in ws.chunks(batch_size.max(1)) {
        let input = Input::from_windows(chunk, views, frames);
        let mut tape = Tape::new();
        let mut f = Fwd::new(&mut tape, &m.store);
        let rep = fb.representation(&mut f, &input, &dev)?; // [B*V, T, J, R]
        out.extend(&f.tape.value(rep).to_vec()?);
        prog.set(out.len());
    }
    // The backbone's activations went back to the CPU buffer pool; the fusion
    // steps after this never ask for those lengths, so they are freed, not held
    // (up to the pool's 4 GiB cap) beside the cache for the rest of the run.
    crate::cpu::pool::release();
    Ok(Some(out))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two windows of 2 views x 3 values, distinct values everywhere.
    fn filled(p: CachePrecision) -> (RepCache, Vec<f32>) {
        let vals: Vec<f32> = (0..12).map(|i| (i as f32 - 5.5) / 6.0).collect();
        let mut c = RepCache::with_capacity(p, 6, 2);
        c.extend(&vals[..6]);
        c.extend(&vals[6..]);
        (c, vals)
    }

    #[test]
    fn f32_gathers_exactly_in_the_given_view_order() {
        let (c, v) = filled(CachePrecision::F32);
        assert_eq!(c.len(), 2);
        assert_eq!(c.bytes(), 48);
        assert_eq!(c.gather(&[1, 0], None, 2), [&v[6..], &v[..6]].concat());
        let swapped = c.gather(&[1], Some(&[vec![1, 0]]), 2);
        assert_eq!(swapped, [&v[9..12], &v[6..9]].concat());
    }

    #[test]
    fn f16_halves_the_bytes_and_rounds_within_its_bound() {
        let (c, v) = filled(CachePrecision::F16);
        assert_eq!(c.bytes(), 24);
        let g = c.gather(&[0, 1], None, 2);
        for (a, b) in g.iter().zip(&v) {
            // every value is in [-1, 1]: f16's spacing there is at most 2^-11, half of it 2^-12
            assert!((a - b).abs() <= 2f32.powi(-12), "{a} against {b}");
        }
        assert!(g.iter().zip(&v).any(|(a, b)| a != b), "f16 rounded nothing");
    }
}
