//! Every .usda passes usd-core's UsdValidation validators, and UsdSkel's skinned
//! points equal our LBS within 0.1 mm; .usdc/.usdz conversion goes through usd-core.

mod common;

use common::*;
use densebody_export::{export, Avatar, ExportOptions, Prepared, RestPose, RigPreset};

#[test]
fn usda_variants_validate_and_skin_like_ours() {
    let Some(py) = usd_python() else { return };
    let m = model();
    let dir = tempfile::tempdir().unwrap();
    let beta = [0.7, 0.2, -0.9];
    let tex = image::RgbImage::from_fn(32, 32, |x, y| {
        image::Rgb([(x * 8) as u8, (y * 8) as u8, 60])
    });
    for preset in [
        RigPreset::Mixamo,
        RigPreset::GameEngine,
        RigPreset::Cmu,
        RigPreset::Full,
    ] {
        let rig = preset.resolve(&m).unwrap();
        let av = Avatar::new(&m, rig, &beta, test_pose(&m, rig)).unwrap();
        for (tag, opts) in [
            ("a", ExportOptions::default()),
            (
                "t",
                ExportOptions {
                    rest: RestPose::T,
                    ..Default::default()
                },
            ),
            (
                "fitted",
                ExportOptions {
                    rest: RestPose::Fitted,
                    ..Default::default()
                },
            ),
            (
                "all",
                ExportOptions {
                    shape_keys: true,
                    influences: 8,
                    texture: Some(tex.clone()),
                    ..Default::default()
                },
            ),
        ] {
            let f = dir.path().join(format!("{preset:?}_{tag}.usda"));
            export(&av, &opts, &f).unwrap();
            let p = Prepared::new(&av, &opts).unwrap();
            let exported_lbs = p.skinned(&p.pose_world, &[]);
            usd_check(&py, &f, &exported_lbs, 1e-4);
            if tag == "all" {
                assert!(dir
                    .path()
                    .join(format!("{preset:?}_all_texture.png"))
                    .exists());
                if preset != RigPreset::Full {
                    // <= 8 influences in these rigs: UsdSkel must equal our own full LBS.
                    let ours = m.pose(rig, &beta, &av.pose).unwrap().vertices;
                    let ours: Vec<[f32; 3]> =
                        p.src_vertex.iter().map(|&v| ours[v as usize]).collect();
                    let r = usd_check(&py, &f, &ours, 1e-4);
                    eprintln!("{preset:?}: UsdSkel vs our LBS worst {} mm", r["worst_mm"]);
                }
            }
        }
    }
}

#[test]
fn usd_check_catches_wrong_points() {
    let Some(py) = usd_python() else { return };
    let m = model();
    let dir = tempfile::tempdir().unwrap();
    let rig = RigPreset::Mixamo.resolve(&m).unwrap();
    let av = Avatar::new(&m, rig, &[], test_pose(&m, rig)).unwrap();
    let f = dir.path().join("x.usda");
    export(&av, &ExportOptions::default(), &f).unwrap();
    let p = Prepared::new(&av, &ExportOptions::default()).unwrap();
    // The bind mesh is not the posed mesh: the check must fail.
    let exp = dir.path().join("x.expect.json");
    std::fs::write(
        &exp,
        serde_json::to_vec(&serde_json::json!({"points": p.positions, "tolerance_m": 1e-4}))
            .unwrap(),
    )
    .unwrap();
    let out = std::process::Command::new(&py)
        .arg(workspace_root().join("tools/validators/usd_check.py"))
        .arg(&f)
        .arg(&exp)
        .output()
        .unwrap();
    assert!(!out.status.success());
}

#[test]
fn usdc_and_usdz_through_usd_core() {
    let Some(py) = usd_python() else { return };
    std::env::set_var("DENSEBODY_USD_PYTHON", &py);
    let m = model();
    let dir = tempfile::tempdir().unwrap();
    let rig = RigPreset::Cmu.resolve(&m).unwrap();
    let av = Avatar::new(&m, rig, &[], test_pose(&m, rig)).unwrap();
    let p = Prepared::new(&av, &ExportOptions::default()).unwrap();
    for ext in ["usdc", "usdz"] {
        let f = dir.path().join(format!("x.{ext}"));
        export(&av, &ExportOptions::default(), &f).unwrap();
        usd_check(&py, &f, &p.skinned(&p.pose_world, &[]), 1e-4);
    }
    // No temporary files left behind.
    let left: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert!(
        left.iter()
            .all(|n| !n.to_string_lossy().starts_with(".densebody")),
        "{left:?}"
    );
}
