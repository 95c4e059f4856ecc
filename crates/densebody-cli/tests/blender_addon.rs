//! The Blender add-on, headless (PyPI bpy 5.0.1 in tools/.venv-bpy): packages the
//! platform zip as users get it (tools/package.sh with the harness's
//! target/release/densebody, no rebuild), installs it into a fresh Blender user
//! folder with no `densebody` on PATH, no model-file variables, HOME elsewhere and
//! the source-tree fallback off, so the bundled program and its bundled model files
//! do the work; imports a photo and checks armature, mesh, vertex groups, shape keys,
//! the error path, Pose from Photo, Animate from BVH (when the CMU clip is there),
//! the preferences override and the report of a program that cannot run. Required
//! when CI=true.

mod common;
use common::*;
use std::path::Path;
use std::process::Command;

#[test]
fn blender_addon_imports_a_photo() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let py = root.join("tools/.venv-bpy/bin/python");
    if !py.is_file() {
        assert!(
            !ci(),
            "CI=true but tools/.venv-bpy is missing: run tools/setup-validators.sh"
        );
        eprintln!("skipping: tools/.venv-bpy not installed (tools/setup-validators.sh)");
        return;
    }
    let d = tempfile::tempdir().unwrap();
    let dist = d.path().join("dist");
    let b = Command::new("bash")
        .arg(root.join("tools/package.sh"))
        .args(["--binary", BIN, "--out-dir", s(&dist)])
        .output()
        .unwrap();
    assert!(
        b.status.success(),
        "tools/package.sh: {}",
        String::from_utf8_lossy(&b.stderr)
    );
    let zip = std::path::PathBuf::from(String::from_utf8_lossy(&b.stdout).trim());
    let name = zip.file_name().unwrap().to_string_lossy().into_owned();
    assert!(
        zip.starts_with(&dist) && name.starts_with("densebody_importer-") && name.ends_with(".zip"),
        "{}",
        zip.display()
    );
    let zip_mb = std::fs::metadata(&zip).unwrap().len() as f64 / 1e6;
    eprintln!("{name}: {zip_mb:.1} MB");
    assert!(
        zip_mb > 30.0,
        "{name} is {zip_mb:.1} MB: program or models missing"
    );
    // An example photo if the repository has one, else a generated one.
    let example = std::fs::read_dir(root.join("examples"))
        .ok()
        .and_then(|rd| {
            rd.flatten().map(|e| e.path()).find(|p| {
                p.extension()
                    .is_some_and(|e| e.eq_ignore_ascii_case("jpg") || e.eq_ignore_ascii_case("png"))
            })
        });
    let photo = match example {
        Some(p) => {
            let dst = d.path().join(format!(
                "person.{}",
                p.extension().unwrap().to_string_lossy()
            ));
            std::fs::copy(&p, &dst).unwrap();
            dst
        }
        None => write(&d.path().join("person.jpg"), &jpeg_bytes(&figure(300, 500))),
    };
    let group = near_and_far(&d.path().join("group.png"));
    let home = d.path().join("home");
    std::fs::create_dir_all(&home).unwrap();
    let mut cmd = Command::new(&py);
    cmd.arg(root.join("tools/blender_addon_test.py"))
        .args([
            "--zip",
            s(&zip),
            "--photo",
            s(&photo),
            "--expect-bundled",
            "--group-photo",
            s(&group),
            "--workdir",
            s(d.path()),
        ])
        .env("PATH", path_without_densebody())
        .env("HOME", &home)
        .env_remove("XDG_DATA_HOME")
        .env_remove("DENSEBODY_WEIGHTS")
        .env_remove("DENSEBODY_POSE_DIR")
        .env("DENSEBODY_NO_SOURCE_TREE", "1")
        .current_dir(d.path());
    let bvh = Path::new("/usr/share/assimp/models/BVH/01_01.bvh");
    let animate_ready = run(&["animate", "--help"]).stdout.contains("--bvh");
    if bvh.is_file() && animate_ready {
        cmd.args(["--bvh", s(bvh)]);
    } else {
        eprintln!(
            "not testing Animate from BVH: densebody animate or the CMU clip is not available"
        );
    }
    let o = cmd.output().unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "blender_addon_test.py failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let v: serde_json::Value =
        serde_json::from_str(stdout.trim_start_matches(|c| c != '{')).unwrap();
    assert!(v["failures"].as_array().unwrap().is_empty(), "{v}");
    assert_eq!(
        v["all_people"],
        serde_json::json!(["group_person0", "group_person1"]),
        "{v}"
    );
    eprintln!(
        "All people: lowest points within {} cm, heights {} m",
        v["all_people_floor_spread_cm"], v["all_people_heights_m"]
    );
    assert!(
        v["shape_keys"].as_u64().unwrap() > 1 && v["vertex_groups"].as_u64().unwrap() > 10,
        "{v}"
    );
}

/// $PATH without the folders that hold a `densebody` program (a developer's
/// `cargo install`): the add-on must use the one in its zip.
fn path_without_densebody() -> std::ffi::OsString {
    let path = std::env::var_os("PATH").unwrap_or_default();
    let kept: Vec<std::path::PathBuf> = std::env::split_paths(&path)
        .filter(|dir| !dir.join("densebody").exists())
        .collect();
    std::env::join_paths(kept).unwrap()
}
