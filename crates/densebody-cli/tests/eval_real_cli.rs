//! `densebody eval --real DIR`: the real-photo benchmark's command on a folder made
//! here (the example photo with a made-up standing skeleton as its "truth"; the
//! real set is fetched by tools/real3d/fetch.py and never committed). The figures
//! are not judged here, only that every column is computed and that bad folders
//! and photos without a person are reported, not fatal.

mod common;
use common::*;
use std::path::Path;

const BAD_INPUT: i32 = 3;

/// A standing skeleton about 2 m in front of the camera (camera frame, metres: x
/// right, y down, z away), the 12 limb joints by name.
fn joints() -> String {
    let j = [
        ("left_shoulder", [0.18, -0.45, 2.0]),
        ("right_shoulder", [-0.18, -0.45, 2.0]),
        ("left_elbow", [0.22, -0.18, 2.05]),
        ("right_elbow", [-0.22, -0.18, 1.95]),
        ("left_wrist", [0.24, 0.05, 1.9]),
        ("right_wrist", [-0.24, 0.05, 1.9]),
        ("left_hip", [0.1, 0.05, 2.0]),
        ("right_hip", [-0.1, 0.05, 2.0]),
        ("left_knee", [0.1, 0.47, 2.02]),
        ("right_knee", [-0.1, 0.47, 1.98]),
        ("left_ankle", [0.1, 0.88, 2.05]),
        ("right_ankle", [-0.1, 0.88, 2.0]),
    ];
    let items: Vec<String> = j
        .iter()
        .map(|(n, p)| format!("\"{n}\": [{}, {}, {}]", p[0], p[1], p[2]))
        .collect();
    format!("{{{}}}", items.join(", "))
}

fn manifest(photos: &[(&str, [f64; 4])]) -> String {
    let rows: Vec<String> = photos
        .iter()
        .map(|(file, b)| {
            format!(
                "{{\"file\": \"{file}\", \"dataset\": \"test\", \"joints_3d\": {}, \"person_box\": [{}, {}, {}, {}]}}",
                joints(),
                b[0],
                b[1],
                b[2],
                b[3]
            )
        })
        .collect();
    format!(
        "{{\"format\": \"densebody-real3d-v1\", \"photos\": [{}]}}",
        rows.join(", ")
    )
}

fn example_photo() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/person.png")
}

#[test]
fn eval_real_scores_every_column_and_reports_photos_without_a_person() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::copy(example_photo(), dir.path().join("person.png")).unwrap();
    // A flat grey photo: nobody to find in its box.
    let grey = image::RgbImage::from_pixel(256, 256, image::Rgb([128, 128, 128]));
    grey.save(dir.path().join("grey.png")).unwrap();
    write(
        &dir.path().join("real3d.json"),
        manifest(&[
            ("person.png", [164.0, 44.0, 184.0, 424.0]),
            ("grey.png", [60.0, 20.0, 120.0, 220.0]),
        ])
        .as_bytes(),
    );
    let r = run(&["eval", "--real", s(dir.path()), "--mirror", "--json"]);
    r.expect(0, &[]);
    let v: serde_json::Value = serde_json::from_str(&r.stdout).expect("JSON report");
    assert_eq!(v["photos"], 2);
    assert_eq!(v["reconstructed"], 1, "{}", r.stdout);
    let row = &v["rows"][0];
    assert_eq!(row["photo"], "person.png");
    for col in ["fit", "world", "flat", "floor"] {
        let e = &row[col];
        let (m, pa) = (e["mpjpe_mm"].as_f64(), e["pa_mpjpe_mm"].as_f64());
        let (m, pa) = (m.expect(col), pa.expect(col));
        assert!(
            m.is_finite() && m > 0.0 && pa > 0.0 && pa <= m + 1e-6,
            "{col}: {e}"
        );
    }
    assert!(row["mirror_pa_mm"]
        .as_f64()
        .is_some_and(|m| m.is_finite() && m >= 0.0));
    assert_eq!(row["joints"]["truth"].as_array().map(Vec::len), Some(12));
    let grey_row = &v["rows"][1];
    assert!(grey_row["fit"].is_null());
    assert!(
        grey_row["notes"][0].as_str().is_some_and(|n| !n.is_empty()),
        "{grey_row}"
    );
    // The table names both photos and the means.
    let r = run(&["eval", "--real", s(dir.path())]);
    r.expect(0, &[]);
    assert!(r.stdout.contains("person.png") && r.stdout.contains("grey.png"));
    assert!(
        r.stdout.contains("1 of 2 photos reconstructed"),
        "{}",
        r.stdout
    );
}

#[test]
fn eval_real_refuses_bad_folders_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    // No manifest.
    run(&["eval", "--real", s(dir.path())]).expect(BAD_INPUT, &["real3d.json"]);
    // A photo the manifest names is missing.
    write(
        &dir.path().join("real3d.json"),
        manifest(&[("missing.png", [0.0, 0.0, 10.0, 10.0])]).as_bytes(),
    );
    run(&["eval", "--real", s(dir.path())]).expect(BAD_INPUT, &["missing.png"]);
    // Not JSON.
    write(&dir.path().join("real3d.json"), b"{ not json");
    run(&["eval", "--real", s(dir.path())]).expect(BAD_INPUT, &["real3d.json"]);
    // --mirror needs --real.
    assert_ne!(run(&["eval", "--mirror"]).code, 0);
}
