//! Motion-capture clips as pose sources: BVH files retargeted onto the rig of the
//! model's 24 SMPL-named joints (CMU, Mixamo, SMPL, MakeHuman and game-engine
//! joint names are recognised by densebody_body::bvh).

use crate::config::Split;
use crate::error::SynthError;
use crate::pose::MotionClip;
use densebody_body::BodyModel;
use std::path::{Path, PathBuf};

/// Where Debian's `assimp-testmodels` puts the CMU clips (subject 01).
pub const CMU_DIR: &str = "/usr/share/assimp/models/BVH";

/// The packaged CMU clips and their split: whole clips, never shared.
pub const CMU_CLIPS: [(&str, Split); 2] = [("01_01.bvh", Split::Train), ("01_03.bvh", Split::Test)];

/// DeepMimic clips (PyPI pybullet 3.2.7, zlib licence) converted to BVH by
/// tools/poses/deepmimic_to_bvh.py, embedded; split by whole clips.
pub const DEEPMIMIC_CLIPS: [(&str, &str, Split); 15] = [
    (
        "humanoid3d_backflip",
        include_str!("../../../assets/poses/deepmimic/humanoid3d_backflip.bvh"),
        Split::Train,
    ),
    (
        "humanoid3d_cartwheel",
        include_str!("../../../assets/poses/deepmimic/humanoid3d_cartwheel.bvh"),
        Split::Train,
    ),
    (
        "humanoid3d_crawl",
        include_str!("../../../assets/poses/deepmimic/humanoid3d_crawl.bvh"),
        Split::Train,
    ),
    (
        "humanoid3d_dance_a",
        include_str!("../../../assets/poses/deepmimic/humanoid3d_dance_a.bvh"),
        Split::Train,
    ),
    (
        "humanoid3d_dance_b",
        include_str!("../../../assets/poses/deepmimic/humanoid3d_dance_b.bvh"),
        Split::Test,
    ),
    (
        "humanoid3d_getup_facedown",
        include_str!("../../../assets/poses/deepmimic/humanoid3d_getup_facedown.bvh"),
        Split::Train,
    ),
    (
        "humanoid3d_getup_faceup",
        include_str!("../../../assets/poses/deepmimic/humanoid3d_getup_faceup.bvh"),
        Split::Train,
    ),
    (
        "humanoid3d_jump",
        include_str!("../../../assets/poses/deepmimic/humanoid3d_jump.bvh"),
        Split::Train,
    ),
    (
        "humanoid3d_kick",
        include_str!("../../../assets/poses/deepmimic/humanoid3d_kick.bvh"),
        Split::Train,
    ),
    (
        "humanoid3d_punch",
        include_str!("../../../assets/poses/deepmimic/humanoid3d_punch.bvh"),
        Split::Test,
    ),
    (
        "humanoid3d_roll",
        include_str!("../../../assets/poses/deepmimic/humanoid3d_roll.bvh"),
        Split::Train,
    ),
    (
        "humanoid3d_run",
        include_str!("../../../assets/poses/deepmimic/humanoid3d_run.bvh"),
        Split::Test,
    ),
    (
        "humanoid3d_spin",
        include_str!("../../../assets/poses/deepmimic/humanoid3d_spin.bvh"),
        Split::Train,
    ),
    (
        "humanoid3d_spinkick",
        include_str!("../../../assets/poses/deepmimic/humanoid3d_spinkick.bvh"),
        Split::Train,
    ),
    (
        "humanoid3d_walk",
        include_str!("../../../assets/poses/deepmimic/humanoid3d_walk.bvh"),
        Split::Train,
    ),
];

/// The DeepMimic clips are short 30 fps keyframe sequences: keep every frame.
pub const DEEPMIMIC_STEP_SECONDS: f64 = 1.0 / 30.0;

/// Seconds between kept frames (mocap at 120 fps repeats itself frame to frame).
pub const FRAME_STEP_SECONDS: f64 = 0.1;

/// Retargets parsed BVH text (named `name`) as a clip of `split`.
pub fn bvh_text_clip(
    text: &str,
    name: &str,
    model: &BodyModel,
    split: Split,
    step_seconds: f64,
) -> Result<MotionClip, SynthError> {
    let bvh = densebody_body::bvh::parse(text, name)?;
    clip_from_bvh(&bvh, name, name, model, split, step_seconds)
}

fn clip_from_bvh(
    bvh: &densebody_body::bvh::Bvh,
    name: &str,
    origin: &str,
    model: &BodyModel,
    split: Split,
    step_seconds: f64,
) -> Result<MotionClip, SynthError> {
    let rig = model.smpl24.rig;
    let motion = densebody_body::bvh::retarget(bvh, model, rig, &[], origin)?;
    let step = ((step_seconds * motion.fps).round() as usize).max(1);
    let frames: Vec<_> = motion.poses.into_iter().step_by(step).collect();
    if frames.is_empty() {
        return Err(SynthError::invalid(origin, "the motion has no frames"));
    }
    Ok(MotionClip {
        name: name.to_string(),
        rig,
        frames,
        split,
    })
}

/// Loads a BVH file as a clip of `split`, keeping one frame every `step_seconds`.
pub fn load_bvh_clip(
    path: &Path,
    model: &BodyModel,
    split: Split,
    step_seconds: f64,
) -> Result<MotionClip, SynthError> {
    let bvh = densebody_body::bvh::load(path)?;
    let origin = path.display().to_string();
    let name = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| origin.clone());
    clip_from_bvh(&bvh, &name, &origin, model, split, step_seconds)
}

/// The packaged CMU clips that exist on this machine, each in its fixed split.
pub fn builtin_clip_paths() -> Vec<(PathBuf, Split)> {
    CMU_CLIPS
        .iter()
        .map(|(f, s)| (Path::new(CMU_DIR).join(f), *s))
        .filter(|(p, _)| p.is_file())
        .collect()
}

/// Loads the built-in clips: the embedded DeepMimic clips, plus the packaged CMU
/// clips where installed (missing files are skipped).
pub fn builtin_clips(model: &BodyModel) -> Result<Vec<MotionClip>, SynthError> {
    let mut clips: Vec<MotionClip> = DEEPMIMIC_CLIPS
        .iter()
        .map(|(name, text, split)| bvh_text_clip(text, name, model, *split, DEEPMIMIC_STEP_SECONDS))
        .collect::<Result<_, _>>()?;
    for (p, s) in builtin_clip_paths() {
        clips.push(load_bvh_clip(&p, model, s, FRAME_STEP_SECONDS)?);
    }
    Ok(clips)
}
