//! `densebody reconstruct` through the real binary: usage errors, bad photos,
//! bad weights. Every failure must leave no output file behind.

mod common;
use common::*;

const BAD_INPUT: i32 = 3;
const USAGE: i32 = 2;

#[test]
fn help_has_an_example() {
    let r = run(&["reconstruct", "--help"]);
    assert_eq!(r.code, 0);
    assert!(
        r.stdout.contains("Examples:") && r.stdout.contains("--bbox"),
        "{}",
        r.stdout
    );
}

#[test]
fn usage_errors() {
    let d = tempfile::tempdir().unwrap();
    let photo = write(
        &d.path().join("p.png"),
        &png_bytes(&image::DynamicImage::ImageRgb8(figure(64, 96))),
    );
    let out = d.path().join("out");
    let o = |n: &str| out.join(n).display().to_string();
    run(&["reconstruct", s(&photo)]).expect(USAGE, &["--output"]);
    run(&["reconstruct", s(&photo), "-o", &o("a.fbx")]).expect(USAGE, &["a.fbx", ".glb"]);
    run(&[
        "reconstruct",
        s(&photo),
        "-o",
        &o("a.glb"),
        "--bbox",
        "1,2,3",
    ])
    .expect(USAGE, &["--bbox", "X,Y,W,H"]);
    run(&[
        "reconstruct",
        s(&photo),
        "-o",
        &o("a.glb"),
        "--bbox",
        "0,0,-4,5",
    ])
    .expect(USAGE, &["positive"]);
    run(&[
        "reconstruct",
        s(&photo),
        "-o",
        &o("a.glb"),
        "--bbox",
        "1000,0,10,10",
    ])
    .expect(USAGE, &["outside the 64x96 photo"]);
    run(&[
        "reconstruct",
        s(&photo),
        "-o",
        &o("a.glb"),
        "--preview",
        &o("p.jpg"),
    ])
    .expect(USAGE, &["--preview", ".png"]);
    run(&[
        "reconstruct",
        s(&photo),
        "-o",
        &o("a.glb"),
        "--no-such-flag",
    ])
    .expect(USAGE, &["--no-such-flag"]);
    assert!(!out.exists(), "no output folder for a usage error");
}

#[test]
fn bad_photos_are_bad_input() {
    let d = tempfile::tempdir().unwrap();
    let good = png_bytes(&image::DynamicImage::ImageRgb8(figure(64, 96)));
    let good_jpg = jpeg_bytes(&figure(64, 96));
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        ("empty.jpg", vec![], "is empty (0 bytes)"),
        (
            "text.jpg",
            b"this is a text file\n".to_vec(),
            "is not a JPEG or PNG image",
        ),
        (
            "trunc.png",
            good[..good.len() / 2].to_vec(),
            "corrupt or truncated",
        ),
        (
            "trunc.jpg",
            good_jpg[..good_jpg.len() / 2].to_vec(),
            "corrupt or truncated",
        ),
        (
            "bomb.png",
            png_bomb(20_000, 20_000),
            "20000x20000 pixels, over the limit",
        ),
        (
            "bomb2.png",
            png_bomb(100_000, 100_000),
            "100000x100000 pixels",
        ),
        (
            "anim.jpg",
            b"GIF89a\x01\x00\x01\x00\x00\x00\x00;".to_vec(),
            "only JPEG and PNG are supported",
        ),
    ];
    for (name, bytes, msg) in cases {
        let p = write(&d.path().join(name), &bytes);
        let out = d.path().join(format!("out-{name}.glb"));
        let r = run(&[
            "reconstruct",
            s(&p),
            "-o",
            s(&out),
            "--weights",
            "/nonexistent/w.safetensors",
        ]);
        r.expect(BAD_INPUT, &[name, msg]);
        assert!(!out.exists(), "{name}: output left behind");
    }
    let missing = d.path().join("missing.jpg");
    run(&["reconstruct", s(&missing), "-o", s(&d.path().join("m.glb"))])
        .expect(BAD_INPUT, &["missing.jpg", "cannot read"]);
    run(&["reconstruct", s(d.path()), "-o", s(&d.path().join("m.glb"))])
        .expect(BAD_INPUT, &["directory"]);
    let leftovers: Vec<String> = files_under(d.path())
        .into_iter()
        .filter(|f| f.contains(".glb"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

#[test]
fn bad_weights_are_bad_input() {
    let d = tempfile::tempdir().unwrap();
    let photo = write(&d.path().join("p.jpg"), &jpeg_bytes(&figure(64, 96)));
    let out = d.path().join("a.glb");
    run(&[
        "reconstruct",
        s(&photo),
        "-o",
        s(&out),
        "--weights",
        s(&d.path().join("none.safetensors")),
    ])
    .expect(BAD_INPUT, &["none.safetensors", "do not exist"]);
    let text = write(&d.path().join("text.safetensors"), b"not weights at all");
    run(&[
        "reconstruct",
        s(&photo),
        "-o",
        s(&out),
        "--weights",
        s(&text),
    ])
    .expect(BAD_INPUT, &["text.safetensors", "safetensors"]);
    // A safetensors file of the wrong architecture (a body asset is one).
    let other = write(
        &d.path().join("body.safetensors"),
        densebody_body::DEFAULT_ASSET,
    );
    run(&[
        "reconstruct",
        s(&photo),
        "-o",
        s(&out),
        "--weights",
        s(&other),
    ])
    .expect(BAD_INPUT, &["body.safetensors", "architecture"]);
    assert!(!out.exists());
    assert_eq!(
        files_under(d.path())
            .iter()
            .filter(|f| f.contains("a.glb"))
            .count(),
        0
    );
}

#[test]
fn bad_body_model_is_bad_input() {
    let d = tempfile::tempdir().unwrap();
    let photo = write(&d.path().join("p.jpg"), &jpeg_bytes(&figure(64, 96)));
    let w = d.path().join("w.safetensors");
    random_weights(&w, 64);
    let out = d.path().join("a.glb");
    let body = write(
        &d.path().join("body.safetensors"),
        &densebody_body::DEFAULT_ASSET[..1000],
    );
    run(&[
        "reconstruct",
        s(&photo),
        "-o",
        s(&out),
        "--weights",
        s(&w),
        "--body",
        s(&body),
    ])
    .expect(BAD_INPUT, &["body.safetensors"]);
    let body = write(&d.path().join("body.fbx"), b"x");
    run(&[
        "reconstruct",
        s(&photo),
        "-o",
        s(&out),
        "--weights",
        s(&w),
        "--body",
        s(&body),
    ])
    .expect(BAD_INPUT, &["body.fbx"]);
    assert!(!out.exists());
}
