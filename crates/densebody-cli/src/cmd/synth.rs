//! `densebody synth`: synthetic training/test samples (docs/dataset.md).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::exit::{bad_input, usage};
use anyhow::Context;
use densebody_body::BodyModel;
use densebody_synth::group::{GroupIndex, GroupWriter};
use densebody_synth::shard::{DatasetIndex, ShardWriter};
use densebody_synth::{
    clips, preview, sample_crop_frame, GroupConfig, PoseSources, SampleStream, Split, SynthConfig,
    Synthesizer, Workspace,
};
use densebody_train::evidence_file::{EvidenceWriter, EVIDENCE_DIR};
use densebody_train::input::EvidenceDrawer;

const EXAMPLE: &str = "Examples:
  densebody synth -o data/train --count 100000 --seed 1
  densebody synth -o data/test --count 2000 --seed 1 --split test --preview
  densebody synth -o data/mine --count 500 --seed 7 --poses walk.bvh --poses dance.bvh
  densebody synth -o data/train --count 100000 --seed 1 --pose-corpus data/poses/cmu
  densebody synth --bench --count 400 --jobs 1 --json     # samples/s per core, nothing written
  densebody synth -o data/groups --count 100 --seed 5 --split test --people 2..5 --width 960 --height 640";

/// Arguments of `densebody synth`.
#[derive(clap::Args)]
#[command(after_help = EXAMPLE)]
pub struct Args {
    /// Output dataset directory (index.json + shard-NNNNN/ folders).
    #[arg(short, long, value_name = "DIR", required_unless_present = "bench")]
    pub output: Option<PathBuf>,
    /// Number of samples.
    #[arg(long, value_name = "N")]
    pub count: u64,
    /// Seed: sample i depends only on (seed, split, i).
    #[arg(long, value_name = "S", default_value_t = 0)]
    pub seed: u64,
    /// Split: train, or test (held-out motion clips, whole bodies in view).
    #[arg(long, default_value = "train", value_parser = ["train", "test"])]
    pub split: String,
    /// BVH motion file(s) to draw poses from (CMU, Mixamo, SMPL or MakeHuman joint
    /// names), instead of the packaged CMU clips. Used for the split being generated.
    #[arg(long, value_name = "FILE.bvh")]
    pub poses: Vec<PathBuf>,
    /// Pose corpus folder (DIR/manifest.json, from tools/poses/fetch_cmu.sh; see
    /// docs/poses.md): draws from the clips of the split being generated (train or
    /// test; val is never drawn), instead of the packaged clips. With --poses, both.
    #[arg(long, value_name = "DIR")]
    pub pose_corpus: Option<PathBuf>,
    /// Only procedural poses (no motion clips).
    #[arg(long, conflicts_with_all = ["poses", "pose_corpus"])]
    pub procedural_only: bool,
    /// Image side in pixels.
    #[arg(long, value_name = "R", default_value_t = 256)]
    pub resolution: usize,
    /// Position-map side in pixels (default: the image resolution).
    #[arg(long, value_name = "M")]
    pub map_resolution: Option<usize>,
    /// Samples per shard.
    #[arg(long, default_value_t = 500)]
    pub shard_size: u64,
    /// Worker threads (0: all cores).
    #[arg(long, default_value_t = 0)]
    pub jobs: usize,
    /// Also write DIR/preview.png: the first samples with their ground truth drawn over them.
    #[arg(long)]
    pub preview: bool,
    /// Replace an existing dataset in DIR.
    #[arg(long)]
    pub overwrite: bool,
    /// Measure throughput only (samples/s, per core); writes nothing.
    #[arg(long)]
    pub bench: bool,
    /// Geometry only: shape, pose, camera and position map, the image a flat grey
    /// (what training a pose-only network uses: no shading, background,
    /// occluders or degradations).
    #[arg(long)]
    pub geometry_only: bool,
    /// Also draw each sample's pose evidence (landmarks and mask, through the
    /// measured noise model, seeded by --seed) into DIR/evidence/ (one file per
    /// shard, written before the shard is listed), for trainers that cannot draw it
    /// (tools/train/gpu/torch_train.py).
    #[arg(long, conflicts_with = "bench")]
    pub evidence: bool,
    /// Folder with the landmark regressor and noise model for --evidence (default:
    /// the pose-model search).
    #[arg(long, value_name = "DIR", requires = "evidence")]
    pub pose_model: Option<PathBuf>,
    /// Body model (.safetensors asset, SMPL .npz/.pkl); default: the embedded model.
    #[arg(long, value_name = "MODEL")]
    pub body: Option<PathBuf>,
    /// Group renders: this many people (N or A..B, e.g. 2..5) per landscape photo
    /// of --width x --height, on one floor at different depths, some facing away,
    /// small, overlapping or cut off by the frame; per-person ground truth (boxes,
    /// visible share, 2D joints, facing) and an owner map instead of position maps
    /// (docs/dataset.md, "Group renders").
    #[arg(long, value_name = "N|A..B", conflicts_with_all = ["bench", "evidence", "geometry_only", "map_resolution", "preview"])]
    pub people: Option<String>,
    /// Group photo width in pixels (with --people).
    #[arg(long, value_name = "W", default_value_t = 960, requires = "people")]
    pub width: usize,
    /// Group photo height in pixels (with --people).
    #[arg(long, value_name = "H", default_value_t = 640, requires = "people")]
    pub height: usize,
    /// Print a JSON summary on stdout.
    #[arg(long)]
    pub json: bool,
}

/// Number of samples shown in the contact sheet.
const PREVIEW_SAMPLES: usize = 16;

fn pose_sources(args: &Args, model: &BodyModel, split: Split) -> anyhow::Result<PoseSources> {
    let mut poses = PoseSources::procedural_only(model).context("procedural pose sampler")?;
    if args.procedural_only {
        return Ok(poses);
    }
    if let Some(dir) = &args.pose_corpus {
        if !dir.is_dir() {
            return Err(bad_input(format!(
                "--pose-corpus {}: no such folder",
                dir.display()
            )));
        }
        let corpus = clips::load_corpus(dir, model, split).map_err(bad_input)?;
        tracing::info!(
            "{}: {} {} clips, {} poses",
            dir.display(),
            corpus.len(),
            split.as_str(),
            corpus.iter().map(|c| c.frames.len()).sum::<usize>()
        );
        poses.clips.extend(corpus);
    }
    if args.poses.is_empty() && args.pose_corpus.is_none() {
        poses.clips = clips::builtin_clips(model).context("packaged CMU clips")?;
        if poses.clips.is_empty() {
            tracing::warn!("no packaged motion clips found in {} (install assimp-testmodels): procedural poses only", clips::CMU_DIR);
        }
    } else {
        for p in &args.poses {
            if !p.is_file() {
                return Err(bad_input(format!("--poses {}: no such file", p.display())));
            }
            let clip = clips::load_bvh_clip(p, model, split, clips::FRAME_STEP_SECONDS)
                .map_err(bad_input)?;
            tracing::info!("{}: {} poses", p.display(), clip.frames.len());
            poses.clips.push(clip);
        }
    }
    Ok(poses)
}

/// Refuses to write over a dataset in `dir` unless `overwrite`, then removes our
/// own files of one there (shard folders, group images, indexes).
fn prepare_output(dir: &Path, overwrite: bool) -> anyhow::Result<()> {
    if dir.join("index.json").exists() && !overwrite {
        return Err(usage(format!(
            "{} already holds a dataset (index.json): pass --overwrite to replace it",
            dir.display()
        )));
    }
    if dir.exists() && !dir.is_dir() {
        return Err(bad_input(format!(
            "{} exists and is not a directory",
            dir.display()
        )));
    }
    if overwrite && dir.is_dir() {
        // Only our own files: shard folders, group photos and owner maps, indexes.
        for e in std::fs::read_dir(dir).with_context(|| format!("cannot list {}", dir.display()))? {
            let p = e?.path();
            let name = p
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            let ours = [EVIDENCE_DIR, "images", "owners"].contains(&name.as_str());
            if p.is_dir() && (name.starts_with("shard-") || ours) {
                std::fs::remove_dir_all(&p)
                    .with_context(|| format!("cannot remove {}", p.display()))?;
            } else if ["index.json", "preview.png", "meta.jsonl"].contains(&name.as_str()) {
                std::fs::remove_file(&p)
                    .with_context(|| format!("cannot remove {}", p.display()))?;
            }
        }
    }
    Ok(())
}

/// Writes the group set `index` describes (render i from (seed, split, i)) with
/// `jobs` threads, in index order.
fn write_groups(
    synth: &Synthesizer,
    dir: &Path,
    index: GroupIndex,
    jobs: usize,
    json: bool,
) -> anyhow::Result<()> {
    let (count, seed, split, group) = (index.count, index.seed, index.split, index.group);
    let mut writer = GroupWriter::create(dir, index)?;
    let pb = crate::cmd::args::counter_bar(count, "", "group renders");
    let start = std::time::Instant::now();
    let mut people = 0usize;
    let mut next = 0u64;
    while next < count {
        // One render per thread at a time; pushed in order.
        let batch: Vec<u64> = (next..count.min(next + jobs as u64)).collect();
        let renders = std::thread::scope(|sc| {
            let handles: Vec<_> = batch
                .iter()
                .map(|&i| {
                    sc.spawn(move || {
                        synth.generate_group(&group, seed, split, i, &mut Workspace::default())
                    })
                })
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().expect("group render thread panicked"))
                .collect::<Result<Vec<_>, _>>()
        })?;
        for r in &renders {
            writer.push(r)?;
            people += r.meta.people.len();
            pb.inc(1);
        }
        next += batch.len() as u64;
    }
    pb.finish_and_clear();
    writer.finish()?;
    let seconds = start.elapsed().as_secs_f64();
    if json {
        let out = serde_json::json!({
            "output": dir.display().to_string(),
            "count": count,
            "people": people,
            "split": split.as_str(),
            "seed": seed,
            "width": group.width,
            "height": group.height,
            "seconds": seconds,
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!(
            "wrote {count} {} group renders ({people} people, {}x{}) to {} ({seconds:.1} s)",
            split.as_str(),
            group.width,
            group.height,
            dir.display()
        );
    }
    Ok(())
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let split: Split = args.split.parse().map_err(|e| usage(format!("{e}")))?;
    if args.count == 0 {
        return Err(usage("--count must be at least 1"));
    }
    let group = match &args.people {
        Some(people) => {
            let group = GroupConfig {
                width: args.width,
                height: args.height,
                people: people.parse().map_err(usage)?,
            };
            group.validate().map_err(usage)?;
            Some(group)
        }
        None => None,
    };
    let config = SynthConfig {
        resolution: args.resolution,
        map_resolution: args.map_resolution.unwrap_or(args.resolution),
        render_image: !args.geometry_only,
        ..SynthConfig::default()
    };
    config.validate().map_err(usage)?;
    let model = super::args::load_body(args.body.as_deref())?;
    let model = Arc::new(model);
    let poses = pose_sources(&args, &model, split)?;
    let clip_names: Vec<String> = poses
        .clips
        .iter()
        .filter(|c| c.split == split)
        .map(|c| c.name.clone())
        .collect();
    let synth = Arc::new(
        Synthesizer::new(model.clone(), config.clone(), poses)
            .context("cannot set up the synthesizer")?,
    );
    let jobs = if args.jobs == 0 {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    } else {
        args.jobs
    };

    if args.bench {
        let r = densebody_synth::bench_synth(synth, args.seed, split, args.count, jobs)?;
        if args.json {
            println!("{}", serde_json::to_string_pretty(&r)?);
        } else {
            let cpu = match r.samples_per_cpu_s {
                Some(c) => format!(", {c:.1} samples per CPU-second"),
                None => String::new(),
            };
            println!(
                "{} samples at {}^2 (map {}^2) on {} thread(s): {:.2} s, {:.1} samples/s, {:.1} samples/s per core{cpu}",
                r.samples, r.resolution, r.map_resolution, r.workers, r.seconds, r.samples_per_s, r.samples_per_s_per_core
            );
        }
        return Ok(());
    }

    let dir = args
        .output
        .clone()
        .ok_or_else(|| usage("-o DIR is required"))?;
    prepare_output(&dir, args.overwrite)?;
    if let Some(group) = group {
        let index = GroupIndex {
            format: String::new(),
            model: model.name.clone(),
            seed: args.seed,
            split,
            count: args.count,
            group,
            joint_names: model.smpl24.names.clone(),
            config: synth.config().clone(),
            clips: clip_names,
        };
        return write_groups(&synth, &dir, index, jobs, args.json);
    }
    let index = DatasetIndex {
        format: String::new(),
        model: model.name.clone(),
        uv_layout: synth.mapper().layout_id().to_string(),
        seed: args.seed,
        split,
        count: args.count,
        resolution: config.resolution,
        map_resolution: synth.config().map_resolution,
        joint_names: model.smpl24.names.clone(),
        config: synth.config().clone(),
        clips: clip_names,
        shards: vec![],
    };
    let mut evidence = if args.evidence {
        let drawer = EvidenceDrawer::find(model.clone(), args.pose_model.as_deref(), args.seed)
            .map_err(crate::exit::train)?;
        Some(
            EvidenceWriter::create(&dir, drawer, args.shard_size, args.seed)
                .map_err(crate::exit::train)?,
        )
    } else {
        None
    };
    let mut writer = ShardWriter::create(&dir, args.shard_size, index)?;
    let pb = crate::cmd::args::counter_bar(args.count, "", "samples");
    let start = std::time::Instant::now();
    let mut shown = Vec::new();
    for s in SampleStream::new(synth.clone(), args.seed, split, 0, Some(args.count), jobs) {
        let s = s?;
        // Before the shard can close: its evidence file exists once it is listed.
        if let Some(ev) = evidence.as_mut() {
            ev.push(&s, args.count).map_err(crate::exit::train)?;
        }
        writer.push(&s)?;
        if args.preview && shown.len() < PREVIEW_SAMPLES {
            let frame = sample_crop_frame(&s.meta.camera, s.meta.root_depth)?;
            shown.push((s, frame));
        }
        pb.inc(1);
    }
    pb.finish_and_clear();
    let index = writer.finish()?;
    let seconds = start.elapsed().as_secs_f64();
    let preview_path = dir.join("preview.png");
    if args.preview {
        preview::write_contact_sheet(&shown, 4, &preview_path)?;
    }
    tracing::info!(
        "wrote {} samples in {} shards to {} ({seconds:.1} s)",
        index.count,
        index.shards.len(),
        dir.display()
    );
    if args.json {
        let out = serde_json::json!({
            "output": dir.display().to_string(),
            "count": index.count,
            "split": split.as_str(),
            "seed": args.seed,
            "shards": index.shards.len(),
            "clips": index.clips,
            "seconds": seconds,
            "samples_per_s": index.count as f64 / seconds.max(1e-9),
            "preview": if args.preview { Some(preview_path.display().to_string()) } else { None },
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!(
            "wrote {} {} samples in {} shard(s) to {} ({:.1} s)",
            index.count,
            split.as_str(),
            index.shards.len(),
            dir.display(),
            seconds
        );
        if args.preview {
            println!("contact sheet: {}", preview_path.display());
        }
    }
    Ok(())
}
