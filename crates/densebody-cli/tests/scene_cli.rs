//! `--people all` and `--scene` on a photo of two people at different distances:
//! every person's files, the scene checked by the glTF-Validator, usd-core
//! (UsdValidation, UsdSkel skinning) and Blender (everyone on one floor, at their
//! fitted heights), the numbered group preview, and the refusals.

mod common;
use common::*;
use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn tool(path: PathBuf, what: &str) -> Option<PathBuf> {
    if path.exists() {
        return Some(path);
    }
    assert!(
        !ci(),
        "CI=true but {what} is missing ({}): run tools/setup-validators.sh",
        path.display()
    );
    eprintln!(
        "skipping {what}: {} not installed (tools/setup-validators.sh)",
        path.display()
    );
    None
}

/// Runs a checker script printing "DENSEBODY_REPORT {json}"; panics unless ok.
fn report(python: &Path, script: &str, args: &[&Path]) -> serde_json::Value {
    let o = Command::new(python)
        .arg(root().join("tools/validators").join(script))
        .args(args)
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    let line = out
        .lines()
        .find_map(|l| l.strip_prefix("DENSEBODY_REPORT "))
        .unwrap_or_else(|| {
            panic!(
                "{script} printed no report:\n{out}\n{}",
                String::from_utf8_lossy(&o.stderr)
            )
        });
    let v: serde_json::Value = serde_json::from_str(line).unwrap();
    assert!(
        o.status.success() && v["ok"] == true,
        "{script} on {:?}: {v}",
        args[0]
    );
    v
}

#[test]
fn people_all_with_scene_puts_everyone_on_one_floor() {
    let d = tempfile::tempdir().unwrap();
    let photo = near_and_far(&d.path().join("group.png"));
    let out = d.path().join("out");
    let r = run(&[
        "reconstruct",
        s(&photo),
        "-o",
        s(&out.join("team.glb")),
        "-o",
        s(&out.join("team.json")),
        "--people",
        "all",
        "--scene",
        "--preview",
        s(&out.join("team.png")),
        "--json",
        "--no-flip-test",
    ]);
    r.expect(0, &[]);
    assert_eq!(
        files_under(&out),
        [
            "team.person0.glb",
            "team.person0.json",
            "team.person1.glb",
            "team.person1.json",
            "team.png",
            "team.scene.glb",
            "team.scene.usda",
        ]
    );
    let v: serde_json::Value = serde_json::from_str(&r.stdout).unwrap();
    let people = v["people"].as_array().unwrap();
    assert_eq!(people.len(), 2, "{v}");
    assert_eq!(people[1]["index"], 1);
    assert!(people[0]["person_box"][0].as_f64() < people[1]["person_box"][0].as_f64());
    assert_eq!(people[1]["outputs"][0], s(&out.join("team.person1.glb")));
    assert_eq!(v["scene"].as_array().unwrap().len(), 2, "{v}");
    // Each person's JSON says which person it is.
    let rec: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("team.person1.json")).unwrap()).unwrap();
    assert_eq!(rec["person"]["index"], 1);
    assert_eq!(rec["person"]["count"], 2);

    // The scene's record: the far person stands further away, both on the floor.
    let scene_glb = out.join("team.scene.glb");
    let glb =
        densebody_export::glb::parse_glb(&std::fs::read(&scene_glb).unwrap(), "scene").unwrap();
    let scene = &glb.doc.scenes[0];
    let extras: serde_json::Value =
        serde_json::from_str(scene.extras.as_ref().unwrap().get()).unwrap();
    let plan = &extras["densebody"]["scene"];
    let placed = plan["people"].as_array().unwrap();
    assert_eq!(placed.len(), 2, "{plan}");
    let depth = |i: usize| placed[i]["depth_m"].as_f64().unwrap();
    let height = |i: usize| placed[i]["height_m"].as_f64().unwrap();
    eprintln!(
        "depths {:.2} / {:.2} m, heights {:.3} / {:.3} m, camera {:.2} m up, pitch {:.1} deg, spread before snap {:.1} cm",
        depth(0),
        depth(1),
        height(0),
        height(1),
        plan["camera_height_m"].as_f64().unwrap(),
        plan["camera_pitch_deg"].as_f64().unwrap(),
        100.0 * plan["floor_spread_m"].as_f64().unwrap()
    );
    // The right person is the same body at 0.6 the size: about 1 / 0.6 as far.
    let ratio = depth(1) / depth(0);
    assert!((1.3..2.1).contains(&ratio), "depth ratio {ratio}: {plan}");
    for i in 0..2 {
        assert!((1.2..2.2).contains(&height(i)), "{plan}");
    }
    let names: Vec<&str> = scene
        .nodes
        .iter()
        .map(|n| glb.doc.nodes[n.value()].name.as_deref().unwrap_or(""))
        .collect();
    assert_eq!(
        names,
        [
            "person0",
            "person0_body",
            "person1",
            "person1_body",
            "camera"
        ]
    );
    let preview = image::open(out.join("team.png")).unwrap();
    assert_eq!(
        (preview.width(), preview.height()),
        image::image_dimensions(&photo).unwrap()
    );

    match gltf_validate(&scene_glb) {
        Ok(true) => {}
        Ok(false) => eprintln!("skipping the glTF-Validator: tools/validators not installed"),
        Err(e) => panic!("{e}"),
    }
    let usda = out.join("team.scene.usda");
    if let Some(py) = tool(root().join("tools/.venv-usd/bin/python"), "usd-core") {
        let v = report(&py, "usd_check.py", &[&usda]);
        assert_eq!(v["skinned_meshes"], 2, "{v}");
    }
    if let Some(py) = tool(root().join("tools/.venv-bpy/bin/python"), "bpy") {
        let expect = out.join("expect.json");
        std::fs::write(
            &expect,
            serde_json::json!({
                "people": ["person0", "person1"],
                "heights_m": [height(0), height(1)],
                "floor_tol_m": 0.03,
            })
            .to_string(),
        )
        .unwrap();
        for file in [&scene_glb, &usda] {
            let v = report(&py, "blender_scene_check.py", &[file, &expect]);
            eprintln!("Blender {}: {v}", file.display());
        }
    }
}

#[test]
fn people_all_and_scene_refuse_what_they_cannot_do() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("a.glb");
    let photo = root().join("examples/person.png");
    run(&["reconstruct", s(&photo), "-o", s(&out), "--scene"])
        .expect(2, &["--scene needs --people all"]);
    run(&[
        "reconstruct",
        s(&photo),
        "-o",
        s(&out),
        "--people",
        "everyone",
    ])
    .expect(2, &["expected largest, all"]);
    run(&[
        "reconstruct",
        s(&photo),
        "-o",
        s(&out),
        "--people",
        "all",
        "--no-pose-model",
    ])
    .expect(2, &["needs the pose model"]);
    run(&[
        "reconstruct",
        s(&photo),
        "-o",
        s(&out),
        "--people",
        "all",
        "--person",
        "1",
    ])
    .expect(2, &["--person"]);
    // Nobody in the photo: no file at all, no temp left.
    let wall = root().join("crates/densebody-pose/tests/data/brick.png");
    run(&[
        "reconstruct",
        s(&wall),
        "-o",
        s(&out),
        "--people",
        "all",
        "--scene",
    ])
    .expect(3, &["no person found in", "brick.png"]);
    assert_eq!(std::fs::read_dir(d.path()).unwrap().count(), 0);
    // --people N is --person N.
    run(&["reconstruct", s(&photo), "-o", s(&out), "--people", "3"])
        .expect(2, &["--person 3", "1 people"]);
}
