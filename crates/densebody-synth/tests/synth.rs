//! Behaviour of sample generation, streams and shards (tube-man model: fast).

use densebody_body::Pose;
use densebody_synth::*;
use std::sync::Arc;

fn synth(config: SynthConfig) -> Synthesizer {
    let model = Arc::new(testmodel::tube_man());
    let poses = PoseSources::procedural_only(&model).unwrap();
    Synthesizer::new(model, config, poses).unwrap()
}

fn small() -> SynthConfig {
    SynthConfig {
        resolution: 96,
        map_resolution: 64,
        ..SynthConfig::default()
    }
}

#[test]
fn projected_3d_joints_equal_2d_joints() {
    let s = synth(small());
    for split in [Split::Train, Split::Test] {
        for i in 0..20 {
            let x = s.generate(11, split, i).unwrap();
            let m = &x.meta;
            assert_eq!(m.joints_3d.len(), 24);
            for (j3, j2) in m.joints_3d.iter().zip(&m.joints_2d) {
                let c = &m.camera;
                let p = [c.fx * j3[0] / j3[2] + c.cx, c.fy * j3[1] / j3[2] + c.cy];
                assert!(
                    (p[0] - j2[0]).abs() < 1e-3 && (p[1] - j2[1]).abs() < 1e-3,
                    "{p:?} vs {j2:?}"
                );
            }
            assert!((m.root_depth - m.joints_3d[0][2]).abs() < 1e-6);
        }
    }
}

#[test]
fn same_seed_same_bytes_different_seed_differs() {
    let s = synth(small());
    let a = s.generate(5, Split::Train, 3).unwrap();
    let b = s.generate(5, Split::Train, 3).unwrap();
    assert_eq!(a.image, b.image);
    assert_eq!(a.map, b.map);
    assert_eq!(a.meta, b.meta);
    for other in [
        s.generate(6, Split::Train, 3).unwrap(),
        s.generate(5, Split::Train, 4).unwrap(),
        s.generate(5, Split::Test, 3).unwrap(),
    ] {
        assert_ne!(a.image, other.image);
        assert_ne!(a.meta.beta, other.meta.beta);
        assert_ne!(a.meta.theta, other.meta.theta);
    }
}

#[test]
fn stream_is_ordered_and_worker_count_independent() {
    let s = Arc::new(synth(small()));
    let one: Vec<Sample> = SampleStream::new(s.clone(), 9, Split::Train, 2, Some(7), 1)
        .map(|r| r.unwrap())
        .collect();
    let three: Vec<Sample> = SampleStream::new(s.clone(), 9, Split::Train, 2, Some(7), 3)
        .map(|r| r.unwrap())
        .collect();
    assert_eq!(one.len(), 7);
    for (k, (a, b)) in one.iter().zip(&three).enumerate() {
        assert_eq!(a.meta.index, 2 + k as u64);
        assert_eq!(a.image, b.image);
        assert_eq!(
            a.image,
            s.generate(9, Split::Train, 2 + k as u64).unwrap().image
        );
    }
    // An endless stream can be consumed partly and dropped without hanging.
    let mut endless = SampleStream::new(s, 9, Split::Test, 0, None, 2);
    for i in 0..10 {
        assert_eq!(endless.next().unwrap().unwrap().meta.index, i);
    }
    drop(endless);
}

#[test]
fn map_resamples_to_the_posed_vertices_from_the_metadata() {
    let s = synth(small());
    let model = s.model();
    for i in 0..5 {
        let x = s.generate(2, Split::Train, i).unwrap();
        let m = &x.meta;
        let rig = model.rig_index(&m.rig).unwrap();
        let pose = Pose {
            rotations: m.theta.clone(),
            translation: [0.0; 3],
        };
        let posed = model.pose(rig, &m.beta, &pose).unwrap();
        let frame = sample_crop_frame(&m.camera, m.root_depth).unwrap();
        let cam: Vec<[f32; 3]> = posed
            .vertices
            .iter()
            .map(|&v| m.camera.to_camera(v))
            .collect();
        let want = frame.points_to_map(&cam).unwrap();
        let got = s.mapper().resample(&x.map).unwrap();
        let err: f32 = want
            .iter()
            .zip(&got)
            .map(|(a, b)| {
                ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
            })
            .sum::<f32>()
            / want.len() as f32;
        assert!(err < 0.01, "mean resample error {err} (crop units)");
        // The 3D joints also follow from the metadata.
        let j = model.smpl24_joints(&posed.joints);
        let j0 = m.camera.to_camera(j[0]);
        assert!((j0[2] - m.root_depth).abs() < 1e-4);
    }
}

#[test]
fn test_split_shows_the_whole_body() {
    let s = synth(small());
    let covered = &s.mapper().raster.covered;
    let r = small().resolution as f32;
    for i in 0..20 {
        let x = s.generate(4, Split::Test, i).unwrap();
        for (p, &c) in covered.iter().enumerate() {
            if c {
                let v = &x.map[p * 3..p * 3 + 3];
                assert!(
                    v[0].abs() < 0.9 && v[1].abs() < 0.9,
                    "sample {i}: surface point {v:?} near or outside the image"
                );
            }
        }
        for j in &x.meta.joints_2d {
            assert!(j[0] > 0.0 && j[1] > 0.0 && j[0] < r && j[1] < r);
        }
    }
}

#[test]
fn clips_are_split_disjointly() {
    let model = Arc::new(testmodel::tube_man());
    let mut poses = PoseSources::procedural_only(&model).unwrap();
    let nj = model.rigs[0].joint_names.len();
    let mut frame = Pose::rest(nj);
    frame.rotations[4] = [0.5, 0.0, 0.0];
    for (name, split) in [
        ("walk", Split::Train),
        ("jump", Split::Train),
        ("dance", Split::Test),
    ] {
        poses.clips.push(MotionClip {
            name: name.into(),
            rig: 0,
            frames: vec![frame.clone(); 3],
            split,
        });
    }
    let cfg = SynthConfig {
        clip_probability: 1.0,
        ..small()
    };
    let s = Synthesizer::new(model, cfg, poses).unwrap();
    for i in 0..10 {
        let tr = s.generate(1, Split::Train, i).unwrap().meta.pose_source;
        let te = s.generate(1, Split::Test, i).unwrap().meta.pose_source;
        assert!(
            tr.starts_with("clip:walk#") || tr.starts_with("clip:jump#"),
            "{tr}"
        );
        assert!(te.starts_with("clip:dance#"), "{te}");
    }
}

#[test]
fn bad_configuration_is_rejected() {
    let model = Arc::new(testmodel::tube_man());
    let poses = PoseSources::procedural_only(&model).unwrap();
    for cfg in [
        SynthConfig {
            resolution: 4,
            ..small()
        },
        SynthConfig {
            margin: -0.1,
            ..small()
        },
        SynthConfig {
            clip_probability: 2.0,
            ..small()
        },
    ] {
        assert!(matches!(
            Synthesizer::new(model.clone(), cfg, poses.clone()),
            Err(SynthError::Config(_))
        ));
    }
    let mut wrong = poses.clone();
    wrong.clips.push(MotionClip {
        name: "x".into(),
        rig: 3,
        frames: vec![],
        split: Split::Train,
    });
    assert!(Synthesizer::new(model.clone(), small(), wrong).is_err());
    let mut no_uv = (*model).clone();
    no_uv.uv = None;
    assert!(matches!(
        Synthesizer::new(Arc::new(no_uv), small(), poses),
        Err(SynthError::Model { .. })
    ));
    assert!("valid".parse::<Split>().is_err());
}

#[test]
fn bvh_clips_retarget_and_feed_samples() {
    let dir = tempfile::tempdir().unwrap();
    let model = Arc::new(testmodel::tube_man());
    // A tiny CMU-named BVH: two frames, the left knee bends in the second.
    let bvh = "HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation\n JOINT LHipJoint\n {\n  OFFSET 0 0 0\n  CHANNELS 3 Zrotation Yrotation Xrotation\n  JOINT LeftUpLeg\n  {\n   OFFSET 1 -1 0\n   CHANNELS 3 Zrotation Yrotation Xrotation\n   JOINT LeftLeg\n   {\n    OFFSET 0 -4 0\n    CHANNELS 3 Zrotation Yrotation Xrotation\n    JOINT LeftFoot\n    {\n     OFFSET 0 -4 0\n     CHANNELS 3 Zrotation Yrotation Xrotation\n     End Site\n     {\n      OFFSET 0 -0.5 1\n     }\n    }\n   }\n  }\n }\n JOINT RHipJoint\n {\n  OFFSET 0 0 0\n  CHANNELS 3 Zrotation Yrotation Xrotation\n  JOINT RightUpLeg\n  {\n   OFFSET -1 -1 0\n   CHANNELS 3 Zrotation Yrotation Xrotation\n   JOINT RightLeg\n   {\n    OFFSET 0 -4 0\n    CHANNELS 3 Zrotation Yrotation Xrotation\n    JOINT RightFoot\n    {\n     OFFSET 0 -4 0\n     CHANNELS 3 Zrotation Yrotation Xrotation\n     End Site\n     {\n      OFFSET 0 -0.5 1\n     }\n    }\n   }\n  }\n }\n JOINT LowerBack\n {\n  OFFSET 0 0.5 0\n  CHANNELS 3 Zrotation Yrotation Xrotation\n  JOINT Spine\n  {\n   OFFSET 0 1.5 0\n   CHANNELS 3 Zrotation Yrotation Xrotation\n   JOINT Spine1\n   {\n    OFFSET 0 1.5 0\n    CHANNELS 3 Zrotation Yrotation Xrotation\n    JOINT Neck\n    {\n     OFFSET 0 1.5 0\n     CHANNELS 3 Zrotation Yrotation Xrotation\n     JOINT Head\n     {\n      OFFSET 0 0.8 0\n      CHANNELS 3 Zrotation Yrotation Xrotation\n      End Site\n      {\n       OFFSET 0 1.5 0\n      }\n     }\n    }\n    JOINT LeftShoulder\n    {\n     OFFSET 0.3 1 0\n     CHANNELS 3 Zrotation Yrotation Xrotation\n     JOINT LeftArm\n     {\n      OFFSET 1.5 0 0\n      CHANNELS 3 Zrotation Yrotation Xrotation\n      JOINT LeftForeArm\n      {\n       OFFSET 3 0 0\n       CHANNELS 3 Zrotation Yrotation Xrotation\n       JOINT LeftHand\n       {\n        OFFSET 2.5 0 0\n        CHANNELS 3 Zrotation Yrotation Xrotation\n        End Site\n        {\n         OFFSET 1 0 0\n        }\n       }\n      }\n     }\n    }\n    JOINT RightShoulder\n    {\n     OFFSET -0.3 1 0\n     CHANNELS 3 Zrotation Yrotation Xrotation\n     JOINT RightArm\n     {\n      OFFSET -1.5 0 0\n      CHANNELS 3 Zrotation Yrotation Xrotation\n      JOINT RightForeArm\n      {\n       OFFSET -3 0 0\n       CHANNELS 3 Zrotation Yrotation Xrotation\n       JOINT RightHand\n       {\n        OFFSET -2.5 0 0\n        CHANNELS 3 Zrotation Yrotation Xrotation\n        End Site\n        {\n         OFFSET -1 0 0\n        }\n       }\n      }\n     }\n    }\n   }\n  }\n }\n}\nMOTION\nFrames: 2\nFrame Time: 0.1\n";
    let zeros = vec!["0"; 6 + 3 * 21].join(" ");
    let mut bent: Vec<String> = vec!["0".into(); 6 + 3 * 21];
    bent[6 + 3 * 2 + 2] = "60".into(); // LeftLeg Xrotation
    let text = format!("{bvh}{zeros}\n{}\n", bent.join(" "));
    let path = dir.path().join("knee.bvh");
    std::fs::write(&path, text).unwrap();
    let clip = clips::load_bvh_clip(&path, &model, Split::Test, 0.0).unwrap();
    assert_eq!(clip.name, "knee");
    assert_eq!(clip.frames.len(), 2);
    assert_eq!(clip.rig, model.smpl24.rig);
    let moved = |f: &Pose| {
        f.rotations
            .iter()
            .map(|r| r.iter().map(|x| x.abs()).sum::<f32>())
            .sum::<f32>()
    };
    assert!(moved(&clip.frames[1]) > moved(&clip.frames[0]) + 0.5);
    let mut poses = PoseSources::procedural_only(&model).unwrap();
    poses.clips.push(clip);
    let cfg = SynthConfig {
        clip_probability: 1.0,
        ..small()
    };
    let s = Synthesizer::new(model.clone(), cfg, poses).unwrap();
    assert!(s
        .generate(0, Split::Test, 0)
        .unwrap()
        .meta
        .pose_source
        .starts_with("clip:knee#"));
    // A broken file is reported with its path.
    let bad = dir.path().join("bad.bvh");
    std::fs::write(&bad, "HIERARCHY\nROOT\n").unwrap();
    let err = clips::load_bvh_clip(&bad, &model, Split::Train, 0.1)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("bad.bvh"), "{err}");
}

#[test]
fn builtin_clips_on_the_default_model_are_split_by_clip() {
    let model = densebody_body::default_model().unwrap();
    let loaded = clips::builtin_clips(&model).unwrap();
    let names = |split: Split| -> Vec<String> {
        loaded
            .iter()
            .filter(|c| c.split == split)
            .map(|c| c.name.clone())
            .collect()
    };
    let (train, test) = (names(Split::Train), names(Split::Test));
    assert!(train.len() >= 12 && test.len() >= 3, "{train:?} {test:?}");
    assert!(train.iter().all(|n| !test.contains(n)));
    assert!(loaded
        .iter()
        .all(|c| !c.frames.is_empty() && c.rig == model.smpl24.rig));
    let paths = clips::builtin_clip_paths();
    if paths.len() < 2 {
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "CI must install assimp-testmodels (CMU clips)"
        );
        eprintln!(
            "skipped CMU part: assimp-testmodels not installed ({})",
            clips::CMU_DIR
        );
        return;
    }
    assert!(train.contains(&"01_01".to_string()) && test.contains(&"01_03".to_string()));
    assert!(loaded
        .iter()
        .filter(|c| c.name.starts_with("01_"))
        .all(|c| c.frames.len() > 100));
}

/// Geometry-only samples carry the same geometry as rendered ones (the image
/// streams are separate), with a flat grey image and no image metadata.
#[test]
fn geometry_only_keeps_the_geometry_and_skips_the_image() {
    let full = synth(small());
    let geom = synth(SynthConfig {
        render_image: false,
        ..small()
    });
    for i in 0..6 {
        let a = full.generate(9, Split::Train, i).unwrap();
        let b = geom.generate(9, Split::Train, i).unwrap();
        assert_eq!(a.map, b.map);
        assert_eq!(a.meta.beta, b.meta.beta);
        assert_eq!(a.meta.theta, b.meta.theta);
        assert_eq!(a.meta.joints_2d, b.meta.joints_2d);
        assert_eq!(a.meta.camera, b.meta.camera);
        assert_eq!(b.image.len(), a.image.len());
        assert!(b.image.iter().all(|&v| v == 128));
        assert!(a.image.iter().any(|&v| v != 128));
        assert_eq!((b.meta.background.as_str(), b.meta.occluders), ("none", 0));
    }
}
