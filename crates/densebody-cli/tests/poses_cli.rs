//! `densebody poses lift-coco`: a label folder becomes a pose corpus that `synth
//! --pose-corpus` reads; bad folders, bad label files and bad options fail with the
//! right exit code, naming the problem, and leave no corpus behind. The labels are
//! written here (a standing person), not COCO's.

mod common;
use common::*;

const USAGE: i32 = 2;
const BAD_INPUT: i32 = 3;

/// A YOLO-pose line of an upright person facing the camera (normalised by a 4:3
/// photo), all 17 joints visible.
fn standing() -> String {
    let pts: [(f32, f32); 17] = [
        (0.500, 0.200),
        (0.510, 0.190),
        (0.490, 0.190),
        (0.520, 0.200),
        (0.480, 0.200),
        (0.545, 0.290),
        (0.455, 0.290),
        (0.560, 0.420),
        (0.440, 0.420),
        (0.565, 0.540),
        (0.435, 0.540),
        (0.530, 0.540),
        (0.470, 0.540),
        (0.535, 0.690),
        (0.465, 0.690),
        (0.535, 0.840),
        (0.465, 0.840),
    ];
    let mut s = String::from("0 0.5 0.52 0.15 0.68");
    for (x, y) in pts {
        s += &format!(" {x} {y} 2");
    }
    s + "\n"
}

#[test]
fn lift_coco_writes_a_corpus_synth_reads_and_refuses_bad_input() {
    let tmp = std::env::temp_dir().join(format!("densebody_poses_cli_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    let labels = tmp.join("labels");
    write(&labels.join("train2017/000001.txt"), standing().as_bytes());
    write(
        &labels.join("train2017/000002.txt"),
        format!("{}{}", standing(), standing()).as_bytes(),
    );
    let out = tmp.join("coco");
    let r = run(&["poses", "lift-coco", s(&labels), "-o", s(&out), "--json"]);
    r.expect(0, &[]);
    let v: serde_json::Value = serde_json::from_str(&r.stdout).expect("json");
    assert_eq!(v["summary"]["splits"]["train"]["people"], 3);
    assert_eq!(v["summary"]["splits"]["train"]["kept"], 3, "{}", r.stdout);
    assert!(out.join("manifest.json").is_file() && out.join("NOTICE.txt").is_file());
    let synth = tmp.join("synth");
    run(&[
        "synth",
        "-o",
        s(&synth),
        "--count",
        "2",
        "--seed",
        "1",
        "--resolution",
        "64",
        "--pose-corpus",
        s(&out),
    ])
    .expect(0, &[]);
    // The contact sheet: the three lifted poses, front and side, in one row.
    let sheet = tmp.join("sheet.png");
    let r = run(&["poses", "sheet", s(&out), "-o", s(&sheet), "--tile", "64"]);
    r.expect(0, &[]);
    assert!(r.stdout.contains("3 of 3 train poses"), "{}", r.stdout);
    let img = image::open(&sheet).expect("sheet png").to_rgb8();
    assert_eq!(img.height(), 64, "one row of 64 px tiles");
    assert!(img.width() > 3 * 64, "three tiles, each with its side view");
    // The bodies are drawn: the tiles are not their plain background.
    let plain = img.pixels().filter(|p| p.0 == [200, 200, 200]).count();
    assert!(plain < (img.width() * img.height()) as usize * 9 / 10);
    run(&[
        "poses",
        "sheet",
        s(&out),
        "-o",
        s(&tmp.join("v.png")),
        "--split",
        "test",
    ])
    .expect(BAD_INPUT, &["manifest.json", "no clips of the test split"]);
    run(&[
        "poses",
        "sheet",
        s(&tmp.join("nope")),
        "-o",
        s(&tmp.join("n.png")),
    ])
    .expect(BAD_INPUT, &["nope", "no such folder"]);
    run(&[
        "poses",
        "sheet",
        s(&out),
        "-o",
        s(&tmp.join("z.png")),
        "--count",
        "0",
    ])
    .expect(USAGE, &["count >= 1"]);
    assert!(!tmp.join("v.png").exists() && !tmp.join("z.png").exists());
    // Training draws the corpus's train clips too, and records it in the recipe.
    let run_dir = tmp.join("run");
    run(&[
        "train",
        "--on-the-fly",
        "--pose-corpus",
        s(&out),
        "--steps",
        "1",
        "--batch",
        "1",
        "--resolution",
        "32",
        "--eval-samples",
        "1",
        "--run-dir",
        s(&run_dir),
        "--out",
        s(&run_dir.join("w.safetensors")),
    ])
    .expect(0, &[]);
    let log = std::fs::read_to_string(run_dir.join("train.jsonl")).expect("log");
    assert!(!log.is_empty());
    run(&[
        "train",
        "--on-the-fly",
        "--pose-corpus",
        s(&tmp.join("nope")),
        "--steps",
        "1",
        "--resolution",
        "32",
        "--run-dir",
        s(&tmp.join("run2")),
        "--out",
        s(&tmp.join("run2/w.safetensors")),
    ])
    .expect(BAD_INPUT, &["nope", "no such folder"]);

    // No such folder; a folder without label files; a broken label file.
    run(&[
        "poses",
        "lift-coco",
        s(&tmp.join("nope")),
        "-o",
        s(&tmp.join("o1")),
    ])
    .expect(BAD_INPUT, &["nope", "no such folder"]);
    let empty = tmp.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    run(&["poses", "lift-coco", s(&empty), "-o", s(&tmp.join("o2"))])
        .expect(BAD_INPUT, &["no COCO label files"]);
    let broken = tmp.join("broken");
    write(&broken.join("val2017/9.txt"), b"0 0.5 0.5 0.2\n");
    run(&["poses", "lift-coco", s(&broken), "-o", s(&tmp.join("o3"))])
        .expect(BAD_INPUT, &["9.txt:1", "4 values"]);
    assert!(!tmp.join("o3").exists());
    run(&[
        "poses",
        "lift-coco",
        s(&labels),
        "-o",
        s(&tmp.join("o4")),
        "--min-joints",
        "40",
    ])
    .expect(USAGE, &["min_labelled"]);
    let bad_prior = tmp.join("prior.safetensors");
    write(&bad_prior, b"not a prior");
    run(&[
        "poses",
        "lift-coco",
        s(&labels),
        "-o",
        s(&tmp.join("o5")),
        "--prior",
        s(&bad_prior),
    ])
    .expect(BAD_INPUT, &["prior.safetensors"]);
    run(&[
        "poses",
        "lift-coco",
        s(&labels),
        "-o",
        s(&tmp.join("o6")),
        "--prior-weight",
        "0",
    ])
    .expect(USAGE, &["--prior-weight"]);
    // Parts lifted at another prior weight are not reused.
    run(&[
        "poses",
        "lift-coco",
        s(&labels),
        "-o",
        s(&out),
        "--prior-weight",
        "3",
    ])
    .expect(BAD_INPUT, &["another pose prior"]);
    assert!(!tmp.join("o5").exists());
    let _ = std::fs::remove_dir_all(&tmp);
}
