use super::*;
use crate::staging::{is_temp_of, temp_path};
use std::sync::atomic::{AtomicUsize, Ordering};

fn touch(root: &Path, rel: &str, bytes: &[u8]) {
    let p = root.join(rel);
    std::fs::create_dir_all(p.parent().unwrap()).unwrap();
    std::fs::write(p, bytes).unwrap();
}

fn names(files: &[PathBuf]) -> Vec<String> {
    files.iter().map(|f| rel_string(f)).collect()
}

/// A cheap stand-in for the pipeline: copies the input, fails on inputs saying "bad".
fn copy_op(item: &BatchItem, temps: &[PathBuf]) -> Result<ItemInfo, PipelineError> {
    let io = |e: std::io::Error| PipelineError::Failed(e.to_string());
    let bytes = std::fs::read(&item.input).map_err(io)?;
    if bytes.starts_with(b"bad") {
        return Err(PipelineError::BadInput(format!(
            "{} is corrupt",
            item.input.display()
        )));
    }
    for t in temps {
        std::fs::write(t, &bytes).map_err(io)?;
    }
    Ok(ItemInfo {
        fit_residual_mm: Some(bytes.len() as f64),
        warnings: vec![],
        people: vec![],
        scene: vec![],
    })
}

fn opts() -> RunOptions {
    RunOptions {
        jobs: 2,
        resume: false,
        shard: Shard::ALL,
        slow_ms: 0,
        exit_code_of: |k| match k {
            ErrorKind::BadInput => 3,
            ErrorKind::Usage => 2,
            ErrorKind::Failure => 1,
        },
    }
}

fn all_files(root: &Path) -> Vec<String> {
    let mut out = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push(rel_string(p.strip_prefix(root).unwrap()));
            }
        }
    }
    out.sort();
    out
}

#[test]
fn discovery_is_recursive_sorted_and_case_insensitive() {
    let d = tempfile::tempdir().unwrap();
    for f in [
        "b.JPG",
        "a/c.png",
        "a/b/d.jpeg",
        "notes.txt",
        "a/.hidden.jpg",
        ".git/x.png",
        "z.Png",
        "a/e.jpg.bak",
    ] {
        touch(d.path(), f, b"x");
    }
    std::fs::create_dir_all(d.path().join("folder.jpg")).unwrap();
    let found = discover(d.path()).unwrap();
    assert_eq!(names(&found), ["a/b/d.jpeg", "a/c.png", "b.JPG", "z.Png"]);
}

#[test]
fn discovery_errors_name_the_folder() {
    let d = tempfile::tempdir().unwrap();
    let missing = d.path().join("nope");
    let e = discover(&missing).unwrap_err();
    assert!(e.to_string().contains("nope"), "{e}");
    touch(d.path(), "f.jpg", b"x");
    let e = discover(&d.path().join("f.jpg")).unwrap_err();
    assert!(matches!(e, BatchError::NotADir { .. }), "{e}");
}

#[test]
fn shards_partition_the_input_exactly() {
    let files: Vec<PathBuf> = (0..500)
        .map(|i| PathBuf::from(format!("dir{}/photo_{i:04}.jpg", i % 7)))
        .collect();
    let formats = vec!["glb".to_string()];
    let all = plan(
        Path::new("in"),
        Path::new("out"),
        &files,
        &formats,
        Shard::ALL,
    );
    assert_eq!(all.len(), 500);
    for n in 1..=9u32 {
        let mut seen: Vec<String> = Vec::new();
        for i in 0..n {
            let part = plan(
                Path::new("in"),
                Path::new("out"),
                &files,
                &formats,
                Shard { index: i, count: n },
            );
            // Balanced within a loose bound (hash-based, not exact).
            assert!(
                n == 1 || part.len() < 2 * 500 / n as usize + 10,
                "shard {i}/{n} has {}",
                part.len()
            );
            seen.extend(part.into_iter().map(|it| it.rel));
        }
        seen.sort();
        let mut expect: Vec<String> = names(&files);
        expect.sort();
        assert_eq!(
            seen, expect,
            "shards of {n} must cover every file exactly once"
        );
    }
}

#[test]
fn shard_key_is_stable() {
    // Fixed values: machines running different builds must agree.
    assert_eq!(shard_key(""), 0xcbf2_9ce4_8422_2325);
    assert_eq!(shard_key("a"), 0xaf63_dc4c_8601_ec8c);
    assert_eq!(shard_key("foobar"), 0x8594_4171_f739_67e8);
}

#[test]
fn shard_parse() {
    assert_eq!(Shard::parse("2/5").unwrap(), Shard { index: 2, count: 5 });
    assert_eq!(Shard::parse("0/1").unwrap(), Shard::ALL);
    for bad in ["5/5", "1/0", "x/3", "3", "-1/3", "1/2/3"] {
        let e = Shard::parse(bad).unwrap_err();
        assert!(e.to_string().contains(bad), "{e}");
    }
}

#[test]
fn plan_mirrors_folders_and_resolves_collisions() {
    let files: Vec<PathBuf> = ["a/p.jpg", "a/p.PNG", "b/q.jpeg"]
        .iter()
        .map(PathBuf::from)
        .collect();
    let formats = vec!["glb".to_string(), "json".to_string()];
    let items = plan(
        Path::new("/in"),
        Path::new("/out"),
        &files,
        &formats,
        Shard::ALL,
    );
    let outs: Vec<Vec<String>> = items
        .iter()
        .map(|i| i.outputs.iter().map(|o| o.display().to_string()).collect())
        .collect();
    assert_eq!(outs[0], ["/out/a/p.jpg.glb", "/out/a/p.jpg.json"]);
    assert_eq!(outs[1], ["/out/a/p.PNG.glb", "/out/a/p.PNG.json"]);
    assert_eq!(outs[2], ["/out/b/q.glb", "/out/b/q.json"]);
    assert_eq!(items[2].input, PathBuf::from("/in/b/q.jpeg"));
}

#[test]
fn good_files_convert_bad_files_are_reported() {
    let d = tempfile::tempdir().unwrap();
    let (inp, out) = (d.path().join("in"), d.path().join("out"));
    touch(&inp, "g1.jpg", b"good one");
    touch(&inp, "sub/g2.png", b"good two");
    touch(&inp, "sub/b1.jpg", b"bad bytes");
    let files = discover(&inp).unwrap();
    let items = plan(&inp, &out, &files, &["glb".to_string()], Shard::ALL);
    let done = AtomicUsize::new(0);
    let report = run_batch(&items, &opts(), &copy_op, &|_| {
        done.fetch_add(1, Ordering::Relaxed);
    })
    .unwrap();
    assert_eq!(done.load(Ordering::Relaxed), 3);
    assert_eq!((report.ok, report.failed, report.skipped), (2, 1, 0));
    let bad = report
        .files
        .iter()
        .find(|e| e.input == "sub/b1.jpg")
        .unwrap();
    assert_eq!(bad.status, Status::Failed);
    assert!(bad.error.as_deref().unwrap().contains("b1.jpg is corrupt"));
    assert_eq!(bad.exit_code, 3);
    let good = report.files.iter().find(|e| e.input == "g1.jpg").unwrap();
    assert_eq!(good.fit_residual_mm, Some(8.0));
    assert_eq!(all_files(&out), ["g1.glb", "sub/g2.glb"]);
    assert_eq!(std::fs::read(out.join("sub/g2.glb")).unwrap(), b"good two");
}

#[test]
fn resume_skips_complete_outputs_and_cleans_stale_temps() {
    let d = tempfile::tempdir().unwrap();
    let (inp, out) = (d.path().join("in"), d.path().join("out"));
    for i in 0..6 {
        touch(&inp, &format!("p{i}.jpg"), format!("photo {i}").as_bytes());
    }
    let files = discover(&inp).unwrap();
    let formats = vec!["glb".to_string(), "json".to_string()];
    let items = plan(&inp, &out, &files, &formats, Shard::ALL);
    // An interrupted earlier run: p0 complete, p1 half renamed, p2 only a temp file.
    touch(&out, "p0.glb", b"photo 0");
    touch(&out, "p0.json", b"photo 0");
    touch(&out, "p1.glb", b"photo 1");
    touch(&out, ".p1.tmp-99999.json", b"half");
    touch(&out, ".p2.tmp-12345.glb", b"half");
    touch(&out, ".p4.tmp-555/p4.glb", b"a killed run's temp folder");
    touch(&out, ".p4.tmp-555/p4.bin", b"with a side file");
    touch(
        &out,
        "..p2.tmp-12345.glb.tmp777",
        b"a writer's temp of our temp",
    );
    touch(
        &out,
        ".p3.glb.tmp4242",
        b"a writer's temp of the final name",
    );
    let calls = AtomicUsize::new(0);
    let counting = |item: &BatchItem, temps: &[PathBuf]| {
        calls.fetch_add(1, Ordering::Relaxed);
        copy_op(item, temps)
    };
    let mut o = opts();
    o.resume = true;
    let report = run_batch(&items, &o, &counting, &|_| {}).unwrap();
    assert_eq!(calls.load(Ordering::Relaxed), 5, "only p0 is complete");
    assert_eq!((report.ok, report.failed, report.skipped), (5, 0, 1));
    assert_eq!(report.files[0].status, Status::Skipped);
    let expect: Vec<String> = (0..6)
        .flat_map(|i| [format!("p{i}.glb"), format!("p{i}.json")])
        .collect();
    let mut expect = expect;
    expect.sort();
    assert_eq!(all_files(&out), expect, "no temp file may remain");
    // A second resume does nothing.
    let report = run_batch(&items, &o, &counting, &|_| {}).unwrap();
    assert_eq!(report.skipped, 6);
    assert_eq!(calls.load(Ordering::Relaxed), 5);
    // Without --resume everything is redone.
    let report = run_batch(&items, &opts(), &counting, &|_| {}).unwrap();
    assert_eq!(report.ok, 6);
}

#[test]
fn a_panicking_file_does_not_stop_the_batch() {
    let d = tempfile::tempdir().unwrap();
    let (inp, out) = (d.path().join("in"), d.path().join("out"));
    touch(&inp, "a.jpg", b"boom");
    touch(&inp, "b.jpg", b"fine");
    let files = discover(&inp).unwrap();
    let items = plan(&inp, &out, &files, &["glb".to_string()], Shard::ALL);
    let op = |item: &BatchItem, temps: &[PathBuf]| {
        std::fs::write(&temps[0], b"partial").map_err(|e| PipelineError::Failed(e.to_string()))?;
        if item.rel == "a.jpg" {
            panic!("simulated bug");
        }
        copy_op(item, temps)
    };
    let report = run_batch(&items, &opts(), &op, &|_| {}).unwrap();
    assert_eq!((report.ok, report.failed), (1, 1));
    assert!(report.files[0]
        .error
        .as_deref()
        .unwrap()
        .contains("simulated bug"));
    assert_eq!(
        all_files(&out),
        ["b.glb"],
        "the panicking file's temp output is removed"
    );
}

#[test]
fn an_op_that_forgets_an_output_fails_cleanly() {
    let d = tempfile::tempdir().unwrap();
    let (inp, out) = (d.path().join("in"), d.path().join("out"));
    touch(&inp, "a.jpg", b"x");
    let items = plan(
        &inp,
        &out,
        &discover(&inp).unwrap(),
        &["glb".to_string(), "json".to_string()],
        Shard::ALL,
    );
    let op = |_: &BatchItem, temps: &[PathBuf]| {
        std::fs::write(&temps[0], b"only one").map_err(|e| PipelineError::Failed(e.to_string()))?;
        Ok(ItemInfo::default())
    };
    let report = run_batch(&items, &opts(), &op, &|_| {}).unwrap();
    assert_eq!(report.failed, 1);
    assert!(report.files[0]
        .error
        .as_deref()
        .unwrap()
        .contains("a.json was not written"));
    assert!(all_files(&out).is_empty());
}

#[test]
fn report_and_atomic_write() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("deep/r.json");
    let report = BatchReport {
        version: 1,
        shard: Shard { index: 1, count: 3 },
        jobs: 2,
        seconds: 1.5,
        ok: 0,
        failed: 0,
        skipped: 0,
        files: vec![],
    };
    write_report(&p, &report).unwrap();
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&p).unwrap()).unwrap();
    assert_eq!(v["shard"]["index"], 1);
    assert_eq!(all_files(d.path()), ["deep/r.json"]);
    // A path under a file cannot be written: error names it, nothing left behind.
    let e = write_atomic(&p.join("x"), b"1").unwrap_err();
    assert!(e.to_string().contains("r.json/x"), "{e}");
}

#[test]
fn person_outputs_are_numbered_before_the_extension() {
    assert_eq!(
        person_output(Path::new("out/a/b.glb"), 2),
        Path::new("out/a/b.person2.glb")
    );
    assert_eq!(
        person_output(Path::new("out/b.jpg.glb"), 0),
        Path::new("out/b.jpg.person0.glb")
    );
    assert_eq!(
        legacy_person_output(Path::new("out/b.jpg.person12.glb")).unwrap(),
        Path::new("out/b.jpg.p12.glb")
    );
    for other in ["out/b.glb", "out/b.personx.glb", "out/person3"] {
        assert_eq!(legacy_person_output(Path::new(other)), None, "{other}");
    }
}

#[test]
fn resume_counts_outputs_written_under_the_earlier_person_names() {
    let d = tempfile::tempdir().unwrap();
    let item = BatchItem {
        input: d.path().join("a.jpg"),
        rel: "a.jpg".into(),
        outputs: vec![
            d.path().join("a.person0.glb"),
            d.path().join("a.person0.json"),
        ],
    };
    assert!(!is_complete(&item));
    std::fs::write(d.path().join("a.p0.glb"), "old").unwrap();
    assert!(!is_complete(&item), "one of two legacy outputs");
    std::fs::write(d.path().join("a.p0.json"), "old").unwrap();
    assert!(is_complete(&item));
}

#[test]
fn temp_names_are_recognised() {
    let t = temp_path(Path::new("/o/a/photo.glb"));
    assert_eq!(
        t,
        PathBuf::from(format!("/o/a/.photo.tmp-{}/photo.glb", std::process::id()))
    );
    let dir = t
        .parent()
        .unwrap()
        .file_name()
        .unwrap()
        .to_string_lossy()
        .into_owned();
    assert!(is_temp_of(&dir, "photo.glb"));
    assert!(is_temp_of(&dir, "photo.json"), "one temp folder per photo");
    assert!(is_temp_of(".photo.glb.tmp99", "photo.glb"));
    assert!(is_temp_of(".photo.tmp-1.glb", "photo.glb"));
    for other in [
        "photo.glb",
        ".photo.tmp-x.glb",
        ".photo2.tmp-1",
        ".photo.tmpnotes",
        ".other.tmp-1",
        "photo.tmp-1.glb",
    ] {
        assert!(!is_temp_of(other, "photo.glb"), "{other}");
    }
}

#[test]
fn stale_temp_cleanup_leaves_other_files() {
    let d = tempfile::tempdir().unwrap();
    for f in [".a.tmp-1.glb", ".a.notes", "a.glb", ".b.tmp-1.glb"] {
        touch(d.path(), f, b"x");
    }
    remove_stale_temps(&d.path().join("a.glb")).unwrap();
    assert_eq!(all_files(d.path()), [".a.notes", ".b.tmp-1.glb", "a.glb"]);
    remove_stale_temps(&d.path().join("missing/a.glb")).unwrap();
}
