//! Every glTF export variant passes the Khronos glTF-Validator with 0 errors and 0
//! warnings (tools/validators/validate_gltf.mjs).

mod common;

use common::*;
use densebody_export::{export, Avatar, ExportOptions, RestPose, RigPreset};

#[test]
fn every_variant_validates() {
    let Some(script) = gltf_validator() else {
        return;
    };
    let m = model();
    let dir = tempfile::tempdir().unwrap();
    let beta = [0.8, -0.5, 0.3];
    let tex = image::RgbImage::from_fn(64, 64, |x, y| {
        image::Rgb([(x * 4) as u8, (y * 4) as u8, 128])
    });
    let mut files = Vec::new();
    for preset in [
        RigPreset::Mixamo,
        RigPreset::GameEngine,
        RigPreset::Cmu,
        RigPreset::Full,
    ] {
        let rig = preset.resolve(&m).unwrap();
        let av = Avatar::new(&m, rig, &beta, test_pose(&m, rig)).unwrap();
        for rest in [RestPose::Fitted, RestPose::A, RestPose::T] {
            let opts = ExportOptions {
                rest,
                ..Default::default()
            };
            let f = dir.path().join(format!("{preset:?}_{rest:?}.glb"));
            export(&av, &opts, &f).unwrap();
            files.push(f);
        }
        let all = ExportOptions {
            shape_keys: true,
            influences: 8,
            texture: Some(tex.clone()),
            ..Default::default()
        };
        let f = dir.path().join(format!("{preset:?}_all.glb"));
        export(&av, &all, &f).unwrap();
        files.push(f);
    }
    let rig = RigPreset::Full.resolve(&m).unwrap();
    let av = Avatar::new(&m, rig, &beta, test_pose(&m, rig)).unwrap();
    for (name, opts) in [
        (
            "shape_keys.glb",
            ExportOptions {
                shape_keys: true,
                ..Default::default()
            },
        ),
        (
            "texture.glb",
            ExportOptions {
                texture: Some(tex.clone()),
                ..Default::default()
            },
        ),
        (
            "influences8.glb",
            ExportOptions {
                influences: 8,
                ..Default::default()
            },
        ),
        (
            "separate.gltf",
            ExportOptions {
                shape_keys: true,
                texture: Some(tex),
                ..Default::default()
            },
        ),
    ] {
        let f = dir.path().join(name);
        export(&av, &opts, &f).unwrap();
        files.push(f);
    }
    for f in &files {
        let report = validate_gltf(&script, f);
        assert_eq!(report["info"]["animationCount"], 0);
    }
    let all = validate_gltf(&script, &dir.path().join("Full_all.glb"));
    assert_eq!(all["info"]["maxInfluences"], 8, "{}", all["info"]);
}
