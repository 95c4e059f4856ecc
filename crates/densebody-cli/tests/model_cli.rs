//! `densebody model info|export` through the real binary, on the embedded model
//! (once it has landed) and on a synthetic SMPL-format body saved as an asset.

#[path = "../../densebody-body/tests/common/synth.rs"]
mod synth;

use std::path::{Path, PathBuf};
use std::process::Command;

struct Out {
    code: i32,
    stdout: String,
    stderr: String,
}

fn run(args: &[&str]) -> Out {
    let o = Command::new(env!("CARGO_BIN_EXE_densebody"))
        .args(args)
        .output()
        .unwrap();
    Out {
        code: o.status.code().unwrap_or(-1),
        stdout: String::from_utf8_lossy(&o.stdout).into(),
        stderr: String::from_utf8_lossy(&o.stderr).into(),
    }
}

impl Out {
    fn ok(self) -> Out {
        assert_eq!(self.code, 0, "stderr: {}", self.stderr);
        self
    }
    fn fails(self, code: i32, needles: &[&str]) -> Out {
        assert_eq!(
            self.code, code,
            "stdout: {} stderr: {}",
            self.stdout, self.stderr
        );
        assert!(!self.stderr.contains("panicked"), "{}", self.stderr);
        for n in needles {
            assert!(
                self.stderr.contains(n),
                "expected '{n}' in stderr: {}",
                self.stderr
            );
        }
        self
    }
}

/// The synthetic SMPL-format body (with UVs) saved as a densebody asset.
fn synthetic_body(dir: &Path) -> PathBuf {
    let a = synth::smpl_arrays(4);
    let obj = dir.join("uv.obj");
    std::fs::write(&obj, synth::uv_obj_text(&a)).unwrap();
    let opts = densebody_body::smpl::SmplOptions {
        uv_obj: Some(obj),
        num_betas: None,
    };
    let m = densebody_body::smpl::from_arrays(&a, "synthetic-smpl-format", "<synthetic>", &opts)
        .unwrap();
    let p = dir.join("synthetic.safetensors");
    densebody_body::asset::save_file(&m, &p).unwrap();
    p
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn obj_counts(text: &str) -> (usize, usize, usize) {
    let n = |pre: &str| text.lines().filter(|l| l.starts_with(pre)).count();
    (n("v "), n("vt "), n("f "))
}

fn obj_vertices(text: &str) -> Vec<[f32; 3]> {
    text.lines()
        .filter_map(|l| l.strip_prefix("v "))
        .map(|l| {
            let v: Vec<f32> = l.split(' ').map(|x| x.parse().unwrap()).collect();
            [v[0], v[1], v[2]]
        })
        .collect()
}

#[test]
fn help_has_examples() {
    for sub in [
        &["model", "--help"][..],
        &["model", "info", "--help"],
        &["model", "export", "--help"],
    ] {
        let r = run(sub).ok();
        assert!(
            r.stdout.contains("Examples:") && r.stdout.contains("densebody model export"),
            "{}",
            r.stdout
        );
    }
}

#[test]
fn info_json_of_the_embedded_model() {
    if densebody_body::DEFAULT_ASSET.is_empty() {
        eprintln!("skipping: assets/body/anny_body.safetensors is empty (the Anny conversion has not landed yet)");
        return;
    }
    let r = run(&["model", "info", "--json"]).ok();
    let j: serde_json::Value = serde_json::from_str(&r.stdout).unwrap();
    assert!(j["num_shapes"].as_u64().unwrap() >= 16, "{j}");
    let rigs: Vec<&str> = j["rigs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["name"].as_str().unwrap())
        .collect();
    for want in ["body", "default", "mixamo", "game_engine", "cmu_mb"] {
        assert!(rigs.contains(&want), "rigs {rigs:?}");
    }
    let names: Vec<&str> = j["smpl24"]["names"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n.as_str().unwrap())
        .collect();
    assert_eq!(names, densebody_body::SMPL24_NAMES.to_vec());
    assert!(j["frame"].as_str().unwrap().starts_with("gltf"));
    assert!(
        j["licence"].as_str().unwrap().contains("CC0"),
        "{}",
        j["licence"]
    );
    let text = run(&["model", "info"]).ok().stdout;
    assert!(
        text.contains("mixamo") && text.contains("left_shoulder"),
        "{text}"
    );
}

#[test]
fn info_of_a_body_file() {
    let d = tempfile::tempdir().unwrap();
    let body = synthetic_body(d.path());
    let r = run(&["model", "info", "--body", s(&body), "--json"]).ok();
    let j: serde_json::Value = serde_json::from_str(&r.stdout).unwrap();
    assert_eq!(j["name"], "synthetic-smpl-format");
    assert_eq!(j["num_vertices"], synth::NV);
    assert_eq!(j["num_faces"], synth::NF);
    assert_eq!(j["num_shapes"], 4);
    assert_eq!(j["pose_correctives"], true);
    assert_eq!(j["uv"]["num_islands"], synth::NJ);
    assert_eq!(j["rigs"][0]["name"], "smpl");
    assert_eq!(j["rigs"][0]["num_joints"], 24);
    assert_eq!(j["rigs"][0]["joint_names"][16], "left_shoulder");
    assert_eq!(j["fit_rig"], "smpl");
    assert_eq!(j["smpl24"]["names"].as_array().unwrap().len(), 24);
    let text = run(&["model", "info", "--body", s(&body)]).ok().stdout;
    assert!(
        text.contains("vertices:   144") && text.contains("smpl") && text.contains("right_hand"),
        "{text}"
    );
}

#[test]
fn export_writes_posed_obj_with_uvs() {
    let d = tempfile::tempdir().unwrap();
    let body = synthetic_body(d.path());
    let out = |n: &str| d.path().join(n);
    let export = |name: &str, extra: &[&str]| -> String {
        let o = out(name);
        let mut args = vec!["model", "export", "--body", s(&body), "-o", s(&o)];
        args.extend(extra);
        run(&args).ok();
        std::fs::read_to_string(&o).unwrap()
    };
    let rest = export("rest.obj", &[]);
    assert_eq!(obj_counts(&rest), (synth::NV, synth::NV, synth::NF));
    assert!(
        rest.lines().any(|l| l.starts_with("f ") && l.contains('/')),
        "faces carry UV indices"
    );
    // Rest + beta 0 reproduces the template.
    let t = obj_vertices(&rest);
    assert!((t[0][1] - 0.9).abs() < 1e-5 && (t[0][0] - 0.03).abs() < 1e-5);
    // The synthetic body is already in a T-pose: t keeps the arms level; a lowers them 45 degrees.
    let tp = obj_vertices(&export("t.obj", &["--pose", "t", "--beta", "0.5,-1.0"]));
    let ap = obj_vertices(&export("a.obj", &["--pose", "a"]));
    let centre = |v: &[[f32; 3]], j: usize| {
        let mut c = [0.0f32; 3];
        for p in &v[j * 6..j * 6 + 6] {
            (0..3).for_each(|i| c[i] += p[i] / 6.0);
        }
        c
    };
    let (sh, el) = (centre(&tp, 16), centre(&tp, 18));
    assert!(
        (el[1] - sh[1]).abs() < 1e-3,
        "t-pose elbow height {} vs shoulder {}",
        el[1],
        sh[1]
    );
    let (sh, el) = (centre(&ap, 16), centre(&ap, 18));
    let ang = (sh[1] - el[1]).atan2(el[0] - sh[0]).to_degrees();
    assert!((ang - 45.0).abs() < 1.0, "a-pose arm at {ang} degrees");
    // Random poses are reproducible by seed and differ between seeds.
    let r1 = export("r1.obj", &["--pose", "random", "--seed", "3"]);
    let r2 = export("r2.obj", &["--pose", "random", "--seed", "3"]);
    let r3 = export("r3.obj", &["--pose", "random", "--seed", "4"]);
    let strip = |t: &str| {
        t.lines()
            .filter(|l| !l.starts_with('#'))
            .collect::<Vec<_>>()
            .join("\n")
    };
    assert_eq!(strip(&r1), strip(&r2));
    assert_ne!(strip(&r1), strip(&r3));
    assert_ne!(strip(&r1), strip(&rest));
    // --json summary.
    let o = out("j.obj");
    let r = run(&[
        "model",
        "export",
        "--body",
        s(&body),
        "--rig",
        "smpl",
        "-o",
        s(&o),
        "--json",
    ])
    .ok();
    let j: serde_json::Value = serde_json::from_str(&r.stdout).unwrap();
    assert_eq!(
        (
            j["rig"].as_str(),
            j["num_vertices"].as_u64(),
            j["uvs"].as_bool()
        ),
        (Some("smpl"), Some(synth::NV as u64), Some(true))
    );
    // Only the requested outputs exist: no temporary files left behind.
    let leftovers: Vec<_> = std::fs::read_dir(d.path())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains(".tmp"))
        .collect();
    assert!(leftovers.is_empty());
}

#[test]
fn bad_body_files_are_bad_input_naming_the_file() {
    let d = tempfile::tempdir().unwrap();
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        (
            "garbage.safetensors",
            b"not a model".to_vec(),
            "not a valid safetensors file",
        ),
        ("empty.safetensors", vec![], "empty"),
        ("bad.npz", b"PK\x03\x04 truncated zip".to_vec(), "npz"),
        (
            "evil.pkl",
            b"\x80\x02cos\nsystem\nX\x04\x00\x00\x00echo\x85R.".to_vec(),
            "os.system",
        ),
        ("body.fbx", b"x".to_vec(), "unknown body-model file type"),
    ];
    for (name, bytes, why) in cases {
        let p = d.path().join(name);
        std::fs::write(&p, bytes).unwrap();
        run(&["model", "info", "--body", s(&p)]).fails(3, &[s(&p), why]);
        let o = d.path().join("out.obj");
        run(&["model", "export", "--body", s(&p), "-o", s(&o)]).fails(3, &[s(&p)]);
        assert!(!o.exists());
    }
    let missing = d.path().join("missing.safetensors");
    run(&["model", "info", "--body", s(&missing)]).fails(3, &[s(&missing)]);
}

#[test]
fn usage_errors() {
    let d = tempfile::tempdir().unwrap();
    let body = synthetic_body(d.path());
    let o = d.path().join("o.obj");
    run(&[
        "model",
        "export",
        "--body",
        s(&body),
        "--rig",
        "nope",
        "-o",
        s(&o),
    ])
    .fails(2, &["--rig nope", "smpl"]);
    run(&[
        "model",
        "export",
        "--body",
        s(&body),
        "--beta",
        "1,2,3,4,5",
        "-o",
        s(&o),
    ])
    .fails(2, &["5 values", "4 shape"]);
    run(&[
        "model",
        "export",
        "--body",
        s(&body),
        "--beta",
        "1,x",
        "-o",
        s(&o),
    ])
    .fails(2, &["--beta"]);
    run(&[
        "model",
        "export",
        "--body",
        s(&body),
        "--pose",
        "sideways",
        "-o",
        s(&o),
    ])
    .fails(2, &["sideways"]);
    run(&["model", "export", "--body", s(&body)]).fails(2, &["--output"]);
    run(&["model", "info", "--body", s(&body), "--uv-obj", "x.obj"]).fails(2, &["--uv-obj"]);
    assert!(!o.exists());
    // An unwritable output is a plain failure, not a panic.
    let no_dir = d.path().join("no/such/dir/o.obj");
    run(&["model", "export", "--body", s(&body), "-o", s(&no_dir)]).fails(1, &["o.obj"]);
}
