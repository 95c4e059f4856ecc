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

/// Seconds between kept frames (mocap at 120 fps repeats itself frame to frame).
pub const FRAME_STEP_SECONDS: f64 = 0.1;

/// Loads a BVH file as a clip of `split`, keeping one frame every `step_seconds`.
pub fn load_bvh_clip(
    path: &Path,
    model: &BodyModel,
    split: Split,
    step_seconds: f64,
) -> Result<MotionClip, SynthError> {
    let bvh = densebody_body::bvh::load(path)?;
    let rig = model.smpl24.rig;
    let origin = path.display().to_string();
    let motion = densebody_body::bvh::retarget(&bvh, model, rig, &[], &origin)?;
    let step = ((step_seconds * motion.fps).round() as usize).max(1);
    let frames: Vec<_> = motion.poses.into_iter().step_by(step).collect();
    if frames.is_empty() {
        return Err(SynthError::invalid(path, "the motion has no frames"));
    }
    let name = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| origin.clone());
    Ok(MotionClip {
        name,
        rig,
        frames,
        split,
    })
}

/// The packaged CMU clips that exist on this machine, each in its fixed split.
pub fn builtin_clip_paths() -> Vec<(PathBuf, Split)> {
    CMU_CLIPS
        .iter()
        .map(|(f, s)| (Path::new(CMU_DIR).join(f), *s))
        .filter(|(p, _)| p.is_file())
        .collect()
}

/// Loads the packaged clips (missing files are skipped: the procedural sampler
/// still works without them).
pub fn builtin_clips(model: &BodyModel) -> Result<Vec<MotionClip>, SynthError> {
    builtin_clip_paths()
        .into_iter()
        .map(|(p, s)| load_bvh_clip(&p, model, s, FRAME_STEP_SECONDS))
        .collect()
}
