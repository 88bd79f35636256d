//! Following the main subject when a frame shows several people.
//!
//! The first frame with anyone picks the person with the largest bounding box
//! weighted by mean confidence; later frames pick the person the tool tracked
//! under the same identity when exactly one person carries it, else the person
//! whose box centre is nearest the previous pick. People with no visible
//! keypoint are not candidates.

use crate::infer::source::frame::Person;

/// Bounding box (min x, min y, max x, max y) and mean confidence of the visible points.
fn bbox(p: &Person) -> Option<([f32; 4], f32)> {
    let vis: Vec<&[f32; 3]> = p.keypoints.iter().filter(|k| k[2] > 0.0).collect();
    if vis.is_empty() {
        return None;
    }
    let mut b = [f32::MAX, f32::MAX, f32::MIN, f32::MIN];
    for k in &vis {
        b[0] = b[0].min(k[0]);
        b[1] = b[1].min(k[1]);
        b[2] = b[2].max(k[0]);
        b[3] = b[3].max(k[1]);
    }
    Some((b, vis.iter().map(|k| k[2]).sum::<f32>() / vis.len() as f32))
}

/// The main-subject track of one view.
#[derive(Clone, Debug, Default)]
pub struct Tracker {
    /// Box centre and identity of the previous pick.
    prev: Option<([f32; 2], Option<i64>)>,
    /// Frames where more than one person was seen.
    pub multi: usize,
}

impl Tracker {
    /// The main subject among one frame's people.
    pub fn pick(&mut self, people: Vec<Person>) -> Option<Person> {
        let cands: Vec<(Person, [f32; 4], f32)> = people
            .into_iter()
            .filter_map(|p| bbox(&p).map(|(b, c)| (p, b, c)))
            .collect();
        if cands.len() > 1 {
            self.multi += 1;
        }
        let score = |b: &[f32; 4], c: f32| (b[2] - b[0]).max(1.0) * (b[3] - b[1]).max(1.0) * c;
        let centre = |b: &[f32; 4]| [(b[0] + b[2]) * 0.5, (b[1] + b[3]) * 0.5];
        let pick = match self.prev {
            None => cands
                .into_iter()
                .max_by(|a, b| score(&a.1, a.2).total_cmp(&score(&b.1, b.2))),
            Some((pc, id)) => {
                let same: Vec<usize> = (0..cands.len())
                    .filter(|&i| id.is_some() && cands[i].0.id == id)
                    .collect();
                if same.len() == 1 {
                    cands.into_iter().nth(same[0])
                } else {
                    cands.into_iter().min_by(|a, b| {
                        let d = |x: &[f32; 4]| {
                            let c = centre(x);
                            (c[0] - pc[0]).powi(2) + (c[1] - pc[1]).powi(2)
                        };
                        d(&a.1).total_cmp(&d(&b.1))
                    })
                }
            }
        };
        pick.map(|(p, b, _)| {
            self.prev = Some((centre(&b), p.id));
            p
        })
    }
}
