//! `densebody animate`: a CMU clip (Debian assimp-testmodels 01_01.bvh) animates a cmu
//! and a mixamo avatar without flipped limbs, and the result passes glTF-Validator.
//!
//! Tolerances: every limb segment (upper arm, forearm, thigh, shin) of the avatar
//! points within 2 degrees of the BVH's segment on every checked frame (limbs are
//! driven directly, so only float error remains; a flipped or mis-compensated limb
//! is tens of degrees off), and the pelvis follows the BVH hips' path, scaled to
//! the avatar, within 2 cm.

mod common;

use common::*;
use densebody_body::bvh::{self, smpl_index};
use densebody_export::animate::{animate_glb_bytes, node_world_at, GltfSkeleton};
use densebody_export::glb::parse_glb;
use densebody_export::{export, Avatar, ExportOptions, RestPose, RigPreset};
use nalgebra::Vector3;
use std::path::Path;

const CLIP: &str = "/usr/share/assimp/models/BVH/01_01.bvh";

fn clip() -> Option<bvh::Bvh> {
    let p = Path::new(CLIP);
    tool(
        "CMU clip (apt-get install assimp-testmodels)",
        p.to_path_buf(),
    )?;
    Some(bvh::load(p).unwrap())
}

fn angle_deg(a: Vector3<f64>, b: Vector3<f64>) -> f64 {
    a.normalize()
        .dot(&b.normalize())
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees()
}

#[test]
fn cmu_clip_animates_cmu_and_mixamo_avatars() {
    let Some(motion) = clip() else { return };
    let script = gltf_validator();
    let m = model();
    let dir = tempfile::tempdir().unwrap();
    let bvh_names: Vec<&str> = motion.joints.iter().map(|j| j.name.as_str()).collect();
    let bvh_smpl = smpl_index(&bvh_names);
    let bvh_of = |s: usize| bvh_smpl.iter().position(|&x| x == Some(s)).unwrap();
    for (preset, rest) in [
        (RigPreset::Cmu, RestPose::A),
        (RigPreset::Mixamo, RestPose::A),
        (RigPreset::Mixamo, RestPose::T),
    ] {
        let rig = preset.resolve(&m).unwrap();
        let av = Avatar::new(&m, rig, &[0.4, -0.6], test_pose(&m, rig)).unwrap();
        let avatar = dir.path().join(format!("{preset:?}_{rest:?}.glb"));
        export(
            &av,
            &ExportOptions {
                rest,
                ..Default::default()
            },
            &avatar,
        )
        .unwrap();
        let bytes = std::fs::read(&avatar).unwrap();
        let (out, report) =
            animate_glb_bytes(&bytes, "avatar.glb", &motion, CLIP, "01_01").unwrap();
        assert_eq!(report.frames, 2752);
        assert!((report.fps - 120.0).abs() < 0.01);
        assert!(report.mapped.len() >= 20, "{:?}", report.mapped);
        let out_path = dir.path().join(format!("{preset:?}_{rest:?}_anim.glb"));
        std::fs::write(&out_path, &out).unwrap();
        if let Some(s) = &script {
            let r = validate_gltf(s, &out_path);
            assert_eq!(r["info"]["animationCount"], 1);
        }
        let glb = parse_glb(&out, "anim.glb").unwrap();
        let sk = GltfSkeleton::from_glb(&glb, "anim.glb").unwrap();
        let av_smpl = smpl_index(&sk.names);
        let av_of = |s: usize| sk.nodes[av_smpl.iter().position(|&x| x == Some(s)).unwrap()];
        let pelvis0 = node_world_at(&glb, Some(0), 0.0, "anim.glb").unwrap()[av_of(0)];
        let hips0 = motion.world(Some(0))[bvh_of(0)].1;
        let mut worst_limb = 0.0f64;
        let mut worst_root = 0.0f64;
        for f in (0..motion.num_frames()).step_by(25) {
            let t = (f as f64 / motion.fps()) as f32;
            let w = node_world_at(&glb, Some(0), t, "anim.glb").unwrap();
            let bw = motion.world(Some(f));
            let head = |n: usize| Vector3::new(w[n][(0, 3)], w[n][(1, 3)], w[n][(2, 3)]);
            for (a, b) in [
                (16, 18),
                (18, 20),
                (17, 19),
                (19, 21),
                (1, 4),
                (4, 7),
                (2, 5),
                (5, 8),
            ] {
                let da = head(av_of(b)) - head(av_of(a));
                let db = bw[bvh_of(b)].1 - bw[bvh_of(a)].1;
                worst_limb = worst_limb.max(angle_deg(da, db));
            }
            let moved =
                head(av_of(0)) - Vector3::new(pelvis0[(0, 3)], pelvis0[(1, 3)], pelvis0[(2, 3)]);
            let want = (bw[bvh_of(0)].1 - hips0) * report.scale;
            worst_root = worst_root.max((moved - want).norm());
        }
        eprintln!("{preset:?} {rest:?}: worst limb angle {worst_limb:.4} deg, worst root path error {:.4} m, scale {:.4}", worst_root, report.scale);
        // Negative control: the static (un-animated) pose is far from the clip's.
        let w = node_world_at(&glb, None, 0.0, "anim.glb").unwrap();
        let bw = motion.world(Some(1000));
        let head = |n: usize| Vector3::new(w[n][(0, 3)], w[n][(1, 3)], w[n][(2, 3)]);
        let control = [(16, 18), (18, 20), (1, 4), (4, 7)]
            .iter()
            .map(|&(a, b)| {
                angle_deg(
                    head(av_of(b)) - head(av_of(a)),
                    bw[bvh_of(b)].1 - bw[bvh_of(a)].1,
                )
            })
            .fold(0.0, f64::max);
        assert!(
            control > 10.0,
            "the check cannot tell poses apart ({control} deg)"
        );
        assert!(
            worst_limb < 2.0,
            "{preset:?} {rest:?}: limb {worst_limb} deg off the BVH"
        );
        assert!(
            worst_root < 0.02,
            "{preset:?} {rest:?}: root path {worst_root} m off"
        );
    }
}

#[test]
fn animate_rejects_bad_inputs() {
    let m = model();
    let dir = tempfile::tempdir().unwrap();
    let rig = RigPreset::Mixamo.resolve(&m).unwrap();
    let av = Avatar::rest(&m, rig, &[]).unwrap();
    let avatar = dir.path().join("a.glb");
    export(&av, &ExportOptions::default(), &avatar).unwrap();
    let bytes = std::fs::read(&avatar).unwrap();
    // A BVH whose joints map to nothing on the avatar.
    let text = "HIERARCHY\nROOT foo\n{\n OFFSET 0 0 0\n CHANNELS 3 Xrotation Yrotation Zrotation\n JOINT bar\n {\n  OFFSET 0 1 0\n  CHANNELS 3 Xrotation Yrotation Zrotation\n  End Site\n  {\n   OFFSET 0 1 0\n  }\n }\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n0 0 0 0 0 0\n";
    let b = bvh::parse(text, "odd.bvh").unwrap();
    let e = animate_glb_bytes(&bytes, "a.glb", &b, "odd.bvh", "x")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("odd.bvh") && e.contains("a.glb") && e.contains("missing"),
        "{e}"
    );
    // Not a GLB.
    let e = animate_glb_bytes(b"hello world, not a glb", "x.glb", &b, "odd.bvh", "x")
        .unwrap_err()
        .to_string();
    assert!(e.contains("x.glb") && e.contains("GLB"), "{e}");
    // A GLB without a skin.
    let mut doc: gltf_json::Root = Default::default();
    doc.asset.version = "2.0".into();
    let plain = densebody_export::glb::to_glb(&doc, &[]).unwrap();
    let e = animate_glb_bytes(&plain, "plain.glb", &b, "odd.bvh", "x")
        .unwrap_err()
        .to_string();
    assert!(e.contains("plain.glb") && e.contains("skin"), "{e}");
}
