//! Learns the Gaussian-mixture pose prior of the embedded body model's fitting rig
//! from motion clips (by default the shipped DeepMimic training clips), and writes it
//! as safetensors; or scores an existing prior on the held-out clips.
//!
//! ```text
//! cargo run --release -p densebody-fit --example learn_pose_prior -- \
//!     [--clips DIR]... [--test-clips DIR]... [--out assets/pose/pose_prior.safetensors] \
//!     [--components 2] [--floor 0.1] [--score PRIOR]
//! ```
//!
//! Every frame of every training clip (`*.bvh` in each `--clips DIR`; default
//! `assets/poses/deepmimic`) is retargeted onto the fitting rig (the body crate's
//! BVH retargeting, as `densebody synth` does), and each pose is used twice: as is
//! and mirrored left/right (a prior that prefers one side would bias the
//! mirrored-labelling test of the guided fit). The held-out clips are scored (mean
//! prior energy per frame, per held-out set) but never learned from: the DeepMimic
//! test clips wherever they are found, and every clip of each `--test-clips DIR`
//! (e.g. the pose corpus's held-out subjects, `data/poses/cmu/test`; docs/poses.md).
//! With the CMU corpus (`--clips assets/poses/deepmimic --clips data/poses/cmu/train
//! --test-clips data/poses/cmu/test`) the prior is learned from CMU data: it may
//! ship under the CMU terms, the clips may not (docs/poses.md).
//!
//! `--score PRIOR` learns nothing and writes nothing: it prints the same energies for
//! an existing prior file, to compare priors on the same held-out sets.

use densebody_body::bvh;
use densebody_fit::{mirror_joints, mirror_pose, FitModel, GmmOptions, PosePrior};
use std::path::{Path, PathBuf};

/// The test clips of `densebody_synth::clips::DEEPMIMIC_CLIPS` (kept out of the prior,
/// so evaluations on test renders stay held out).
const TEST_CLIPS: [&str; 3] = ["humanoid3d_run", "humanoid3d_punch", "humanoid3d_dance_b"];

/// A clip's file stem and its poses.
type NamedPoses = (String, Vec<Vec<f32>>);

/// The poses (non-root rotations, flattened) of every `*.bvh` in `dir`, per file
/// stem, in name order, retargeted onto the fitting rig.
fn clip_poses(
    dir: &Path,
    model: &densebody_body::BodyModel,
) -> Result<Vec<NamedPoses>, Box<dyn std::error::Error>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| format!("{}: {e}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "bvh"))
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(format!("{}: no .bvh files", dir.display()).into());
    }
    let mut out = Vec::with_capacity(files.len());
    for f in &files {
        let stem = f
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let b = bvh::load(f)?;
        let motion = bvh::retarget(&b, model, model.fit_rig, &[], &f.display().to_string())?;
        let poses: Vec<Vec<f32>> = motion
            .poses
            .iter()
            .map(|p| p.rotations[1..].iter().flatten().copied().collect())
            .collect();
        if let Some(i) = poses.iter().position(|p| p.iter().any(|x| !x.is_finite())) {
            return Err(
                format!("{}: frame {i} retargets to a non-finite pose", f.display()).into(),
            );
        }
        out.push((stem, poses));
    }
    Ok(out)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let (mut clip_dirs, mut test_dirs) = (Vec::<PathBuf>::new(), Vec::<PathBuf>::new());
    let mut out = PathBuf::from("assets/pose/pose_prior.safetensors");
    let mut score: Option<PathBuf> = None;
    let mut opts = GmmOptions::default();
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut val = || args.next().ok_or(format!("{a} needs a value"));
        match a.as_str() {
            "--clips" => clip_dirs.push(val()?.into()),
            "--test-clips" => test_dirs.push(val()?.into()),
            "--out" => out = val()?.into(),
            "--score" => score = Some(val()?.into()),
            "--components" => opts.components = val()?.parse()?,
            "--floor" => opts.floor = val()?.parse()?,
            other => return Err(format!("unknown argument {other}").into()),
        }
    }
    if clip_dirs.is_empty() {
        clip_dirs.push(PathBuf::from("assets/poses/deepmimic"));
    }
    let model = densebody_body::default_model()?;
    let fm = FitModel::new(&model)?;
    let rig = &model.rigs[model.fit_rig];
    let names: Vec<String> = rig.joint_names[1..].to_vec();
    let partner =
        mirror_joints(&names).ok_or("the fitting rig's joints do not pair up left/right")?;
    let mut train = Vec::new();
    // (set name, poses): the DeepMimic test clips, then one set per --test-clips DIR.
    let mut tests: Vec<NamedPoses> = vec![("DeepMimic test clips".into(), vec![])];
    let mut used = Vec::new();
    for dir in &clip_dirs {
        let (mut clips, mut frames, mut listed) = (0usize, 0usize, Vec::new());
        for (stem, poses) in clip_poses(dir, &model)? {
            if TEST_CLIPS.contains(&stem.as_str()) {
                tests[0].1.extend(poses);
                continue;
            }
            clips += 1;
            frames += poses.len();
            listed.push(format!("{stem} ({})", poses.len()));
            for p in poses {
                train.push(mirror_pose(&p, &partner));
                train.push(p);
            }
        }
        // A long corpus is summarised, a few clips are named.
        used.push(if listed.len() <= 20 {
            format!("{}: {}", dir.display(), listed.join(", "))
        } else {
            format!("{}: {clips} clips, {frames} frames", dir.display())
        });
    }
    for dir in &test_dirs {
        let poses = clip_poses(dir, &model)?
            .into_iter()
            .flat_map(|(_, p)| p)
            .collect();
        tests.push((dir.display().to_string(), poses));
    }
    let frames = train.len() / 2;
    let source = format!(
        "EM Gaussian mixture, {} components, variance floor {} rad; {frames} frames (and their \
         left/right mirror images, {} samples) of training clips retargeted onto rig '{}' of \
         '{}' ({}); held out: the DeepMimic test clips {}{}",
        opts.components,
        opts.floor,
        train.len(),
        rig.name,
        model.name,
        used.join("; "),
        TEST_CLIPS.join(", "),
        test_dirs
            .iter()
            .map(|d| format!(", every clip of {}", d.display()))
            .collect::<String>()
    );
    let t = std::time::Instant::now();
    let prior = match &score {
        Some(p) => PosePrior::load(p, &fm)?,
        None => PosePrior::learn(&model.name, &rig.name, names, &train, &opts, &source)?,
    };
    let energy = |set: &[Vec<f32>]| {
        set.iter()
            .map(|p| {
                prior.neg_log_density(&nalgebra::DVector::from_iterator(
                    p.len(),
                    p.iter().map(|&x| x as f64),
                ))
            })
            .sum::<f64>()
            / set.len().max(1) as f64
    };
    match &score {
        Some(p) => println!("scoring {}: {}", p.display(), prior.source()),
        None => println!(
            "learned in {:.1} s: {} components, weights {:?}",
            t.elapsed().as_secs_f64(),
            prior.num_components(),
            prior
                .weights()
                .iter()
                .map(|w| (w * 1000.0).round() / 1000.0)
                .collect::<Vec<_>>()
        ),
    }
    println!(
        "mean -ln density per frame: train {:.2} ({frames} frames, mirrored too)",
        energy(&train)
    );
    for (name, set) in tests.iter().filter(|(_, s)| !s.is_empty()) {
        println!(
            "  held out, {name}: {:.2} ({} frames)",
            energy(set),
            set.len()
        );
    }
    if score.is_some() {
        return Ok(());
    }
    prior.save(&out)?;
    // Read back through the checked loader.
    let back = PosePrior::load(&out, &fm)?;
    println!(
        "wrote {} ({} bytes): {}",
        out.display(),
        std::fs::metadata(&out)?.len(),
        back.source()
    );
    Ok(())
}
