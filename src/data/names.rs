//! Mapping a source skeleton onto H36M-17 when no built-in map fits: a name
//! matcher for the common naming families, then a structural check that
//! refuses a wrong guess.
//!
//! Names are split into words (separators, camelCase, digits), namespace and
//! rig prefixes are dropped (`mixamorig:`, `Character1_`, `Bip01`, `CC_Base_`,
//! `DEF-`, ...), the side is read from `Left`/`Right`, `L`/`R`, `l_`/`_l`,
//! `.L`, or a leading `l`/`r` glued to a body word (`lfemur`), and the rest is
//! matched against synonyms: UpLeg/Thigh/Femur (weak: a sided Hip),
//! Leg/Shin/Knee/Tibia/Calf, Foot/Ankle, Arm/UpperArm/Humerus/Shldr (weak:
//! Shoulder, which is the clavicle in MotionBuilder names and the upper arm in
//! MocapBank's), ForeArm/Elbow/Radius, Hand/Wrist, Spine/Chest/Back/Abdomen,
//! Neck, Head, and Head End/Top/Nub/Site.
//!
//! The map is then built along the tree: each knee is the topmost shin-word
//! joint of its side, its hip the topmost thigh-word ancestor, its ankle the
//! topmost foot-word descendant (arms likewise); the pelvis is where the
//! legs and the spine meet, the thorax the first neck joint (else where the arms meet), the
//! spine the joint between pelvis and thorax nearest their midpoint in the
//! rest pose. [`check`] then tests any map against the tree and the rest
//! pose: hip → knee → ankle and shoulder → elbow → wrist chains, arms from
//! the upper spine, plausible bone-length ratios, and toes pointing forward.
//!
//! One file though past 600 lines (about 45 of them its unit tests): the
//! matcher and the structural check share the part labels and the tree walk,
//! and the check is what keeps a guess honest; apart they would be read together.

use crate::data::skeleton::{h36m, JointMap, H36M_NAMES, J};
use glam::DVec3;

/// A source skeleton as the matcher sees it: joints in parents-first order
/// and their positions in the rest pose (every rotation zero).
#[derive(Clone, Debug)]
pub struct Skeleton {
    pub names: Vec<String>,
    pub parents: Vec<Option<usize>>,
    pub rest: Vec<DVec3>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Side {
    L,
    R,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Part {
    Pelvis,
    Spine,
    Neck,
    Head,
    HeadEnd,
    Collar,
    /// "Shoulder": the clavicle or the upper arm, decided by the tree.
    Shoulder,
    UpperArm,
    Forearm,
    Hand,
    /// A bone from the pelvis centre to the hip (CMU's LHipJoint, Daz's lButtock).
    HipJoint,
    /// A sided "Hip": the thigh's start unless a thigh word is found.
    Hip,
    Thigh,
    Shin,
    Foot,
    Toe,
    Other,
}

/// Words of a name, lower case, with namespace and rig prefixes removed.
fn words(name: &str) -> Vec<String> {
    let name = name.rsplit([':', '|']).next().unwrap_or(name);
    let chars: Vec<char> = name.chars().collect();
    let mut out: Vec<String> = Vec::new();
    let mut cur = String::new();
    for (i, &c) in chars.iter().enumerate() {
        if !c.is_alphanumeric() {
            if !cur.is_empty() {
                out.push(std::mem::take(&mut cur));
            }
            continue;
        }
        if let Some(&p) = cur.chars().last().as_ref() {
            let next_lower = chars.get(i + 1).is_some_and(|n| n.is_lowercase());
            let boundary = (p.is_lowercase() && c.is_uppercase())
                || (p.is_uppercase() && c.is_uppercase() && next_lower)
                || (p.is_ascii_digit() != c.is_ascii_digit());
            if boundary {
                out.push(std::mem::take(&mut cur));
            }
        }
        cur.push(c);
    }
    if !cur.is_empty() {
        out.push(cur);
    }
    let prefixes = [
        "bip",
        "mixamorig",
        "character",
        "cc",
        "base",
        "def",
        "org",
        "mch",
        "jnt",
    ];
    out.into_iter()
        .map(|w| w.to_lowercase())
        .filter(|w| !w.chars().all(|c| c.is_ascii_digit()) && !prefixes.contains(&w.as_str()))
        .collect()
}

/// Body words a glued side letter may stand before (`lfemur`, `rhipjoint`).
const GLUE: [&str; 22] = [
    "hip", "femur", "tibia", "foot", "toe", "thigh", "shin", "knee", "ankle", "leg", "upleg",
    "clavicle", "collar", "humerus", "radius", "wrist", "hand", "finger", "thumb", "shoulder",
    "arm", "forearm",
];

fn side_and_words(name: &str) -> (Option<Side>, Vec<String>) {
    let mut ws = words(name);
    let mut side = None;
    ws.retain(|w| {
        let s = match w.as_str() {
            "left" | "l" | "lf" | "lft" => Some(Side::L),
            "right" | "r" | "rt" | "rgt" => Some(Side::R),
            _ => None,
        };
        if s.is_some() && side.is_none() {
            side = s;
            false
        } else {
            s.is_none()
        }
    });
    if side.is_none() {
        if let Some(first) = ws.first_mut() {
            for (prefix, s) in [
                ("left", Side::L),
                ("right", Side::R),
                ("l", Side::L),
                ("r", Side::R),
            ] {
                if let Some(rest) = first.strip_prefix(prefix) {
                    if GLUE.iter().any(|g| rest.starts_with(g)) {
                        side = Some(s);
                        *first = rest.to_string();
                        break;
                    }
                }
            }
        }
    }
    (side, ws)
}

fn label(name: &str) -> (Option<Side>, Part) {
    let (side, mut ws) = side_and_words(name);
    // End markers are whole words (`Head_end`, `HeadTop_End`, `HeadNub`), or a
    // head name glued to one (`headend`); `lShldrBend` ends in "end" too.
    let markers = ["end", "nub", "top", "tip", "site"];
    let mut terminal = false;
    while ws.len() > 1 && ws.last().is_some_and(|w| markers.contains(&w.as_str())) {
        ws.pop();
        terminal = true;
    }
    let core = ws.concat();
    let has = |ws: &[&str]| ws.iter().any(|w| core.contains(w));
    let glued_head =
        ["headend", "headtop", "headnub", "headtopend", "headsite"].contains(&core.as_str());
    let base = if glued_head { "head" } else { core.as_str() };
    terminal |= glued_head;
    let part = if core.is_empty() {
        Part::Other
    } else if terminal {
        if base.contains("head") && side.is_none() {
            Part::HeadEnd
        } else {
            Part::Other
        }
    } else if has(&[
        "thumb", "index", "middle", "ring", "pinky", "pinkie", "finger", "carpal",
    ]) || (side.is_some() && core.starts_with("mid"))
        || has(&[
            "eye", "jaw", "tongue", "brow", "teeth", "cheek", "nose", "mouth",
        ])
        || core == "ear"
    {
        Part::Other
    } else if has(&["toe", "ball"]) {
        Part::Toe
    } else if has(&["foot", "ankle"]) {
        Part::Foot
    } else if has(&["hipjoint", "buttock"]) {
        Part::HipJoint
    } else if has(&["upleg", "upperleg", "thigh", "femur"]) {
        Part::Thigh
    } else if has(&["shin", "knee", "tibia", "calf", "lowerleg", "leg", "crus"]) {
        Part::Shin
    } else if has(&["forearm", "lowerarm", "elbow", "radius", "ulna"]) {
        Part::Forearm
    } else if has(&["uparm", "upperarm", "humerus", "shldr", "arm"]) {
        Part::UpperArm
    } else if has(&["collar", "clavicle", "clav", "scapula"]) {
        Part::Collar
    } else if has(&["shoulder"]) {
        Part::Shoulder
    } else if has(&["hand", "wrist", "palm"]) {
        Part::Hand
    } else if side.is_some() && has(&["hip"]) {
        Part::Hip
    } else if has(&["neck"]) {
        Part::Neck
    } else if has(&["head", "skull"]) {
        Part::Head
    } else if has(&["hips", "hip", "pelvis", "root"]) {
        Part::Pelvis
    } else if has(&[
        "spine", "chest", "back", "abdomen", "torso", "waist", "thorax", "belly", "lumbar",
    ]) {
        Part::Spine
    } else {
        Part::Other
    };
    let limb = !matches!(
        part,
        Part::Pelvis | Part::Spine | Part::Neck | Part::Head | Part::HeadEnd | Part::Other
    );
    match (limb, side) {
        (true, Some(_)) | (false, None) => (side, part),
        _ => (side, Part::Other),
    }
}

/// Tree queries over a [`Skeleton`].
struct Tree<'a> {
    sk: &'a Skeleton,
    depth: Vec<usize>,
}

impl<'a> Tree<'a> {
    fn new(sk: &'a Skeleton) -> Self {
        let mut depth = vec![0usize; sk.parents.len()];
        for (i, p) in sk.parents.iter().enumerate() {
            if let Some(p) = *p {
                depth[i] = depth[p] + 1;
            }
        }
        Tree { sk, depth }
    }
    /// `a` is a proper ancestor of `d`.
    fn above(&self, a: usize, d: usize) -> bool {
        let mut c = self.sk.parents[d];
        while let Some(p) = c {
            if p == a {
                return true;
            }
            if self.depth[p] < self.depth[a] {
                return false;
            }
            c = self.sk.parents[p];
        }
        false
    }
    fn lca(&self, mut a: usize, mut b: usize) -> Option<usize> {
        while a != b {
            let (deep, other) = if self.depth[a] >= self.depth[b] {
                (a, b)
            } else {
                (b, a)
            };
            a = self.sk.parents[deep]?;
            b = other;
        }
        Some(a)
    }
    fn topmost(&self, it: impl Iterator<Item = usize>) -> Option<usize> {
        it.min_by_key(|&i| (self.depth[i], i))
    }
    fn deepest(&self, it: impl Iterator<Item = usize>) -> Option<usize> {
        it.max_by_key(|&i| (self.depth[i], usize::MAX - i))
    }
}

/// Guess a map from the joint names and the tree.
///
/// # Errors
/// A sentence saying which H36M joint the names do not give.
pub fn guess(sk: &Skeleton) -> std::result::Result<JointMap, String> {
    let labels: Vec<(Option<Side>, Part)> = sk.names.iter().map(|n| label(n)).collect();
    let t = Tree::new(sk);
    let n = sk.names.len();
    let of = |side: Option<Side>, part: Part| {
        let labels = &labels;
        (0..n).filter(move |&i| labels[i] == (side, part))
    };
    let name = |i: usize| sk.names[i].clone();
    let mut sources: Vec<Vec<String>> = vec![Vec::new(); J];
    let mut legs = [[0usize; 3]; 2];
    let mut arms = [[0usize; 3]; 2];
    for (k, side) in [Side::L, Side::R].into_iter().enumerate() {
        let sn = if side == Side::L { "left" } else { "right" };
        let knee = t
            .topmost(of(Some(side), Part::Shin))
            .ok_or_else(|| format!("no {sn} knee/shin joint (Leg, Shin, Knee, Tibia, Calf)"))?;
        let hip = t
            .topmost(of(Some(side), Part::Thigh).filter(|&i| t.above(i, knee)))
            .or_else(|| t.topmost(of(Some(side), Part::Hip).filter(|&i| t.above(i, knee))))
            .ok_or_else(|| {
                format!(
                    "no {sn} thigh joint (UpLeg, Thigh, Femur, Hip) above {}",
                    name(knee)
                )
            })?;
        let ankle = t
            .topmost(of(Some(side), Part::Foot).filter(|&i| t.above(knee, i)))
            .ok_or_else(|| format!("no {sn} foot/ankle joint below {}", name(knee)))?;
        legs[k] = [hip, knee, ankle];
        let elbow = t
            .topmost(of(Some(side), Part::Forearm))
            .ok_or_else(|| format!("no {sn} elbow joint (ForeArm, Elbow, Radius)"))?;
        let shoulder = t
            .topmost(of(Some(side), Part::UpperArm).filter(|&i| t.above(i, elbow)))
            .or_else(|| t.deepest(of(Some(side), Part::Shoulder).filter(|&i| t.above(i, elbow))))
            .ok_or_else(|| {
                format!(
                    "no {sn} upper-arm joint (Arm, UpperArm, Humerus, Shoulder) above {}",
                    name(elbow)
                )
            })?;
        let wrist = t
            .topmost(of(Some(side), Part::Hand).filter(|&i| t.above(elbow, i)))
            .ok_or_else(|| format!("no {sn} hand/wrist joint below {}", name(elbow)))?;
        arms[k] = [shoulder, elbow, wrist];
    }
    // The pelvis: where the legs and the spine meet.
    let pelvis = t
        .lca(legs[0][0], legs[1][0])
        .and_then(|p| t.lca(p, arms[0][0]))
        .ok_or("the legs and arms are in different trees")?;
    let thorax = t
        .topmost(of(None, Part::Neck).filter(|&i| t.above(pelvis, i)))
        .or_else(|| t.lca(arms[0][0], arms[1][0]))
        .ok_or("no neck joint, and the arms are in different trees")?;
    let head = t
        .topmost(of(None, Part::Head).filter(|&i| t.above(thorax, i)))
        .ok_or_else(|| format!("no head joint below {}", name(thorax)))?;
    let top = t.topmost(of(None, Part::HeadEnd).filter(|&i| t.above(head, i)));
    // The spine: on the path pelvis -> thorax, nearest their midpoint at rest.
    let mid = (sk.rest[pelvis] + sk.rest[thorax]) * 0.5;
    let mut path = Vec::new();
    let mut c = sk.parents[thorax];
    while let Some(p) = c {
        if p == pelvis {
            break;
        }
        path.push(p);
        c = sk.parents[p];
    }
    let spine = path.iter().copied().min_by(|&a, &b| {
        (sk.rest[a] - mid)
            .length()
            .total_cmp(&(sk.rest[b] - mid).length())
    });
    let set = |s: &mut Vec<Vec<String>>, j: usize, v: &[usize]| {
        s[j] = v.iter().map(|&i| name(i)).collect()
    };
    set(&mut sources, h36m::PELVIS, &[pelvis]);
    for (k, (hip, knee, ankle, sh, el, wr)) in [
        (
            h36m::L_HIP,
            h36m::L_KNEE,
            h36m::L_ANKLE,
            h36m::L_SHOULDER,
            h36m::L_ELBOW,
            h36m::L_WRIST,
        ),
        (
            h36m::R_HIP,
            h36m::R_KNEE,
            h36m::R_ANKLE,
            h36m::R_SHOULDER,
            h36m::R_ELBOW,
            h36m::R_WRIST,
        ),
    ]
    .into_iter()
    .enumerate()
    {
        set(&mut sources, hip, &[legs[k][0]]);
        set(&mut sources, knee, &[legs[k][1]]);
        set(&mut sources, ankle, &[legs[k][2]]);
        set(&mut sources, sh, &[arms[k][0]]);
        set(&mut sources, el, &[arms[k][1]]);
        set(&mut sources, wr, &[arms[k][2]]);
    }
    match spine {
        Some(s) => set(&mut sources, h36m::SPINE, &[s]),
        None => set(&mut sources, h36m::SPINE, &[pelvis, thorax]),
    }
    set(&mut sources, h36m::THORAX, &[thorax]);
    match top {
        Some(top) => {
            set(&mut sources, h36m::NOSE, &[head]);
            set(&mut sources, h36m::HEAD, &[top]);
        }
        None => {
            set(&mut sources, h36m::NOSE, &[thorax, head]);
            set(&mut sources, h36m::HEAD, &[head]);
        }
    }
    Ok(JointMap {
        name: "guessed from the joint names".into(),
        sources,
    })
}

/// What is wrong with `map` on this skeleton (empty: nothing found): the
/// tree relations of H36M's chains, bone-length ratios in the rest pose, and
/// the toes (when the names give them) pointing forward of left × up.
pub fn check(map: &JointMap, sk: &Skeleton) -> Vec<String> {
    let t = Tree::new(sk);
    let index = |s: &str| sk.names.iter().position(|n| n == s);
    let idx: Vec<Vec<usize>> = map
        .sources
        .iter()
        .map(|v| v.iter().filter_map(|s| index(s)).collect())
        .collect();
    let mut problems = Vec::new();
    if idx.len() != J || idx.iter().any(|v| v.is_empty()) {
        problems.push("the map does not name a file joint for every H36M joint".into());
        return problems;
    }
    let one = |j: usize| (idx[j].len() == 1).then(|| idx[j][0]);
    let pos = |j: usize| idx[j].iter().map(|&i| sk.rest[i]).sum::<DVec3>() / idx[j].len() as f64;
    let what = |j: usize| format!("{} ({})", H36M_NAMES[j], map.sources[j].join("+"));
    use h36m::*;
    let chains = [
        (PELVIS, L_HIP),
        (L_HIP, L_KNEE),
        (L_KNEE, L_ANKLE),
        (PELVIS, R_HIP),
        (R_HIP, R_KNEE),
        (R_KNEE, R_ANKLE),
        (PELVIS, L_SHOULDER),
        (L_SHOULDER, L_ELBOW),
        (L_ELBOW, L_WRIST),
        (PELVIS, R_SHOULDER),
        (R_SHOULDER, R_ELBOW),
        (R_ELBOW, R_WRIST),
        (PELVIS, THORAX),
    ];
    for (a, d) in chains {
        if let (Some(ia), Some(id)) = (one(a), one(d)) {
            if !t.above(ia, id) {
                problems.push(format!("{} is not below {} in the tree", what(d), what(a)));
            }
        }
    }
    for (arm, leg) in [
        (L_SHOULDER, L_HIP),
        (L_SHOULDER, R_HIP),
        (R_SHOULDER, L_HIP),
        (R_SHOULDER, R_HIP),
        (L_KNEE, R_HIP),
        (R_KNEE, L_HIP),
    ] {
        if let (Some(ia), Some(il)) = (one(arm), one(leg)) {
            if ia == il || t.above(il, ia) {
                problems.push(format!("{} hangs from the leg {}", what(arm), what(leg)));
            }
        }
    }
    let torso = (pos(THORAX) - pos(PELVIS)).length();
    for sh in [L_SHOULDER, R_SHOULDER] {
        if let (Some(is), Some(it), Some(ip)) = (one(sh), one(THORAX), one(PELVIS)) {
            if let Some(b) = t.lca(is, it) {
                if b == ip || t.above(b, ip) || (sk.rest[b] - sk.rest[ip]).length() < 0.25 * torso {
                    problems.push(format!(
                        "{} does not branch from the upper spine (it meets the spine at {}, near the pelvis)",
                        what(sh),
                        sk.names[b]
                    ));
                }
            }
        }
    }
    let len = |a: usize, b: usize| (pos(a) - pos(b)).length();
    let bones = [
        ("left thigh", L_HIP, L_KNEE),
        ("left shin", L_KNEE, L_ANKLE),
        ("right thigh", R_HIP, R_KNEE),
        ("right shin", R_KNEE, R_ANKLE),
        ("left upper arm", L_SHOULDER, L_ELBOW),
        ("left forearm", L_ELBOW, L_WRIST),
        ("right upper arm", R_SHOULDER, R_ELBOW),
        ("right forearm", R_ELBOW, R_WRIST),
        ("torso", PELVIS, THORAX),
        ("hip width", L_HIP, R_HIP),
    ];
    let l: Vec<f64> = bones.iter().map(|b| len(b.1, b.2)).collect();
    let scale = l.iter().copied().fold(0.0, f64::max);
    if !(scale.is_finite() && scale > 0.0) {
        problems.push("the rest pose has no extent".into());
        return problems;
    }
    for (b, &v) in bones.iter().zip(&l) {
        if v < 1e-3 * scale {
            problems.push(format!(
                "the {} ({} → {}) has zero length",
                b.0,
                map.sources[b.1].join("+"),
                map.sources[b.2].join("+")
            ));
        }
    }
    if !problems.is_empty() {
        return problems;
    }
    // (numerator, denominator, allowed range): generous human proportions.
    // Captured skeletons are fitted per subject and can be odd: CMU subject
    // 05's forearm is 0.45 times its upper arm (2.44 vs 5.42 inches, in every
    // exporter's file of that subject), so segment-to-segment ratios allow
    // 0.35-2.85 (a factor 2.85 either way); a wrong guess (a joint taken from
    // the wrong chain) fails the tree checks above or gives a zero length.
    let ratios = [
        (1, 0, 0.35, 2.85),
        (3, 2, 0.35, 2.85),
        (5, 4, 0.35, 2.85),
        (7, 6, 0.35, 2.85),
        (0, 2, 0.8, 1.25),
        (1, 3, 0.8, 1.25),
        (4, 6, 0.8, 1.25),
        (5, 7, 0.8, 1.25),
        (4, 0, 0.3, 1.5),
        (8, 0, 0.3, 3.0),
        (9, 0, 0.05, 1.5),
    ];
    for (a, b, lo, hi) in ratios {
        let r = l[a] / l[b];
        if !(lo..=hi).contains(&r) {
            problems.push(format!(
                "the {} is {r:.2} times the {} (expected {lo}-{hi}): {} {:.3}, {} {:.3} file units",
                bones[a].0, bones[b].0, bones[a].0, l[a], bones[b].0, l[b]
            ));
        }
    }
    // Toes forward of left x up (right-handed axes), when the names give toes.
    let labels: Vec<(Option<Side>, Part)> = sk.names.iter().map(|n| label(n)).collect();
    let toe = |side: Side, ankle: usize| {
        t.topmost(
            (0..sk.names.len())
                .filter(|&i| labels[i] == (Some(side), Part::Toe) && t.above(ankle, i)),
        )
    };
    if let (Some(al), Some(ar)) = (one(L_ANKLE), one(R_ANKLE)) {
        if let (Some(tl), Some(tr)) = (toe(Side::L, al), toe(Side::R, ar)) {
            let fwd = (pos(L_HIP) - pos(R_HIP)).cross(pos(THORAX) - pos(PELVIS));
            let toes = (sk.rest[tl] - sk.rest[al]) + (sk.rest[tr] - sk.rest[ar]);
            if fwd.dot(toes) < -0.3 * fwd.length() * toes.length() {
                problems.push(format!(
                    "the toes ({}, {}) point backwards: left and right look swapped (or the file's axes are left-handed)",
                    sk.names[tl], sk.names[tr]
                ));
            }
        }
    }
    problems
}

/// The map as a JSON object that `--mapping` reads.
pub fn to_json(map: &JointMap) -> String {
    let mut obj = serde_json::Map::new();
    for (h, s) in H36M_NAMES.iter().zip(&map.sources) {
        let v = if s.len() == 1 {
            serde_json::Value::String(s[0].clone())
        } else {
            serde_json::json!(s)
        };
        obj.insert(h.to_string(), v);
    }
    serde_json::to_string_pretty(&serde_json::Value::Object(obj)).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_split_into_side_and_part() {
        let cases: [(&str, Option<Side>, Part); 32] = [
            ("mixamorig:LeftUpLeg", Some(Side::L), Part::Thigh),
            ("mixamorig:HeadTop_End", None, Part::HeadEnd),
            ("LHipJoint", Some(Side::L), Part::HipJoint),
            ("LeftHip", Some(Side::L), Part::Hip),
            ("Hips", None, Part::Pelvis),
            ("hip", None, Part::Pelvis),
            ("lfemur", Some(Side::L), Part::Thigh),
            ("rtibia", Some(Side::R), Part::Shin),
            ("lowerback", None, Part::Spine),
            ("rhipjoint", Some(Side::R), Part::HipJoint),
            ("Bip01 L Calf", Some(Side::L), Part::Shin),
            ("Bip01_R_UpperArm", Some(Side::R), Part::UpperArm),
            ("Bip01 HeadNub", None, Part::HeadEnd),
            ("CC_Base_L_Forearm", Some(Side::L), Part::Forearm),
            ("CC_Base_R_Upperarm", Some(Side::R), Part::UpperArm),
            ("DEF-thigh.L", Some(Side::L), Part::Thigh),
            ("DEF-upper_arm.R.001", Some(Side::R), Part::UpperArm),
            ("thigh_l", Some(Side::L), Part::Thigh),
            ("l_shin", Some(Side::L), Part::Shin),
            ("lShldrBend", Some(Side::L), Part::UpperArm),
            ("rForearmTwist", Some(Side::R), Part::Forearm),
            ("LeftShoulder", Some(Side::L), Part::Shoulder),
            ("LeftCollar", Some(Side::L), Part::Collar),
            ("LeftHandIndex1", Some(Side::L), Part::Other),
            ("rMid1", Some(Side::R), Part::Other),
            ("leftEye", Some(Side::L), Part::Other),
            ("Head_end", None, Part::HeadEnd),
            ("LeftToe_End", Some(Side::L), Part::Other),
            ("Character1_RightFoot", Some(Side::R), Part::Foot),
            ("neckLower", None, Part::Neck),
            ("lThighBend", Some(Side::L), Part::Thigh),
            ("headend", None, Part::HeadEnd),
        ];
        for (n, s, p) in cases {
            assert_eq!(label(n), (s, p), "{n}");
        }
    }
}
