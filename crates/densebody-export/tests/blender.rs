//! Blender 5.0 (PyPI bpy, headless) imports our .glb and .usda: bone names and
//! hierarchy as exported, every bone's tail toward its child, posed vertices equal
//! ours within 1 mm, shape keys present when asked.

mod common;

use common::*;
use densebody_export::{export, Avatar, ExportOptions, Prepared, RestPose, RigPreset};

#[test]
fn blender_imports_glb_variants() {
    let Some(py) = bpy_python() else { return };
    let m = model();
    let dir = tempfile::tempdir().unwrap();
    let beta = [0.6, -0.4];
    for (preset, rest, shape_keys) in [
        (RigPreset::Mixamo, RestPose::A, true),
        (RigPreset::Full, RestPose::T, false),
        (RigPreset::Cmu, RestPose::Fitted, false),
        (RigPreset::GameEngine, RestPose::A, false),
    ] {
        let rig = preset.resolve(&m).unwrap();
        let av = Avatar::new(&m, rig, &beta, test_pose(&m, rig)).unwrap();
        let opts = ExportOptions {
            rest,
            shape_keys,
            ..Default::default()
        };
        let f = dir.path().join(format!("{preset:?}_{rest:?}.glb"));
        export(&av, &opts, &f).unwrap();
        let p = Prepared::new(&av, &opts).unwrap();
        let posed = p.skinned(&p.pose_world, &[]);
        let report = blender_check(&py, &f, &blender_expect(&p, Some(posed), None, shape_keys));
        eprintln!("{}: {report}", f.display());
    }
}

#[test]
fn blender_imports_usda() {
    let Some(py) = bpy_python() else { return };
    let m = model();
    let dir = tempfile::tempdir().unwrap();
    for (preset, shape_keys) in [(RigPreset::Mixamo, true), (RigPreset::Full, false)] {
        let rig = preset.resolve(&m).unwrap();
        let av = Avatar::new(&m, rig, &[0.3], test_pose(&m, rig)).unwrap();
        let opts = ExportOptions {
            shape_keys,
            ..Default::default()
        };
        let f = dir.path().join(format!("{preset:?}.usda"));
        export(&av, &opts, &f).unwrap();
        let mut p = Prepared::new(&av, &opts).unwrap();
        p.names = densebody_export::usd::usd_joint_names(&p.names);
        let posed = p.skinned(&p.pose_world, &[]);
        let report = blender_check(&py, &f, &blender_expect(&p, Some(posed), None, shape_keys));
        eprintln!("{}: {report}", f.display());
    }
}
