//! Scenes of several placed avatars through the real tools: the glTF-Validator,
//! usd-core (UsdValidation, UsdSkel skinning of every person, textures beside
//! the file) and Blender (every person on one floor; a person lifted off it is
//! caught).

mod common;
use common::*;
use densebody_export::scene::{write_scene_glb, write_scene_usda};
use densebody_export::{
    Avatar, ExportOptions, Placement, Prepared, RigPreset, Scene, SceneAvatar, SceneCamera,
};
use std::path::Path;
use std::process::Command;

fn turn_y(deg: f64, t: [f64; 3]) -> Placement {
    let (s, c) = deg.to_radians().sin_cos();
    Placement {
        rotation: [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]],
        translation: t,
    }
}

fn gradient() -> image::RgbImage {
    image::RgbImage::from_fn(64, 64, |x, y| {
        image::Rgb([(4 * x) as u8, (4 * y) as u8, 128])
    })
}

/// Two textured, shape-keyed, 8-influence avatars in `turns` (degrees about
/// up), lifted so that each one's lowest skinned point is at y = `floors[i]`.
fn scene<'a>(
    m: &'a densebody_body::BodyModel,
    floors: [f64; 2],
) -> (Scene<'a>, Vec<[f32; 3]>, [f64; 2]) {
    let rig = RigPreset::Full.resolve(m).unwrap();
    let avatar = Avatar::new(m, rig, &[0.4, -0.2], test_pose(m, rig)).unwrap();
    let opts = |name: &str| ExportOptions {
        shape_keys: true,
        influences: 8,
        texture: Some(gradient()),
        name: name.into(),
        ..Default::default()
    };
    let p = Prepared::new(&avatar, &opts("x")).unwrap();
    let skinned = p.skinned(&p.pose_world, &[]);
    let mut avatars = Vec::new();
    let mut heights = [0.0; 2];
    for (i, (turn, x, z)) in [(15.0, -0.6, 0.0), (-40.0, 0.8, -2.5)]
        .into_iter()
        .enumerate()
    {
        let mut place = turn_y(turn, [x, 0.0, z]);
        let ys: Vec<f64> = skinned
            .iter()
            .map(|v| {
                let r = place.rotation[1];
                r[0] * f64::from(v[0]) + r[1] * f64::from(v[1]) + r[2] * f64::from(v[2])
            })
            .collect();
        let lo = ys.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = ys.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        place.translation[1] = floors[i] - lo;
        heights[i] = hi - lo;
        avatars.push(SceneAvatar {
            avatar: avatar.clone(),
            opts: opts(&format!("person{i}")),
            placement: place,
        });
    }
    let camera = SceneCamera {
        placement: turn_y(0.0, [0.0, 1.4, 4.0]),
        yfov: 0.6,
        aspect: 4.0 / 3.0,
    };
    let s = Scene {
        name: "group_scene".into(),
        avatars,
        camera: Some(camera),
        info: serde_json::json!({"test": true}),
    };
    (s, skinned, heights)
}

fn blender_scene(py: &Path, file: &Path, heights: [f64; 2]) -> (bool, serde_json::Value) {
    let exp = file.with_extension("people.json");
    std::fs::write(
        &exp,
        serde_json::json!({"people": ["person0", "person1"], "heights_m": heights, "floor_tol_m": 0.01})
            .to_string(),
    )
    .unwrap();
    let out = Command::new(py)
        .arg(workspace_root().join("tools/validators/blender_scene_check.py"))
        .arg(file)
        .arg(&exp)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let line = stdout
        .lines()
        .find_map(|l| l.strip_prefix("DENSEBODY_REPORT "))
        .unwrap_or_else(|| {
            panic!(
                "no report: {stdout}\n{}",
                String::from_utf8_lossy(&out.stderr)
            )
        });
    (out.status.success(), serde_json::from_str(line).unwrap())
}

#[test]
fn scenes_validate_and_skin_every_person() {
    let m = model();
    let dir = tempfile::tempdir().unwrap();
    let (s, skinned, _) = scene(&m, [0.0, 0.0]);
    let glb = dir.path().join("group.scene.glb");
    write_scene_glb(&s, &glb).unwrap();
    if let Some(script) = gltf_validator() {
        let report = validate_gltf(&script, &glb);
        assert_eq!(report["info"]["animationCount"], 0);
    }
    let usda = dir.path().join("group.scene.usda");
    write_scene_usda(&s, &usda).unwrap();
    for i in 0..2 {
        assert!(dir
            .path()
            .join(format!("group.scene_person{i}_texture.png"))
            .is_file());
    }
    if let Some(py) = usd_python() {
        // UsdSkel skins in skeleton space: both people are the same posed body.
        let r = usd_check(&py, &usda, &skinned, 1e-4);
        assert_eq!(r["skinned_meshes"], 2, "{r}");
    }
}

#[test]
fn blender_finds_everyone_on_one_floor_and_a_lifted_person_off_it() {
    let Some(py) = bpy_python() else { return };
    let m = model();
    let dir = tempfile::tempdir().unwrap();
    for (floors, on_floor) in [([0.0, 0.0], true), ([0.0, 0.1], false)] {
        let (s, _, heights) = scene(&m, floors);
        for ext in ["glb", "usda"] {
            let f = dir.path().join(format!("g{}.scene.{ext}", floors[1]));
            if ext == "glb" {
                write_scene_glb(&s, &f).unwrap();
            } else {
                write_scene_usda(&s, &f).unwrap();
            }
            let (ok, report) = blender_scene(&py, &f, heights);
            assert_eq!(ok, on_floor, "{}: {report}", f.display());
            let spread = report["floor_spread_cm"].as_f64().unwrap();
            if on_floor {
                assert!(spread < 0.5, "{report}");
            } else {
                assert!((spread - 10.0).abs() < 0.5, "{report}");
            }
        }
    }
}
