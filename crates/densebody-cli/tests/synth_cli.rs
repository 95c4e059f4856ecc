//! `densebody synth` end to end: shards, determinism, preview, bench, errors.

use std::path::Path;
use std::process::{Command, Output};

fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_densebody"))
        .arg("synth")
        .args(args)
        .output()
        .expect("run densebody")
}

fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push((
                    p.strip_prefix(dir).unwrap().display().to_string(),
                    std::fs::read(&p).unwrap(),
                ));
            }
        }
    }
    out.sort();
    out
}

#[test]
fn writes_shards_preview_and_json() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("ds");
    let d = dir.to_str().unwrap();
    let o = run(&[
        "-o",
        d,
        "--count",
        "6",
        "--seed",
        "3",
        "--resolution",
        "64",
        "--shard-size",
        "4",
        "--preview",
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(summary["count"], 6);
    assert_eq!(summary["shards"], 2);
    let index: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("index.json")).unwrap()).unwrap();
    assert_eq!(index["format"], "densebody-synth/1");
    assert_eq!(index["map_resolution"], 64);
    assert_eq!(index["joint_names"].as_array().unwrap().len(), 24);
    let meta = std::fs::read_to_string(dir.join("shard-00001/meta.jsonl")).unwrap();
    assert_eq!(meta.lines().count(), 2);
    let first: serde_json::Value = serde_json::from_str(meta.lines().next().unwrap()).unwrap();
    assert_eq!(first["index"], 4);
    assert_eq!(first["joints_2d"].as_array().unwrap().len(), 24);
    let img = image::open(dir.join("shard-00000/images/00000003.png")).unwrap();
    assert_eq!((img.width(), img.height()), (64, 64));
    let sheet = image::open(dir.join("preview.png")).unwrap();
    assert!(sheet.width() >= 2 * 64 * 4 && sheet.height() >= 2 * 64);
    // The reader sees the same samples.
    let mut r = densebody_synth::ShardReader::open(&dir).unwrap();
    assert_eq!(r.len(), 6);
    assert_eq!(r.get(5).unwrap().meta.index, 5);
}

#[test]
fn deterministic_by_seed_for_any_job_count() {
    let tmp = tempfile::tempdir().unwrap();
    let base = ["--count", "5", "--resolution", "48", "--shard-size", "3"];
    let mut outs = Vec::new();
    for (name, seed, jobs) in [("a", "11", "1"), ("b", "11", "2"), ("c", "12", "2")] {
        let dir = tmp.path().join(name);
        let mut args = vec!["-o", dir.to_str().unwrap(), "--seed", seed, "--jobs", jobs];
        args.extend(base);
        let o = run(&args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        outs.push(files(&dir));
    }
    assert_eq!(outs[0], outs[1], "same seed, different --jobs: same bytes");
    let maps = |f: &Vec<(String, Vec<u8>)>| {
        f.iter()
            .find(|(n, _)| n.ends_with("shard-00000/maps.safetensors"))
            .unwrap()
            .1
            .clone()
    };
    assert_ne!(
        maps(&outs[0]),
        maps(&outs[2]),
        "another seed gives other samples"
    );
}

#[test]
fn test_split_uses_held_out_clips() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("t");
    let o = run(&[
        "-o",
        dir.to_str().unwrap(),
        "--count",
        "2",
        "--seed",
        "1",
        "--split",
        "test",
        "--resolution",
        "32",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let index: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("index.json")).unwrap()).unwrap();
    assert_eq!(index["split"], "test");
    let clips: Vec<String> = index["clips"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_str().unwrap().to_string())
        .collect();
    for held_out in ["humanoid3d_run", "humanoid3d_punch", "humanoid3d_dance_b"] {
        assert!(clips.iter().any(|c| c == held_out), "{clips:?}");
    }
    assert!(
        !clips.iter().any(|c| c == "humanoid3d_walk" || c == "01_01"),
        "{clips:?}"
    );
    if Path::new("/usr/share/assimp/models/BVH/01_03.bvh").exists() {
        assert!(clips.iter().any(|c| c == "01_03"));
    } else {
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "CI must install assimp-testmodels"
        );
        eprintln!("skipped clip check: assimp-testmodels not installed");
    }
}

#[test]
fn bench_prints_rate_per_core() {
    let o = run(&[
        "--bench",
        "--count",
        "4",
        "--jobs",
        "1",
        "--resolution",
        "64",
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["samples"], 4);
    assert!(r["samples_per_s_per_core"].as_f64().unwrap() > 0.0);
}

#[test]
fn bad_input_and_usage_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("x");
    let d = dir.to_str().unwrap();
    let o = run(&["-o", d, "--count", "1", "--poses", "/no/such/walk.bvh"]);
    assert_eq!(o.status.code(), Some(3));
    assert!(String::from_utf8_lossy(&o.stderr).contains("/no/such/walk.bvh"));
    let bad = tmp.path().join("bad.bvh");
    std::fs::write(&bad, "HIERARCHY\nROOT Hips\n{\n").unwrap();
    let o = run(&["-o", d, "--count", "1", "--poses", bad.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(3));
    assert!(String::from_utf8_lossy(&o.stderr).contains("bad.bvh"));
    assert_eq!(
        run(&["-o", d, "--count", "1", "--split", "val"])
            .status
            .code(),
        Some(2)
    );
    assert_eq!(run(&["-o", d, "--count", "0"]).status.code(), Some(2));
    assert_eq!(
        run(&["-o", d, "--count", "1", "--resolution", "4"])
            .status
            .code(),
        Some(2)
    );
    // An existing dataset is kept unless --overwrite.
    assert!(run(&["-o", d, "--count", "1", "--resolution", "32"])
        .status
        .success());
    assert_eq!(
        run(&["-o", d, "--count", "1", "--resolution", "32"])
            .status
            .code(),
        Some(2)
    );
    assert!(
        run(&["-o", d, "--count", "2", "--resolution", "32", "--overwrite"])
            .status
            .success()
    );
    let index: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("index.json")).unwrap()).unwrap();
    assert_eq!(index["count"], 2);
}

/// `--evidence`: one file per shard, written with the shard; the drawn evidence is
/// what `densebody train` draws for the same samples, and each file's reference is
/// the network's encoding of its first sample as stored.
#[test]
fn evidence_files_hold_the_training_draws() {
    use densebody_net::{encode_conditioned, InputKind, PoseEvidence};
    use safetensors::SafeTensors;
    let d = tempfile::tempdir().unwrap();
    let dir = d.path().join("ev");
    let pose = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/pose");
    let args = [
        "-o",
        dir.to_str().unwrap(),
        "--count",
        "5",
        "--seed",
        "9",
        "--resolution",
        "64",
    ];
    let mut a = args.to_vec();
    a.extend([
        "--shard-size",
        "2",
        "--evidence",
        "--pose-model",
        pose.to_str().unwrap(),
    ]);
    let r = run(&a);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let model = std::sync::Arc::new(densebody_body::default_model().unwrap());
    let drawer = densebody_train::input::EvidenceDrawer::find(model, Some(&pose), 9).unwrap();
    let mut reader = densebody_synth::ShardReader::open(&dir).unwrap();
    for (k, first, n) in [(0, 0, 2), (1, 2, 2), (2, 4, 1)] {
        let bytes = std::fs::read(dir.join(format!("evidence/shard-{k:05}.safetensors"))).unwrap();
        let st = SafeTensors::deserialize(&bytes).unwrap();
        let f32s = |name: &str| -> Vec<f32> {
            let t = st.tensor(name).unwrap();
            t.data()
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect()
        };
        let (points, conf, mask) = (
            f32s("points"),
            f32s("confidence"),
            st.tensor("mask").unwrap(),
        );
        assert_eq!(points.len(), n * 66);
        assert_eq!(mask.shape(), [n, 64, 64]);
        for i in 0..n {
            let want = drawer
                .draw(&reader.get((first + i) as u64).unwrap())
                .unwrap();
            let got: Vec<f32> = want.points.iter().flatten().copied().collect();
            assert_eq!(
                &points[i * 66..(i + 1) * 66],
                &got[..],
                "sample {}",
                first + i
            );
            assert_eq!(&conf[i * 33..(i + 1) * 33], &want.confidence[..]);
            let m = &mask.data()[i * 4096..(i + 1) * 4096];
            assert!(m
                .iter()
                .zip(&want.mask)
                .all(|(&q, &v)| (f32::from(q) / 255.0 - v).abs() <= 0.5 / 255.0 + 1e-6));
        }
        let stored = PoseEvidence::new(
            points[..66].chunks_exact(2).map(|c| [c[0], c[1]]).collect(),
            conf[..33].to_vec(),
            mask.data()[..4096]
                .iter()
                .map(|&q| f32::from(q) / 255.0)
                .collect(),
            64,
        )
        .unwrap();
        let enc = encode_conditioned(InputKind::Pose, 64, 64, None, Some(&stored)).unwrap();
        assert_eq!(f32s("reference"), enc, "shard {k}");
    }
    // A folder without the regressor and noise model is named, exit 3, no dataset.
    let bad = d.path().join("bad");
    let mut a = args.to_vec();
    a[1] = bad.to_str().unwrap();
    a.extend(["--evidence", "--pose-model", d.path().to_str().unwrap()]);
    let r = run(&a);
    assert_eq!(
        r.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&r.stderr)
    );
    assert!(String::from_utf8_lossy(&r.stderr).contains("landmark"));
    assert!(!bad.join("index.json").exists());
}

/// `--people`: a group set, the same for any job count, replacing a single-person
/// set with --overwrite, scored by `eval --people`; bad ranges and sizes refused.
#[test]
fn group_sets_are_deterministic_and_eval_people_scores_them() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    let group = |dir: &Path, jobs: &str, extra: &[&str]| {
        let mut args = vec![
            "-o",
            dir.to_str().unwrap(),
            "--count",
            "2",
            "--seed",
            "4",
            "--split",
            "test",
            "--people",
            "2..3",
            "--width",
            "480",
            "--height",
            "320",
            "--jobs",
            jobs,
            "--procedural-only",
        ];
        args.extend_from_slice(extra);
        run(&args)
    };
    // A single-person set first: --overwrite replaces it whole.
    assert!(run(&[
        "-o",
        a.to_str().unwrap(),
        "--count",
        "1",
        "--resolution",
        "32"
    ])
    .status
    .success());
    assert_eq!(
        group(&a, "1", &[]).status.code(),
        Some(2),
        "not without --overwrite"
    );
    let o = group(&a, "1", &["--overwrite"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(!a.join("shard-00000").exists(), "the old shards are gone");
    assert!(group(&b, "2", &[]).status.success());
    assert_eq!(files(&a), files(&b));
    let index: serde_json::Value =
        serde_json::from_slice(&std::fs::read(a.join("index.json")).unwrap()).unwrap();
    assert_eq!(index["format"], "densebody-groups/1");
    assert_eq!(index["group"]["width"], 480);
    let r = densebody_synth::group::GroupReader::open(&a).unwrap();
    let people: usize = (0..2).map(|i| r.get(i).unwrap().meta.people.len()).sum();
    assert!((4..=6).contains(&people), "{people}");

    let o = Command::new(env!("CARGO_BIN_EXE_densebody"))
        .args(["eval", "--people", a.to_str().unwrap(), "--json"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(report["photos"], 2);
    let scored = report["people"].as_u64().unwrap() + report["ignored"].as_u64().unwrap();
    assert_eq!(scored, people as u64);
    let recall = report["recall"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&recall), "{recall}");
    assert_eq!(report["kinds"].as_array().unwrap().len(), 6);
    let o = Command::new(env!("CARGO_BIN_EXE_densebody"))
        .args([
            "eval",
            "--people",
            tmp.path().join("none").to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(3));
    assert!(String::from_utf8_lossy(&o.stderr).contains("none"));

    let c = tmp.path().join("c");
    for bad in [
        vec!["--people", "0..2"],
        vec!["--people", "4..2"],
        vec!["--people", "2", "--width", "16"],
        vec!["--width", "480"],
        vec!["--people", "2", "--preview"],
    ] {
        let mut args = vec!["-o", c.to_str().unwrap(), "--count", "1"];
        args.extend_from_slice(&bad);
        assert_eq!(run(&args).status.code(), Some(2), "{bad:?}");
    }
    assert!(!c.join("index.json").exists());
}
