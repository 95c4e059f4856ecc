//! Shared helpers of the export integration tests: locating the external checkers
//! (installed by tools/setup-validators.sh) and running them.
#![allow(dead_code)]

use densebody_body::{BodyModel, Pose};
use std::path::{Path, PathBuf};
use std::process::Command;

pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .canonicalize()
        .unwrap()
}

fn ci() -> bool {
    std::env::var("CI").as_deref() == Ok("true")
}

/// `Some(path)` if the tool exists; otherwise fails under CI=true, or prints why the
/// test is skipped and returns `None`.
pub fn tool(what: &str, path: PathBuf) -> Option<PathBuf> {
    if path.exists() {
        return Some(path);
    }
    let msg = format!(
        "{what} not found at {} (run tools/setup-validators.sh)",
        path.display()
    );
    if ci() {
        panic!("{msg}");
    }
    eprintln!("skipping: {msg}");
    None
}

/// The node script wrapping the Khronos glTF-Validator.
pub fn gltf_validator() -> Option<PathBuf> {
    let root = workspace_root();
    let script = std::env::var_os("DENSEBODY_NODE_VALIDATOR")
        .map(PathBuf::from)
        .unwrap_or_else(|| root.join("tools/validators/validate_gltf.mjs"));
    tool(
        "glTF-Validator",
        root.join("tools/validators/node_modules/gltf-validator/package.json"),
    )?;
    tool("validate_gltf.mjs", script)
}

pub fn usd_python() -> Option<PathBuf> {
    let p = std::env::var_os("DENSEBODY_USD_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace_root().join("tools/.venv-usd/bin/python"));
    tool("usd-core venv python", p)
}

pub fn bpy_python() -> Option<PathBuf> {
    let p = std::env::var_os("DENSEBODY_BPY_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace_root().join("tools/.venv-bpy/bin/python"));
    tool("bpy venv python", p)
}

/// Runs the glTF-Validator on `file`; panics with the report unless 0 errors, 0 warnings.
pub fn validate_gltf(script: &Path, file: &Path) -> serde_json::Value {
    let out = Command::new("node")
        .arg(script)
        .arg(file)
        .output()
        .expect("cannot run node");
    let text = String::from_utf8_lossy(&out.stdout);
    let report: serde_json::Value = serde_json::from_str(&text).unwrap_or_else(|_| {
        panic!(
            "{}: validator printed no report: {} {}",
            file.display(),
            text,
            String::from_utf8_lossy(&out.stderr)
        )
    });
    let issues = &report["issues"];
    assert!(
        out.status.success() && issues["numErrors"] == 0 && issues["numWarnings"] == 0,
        "{}: glTF-Validator: {}",
        file.display(),
        serde_json::to_string_pretty(&issues["messages"]).unwrap()
    );
    report
}

pub fn model() -> BodyModel {
    densebody_body::default_model().unwrap()
}

/// A varied test pose on rig `rig` (elbows and knees bent, body turned).
pub fn test_pose(m: &BodyModel, rig: usize) -> Pose {
    let n = m.rigs[rig].joint_names.len();
    let mut p = Pose::rest(n);
    for (j, r) in p.rotations.iter_mut().enumerate().skip(1) {
        let t = j as f32;
        *r = [
            0.25 * (t * 1.3).sin(),
            0.2 * (t * 0.7).cos(),
            0.2 * (t * 2.1).sin(),
        ];
    }
    p.rotations[0] = [0.1, 0.6, -0.05];
    p.translation = [0.2, 0.05, -0.3];
    p
}

/// Expectation file for tools/validators/blender_check.py.
pub fn blender_expect(
    p: &densebody_export::Prepared,
    posed: Option<Vec<[f32; 3]>>,
    frame: Option<i32>,
    shape_keys: bool,
) -> serde_json::Value {
    let bones: Vec<serde_json::Value> = (0..p.names.len())
        .map(|c| {
            let w = &p.bind_world[c];
            serde_json::json!({
                "name": p.names[c],
                "parent": p.parents[c].map(|q| p.names[q].clone()),
                "head": [w[(0, 3)], w[(1, 3)], w[(2, 3)]],
                "dir": [w[(0, 1)], w[(1, 1)], w[(2, 1)]],
            })
        })
        .collect();
    serde_json::json!({
        "bones": bones,
        "posed_vertices": posed,
        "frame": frame,
        "shape_keys": if shape_keys { p.morphs.iter().map(|m| m.0.clone()).collect::<Vec<_>>() } else { vec![] },
        "tolerance_m": 0.001,
    })
}

/// Runs blender_check.py; panics with its report unless every check passed.
pub fn blender_check(python: &Path, file: &Path, expect: &serde_json::Value) -> serde_json::Value {
    let exp_path = file.with_extension("expect.json");
    std::fs::write(&exp_path, serde_json::to_vec(expect).unwrap()).unwrap();
    let script = workspace_root().join("tools/validators/blender_check.py");
    let out = Command::new(python)
        .arg(&script)
        .arg(file)
        .arg(&exp_path)
        .output()
        .expect("cannot run bpy python");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let line = stdout
        .lines()
        .find_map(|l| l.strip_prefix("DENSEBODY_REPORT "))
        .unwrap_or_else(|| {
            panic!(
                "{}: blender_check printed no report:\n{stdout}\n{}",
                file.display(),
                String::from_utf8_lossy(&out.stderr)
            )
        });
    let report: serde_json::Value = serde_json::from_str(line).unwrap();
    assert!(
        out.status.success() && report["ok"] == true,
        "{}: Blender check failed: {}",
        file.display(),
        serde_json::to_string_pretty(&report).unwrap()
    );
    report
}

/// Runs usd_check.py on `file` with the expected skinned points; panics on failure.
pub fn usd_check(python: &Path, file: &Path, points: &[[f32; 3]], tol_m: f64) -> serde_json::Value {
    let exp_path = file.with_extension("expect.json");
    std::fs::write(
        &exp_path,
        serde_json::to_vec(&serde_json::json!({"points": points, "tolerance_m": tol_m})).unwrap(),
    )
    .unwrap();
    let script = workspace_root().join("tools/validators/usd_check.py");
    let out = Command::new(python)
        .arg(&script)
        .arg(file)
        .arg(&exp_path)
        .output()
        .expect("cannot run usd python");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let line = stdout
        .lines()
        .find_map(|l| l.strip_prefix("DENSEBODY_REPORT "))
        .unwrap_or_else(|| {
            panic!(
                "{}: usd_check printed no report:\n{stdout}\n{}",
                file.display(),
                String::from_utf8_lossy(&out.stderr)
            )
        });
    let report: serde_json::Value = serde_json::from_str(line).unwrap();
    assert!(
        out.status.success() && report["ok"] == true,
        "{}: usd check failed: {}",
        file.display(),
        serde_json::to_string_pretty(&report).unwrap()
    );
    report
}
