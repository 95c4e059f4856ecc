use super::*;
use crate::config::SynthConfig;
use crate::pose::PoseSources;
use crate::shard::encode_png;
use std::sync::Arc;

fn synth() -> Synthesizer {
    let model = Arc::new(crate::testmodel::tube_man());
    let poses = PoseSources::procedural_only(&model).unwrap();
    let cfg = SynthConfig {
        resolution: 64,
        map_resolution: 16,
        ..SynthConfig::default()
    };
    Synthesizer::new(model, cfg, poses).unwrap()
}

fn small_group() -> GroupConfig {
    GroupConfig {
        width: 240,
        height: 160,
        people: PeopleRange { min: 2, max: 5 },
    }
}

fn key(j: u64) -> SampleKey {
    SampleKey {
        seed: 9 + j,
        split: Split::Test,
        index: 0,
    }
}

/// A level camera at eye height 1.2 m over the floor, looking along -z.
fn level_camera(g: &GroupConfig) -> Camera {
    let (rotation, translation) = look_at([0.0, 1.2, 0.0], [0.0, 1.2, -10.0], 0.0);
    Camera {
        fx: 200.0,
        fy: 200.0,
        cx: g.width as f32 * 0.5,
        cy: g.height as f32 * 0.5,
        width: g.width,
        height: g.height,
        rotation,
        translation,
    }
}

#[test]
fn people_ranges_parse_and_bad_ones_are_refused() {
    let r: PeopleRange = "2..5".parse().unwrap();
    assert_eq!((r.min, r.max), (2, 5));
    let r: PeopleRange = "3".parse().unwrap();
    assert_eq!((r.min, r.max), (3, 3));
    let r: PeopleRange = "1..=4".parse().unwrap();
    assert_eq!((r.min, r.max), (1, 4));
    for bad in ["0..2", "5..2", "x", "2..", "1..13", ""] {
        assert!(bad.parse::<PeopleRange>().is_err(), "{bad}");
    }
    let mut g = small_group();
    g.width = 32;
    assert!(g.validate().is_err());
}

#[test]
fn a_group_depends_only_on_its_key_and_its_truth_matches_its_owner_map() {
    let s = synth();
    let g = small_group();
    let mut ws = Workspace::default();
    let a = s.generate_group(&g, 4, Split::Test, 2, &mut ws).unwrap();
    let b = s
        .generate_group(&g, 4, Split::Test, 2, &mut Workspace::default())
        .unwrap();
    assert_eq!(a.image, b.image);
    assert_eq!(a.owners, b.owners);
    assert_eq!(a.meta, b.meta);
    let c = s.generate_group(&g, 4, Split::Test, 3, &mut ws).unwrap();
    assert_ne!(a.image, c.image);
    for x in [&a, &c] {
        let m = &x.meta;
        assert!((2..=5).contains(&m.people.len()), "{}", m.people.len());
        assert_eq!(x.image.len(), 240 * 160 * 3);
        for (k, p) in m.people.iter().enumerate() {
            let owned = x.owners.iter().filter(|&&o| o as usize == k + 1).count();
            assert_eq!(owned as u64, p.visible_pixels);
            assert_eq!(p.joints_2d.len(), 24);
            assert!((0.0..=1.0).contains(&p.visible_fraction));
            if let Some(b) = p.box_visible {
                // What shows lies within the whole body's box.
                let f = p.box_full;
                assert!(
                    b[0] + 1.0 >= f[0] && b[0] + b[2] <= f[0] + f[2] + 1.0,
                    "{b:?} {f:?}"
                );
            }
        }
        assert!(x.owners.iter().all(|&o| o as usize <= m.people.len()));
    }
}

#[test]
fn the_nearer_person_hides_the_farther_one() {
    let s = synth();
    let g = small_group();
    let camera = level_camera(&g);
    let scene = key(0);
    // The same column, 3 m and 6 m away: the far one is behind the near one.
    let near = place(s.sample_body(key(1)).unwrap(), 0.0, [0.0, -3.0], key(1));
    let far = place(s.sample_body(key(2)).unwrap(), 0.0, [0.05, -6.0], key(2));
    let mut ws = Workspace::default();
    let x = s
        .render_group(scene, &g, &camera, &[far, near], &mut ws)
        .unwrap();
    let (f, n) = (&x.meta.people[0], &x.meta.people[1]);
    assert!(n.depth < f.depth);
    assert_eq!(
        n.visible_fraction, 1.0,
        "nobody is in front of the near one"
    );
    assert!(f.visible_fraction < 0.9, "far: {}", f.visible_fraction);
    assert!(f.is_occluded() && !n.is_occluded());
    // Drawn in the other order, the depth test gives the same picture.
    let near = place(s.sample_body(key(1)).unwrap(), 0.0, [0.0, -3.0], key(1));
    let far = place(s.sample_body(key(2)).unwrap(), 0.0, [0.05, -6.0], key(2));
    let y = s
        .render_group(scene, &g, &camera, &[near, far], &mut ws)
        .unwrap();
    let swapped: Vec<u8> = y.owners.iter().map(|&o| [0, 2, 1][o as usize]).collect();
    assert_eq!(swapped, x.owners);
}

#[test]
fn turning_a_person_round_turns_them_away_and_the_frame_cuts_people_off() {
    let s = synth();
    let g = small_group();
    let camera = level_camera(&g);
    for j in 1..6 {
        let facing: Vec<bool> = [0.3f32, 0.3 + std::f32::consts::PI]
            .iter()
            .map(|&h| {
                let p = place(s.sample_body(key(j)).unwrap(), h, [0.0, -4.0], key(j));
                let joints: Vec<[f32; 3]> = p.joints.iter().map(|&v| camera.to_camera(v)).collect();
                faces_away(&joints, &camera)
            })
            .collect();
        assert_ne!(facing[0], facing[1], "person {j}");
    }
    // Half past the right edge: cut off; in the middle: not.
    let edge = place(s.sample_body(key(1)).unwrap(), 0.0, [2.4, -4.0], key(1));
    let mid = place(s.sample_body(key(2)).unwrap(), 0.0, [-0.5, -5.0], key(2));
    let x = s
        .render_group(key(0), &g, &camera, &[edge, mid], &mut Workspace::default())
        .unwrap();
    let (e, m) = (&x.meta.people[0], &x.meta.people[1]);
    assert!(
        e.is_cut_off() && e.in_frame_fraction > 0.1,
        "{}",
        e.in_frame_fraction
    );
    assert!(!m.is_cut_off(), "{}", m.in_frame_fraction);
    // Feet on the floor: the lowest joint projects below the pelvis.
    assert!(m.joints_2d.iter().any(|j| j[1] > m.joints_2d[0][1]));
}

#[test]
fn a_set_reads_back_and_bad_use_and_files_are_refused() {
    let s = synth();
    let g = GroupConfig {
        width: 96,
        height: 64,
        people: PeopleRange { min: 2, max: 3 },
    };
    let dir = tempfile::tempdir().unwrap();
    let index = GroupIndex {
        format: String::new(),
        model: s.model().name.clone(),
        seed: 1,
        split: Split::Test,
        count: 2,
        group: g,
        joint_names: s.model().smpl24.names.clone(),
        config: s.config().clone(),
        clips: vec![],
    };
    let mut ws = Workspace::default();
    let renders: Vec<GroupSample> = (0..2)
        .map(|i| s.generate_group(&g, 1, Split::Test, i, &mut ws).unwrap())
        .collect();
    let mut w = GroupWriter::create(dir.path(), index.clone()).unwrap();
    assert!(w.push(&renders[1]).is_err(), "out of order");
    w.push(&renders[0]).unwrap();
    assert!(
        GroupReader::open(dir.path()).is_err(),
        "no index before finish"
    );
    let short = GroupWriter::create(dir.path(), index.clone()).unwrap();
    assert!(short.finish().is_err(), "fewer than announced");
    let mut w = GroupWriter::create(dir.path(), index).unwrap();
    for r in &renders {
        w.push(r).unwrap();
    }
    w.finish().unwrap();
    let r = GroupReader::open(dir.path()).unwrap();
    assert_eq!(r.len(), 2);
    let back = r.get(1).unwrap();
    assert_eq!(back.image, renders[1].image);
    assert_eq!(back.owners, renders[1].owners);
    assert_eq!(back.meta, renders[1].meta);
    assert!(r.get(2).is_err());
    // A damaged owner map, a photo of the wrong size, another format.
    let owners = dir.path().join("owners").join("00000000.png");
    let mut bad = renders[0].owners.clone();
    bad[0] = 9;
    std::fs::write(
        &owners,
        encode_png(&bad, 96, 64, image::ExtendedColorType::L8).unwrap(),
    )
    .unwrap();
    let e = r.get(0).unwrap_err().to_string();
    assert!(e.contains("owner 9") && e.contains("00000000.png"), "{e}");
    std::fs::write(
        r.image_path(1),
        encode_png(&[0; 8 * 8 * 3], 8, 8, image::ExtendedColorType::Rgb8).unwrap(),
    )
    .unwrap();
    assert!(r.get(1).unwrap_err().to_string().contains("8x8"));
    let idx = dir.path().join("index.json");
    let text = std::fs::read_to_string(&idx).unwrap();
    std::fs::write(&idx, text.replace(GROUP_FORMAT, "densebody-synth/1")).unwrap();
    assert!(GroupReader::open(dir.path()).is_err());
}
