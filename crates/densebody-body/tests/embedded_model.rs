//! Properties of the embedded default body model (assets/body/anny_body.safetensors).
//! Until the converted asset lands the file is empty and these tests say so and skip.

use densebody_body::{default_model, poses, BodyModel, DEFAULT_ASSET, SMPL24_NAMES};

/// Mirror symmetry tolerance: |template[mirror[v]] - (-x, y, z)| per axis, metres.
const MIRROR_TOL_M: f32 = 1e-3;

fn model() -> Option<BodyModel> {
    if DEFAULT_ASSET.is_empty() {
        eprintln!("skipping: assets/body/anny_body.safetensors is empty (the Anny conversion has not landed yet)");
        return None;
    }
    Some(default_model().expect("the embedded model must load"))
}

#[test]
fn has_shape_basis_rigs_and_smpl24() {
    let Some(m) = model() else { return };
    assert!(m.num_shapes >= 16, "only {} shape directions", m.num_shapes);
    for r in ["body", "default", "mixamo", "game_engine", "cmu_mb"] {
        assert!(m.rig_index(r).is_some(), "rig '{r}' missing");
    }
    assert_eq!(m.rigs[m.fit_rig].name, "body");
    assert_eq!(m.smpl24.names, SMPL24_NAMES.to_vec());
    assert_eq!(m.smpl24.terms.len(), 24);
    assert!(m.uv.is_some(), "the embedded model has UVs");
    assert!(m.pose_dirs.is_none());
}

#[test]
fn skin_weights_are_non_negative_and_sum_to_one() {
    let Some(m) = model() else { return };
    for r in &m.rigs {
        let k = r.skin.influences;
        for (v, w) in r.skin.weights.chunks_exact(k).enumerate() {
            assert!(
                w.iter().all(|&x| x >= 0.0),
                "rig {} vertex {v}: {w:?}",
                r.name
            );
            let s: f32 = w.iter().sum();
            assert!(
                (s - 1.0).abs() < 1e-5,
                "rig {} vertex {v} sums to {s}",
                r.name
            );
        }
    }
}

#[test]
fn every_rig_is_one_tree_with_parents_first() {
    let Some(m) = model() else { return };
    for r in &m.rigs {
        assert_eq!(r.parents[0], None, "rig {}", r.name);
        for (c, p) in r.parents.iter().enumerate().skip(1) {
            let p = p.unwrap_or_else(|| panic!("rig {}: joint {c} is a second root", r.name));
            assert!(p < c, "rig {}: joint {c} has parent {p}", r.name);
        }
    }
}

#[test]
fn uvs_are_in_the_unit_square() {
    let Some(m) = model() else { return };
    let uv = m.uv.as_ref().unwrap();
    assert!(uv.coords.iter().flatten().all(|x| (0.0..=1.0).contains(x)));
    assert_eq!(uv.face_uvs.len(), m.faces.len());
    assert!(
        uv.num_islands >= 2,
        "seams are explicit: {} islands",
        uv.num_islands
    );
}

#[test]
fn template_is_left_right_symmetric_through_the_mirror_table() {
    let Some(m) = model() else { return };
    let mir = m
        .mirror
        .as_ref()
        .expect("the embedded model has a mirror table");
    let mut worst = 0f32;
    for (v, &w) in mir.iter().enumerate() {
        assert_eq!(
            mir[w as usize] as usize, v,
            "mirror is not an involution at {v}"
        );
        let (p, q) = (m.template[v], m.template[w as usize]);
        worst = worst
            .max((p[0] + q[0]).abs())
            .max((p[1] - q[1]).abs())
            .max((p[2] - q[2]).abs());
    }
    assert!(worst <= MIRROR_TOL_M, "template mirror asymmetry {worst} m");
}

#[test]
fn rest_is_an_a_pose_and_t_pose_levels_the_arms() {
    let Some(m) = model() else { return };
    let angles = poses::rest_arm_angles(&m, m.fit_rig, &[]).unwrap();
    assert!(
        angles.iter().all(|a| (30.0..60.0).contains(a)),
        "rest arm angles {angles:?}"
    );
    let a = poses::a_pose(&m, m.fit_rig, &[]).unwrap();
    assert!(
        a.rotations.iter().flatten().all(|&x| x == 0.0),
        "Anny's rest already is the A-pose"
    );
    let named = m.smpl24_joints(&m.rest_joints(m.smpl24.rig, &[]).unwrap());
    for rig in 0..m.rigs.len() {
        let rest = m.rest_joints(rig, &[]).unwrap();
        let nearest = |p: [f32; 3]| {
            let d = |q: [f32; 3]| (0..3).map(|i| (q[i] - p[i]).powi(2)).sum::<f32>();
            (0..rest.len())
                .min_by(|&a, &b| d(rest[a]).total_cmp(&d(rest[b])))
                .unwrap()
        };
        let t = poses::t_pose(&m, rig, &[]).unwrap();
        let posed = m.pose(rig, &[], &t).unwrap().joints;
        for (s, e) in [(16, 18), (17, 19)] {
            let dy = posed[nearest(named[e])][1] - posed[nearest(named[s])][1];
            assert!(
                dy.abs() < 1e-3,
                "rig {}: elbow {dy} m off the shoulder's height",
                m.rigs[rig].name
            );
        }
    }
}
