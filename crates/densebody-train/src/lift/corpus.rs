//! COCO label folders lifted into a pose corpus (`densebody-pose-corpus/1`, the
//! format `densebody synth --pose-corpus` reads): resumable in parts, written
//! whole or not at all.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use densebody_body::bvh::Bvh;
use densebody_body::fsutil::write_atomic;
use densebody_body::Pose;
use rayon::prelude::*;
use serde_json::json;

use super::{parse_labels, LiftedPose, Lifter, Reject};
use crate::TrainError;

/// Label sub-folders and the corpus split each goes to (COCO's val photos are
/// never drawn by `synth`, which reads only train and test).
pub const LABEL_SPLITS: [(&str, &str); 2] = [("train2017", "train"), ("val2017", "val")];

/// Label files per resumable part.
pub const PART_FILES: usize = 500;

/// Poses per BVH clip of the corpus.
pub const CLIP_FRAMES: usize = 2000;

/// The notice written beside the lifted poses.
pub const COCO_NOTICE: &str =
    "The 2D keypoints behind these poses are the COCO 2017 person-keypoint \
annotations (https://cocodataset.org), licensed by the COCO Consortium under the Creative \
Commons Attribution 4.0 License; Lin et al., \"Microsoft COCO: Common Objects in Context\", \
ECCV 2014. The 3D poses were made from them by densebody's keypoint fit (densebody poses \
lift-coco); they are not COCO's data and not motion capture.\n";

/// One part's outcome (`OUT.parts/SPLIT_NNNNN.json`).
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
struct Part {
    photos: usize,
    people: usize,
    kept: Vec<LiftedPose>,
    rejected: BTreeMap<String, usize>,
}

/// Counts per split.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct SplitCounts {
    pub photos: usize,
    pub people: usize,
    pub kept: usize,
    pub rejected: BTreeMap<String, usize>,
}

/// What [`lift_labels`] did.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct LiftSummary {
    pub splits: BTreeMap<String, SplitCounts>,
    /// Parts reused from an earlier run.
    pub parts_reused: usize,
    pub parts_computed: usize,
}

/// The label files of each split under `labels` (`train2017/*.txt`, `val2017/*.txt`),
/// sorted; at most `limit` per split. Fails, naming the folder, if it has neither.
pub fn label_files(
    labels: &Path,
    limit: Option<usize>,
) -> Result<Vec<(&'static str, Vec<PathBuf>)>, TrainError> {
    let mut out = Vec::new();
    for (sub, split) in LABEL_SPLITS {
        let dir = labels.join(sub);
        if !dir.is_dir() {
            continue;
        }
        let rd = std::fs::read_dir(&dir)
            .map_err(|e| TrainError::input(&dir, format!("{}: {e}", dir.display())))?;
        let mut files: Vec<PathBuf> = rd
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "txt"))
            .collect();
        files.sort();
        if let Some(n) = limit {
            files.truncate(n);
        }
        out.push((split, files));
    }
    if out.iter().all(|(_, f)| f.is_empty()) {
        return Err(TrainError::input(
            labels,
            format!(
                "{}: no COCO label files (expected train2017/*.txt or val2017/*.txt, YOLO-pose lines)",
                labels.display()
            ),
        ));
    }
    Ok(out)
}

fn lift_part(lifter: &Lifter, files: &[PathBuf]) -> Result<Part, TrainError> {
    let results: Vec<(usize, Vec<Result<LiftedPose, Reject>>)> = files
        .par_iter()
        .map(|f| {
            let text = std::fs::read_to_string(f)
                .map_err(|e| TrainError::input(f, format!("{}: {e}", f.display())))?;
            let people = parse_labels(&text, f)?;
            Ok((people.len(), lifter.lift_photo(&people)))
        })
        .collect::<Result<_, TrainError>>()?;
    let mut part = Part {
        photos: files.len(),
        ..Part::default()
    };
    for (n, r) in results {
        part.people += n;
        for x in r {
            match x {
                Ok(p) => part.kept.push(p),
                Err(why) => *part.rejected.entry(why.name().into()).or_default() += 1,
            }
        }
    }
    Ok(part)
}

/// `OUT.parts`: where the parts of a run on `out` are kept.
pub fn parts_dir(out: &Path) -> PathBuf {
    let mut name = out.file_name().unwrap_or_default().to_os_string();
    name.push(".parts");
    out.with_file_name(name)
}

fn write_err(path: &Path, error: std::io::Error) -> TrainError {
    TrainError::Write {
        path: path.to_path_buf(),
        error,
    }
}

/// Lifts every label file under `labels` (see [`label_files`]) and writes the pose
/// corpus `out`: `train/` and `val/` clips of the fitting rig (BVH, one pose per
/// frame), `manifest.json` and `NOTICE.txt`. Work is kept in parts of
/// [`PART_FILES`] files in [`parts_dir`]`(out)`, so a killed run resumes where it
/// stopped; parts made with other options are refused. `out` is replaced only when
/// everything is done. `progress(done, total)` counts label files.
pub fn lift_labels(
    lifter: &Lifter,
    labels: &Path,
    out: &Path,
    limit: Option<usize>,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<LiftSummary, TrainError> {
    let splits = label_files(labels, limit)?;
    let parts = parts_dir(out);
    std::fs::create_dir_all(&parts).map_err(|e| write_err(&parts, e))?;
    let opts_path = parts.join("options.json");
    let run = json!({
        "options": lifter.options(),
        "prior": lifter.prior_source(),
        "prior_weight": lifter.prior_weight(),
    });
    let opts_json =
        serde_json::to_vec_pretty(&run).map_err(|e| TrainError::Options(e.to_string()))?;
    match std::fs::read(&opts_path) {
        Ok(old) if old != opts_json => {
            return Err(TrainError::input(
                &opts_path,
                format!(
                    "{} holds parts made with other options or another pose prior; remove {} to start again",
                    opts_path.display(),
                    parts.display()
                ),
            ))
        }
        Ok(_) => {}
        Err(_) => write_atomic(&opts_path, &opts_json).map_err(|e| write_err(&opts_path, e))?,
    }
    let total: usize = splits.iter().map(|(_, f)| f.len()).sum();
    let mut done = 0;
    let mut summary = LiftSummary::default();
    let mut kept: BTreeMap<&str, Vec<LiftedPose>> = BTreeMap::new();
    for (split, files) in &splits {
        let counts = summary.splits.entry(split.to_string()).or_default();
        for (i, chunk) in files.chunks(PART_FILES).enumerate() {
            let path = parts.join(format!("{split}_{i:05}.json"));
            let reused = std::fs::read(&path)
                .ok()
                .and_then(|b| serde_json::from_slice::<Part>(&b).ok())
                .filter(|p| p.photos == chunk.len());
            let part = match reused {
                Some(p) => {
                    summary.parts_reused += 1;
                    p
                }
                None => {
                    let p = lift_part(lifter, chunk)?;
                    let bytes =
                        serde_json::to_vec(&p).map_err(|e| TrainError::Options(e.to_string()))?;
                    write_atomic(&path, &bytes).map_err(|e| write_err(&path, e))?;
                    summary.parts_computed += 1;
                    p
                }
            };
            counts.photos += part.photos;
            counts.people += part.people;
            counts.kept += part.kept.len();
            for (k, v) in &part.rejected {
                *counts.rejected.entry(k.clone()).or_default() += v;
            }
            kept.entry(split).or_default().extend(part.kept);
            done += chunk.len();
            progress(done, total);
        }
    }
    write_corpus(lifter, out, &kept, &summary)?;
    Ok(summary)
}

fn write_corpus(
    lifter: &Lifter,
    out: &Path,
    kept: &BTreeMap<&str, Vec<LiftedPose>>,
    summary: &LiftSummary,
) -> Result<(), TrainError> {
    let model = lifter.model;
    let rig = model.fit_rig;
    let mut tmp_name = out.file_name().unwrap_or_default().to_os_string();
    tmp_name.push(".tmp");
    let tmp = out.with_file_name(tmp_name);
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(|e| write_err(&tmp, e))?;
    }
    let zeros = vec![0.0f32; model.num_shapes];
    let mut clips = Vec::new();
    for (split, poses) in kept {
        let dir = tmp.join(split);
        std::fs::create_dir_all(&dir).map_err(|e| write_err(&dir, e))?;
        for (k, chunk) in poses.chunks(CLIP_FRAMES).enumerate() {
            let frames: Vec<Pose> = chunk
                .iter()
                .map(|p| Pose {
                    rotations: p.rotations.clone(),
                    translation: [0.0; 3],
                })
                .collect();
            let bvh = Bvh::from_rig(model, rig, &zeros, &frames, 10.0)?;
            let file = format!("{split}/coco__{split}_{k:03}.bvh");
            let path = tmp.join(&file);
            std::fs::write(&path, bvh.to_text()).map_err(|e| write_err(&path, e))?;
            clips.push(
                json!({"file": file, "split": split, "subject": null, "frames": frames.len()}),
            );
        }
    }
    let manifest = json!({
        "format": densebody_synth::clips::CORPUS_FORMAT,
        "what": "COCO 2017 person keypoints (2D) lifted to 3D poses of the fitting rig by the keypoint fit",
        "options": lifter.options(),
        "prior": lifter.prior_source(),
        "prior_weight": lifter.prior_weight(),
        "counts": summary.splits,
        "clips": clips,
    });
    let mpath = tmp.join(densebody_synth::clips::CORPUS_MANIFEST);
    let text =
        serde_json::to_string_pretty(&manifest).map_err(|e| TrainError::Options(e.to_string()))?;
    std::fs::write(&mpath, text).map_err(|e| write_err(&mpath, e))?;
    let npath = tmp.join("NOTICE.txt");
    std::fs::write(&npath, COCO_NOTICE).map_err(|e| write_err(&npath, e))?;
    if out.exists() {
        std::fs::remove_dir_all(out).map_err(|e| write_err(out, e))?;
    }
    std::fs::rename(&tmp, out).map_err(|e| write_err(out, e))
}
