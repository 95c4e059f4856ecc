//! The pose model in the real pipeline: people are found (all of them with
//! `batch --people all`), photos without a person are refused, `--person` picks.

mod common;
use common::*;
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The example photo and its mirror image side by side: two people.
fn two_people(dir: &Path) -> PathBuf {
    let one = image::open(root().join("examples/person.png"))
        .unwrap()
        .to_rgb8();
    let (w, h) = one.dimensions();
    let mut two = image::RgbImage::new(2 * w, h);
    image::imageops::replace(&mut two, &one, 0, 0);
    image::imageops::replace(
        &mut two,
        &image::imageops::flip_horizontal(&one),
        i64::from(w),
        0,
    );
    let p = dir.join("two.png");
    two.save(&p).unwrap();
    p
}

#[test]
fn photos_without_a_person_are_refused() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("a.glb");
    for name in ["chelsea.png", "brick.png", "coffee.png", "rocket.jpg"] {
        let photo = root().join("crates/densebody-pose/tests/data").join(name);
        run(&["reconstruct", s(&photo), "-o", s(&out)]).expect(3, &["no person found in", name]);
        assert!(!out.exists(), "no output for {name}");
        assert_eq!(
            std::fs::read_dir(d.path()).unwrap().count(),
            0,
            "no temp files"
        );
    }
}

#[test]
fn person_picks_by_index_and_box() {
    let d = tempfile::tempdir().unwrap();
    let photo = two_people(d.path());
    let json = |extra: &[&str]| {
        let out = d.path().join("a.glb");
        let mut args = vec![
            "reconstruct",
            s(&photo),
            "-o",
            s(&out),
            "--json",
            "--no-flip-test",
        ];
        args.extend_from_slice(extra);
        let r = run(&args);
        assert_eq!(r.code, 0, "{}", r.stderr);
        let v: serde_json::Value = serde_json::from_str(&r.stdout).unwrap();
        // The guided fit follows the landmarks it was given (PCK against the
        // landmark model, within 0.1 of the person's height).
        let pck = v["landmark_pck"]["0.1"].as_f64().unwrap_or(-1.0);
        let strict = v["landmark_pck"]["0.05"].as_f64().unwrap_or(2.0);
        assert!((0.9..=1.0).contains(&pck) && strict <= pck, "{v}");
        v["person"].clone()
    };
    let right = json(&["--person", "1"]);
    assert_eq!(right["count"], 2, "{right}");
    assert_eq!(right["index"], 1);
    assert!(right["box"][0].as_f64().unwrap() > 512.0, "{right}");
    let left = json(&["--bbox", "100,0,300,512"]);
    assert_eq!(left["index"], 0, "{left}");
    run(&[
        "reconstruct",
        s(&photo),
        "-o",
        s(&d.path().join("b.glb")),
        "--person",
        "2",
    ])
    .expect(2, &["--person 2", "2 people"]);
}

#[test]
fn all_people_writes_one_avatar_per_person() {
    let d = tempfile::tempdir().unwrap();
    let inp = d.path().join("in");
    std::fs::create_dir_all(&inp).unwrap();
    two_people(&inp);
    std::fs::copy(
        root().join("crates/densebody-pose/tests/data/brick.png"),
        inp.join("wall.png"),
    )
    .unwrap();
    let out = d.path().join("out");
    let rep = d.path().join("r.json");
    run(&[
        "batch",
        s(&inp),
        "-o",
        s(&out),
        "--people",
        "all",
        "--scene",
        "--format",
        "glb,json",
        "--report",
        s(&rep),
        "--no-flip-test",
    ])
    .expect(4, &["wall.png", "no person found"]);
    assert_eq!(
        files_under(&out),
        [
            "two.person0.glb",
            "two.person0.json",
            "two.person1.glb",
            "two.person1.json",
            "two.scene.glb",
            "two.scene.usda"
        ]
    );
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&rep).unwrap()).unwrap();
    let files = v["files"].as_array().unwrap();
    let two = files.iter().find(|f| f["input"] == "two.png").unwrap();
    let people = two["people"].as_array().unwrap();
    assert_eq!(people.len(), 2, "{two}");
    assert!(people[0]["person_box"][0].as_f64() < people[1]["person_box"][0].as_f64());
    let wall = files.iter().find(|f| f["input"] == "wall.png").unwrap();
    assert_eq!(wall["exit_code"], 3, "{wall}");
    // The JSON of person 1 holds what the pose model saw.
    let rec: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("two.person1.json")).unwrap()).unwrap();
    assert_eq!(rec["person"]["index"], 1);
    assert_eq!(rec["person"]["landmarks"].as_object().unwrap().len(), 33);
    assert_eq!(rec["person"]["joints_seen"].as_object().unwrap().len(), 24);
    assert_eq!(
        two["scene"],
        serde_json::json!([
            s(&out.join("two.scene.glb")),
            s(&out.join("two.scene.usda"))
        ]),
        "{two}"
    );
    // --resume finds both people's files complete, also through the deprecated
    // --all-people, and also under the names --all-people used to write.
    let resumed = |flags: &[&str]| {
        let mut args = vec![
            "batch",
            s(&inp),
            "-o",
            s(&out),
            "--format",
            "glb,json",
            "--resume",
            "--json",
        ];
        args.extend_from_slice(flags);
        let r = run(&args);
        r.expect(4, &[]);
        let v: serde_json::Value = serde_json::from_str(&r.stdout).unwrap();
        v["skipped"].as_u64().unwrap()
    };
    assert_eq!(resumed(&["--people", "all"]), 1);
    assert_eq!(resumed(&["--all-people"]), 1);
    for (new, old) in [
        ("two.person0.glb", "two.p0.glb"),
        ("two.person0.json", "two.p0.json"),
    ] {
        std::fs::rename(out.join(new), out.join(old)).unwrap();
    }
    assert_eq!(resumed(&["--people", "all"]), 1);
    assert_eq!(resumed(&[]), 0, "the largest person's two.glb is not there");
    // Without the pose model there are no people to list.
    run(&[
        "batch",
        s(&inp),
        "-o",
        s(&out),
        "--people",
        "all",
        "--no-pose-model",
    ])
    .expect(2, &["needs the pose model"]);
    run(&["batch", s(&inp), "-o", s(&out), "--scene"]).expect(2, &["--scene needs --people all"]);
}

/// Weights of a network conditioned on the pose model's evidence run with the pose
/// model (flip averaging included). Without it, RGB + evidence weights see no
/// evidence (as when the pose model misses); evidence-only weights are refused.
#[test]
fn conditioned_weights_need_and_get_the_pose_evidence() {
    let d = tempfile::tempdir().unwrap();
    let photo = root().join("examples/person.png");
    for kind in [
        densebody_net::InputKind::RgbPose,
        densebody_net::InputKind::Pose,
    ] {
        let w = d
            .path()
            .join(format!("{}.safetensors", kind.name().replace('+', "_")));
        random_weights_for(&w, 64, kind);
        let out = d.path().join("a.glb");
        run(&[
            "reconstruct",
            s(&photo),
            "-o",
            s(&out),
            "--weights",
            s(&w),
            "--json",
        ])
        .expect(0, &[]);
        assert!(out.is_file(), "{}: avatar written", kind.name());
        std::fs::remove_file(&out).unwrap();
        let without = run(&[
            "reconstruct",
            s(&photo),
            "-o",
            s(&out),
            "--weights",
            s(&w),
            "--no-pose-model",
        ]);
        if kind == densebody_net::InputKind::Pose {
            without.expect(
                2,
                &["take only the pose model's landmarks and mask", kind.name()],
            );
            assert!(!out.exists(), "no output without the evidence");
        } else {
            assert_ne!(without.code, 2, "{}", without.stderr);
            assert!(!without.stderr.contains("panicked"), "{}", without.stderr);
        }
    }
}

/// Reconstructs `photo` (a person in part out of view, their `unseen` joint among
/// those not seen, the hips seen) and returns each leg's (hip, knee, ankle) photo
/// y, left then right, and the warnings.
fn legs_of_a_partial_person(photo: &Path, unseen: &str) -> ([(f64, f64, f64); 2], String) {
    let json = photo.with_extension("json");
    let r = run(&["reconstruct", s(photo), "-o", s(&json), "--json"]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    assert!(
        r.stderr.contains("only part of the person is in view"),
        "{}",
        r.stderr
    );
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let seen = &v["person"]["joints_seen"];
    assert_eq!(seen[unseen], false, "{seen}");
    assert_eq!(seen["left_hip"], true, "{seen}");
    assert_eq!(seen["left_shoulder"], true, "{seen}");
    let y = |joint: &str| v["joints_2d"][joint][1].as_f64().unwrap();
    let legs = ["left", "right"].map(|side| {
        (
            y(&format!("{side}_hip")),
            y(&format!("{side}_knee")),
            y(&format!("{side}_ankle")),
        )
    });
    (legs, r.stderr)
}

#[test]
fn a_person_cut_off_at_the_waist_gets_legs_below_the_photo() {
    // The example photo's top 55 %: head to hips. The legs are not in the photo,
    // so the network's map says nothing of them; the landmark model's guess puts
    // them below the frame, and the avatar's legs must follow it there, not fold
    // up into the photo.
    let d = tempfile::tempdir().unwrap();
    let full = image::open(root().join("examples/person.png"))
        .unwrap()
        .to_rgb8();
    let (w, h) = full.dimensions();
    let cut_h = h * 55 / 100;
    let upper = image::imageops::crop_imm(&full, 0, 0, w, cut_h).to_image();
    let photo = d.path().join("upper.png");
    upper.save(&photo).unwrap();
    for (hip, knee, ankle) in legs_of_a_partial_person(&photo, "left_ankle").0 {
        assert!(hip < f64::from(cut_h), "hip {hip} in the photo");
        assert!(
            knee > hip && ankle > knee && ankle > f64::from(cut_h),
            "leg: hip {hip}, knee {knee}, ankle {ankle}, photo height {cut_h}"
        );
    }
}

#[test]
fn a_person_behind_a_desk_gets_legs_behind_it() {
    // The example photo with a flat "desk" over its lower 45 %: the legs are
    // inside the photo but hidden. The network's map shows the desk there (it
    // folded the legs up into the torso); the landmark model's guess puts them
    // behind the desk, and the avatar's legs must follow it there.
    let d = tempfile::tempdir().unwrap();
    let mut img = image::open(root().join("examples/person.png"))
        .unwrap()
        .to_rgb8();
    let (w, h) = img.dimensions();
    let desk_top = h * 55 / 100;
    for y in desk_top..h {
        for x in 0..w {
            img.put_pixel(x, y, image::Rgb([120, 80, 40]));
        }
    }
    let photo = d.path().join("desk.png");
    img.save(&photo).unwrap();
    let (legs, warnings) = legs_of_a_partial_person(&photo, "left_knee");
    assert!(warnings.contains("hidden"), "{warnings}");
    for (hip, knee, ankle) in legs {
        assert!(
            knee > hip + 0.05 * f64::from(h) && ankle > knee && ankle > f64::from(desk_top),
            "leg: hip {hip}, knee {knee}, ankle {ankle}, desk top {desk_top}"
        );
    }
}
