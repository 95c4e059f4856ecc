use super::*;

fn turn_y(deg: f64, t: [f64; 3]) -> Placement {
    let (s, c) = deg.to_radians().sin_cos();
    Placement {
        rotation: [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]],
        translation: t,
    }
}

fn two_people(model: &densebody_body::BodyModel) -> Scene<'_> {
    let rig = model.fit_rig;
    let avatar = |name: &str, placement| SceneAvatar {
        avatar: Avatar::rest(model, rig, &[]).unwrap(),
        opts: ExportOptions {
            name: name.into(),
            ..Default::default()
        },
        placement,
    };
    Scene {
        name: "group".into(),
        avatars: vec![
            avatar("person0", turn_y(0.0, [-0.5, 0.0, 0.0])),
            avatar("person1", turn_y(30.0, [0.6, 0.0, -2.0])),
        ],
        camera: Some(SceneCamera {
            placement: turn_y(0.0, [0.0, 1.5, 4.0]),
            yfov: 0.7,
            aspect: 1.5,
        }),
        info: serde_json::json!({"floor": "test"}),
    }
}

#[test]
fn gltf_scene_places_each_person_by_their_node() {
    let model = densebody_body::default_model().unwrap();
    let scene = two_people(&model);
    let d = build_gltf(&scene).unwrap();
    let root = &d.root;
    let names: Vec<&str> = root.scenes[0]
        .nodes
        .iter()
        .map(|n| root.nodes[n.value()].name.as_deref().unwrap_or(""))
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
    assert_eq!(root.skins.len(), 2);
    assert_eq!(root.meshes.len(), 2);
    // Each skin's joints are its own nodes, rooted under its person's node.
    for (i, skin) in root.skins.iter().enumerate() {
        let person = root.scenes[0].nodes[2 * i].value();
        let kids = root.nodes[person].children.as_ref().unwrap();
        assert_eq!(kids[0], skin.joints[0]);
        assert_eq!(skin.skeleton, Some(skin.joints[0]));
        let t = root.nodes[person].translation.unwrap();
        assert_eq!(t, scene.avatars[i].placement.translation.map(|v| v as f32));
    }
    let j0 = root.skins[0]
        .joints
        .iter()
        .map(|j| j.value())
        .max()
        .unwrap();
    let j1 = root.skins[1]
        .joints
        .iter()
        .map(|j| j.value())
        .min()
        .unwrap();
    assert!(j0 < j1, "the two skeletons share no node");
    let q = root.nodes[root.scenes[0].nodes[2].value()]
        .rotation
        .unwrap()
        .0;
    // 30 degrees about +Y: (0, sin 15, 0, cos 15).
    assert!((q[1] - 15f32.to_radians().sin()).abs() < 1e-6, "{q:?}");
    assert_eq!(root.cameras.len(), 1);
    let count = root.nodes.len();
    let glb = d.glb().unwrap();
    let parsed = crate::glb::parse_glb(&glb, "scene").unwrap();
    assert_eq!(parsed.doc.nodes.len(), count);
}

#[test]
fn usd_scene_holds_one_skel_root_per_person() {
    let model = densebody_body::default_model().unwrap();
    let scene = two_people(&model);
    let text = usda_text(&scene, &[None, None]).unwrap();
    assert!(text.contains("defaultPrim = \"group\""));
    assert!(text.contains("upAxis = \"Y\""));
    for p in ["person0", "person1"] {
        assert!(text.contains(&format!("def SkelRoot \"{p}\"")), "{p}");
        assert!(text.contains(&format!("rel skel:skeleton = </group/{p}/Skeleton>")));
        assert!(text.contains(&format!("</group/{p}/Looks/skin>")));
    }
    // person1's placement: row-vector matrix, translation in the last row.
    assert!(text.contains("(0.6, 0, -2, 1) )"), "translation row");
    assert!(text.contains("def Camera \"camera\""));
    assert_eq!(text.matches('{').count(), text.matches('}').count());
}

#[test]
fn bad_scenes_are_refused() {
    let model = densebody_body::default_model().unwrap();
    let mut scene = two_people(&model);
    scene.avatars[1].opts.name = "person0".into();
    let e = build_gltf(&scene).err().unwrap().to_string();
    assert!(e.contains("not a unique identifier"), "{e}");
    let mut scene = two_people(&model);
    scene.avatars[0].placement.rotation[0][0] = 2.0;
    let e = usda_text(&scene, &[]).unwrap_err().to_string();
    assert!(e.contains("placement of person0"), "{e}");
    let mut scene = two_people(&model);
    scene.avatars[1].placement.translation[2] = f64::NAN;
    assert!(build_gltf(&scene).is_err());
    let mut scene = two_people(&model);
    scene.avatars.clear();
    let e = build_gltf(&scene).err().unwrap().to_string();
    assert!(e.contains("no avatar"), "{e}");
    let mut scene = two_people(&model);
    if let Some(c) = &mut scene.camera {
        c.yfov = 0.0;
    }
    assert!(build_gltf(&scene).is_err());
}
