//! The order of a window's views. A user lists cameras in an order the model
//! cannot know (and real cameras are not evenly spaced), so training may hand
//! each window's views over in a random order ([`ViewOrder`]); a multi-view
//! model then cannot tie its view slots (STA-TFM's view embeddings) to a
//! place in the rig. The permutation moves every view-indexed tensor of a
//! window together (2D, pixels, mask, cameras) and, for a frozen backbone's
//! cached output, its view blocks.
//! Legend: V views, T frames, J joints, R representation channels.

use super::Window;
use crate::data::skeleton::J;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// How training orders each window's views.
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
pub enum ViewOrder {
    /// The dataset's order: cameras around the subject from the rig's first
    /// (the paper's; what checkpoints from before this choice were trained with).
    #[default]
    Given,
    /// Around the ring from a random start, in a random direction.
    Ring,
    /// Any permutation, uniformly.
    Shuffle,
}

impl ViewOrder {
    /// A permutation of `views` slots: slot k of the new order holds view `perm[k]`.
    pub fn draw(self, views: usize, rng: &mut ChaCha8Rng) -> Vec<usize> {
        match self {
            ViewOrder::Given => (0..views).collect(),
            ViewOrder::Ring => {
                let start = rng.random_range(0..views.max(1));
                let back = rng.random_bool(0.5);
                (0..views)
                    .map(|k| {
                        let step = if back { views - k } else { k };
                        (start + step) % views
                    })
                    .collect()
            }
            ViewOrder::Shuffle => {
                let mut p: Vec<usize> = (0..views).collect();
                for k in (1..views).rev() {
                    p.swap(k, rng.random_range(0..=k));
                }
                p
            }
        }
    }
}

/// Reorder the blocks of `data` ([V, per] flattened) so block k is old block `perm[k]`.
pub fn permute_blocks(data: &[f32], perm: &[usize]) -> Vec<f32> {
    let per = data.len() / perm.len().max(1);
    perm.iter()
        .flat_map(|&v| data[v * per..(v + 1) * per].iter().copied())
        .collect()
}

impl Window {
    /// The window with its views in the order `perm` (slot k holds view `perm[k]`):
    /// x2d, x2d_px [V, T, J, 3], mask [V, T] and cameras [V, 18] move together.
    ///
    /// # Panics
    /// When `perm` is not as long as the window has views (a programming error).
    pub fn with_view_order(&self, perm: &[usize]) -> Window {
        let v = perm.len();
        assert!(
            v > 0 && self.mask.len() % v == 0 && self.cameras.len() == 18 * v,
            "with_view_order: {} views in the permutation, the window has masks of {} and cameras of {}",
            v,
            self.mask.len(),
            self.cameras.len()
        );
        debug_assert_eq!(self.x2d.len(), self.mask.len() * J * 3);
        Window {
            x2d: permute_blocks(&self.x2d, perm),
            x2d_px: permute_blocks(&self.x2d_px, perm),
            mask: permute_blocks(&self.mask, perm),
            cameras: permute_blocks(&self.cameras, perm),
            ..self.clone()
        }
    }
}
