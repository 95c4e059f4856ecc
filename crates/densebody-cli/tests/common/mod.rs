//! Shared helpers of the CLI integration tests: run the real binary, make photos
//! and corrupt files.
#![allow(dead_code)]

use std::io::Cursor;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use image::{DynamicImage, ImageEncoder, ImageFormat, Rgb, RgbImage};

pub const BIN: &str = env!("CARGO_BIN_EXE_densebody");

pub struct Run {
    pub code: i32,
    pub stdout: String,
    pub stderr: String,
}

impl Run {
    fn from(o: Output) -> Run {
        Run {
            code: o.status.code().unwrap_or(-1),
            stdout: String::from_utf8_lossy(&o.stdout).into_owned(),
            stderr: String::from_utf8_lossy(&o.stderr).into_owned(),
        }
    }

    /// Asserts the exit code and that stderr contains each of `parts`.
    pub fn expect(&self, code: i32, parts: &[&str]) -> &Run {
        assert_eq!(
            self.code, code,
            "exit code; stderr:\n{}\nstdout:\n{}",
            self.stderr, self.stdout
        );
        for p in parts {
            assert!(
                self.stderr.contains(p),
                "stderr lacks {p:?}:\n{}",
                self.stderr
            );
        }
        assert!(!self.stderr.contains("panicked"), "panic:\n{}", self.stderr);
        self
    }
}

/// Runs `densebody ARGS` with a clean environment for our variables.
pub fn run(args: &[&str]) -> Run {
    run_env(args, &[])
}

pub fn run_env(args: &[&str], env: &[(&str, &str)]) -> Run {
    let mut c = Command::new(BIN);
    c.args(args)
        .env_remove("DENSEBODY_WEIGHTS")
        .env_remove("DENSEBODY_TEST_SLOW_MS")
        .env("RUST_LOG", "warn");
    for (k, v) in env {
        c.env(k, v);
    }
    Run::from(c.output().expect("run densebody"))
}

pub fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

/// A photo-like test image: a light figure on a darker background.
pub fn figure(w: u32, h: u32) -> RgbImage {
    RgbImage::from_fn(w, h, |x, y| {
        let (fx, fy) = (x as f32 / w as f32 - 0.5, y as f32 / h as f32 - 0.5);
        if fx.abs() < 0.1 && fy.abs() < 0.4 {
            Rgb([220, 180, 160])
        } else {
            Rgb([40 + (x % 50) as u8, 60, 90])
        }
    })
}

pub fn png_bytes(img: &DynamicImage) -> Vec<u8> {
    let mut out = Vec::new();
    img.write_to(&mut Cursor::new(&mut out), ImageFormat::Png)
        .unwrap();
    out
}

pub fn jpeg_bytes(img: &RgbImage) -> Vec<u8> {
    let mut out = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 90)
        .write_image(
            img.as_raw(),
            img.width(),
            img.height(),
            image::ExtendedColorType::Rgb8,
        )
        .unwrap();
    out
}

/// Rewrites the IHDR size of a PNG (CRC fixed up): a decompression-bomb header.
pub fn png_bomb(w: u32, h: u32) -> Vec<u8> {
    let mut png = png_bytes(&DynamicImage::ImageRgb8(figure(32, 32)));
    png[16..20].copy_from_slice(&w.to_be_bytes());
    png[20..24].copy_from_slice(&h.to_be_bytes());
    let mut c = 0xffff_ffffu32;
    for &b in &png[12..29] {
        c ^= u32::from(b);
        for _ in 0..8 {
            c = if c & 1 != 0 {
                0xedb8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
        }
    }
    png[29..33].copy_from_slice(&(!c).to_be_bytes());
    png
}

/// Every file under `dir`, relative, sorted (hidden ones included).
pub fn files_under(dir: &Path) -> Vec<String> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let Ok(rd) = std::fs::read_dir(&d) else {
            continue;
        };
        for e in rd {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push(
                    p.strip_prefix(dir)
                        .unwrap()
                        .to_string_lossy()
                        .replace('\\', "/"),
                );
            }
        }
    }
    out.sort();
    out
}

pub fn write(path: &Path, bytes: &[u8]) -> PathBuf {
    if let Some(d) = path.parent() {
        std::fs::create_dir_all(d).unwrap();
    }
    std::fs::write(path, bytes).unwrap();
    path.to_path_buf()
}

/// Random-initialised network weights at a small resolution: the pipeline runs end
/// to end on them (the avatar is meaningless, the mechanics are real).
pub fn random_weights(path: &Path, resolution: usize) {
    random_weights_for(path, resolution, densebody_net::InputKind::Rgb);
}

/// [`random_weights`] for a network that sees `input`.
pub fn random_weights_for(path: &Path, resolution: usize, input: densebody_net::InputKind) {
    let net = densebody_net::DenseBodyNet::new(
        densebody_net::NetConfig {
            resolution,
            input,
            ..Default::default()
        },
        7,
    )
    .unwrap();
    net.save(path).unwrap();
}

/// Whether tests needing external tools must run (CI) or may skip.
pub fn ci() -> bool {
    std::env::var("CI").is_ok_and(|v| v == "true")
}

/// The hidden flag of the test-only predictor that "sees" the rest template in
/// every photo.
pub const TEMPLATE_FLAG: &str = "--test-template-predictor";

/// Runs the binary with the template predictor instead of the network and without
/// the person detector (the test photos are drawn figures, not people).
pub fn run_template(args: &[&str]) -> Run {
    let mut all = args.to_vec();
    all.extend([TEMPLATE_FLAG, "--no-pose-model"]);
    run(&all)
}

/// Runs the Khronos glTF-Validator on `file` (tools/validators). Ok(false) means the
/// tool is not installed (allowed only outside CI).
pub fn gltf_validate(file: &Path) -> Result<bool, String> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let script = root.join("tools/validators/validate_gltf.mjs");
    if !root
        .join("tools/validators/node_modules/gltf-validator")
        .is_dir()
    {
        if ci() {
            return Err("CI=true but tools/validators/node_modules is missing: run tools/setup-validators.sh".into());
        }
        return Ok(false);
    }
    let o = Command::new("node")
        .arg(&script)
        .arg(file)
        .output()
        .map_err(|e| format!("cannot run node: {e}"))?;
    if o.status.success() {
        Ok(true)
    } else {
        Err(format!(
            "{}: glTF validator failed:\n{}",
            file.display(),
            String::from_utf8_lossy(&o.stdout)
        ))
    }
}

/// A folder of good photos (some in sub-folders) and corrupt ones.
pub fn photo_folder(dir: &Path, good: usize) -> (Vec<String>, Vec<String>) {
    let mut goods = Vec::new();
    for i in 0..good {
        let rel = if i % 3 == 0 {
            format!("sub/g{i:02}.jpg")
        } else {
            format!("g{i:02}.png")
        };
        let img = figure(64 + 8 * i as u32, 96);
        let bytes = if rel.ends_with(".jpg") {
            jpeg_bytes(&img)
        } else {
            png_bytes(&DynamicImage::ImageRgb8(img))
        };
        write(&dir.join(&rel), &bytes);
        goods.push(rel);
    }
    let full = jpeg_bytes(&figure(64, 96));
    let bads = vec![
        ("bad/empty.jpg", Vec::new()),
        ("bad/text.JPG", b"plain text, not a photo".to_vec()),
        ("bad/cut.jpg", full[..full.len() / 2].to_vec()),
        ("bomb.png", png_bomb(30_000, 30_000)),
    ];
    let mut badn = Vec::new();
    for (rel, bytes) in bads {
        write(&dir.join(rel), &bytes);
        badn.push(rel.to_string());
    }
    write(&dir.join("notes.txt"), b"ignored: not an image extension");
    (goods, badn)
}

/// The example photo twice on one backdrop: full size on the left, at 0.6 its
/// size on the right with its feet higher up (further away on the same floor).
pub fn near_and_far(p: &Path) -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let one = image::open(root.join("examples/person.png"))
        .unwrap()
        .to_rgb8();
    let (w, h) = one.dimensions();
    let backdrop = *one.get_pixel(2, 2);
    let mut group = image::RgbImage::from_pixel(2 * w, h + 48, backdrop);
    image::imageops::replace(&mut group, &one, 0, 48);
    let far = image::imageops::resize(
        &one,
        w * 3 / 5,
        h * 3 / 5,
        image::imageops::FilterType::Triangle,
    );
    image::imageops::replace(&mut group, &far, i64::from(w) + 100, 60);
    group.save(p).unwrap();
    p.to_path_buf()
}
