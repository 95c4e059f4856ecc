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

/// The `format` of a pose-corpus manifest (tools/poses/cmu_corpus.py, docs/poses.md).
pub const CORPUS_FORMAT: &str = "densebody-pose-corpus/1";

/// The manifest's file name inside a corpus folder.
pub const CORPUS_MANIFEST: &str = "manifest.json";

/// The splits a corpus may hold; `val` is never drawn by `synth`.
pub const CORPUS_SPLITS: [&str; 3] = ["train", "val", "test"];

#[derive(Debug, serde::Deserialize)]
struct CorpusManifest {
    format: String,
    clips: Vec<CorpusEntry>,
}

#[derive(Debug, serde::Deserialize)]
struct CorpusEntry {
    /// BVH path relative to the corpus folder.
    file: String,
    split: String,
    /// CMU subject id; `None` where the source names none.
    #[serde(default)]
    subject: Option<String>,
    /// Frames in the file (checked when given).
    #[serde(default)]
    frames: Option<usize>,
}

/// One clip of a pose corpus, as the manifest lists it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CorpusClip {
    pub path: PathBuf,
    pub split: String,
    pub subject: Option<String>,
    pub frames: Option<usize>,
}

/// Reads and checks `DIR/manifest.json`: the format, each clip's split and relative
/// path, no file listed twice and no subject in two splits (held-out subjects never
/// train). Every error names the manifest.
pub fn read_corpus_manifest(dir: &Path) -> Result<Vec<CorpusClip>, SynthError> {
    let path = dir.join(CORPUS_MANIFEST);
    let bytes = densebody_body::asset::read_limited(&path)?;
    let m: CorpusManifest = serde_json::from_slice(&bytes)
        .map_err(|e| SynthError::invalid(&path, format!("not a pose-corpus manifest: {e}")))?;
    if m.format != CORPUS_FORMAT {
        return Err(SynthError::invalid(
            &path,
            format!("format '{}', expected '{CORPUS_FORMAT}'", m.format),
        ));
    }
    let mut out: Vec<CorpusClip> = Vec::with_capacity(m.clips.len());
    let mut subject_split: std::collections::HashMap<String, String> = Default::default();
    for (i, c) in m.clips.into_iter().enumerate() {
        let bad = |problem: String| {
            SynthError::invalid(&path, format!("clip {i} ('{}'): {problem}", c.file))
        };
        if !CORPUS_SPLITS.contains(&c.split.as_str()) {
            return Err(bad(format!(
                "unknown split '{}' (expected train, val or test)",
                c.split
            )));
        }
        let rel = Path::new(&c.file);
        if c.file.is_empty()
            || !rel
                .components()
                .all(|k| matches!(k, std::path::Component::Normal(_)))
        {
            return Err(bad(
                "the file must be a relative path inside the corpus".into()
            ));
        }
        let p = dir.join(rel);
        if out.iter().any(|o| o.path == p) {
            return Err(bad("listed twice".into()));
        }
        if let Some(s) = &c.subject {
            if let Some(other) = subject_split.insert(s.clone(), c.split.clone()) {
                if other != c.split {
                    return Err(bad(format!(
                        "subject '{s}' is in both the {other} and the {} split",
                        c.split
                    )));
                }
            }
        }
        out.push(CorpusClip {
            path: p,
            split: c.split,
            subject: c.subject,
            frames: c.frames,
        });
    }
    Ok(out)
}

/// Loads the clips of `split` from the pose corpus in `dir` (every frame: the
/// corpus holds distinct poses only). Fails, naming the manifest, if the split has
/// no clips; naming the BVH file if one is missing, unreadable or not as long as
/// the manifest says.
pub fn load_corpus(
    dir: &Path,
    model: &BodyModel,
    split: Split,
) -> Result<Vec<MotionClip>, SynthError> {
    let entries = read_corpus_manifest(dir)?;
    let mine: Vec<&CorpusClip> = entries
        .iter()
        .filter(|c| c.split == split.as_str())
        .collect();
    if mine.is_empty() {
        return Err(SynthError::invalid(
            dir.join(CORPUS_MANIFEST),
            format!("no clips of the {} split", split.as_str()),
        ));
    }
    mine.into_iter()
        .map(|c| {
            let clip = load_bvh_clip(&c.path, model, split, 0.0)?;
            match c.frames {
                Some(n) if n != clip.frames.len() => Err(SynthError::invalid(
                    &c.path,
                    format!("{} frames, the manifest says {n}", clip.frames.len()),
                )),
                _ => Ok(clip),
            }
        })
        .collect()
}
