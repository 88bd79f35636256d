//! Gap filling: a run of at most `max` frames without a pose, between two
//! frames with one, is filled by linear interpolation of every joint
//! coordinate between them (state [`PoseState::Interpolated`], confidence 0).
//! Longer gaps, and gaps at the start or the end of the sequence (with a pose
//! on one side only), stay missing. Holds at most `max + 1` frames.

use super::Stage;
use crate::error::Result;
use crate::infer::lift::{PoseFrame, PoseState};

/// The gap-filling stage.
#[derive(Debug)]
pub struct GapFill {
    max: usize,
    /// The last frame with a pose (the gap's left side).
    before: Option<PoseFrame>,
    /// Missing frames since `before`, while they might still be filled.
    gap: Vec<PoseFrame>,
    /// The current gap grew past `max`: its frames go out as they come.
    too_long: bool,
}

impl GapFill {
    /// Fill gaps of up to `max` frames.
    pub fn new(max: usize) -> GapFill {
        GapFill {
            max,
            before: None,
            gap: Vec::new(),
            too_long: false,
        }
    }
}

impl Stage for GapFill {
    fn push(&mut self, f: PoseFrame, out: &mut Vec<PoseFrame>) -> Result<()> {
        if f.state.has_pose() {
            if let Some(a) = self.before.filter(|_| !self.gap.is_empty()) {
                let n = self.gap.len() + 1;
                for (k, mut g) in self.gap.drain(..).enumerate() {
                    let s = (k + 1) as f32 / n as f32;
                    for j in 0..g.pose.len() {
                        for c in 0..3 {
                            g.pose[j][c] = a.pose[j][c] + s * (f.pose[j][c] - a.pose[j][c]);
                        }
                    }
                    g.state = PoseState::Interpolated;
                    g.confidence = 0.0;
                    g.joint_confidence = [0.0; crate::data::skeleton::J];
                    out.push(g);
                }
            }
            self.too_long = false;
            self.before = Some(f);
            out.push(f);
        } else if self.before.is_none() || self.too_long {
            out.push(f);
        } else {
            self.gap.push(f);
            if self.gap.len() > self.max {
                self.too_long = true;
                out.append(&mut self.gap);
            }
        }
        Ok(())
    }

    fn finish(&mut self, out: &mut Vec<PoseFrame>) -> Result<()> {
        out.append(&mut self.gap);
        Ok(())
    }

    fn lookahead(&self) -> usize {
        self.max + 1
    }
}
