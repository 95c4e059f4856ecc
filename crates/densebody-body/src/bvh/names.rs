//! Joint-name maps from common skeleton conventions to the 24 SMPL joints
//! (`SMPL24_NAMES` index order). docs/rigs.md lists the same tables.

/// A skeleton naming convention.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NameConvention {
    /// SMPL names, snake_case (`left_hip`) or original (`L_Hip`).
    Smpl,
    /// CMU mocap BVH (cgspeed conversion, e.g. Debian's 01_01.bvh) and our `cmu_mb` rig.
    Cmu,
    /// Mixamo, with or without the `mixamorig:` namespace.
    Mixamo,
    /// Unreal-mannequin-like names (`thigh_l`, `spine_01`), our `game_engine` rig.
    GameEngine,
    /// MakeHuman / Anny default skeleton (`upperleg01.L`, `spine04`).
    MakeHuman,
}

/// (name, SMPL-24 index) pairs per convention. Names are compared case-insensitively
/// after stripping a namespace prefix (`mixamorig:Hips` -> `Hips`).
const CMU: &[(&str, usize)] = &[
    ("Hips", 0),
    ("LeftUpLeg", 1),
    ("RightUpLeg", 2),
    ("LowerBack", 3),
    ("LeftLeg", 4),
    ("RightLeg", 5),
    ("Spine", 6),
    ("LeftFoot", 7),
    ("RightFoot", 8),
    ("Spine1", 9),
    ("LeftToeBase", 10),
    ("RightToeBase", 11),
    ("Neck", 12),
    ("LeftShoulder", 13),
    ("RightShoulder", 14),
    ("Head", 15),
    ("LeftArm", 16),
    ("RightArm", 17),
    ("LeftForeArm", 18),
    ("RightForeArm", 19),
    ("LeftHand", 20),
    ("RightHand", 21),
    ("LeftFingerBase", 22),
    ("RightFingerBase", 23),
];

const MIXAMO: &[(&str, usize)] = &[
    ("Hips", 0),
    ("LeftUpLeg", 1),
    ("RightUpLeg", 2),
    ("Spine", 3),
    ("LeftLeg", 4),
    ("RightLeg", 5),
    ("Spine1", 6),
    ("LeftFoot", 7),
    ("RightFoot", 8),
    ("Spine2", 9),
    ("LeftToeBase", 10),
    ("RightToeBase", 11),
    ("Neck", 12),
    ("LeftShoulder", 13),
    ("RightShoulder", 14),
    ("Head", 15),
    ("LeftArm", 16),
    ("RightArm", 17),
    ("LeftForeArm", 18),
    ("RightForeArm", 19),
    ("LeftHand", 20),
    ("RightHand", 21),
    ("LeftHandMiddle1", 22),
    ("RightHandMiddle1", 23),
];

const GAME_ENGINE: &[(&str, usize)] = &[
    ("pelvis", 0),
    ("thigh_l", 1),
    ("thigh_r", 2),
    ("spine_01", 3),
    ("calf_l", 4),
    ("calf_r", 5),
    ("spine_02", 6),
    ("foot_l", 7),
    ("foot_r", 8),
    ("spine_03", 9),
    ("ball_l", 10),
    ("ball_r", 11),
    ("neck_01", 12),
    ("clavicle_l", 13),
    ("clavicle_r", 14),
    ("head", 15),
    ("upperarm_l", 16),
    ("upperarm_r", 17),
    ("lowerarm_l", 18),
    ("lowerarm_r", 19),
    ("hand_l", 20),
    ("hand_r", 21),
    ("middle_01_l", 22),
    ("middle_01_r", 23),
];

/// MakeHuman/Anny names; some SMPL joints have two spellings (our `body` rig has
/// `toes.L`/`knuckles.L`, the full `default` rig `toe3-1.L`/`finger3-1.L`).
const MAKEHUMAN: &[(&str, usize)] = &[
    ("root", 0),
    ("upperleg01.L", 1),
    ("upperleg01.R", 2),
    ("spine04", 3),
    ("lowerleg01.L", 4),
    ("lowerleg01.R", 5),
    ("spine02", 6),
    ("foot.L", 7),
    ("foot.R", 8),
    ("spine01", 9),
    ("toes.L", 10),
    ("toe3-1.L", 10),
    ("toes.R", 11),
    ("toe3-1.R", 11),
    ("neck01", 12),
    ("clavicle.L", 13),
    ("clavicle.R", 14),
    ("head", 15),
    ("upperarm01.L", 16),
    ("upperarm01.R", 17),
    ("lowerarm01.L", 18),
    ("lowerarm01.R", 19),
    ("wrist.L", 20),
    ("wrist.R", 21),
    ("knuckles.L", 22),
    ("finger3-1.L", 22),
    ("knuckles.R", 23),
    ("finger3-1.R", 23),
];

const SMPL_ORIGINAL: [&str; 24] = [
    "Pelvis",
    "L_Hip",
    "R_Hip",
    "Spine1",
    "L_Knee",
    "R_Knee",
    "Spine2",
    "L_Ankle",
    "R_Ankle",
    "Spine3",
    "L_Foot",
    "R_Foot",
    "Neck",
    "L_Collar",
    "R_Collar",
    "Head",
    "L_Shoulder",
    "R_Shoulder",
    "L_Elbow",
    "R_Elbow",
    "L_Wrist",
    "R_Wrist",
    "L_Hand",
    "R_Hand",
];

/// The name without a namespace prefix (`mixamorig:Hips`, `mixamorig1:Hips` -> `Hips`).
pub fn strip_namespace(name: &str) -> &str {
    name.rsplit(':').next().unwrap_or(name).trim()
}

impl NameConvention {
    /// All conventions, in detection tie-break order.
    pub const ALL: [NameConvention; 5] = [
        NameConvention::Smpl,
        NameConvention::Cmu,
        NameConvention::Mixamo,
        NameConvention::GameEngine,
        NameConvention::MakeHuman,
    ];

    /// The convention's name table: (joint name, SMPL-24 index).
    pub fn table(self) -> Vec<(&'static str, usize)> {
        match self {
            NameConvention::Smpl => crate::model::SMPL24_NAMES
                .iter()
                .copied()
                .zip(0..)
                .collect(),
            NameConvention::Cmu => CMU.to_vec(),
            NameConvention::Mixamo => MIXAMO.to_vec(),
            NameConvention::GameEngine => GAME_ENGINE.to_vec(),
            NameConvention::MakeHuman => MAKEHUMAN.to_vec(),
        }
    }

    /// SMPL-24 index of a joint name in this convention.
    pub fn smpl_index(self, name: &str) -> Option<usize> {
        let n = strip_namespace(name);
        if self == NameConvention::Smpl {
            if let Some(i) = SMPL_ORIGINAL.iter().position(|s| s.eq_ignore_ascii_case(n)) {
                return Some(i);
            }
        }
        self.table()
            .into_iter()
            .find(|(s, _)| s.eq_ignore_ascii_case(n))
            .map(|(_, i)| i)
    }

    /// The convention that names the most of `names` (CMU and Mixamo share many names:
    /// CMU's `LowerBack`/`LHipJoint` and Mixamo's `Spine2` decide between them).
    pub fn detect<S: AsRef<str>>(names: &[S]) -> NameConvention {
        let has = |w: &str| {
            names
                .iter()
                .any(|n| strip_namespace(n.as_ref()).eq_ignore_ascii_case(w))
        };
        if has("LowerBack") || has("LHipJoint") {
            return NameConvention::Cmu;
        }
        let score = |c: NameConvention| {
            names
                .iter()
                .filter(|n| c.smpl_index(n.as_ref()).is_some())
                .count()
        };
        let mut best = NameConvention::Smpl;
        let mut best_score = score(best);
        for c in NameConvention::ALL {
            let s = score(c);
            if s > best_score {
                best = c;
                best_score = s;
            }
        }
        best
    }
}

/// Per joint, its SMPL-24 index under the detected convention (each SMPL joint used at
/// most once: the first joint with the name wins).
pub fn smpl_index<S: AsRef<str>>(names: &[S]) -> Vec<Option<usize>> {
    let conv = NameConvention::detect(names);
    let mut used = [false; 24];
    names
        .iter()
        .map(|n| {
            let i = conv.smpl_index(n.as_ref())?;
            if used[i] {
                return None;
            }
            used[i] = true;
            Some(i)
        })
        .collect()
}
