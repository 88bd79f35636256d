//! The backbone cache: with a frozen first stage (STA-TFM's DSTformer), its
//! output for a window never changes during training, so it is computed once
//! per window and the trainable stage runs from it (exact, and about 7x faster
//! here), when it fits the run's memory budget.

use crate::autograd::Tape;
use crate::data::rig::Window;
use crate::error::Result;
use crate::model::{Input, LoadedModel};
use crate::nn::Fwd;
use crate::progress::Progress;

/// Frozen-backbone representations, one [V, T, J, R] vector per window, in window order.
pub type RepCache = Vec<Vec<f32>>;

/// The cache for `ws` when `m` has a frozen first stage and the cache fits
/// in `budget_gib`; None otherwise (with the reason printed).
///
/// # Errors
/// On model errors.
pub fn build_rep_cache(
    m: &LoadedModel,
    ws: &[&Window],
    views: usize,
    frames: usize,
    batch_size: usize,
    budget_gib: f64,
    what: &str,
) -> Result<Option<RepCache>> {
    let Some(fb) = m.model.frozen_backbone() else {
        return Ok(None);
    };
    if budget_gib <= 0.0 || ws.is_empty() {
        return Ok(None);
    }
    let per = fb.rep_len(views, frames);
    let gib = (per * ws.len() * 4) as f64 / (1u64 << 30) as f64;
    if gib > budget_gib {
        eprintln!("backbone cache for {what}: {gib:.1} GiB exceeds the {budget_gib} GiB budget; running the frozen backbone every step instead");
        return Ok(None);
    }
    let dev = m.device();
    let mut prog = Progress::new(
        &format!("backbone cache ({what}, {gib:.2} GiB)"),
        ws.len(),
        "windows",
    );
    let mut out = Vec::with_capacity(ws.len());
    for chunk in ws.chunks(batch_size.max(1)) {
        let input = Input::from_windows(chunk, views, frames);
        let mut tape = Tape::new();
        let mut f = Fwd::new(&mut tape, &m.store);
        let rep = fb.representation(&mut f, &input, &dev)?; // [B*V, T, J, R]
        out.extend(f.tape.value(rep).to_vec()?.chunks(per).map(|c| c.to_vec()));
        prog.set(out.len());
    }
    Ok(Some(out))
}
