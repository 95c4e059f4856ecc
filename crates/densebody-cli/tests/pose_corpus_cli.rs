//! `densebody synth --pose-corpus DIR`: the split of the manifest is respected and a
//! bad manifest or corpus file fails (exit 3) naming the file. The corpus is a tiny
//! synthetic one written here (CMU joint names), not converted mocap.

mod common;
use common::*;
use std::path::Path;

const BAD_INPUT: i32 = 3;

/// (name, parent, offset in metres): a CMU-named skeleton, Y up, facing +Z.
const SKELETON: [(&str, Option<usize>, [f64; 3]); 17] = [
    ("Hips", None, [0.0, 0.95, 0.0]),
    ("LeftUpLeg", Some(0), [0.09, -0.05, 0.0]),
    ("LeftLeg", Some(1), [0.0, -0.42, 0.0]),
    ("LeftFoot", Some(2), [0.0, -0.42, 0.0]),
    ("RightUpLeg", Some(0), [-0.09, -0.05, 0.0]),
    ("RightLeg", Some(4), [0.0, -0.42, 0.0]),
    ("RightFoot", Some(5), [0.0, -0.42, 0.0]),
    ("LowerBack", Some(0), [0.0, 0.1, 0.0]),
    ("Spine1", Some(7), [0.0, 0.3, 0.0]),
    ("Neck", Some(8), [0.0, 0.15, 0.0]),
    ("Head", Some(9), [0.0, 0.1, 0.0]),
    ("LeftArm", Some(8), [0.18, 0.1, 0.0]),
    ("LeftForeArm", Some(11), [0.28, 0.0, 0.0]),
    ("LeftHand", Some(12), [0.25, 0.0, 0.0]),
    ("RightArm", Some(8), [-0.18, 0.1, 0.0]),
    ("RightForeArm", Some(14), [-0.28, 0.0, 0.0]),
    ("RightHand", Some(15), [-0.25, 0.0, 0.0]),
];

/// A BVH of SKELETON with `frames` frames; frame f bends the knees and elbows by
/// `bend * (f + 1)` degrees.
fn bvh(frames: usize, bend: f64) -> String {
    fn joint(s: &mut String, j: usize, depth: usize) {
        let (name, parent, o) = SKELETON[j];
        let ind = "  ".repeat(depth);
        let kw = if parent.is_none() { "ROOT" } else { "JOINT" };
        s.push_str(&format!(
            "{ind}{kw} {name}\n{ind}{{\n{ind}  OFFSET {} {} {}\n",
            o[0], o[1], o[2]
        ));
        if parent.is_none() {
            s.push_str(&format!(
                "{ind}  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation\n"
            ));
        } else {
            s.push_str(&format!(
                "{ind}  CHANNELS 3 Zrotation Yrotation Xrotation\n"
            ));
        }
        let kids: Vec<usize> = (0..SKELETON.len())
            .filter(|&k| SKELETON[k].1 == Some(j))
            .collect();
        for &k in &kids {
            joint(s, k, depth + 1);
        }
        if kids.is_empty() {
            s.push_str(&format!(
                "{ind}  End Site\n{ind}  {{\n{ind}    OFFSET 0 -0.05 0\n{ind}  }}\n"
            ));
        }
        s.push_str(&format!("{ind}}}\n"));
    }
    let mut s = String::from("HIERARCHY\n");
    joint(&mut s, 0, 0);
    s.push_str(&format!("MOTION\nFrames: {frames}\nFrame Time: 0.1\n"));
    for f in 0..frames {
        let a = bend * (f + 1) as f64;
        let mut row = vec![0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        for (name, _, _) in SKELETON.iter().skip(1) {
            let (z, x) = match *name {
                "LeftLeg" | "RightLeg" => (0.0, a),
                "LeftArm" => (-a, 0.0),
                "RightArm" => (a, 0.0),
                _ => (0.0, 0.0),
            };
            row.extend([z, 0.0, x]);
        }
        let row: Vec<String> = row.iter().map(|v| format!("{v}")).collect();
        s.push_str(&row.join(" "));
        s.push('\n');
    }
    s
}

/// A corpus in `dir`: train clips a (subject 01) and b (no subject), val c, test d
/// (subject 09), with `extra` entries appended to the manifest's clip list.
fn corpus(dir: &Path, extra: &[serde_json::Value]) {
    for (f, n, bend) in [
        ("train/a.bvh", 3, 10.0),
        ("train/b.bvh", 2, 15.0),
        ("val/c.bvh", 2, 20.0),
        ("test/d.bvh", 4, 12.0),
    ] {
        write(&dir.join(f), bvh(n, bend).as_bytes());
    }
    let mut clips = vec![
        serde_json::json!({"file": "train/a.bvh", "split": "train", "subject": "01", "frames": 3}),
        serde_json::json!({"file": "train/b.bvh", "split": "train", "subject": null, "frames": 2}),
        serde_json::json!({"file": "val/c.bvh", "split": "val", "subject": "05", "frames": 2}),
        serde_json::json!({"file": "test/d.bvh", "split": "test", "subject": "09", "frames": 4}),
    ];
    clips.extend(extra.iter().cloned());
    let m = serde_json::json!({"format": "densebody-pose-corpus/1", "clips": clips});
    write(
        &dir.join("manifest.json"),
        serde_json::to_string_pretty(&m).unwrap().as_bytes(),
    );
}

fn synth_clips(corpus: &Path, out: &Path, split: &str) -> Vec<String> {
    run(&[
        "synth",
        "-o",
        s(out),
        "--count",
        "3",
        "--seed",
        "1",
        "--split",
        split,
        "--resolution",
        "32",
        "--geometry-only",
        "--pose-corpus",
        s(corpus),
    ])
    .expect(0, &[]);
    let index: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("index.json")).unwrap()).unwrap();
    let mut clips: Vec<String> = index["clips"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_str().unwrap().to_string())
        .collect();
    clips.sort();
    clips
}

#[test]
fn corpus_split_is_respected() {
    let tmp = tempfile::tempdir().unwrap();
    let c = tmp.path().join("corpus");
    corpus(&c, &[]);
    // Only the corpus's clips of the split: no val clip, no packaged clip.
    assert_eq!(
        synth_clips(&c, &tmp.path().join("train"), "train"),
        ["a", "b"]
    );
    assert_eq!(synth_clips(&c, &tmp.path().join("test"), "test"), ["d"]);
}

#[test]
fn bad_corpus_fails_naming_the_file() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let go = |c: &Path| {
        run(&[
            "synth",
            "-o",
            s(&out),
            "--count",
            "1",
            "--resolution",
            "32",
            "--geometry-only",
            "--pose-corpus",
            s(c),
        ])
    };
    let check = |name: &str, extra: &[serde_json::Value], problem: &str, file: &str| {
        let c = tmp.path().join(name);
        corpus(&c, extra);
        let r = go(&c);
        let named = c.join(file);
        r.expect(BAD_INPUT, &[s(&named), problem]);
        assert!(
            !out.join("index.json").exists(),
            "{name}: no output on failure"
        );
    };
    // A manifest that is not JSON.
    let c = tmp.path().join("garbage");
    corpus(&c, &[]);
    write(
        &c.join("manifest.json"),
        b"{\"format\": \"densebody-pose-corpus/1\", \"clips\": [",
    );
    go(&c).expect(
        BAD_INPUT,
        &[s(&c.join("manifest.json")), "not a pose-corpus manifest"],
    );
    // No manifest at all.
    let c = tmp.path().join("empty");
    std::fs::create_dir_all(&c).unwrap();
    go(&c).expect(BAD_INPUT, &[s(&c.join("manifest.json"))]);
    // A file listed twice; a held-out subject listed in train too.
    check(
        "leak",
        &[serde_json::json!({"file": "test/d.bvh", "split": "train", "subject": "09"})],
        "listed twice",
        "manifest.json",
    );
    check(
        "leak2",
        &[serde_json::json!({"file": "train/e.bvh", "split": "train", "subject": "09"})],
        "subject '09' is in both the test and the train split",
        "manifest.json",
    );
    check(
        "split",
        &[serde_json::json!({"file": "train/e.bvh", "split": "holdout"})],
        "unknown split 'holdout'",
        "manifest.json",
    );
    check(
        "escape",
        &[serde_json::json!({"file": "../a.bvh", "split": "train"})],
        "relative path inside the corpus",
        "manifest.json",
    );
    // A listed file that is missing, and one shorter than the manifest says.
    check(
        "missing",
        &[serde_json::json!({"file": "train/gone.bvh", "split": "train"})],
        "",
        "train/gone.bvh",
    );
    let c = tmp.path().join("short");
    corpus(&c, &[]);
    write(&c.join("train/a.bvh"), bvh(2, 10.0).as_bytes());
    go(&c).expect(
        BAD_INPUT,
        &[s(&c.join("train/a.bvh")), "2 frames, the manifest says 3"],
    );
    // A corrupt BVH.
    let c = tmp.path().join("corrupt");
    corpus(&c, &[]);
    write(&c.join("train/b.bvh"), b"HIERARCHY\nROOT Hips\n{\n");
    go(&c).expect(BAD_INPUT, &[s(&c.join("train/b.bvh"))]);
    // The folder itself missing.
    go(&tmp.path().join("nowhere")).expect(BAD_INPUT, &["nowhere", "no such folder"]);
}
