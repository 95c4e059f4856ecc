//! The densebody asset format: save/load round trip and every validation failure.

mod common;

use common::synth::{self, smpl_arrays, NJ};
use densebody_body::asset::{load_bytes, load_file, save_file, to_bytes};
use densebody_body::smpl::{from_arrays, SmplOptions};
use densebody_body::{BodyModel, Pose};
use safetensors::{tensor::TensorView, Dtype, SafeTensors};
use std::collections::HashMap;

/// A valid model with UVs, a mirror table, pose correctives and two rigs.
fn model() -> BodyModel {
    let a = smpl_arrays(6);
    let dir = tempfile::tempdir().unwrap();
    let obj = dir.path().join("uv.obj");
    std::fs::write(&obj, synth::uv_obj_text(&a)).unwrap();
    let mut m = from_arrays(
        &a,
        "synthetic",
        "<synthetic>",
        &SmplOptions {
            uv_obj: Some(obj),
            num_betas: None,
        },
    )
    .unwrap();
    // A second rig over the same surface: the same skeleton, rigidly skinned.
    let mut r2 = m.rigs[0].clone();
    r2.name = "rigid".into();
    r2.skin
        .weights
        .chunks_exact_mut(r2.skin.influences)
        .for_each(|w| {
            w.iter_mut()
                .enumerate()
                .for_each(|(i, x)| *x = if i == 0 { 1.0 } else { 0.0 });
        });
    r2.skin
        .joints
        .chunks_exact_mut(r2.skin.influences)
        .for_each(|j| j[1..].iter_mut().for_each(|x| *x = 0));
    m.rigs.push(r2);
    m.fit_rig = 1;
    m
}

fn err_of(r: Result<BodyModel, densebody_body::BodyError>) -> String {
    match r {
        Ok(m) => panic!("expected an error, got model '{}'", m.name),
        Err(e) => e.to_string(),
    }
}

#[test]
fn save_and_load_round_trip() {
    let m = model();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("body.safetensors");
    save_file(&m, &p).unwrap();
    // No temporary file is left next to the output.
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    let back = load_file(&p).unwrap();
    assert_eq!(back.name, m.name);
    assert_eq!(back.licence, m.licence);
    assert_eq!(back.template, m.template);
    assert_eq!(back.faces, m.faces);
    assert_eq!(back.num_shapes, m.num_shapes);
    assert_eq!(back.shape_dirs, m.shape_dirs);
    assert_eq!(
        back.pose_dirs.as_ref().unwrap().dirs,
        m.pose_dirs.as_ref().unwrap().dirs
    );
    let (u, bu) = (m.uv.as_ref().unwrap(), back.uv.as_ref().unwrap());
    assert_eq!(
        (
            &bu.id,
            &bu.coords,
            &bu.face_uvs,
            &bu.face_island,
            bu.num_islands
        ),
        (&u.id, &u.coords, &u.face_uvs, &u.face_island, u.num_islands)
    );
    assert_eq!(back.part_names, m.part_names);
    assert_eq!(back.vertex_part, m.vertex_part);
    assert_eq!(back.mirror, m.mirror);
    assert_eq!(back.fit_rig, 1);
    assert_eq!(back.smpl24.rig, m.smpl24.rig);
    assert_eq!(back.smpl24.terms, m.smpl24.terms);
    for (a, b) in m.rigs.iter().zip(&back.rigs) {
        assert_eq!(a.name, b.name);
        assert_eq!(a.joint_names, b.joint_names);
        assert_eq!(a.parents, b.parents);
        assert_eq!(a.joint_template, b.joint_template);
        assert_eq!(a.joint_shape_dirs, b.joint_shape_dirs);
        assert_eq!(a.tail_template, b.tail_template);
        assert_eq!(a.tail_shape_dirs, b.tail_shape_dirs);
        assert_eq!(
            (a.skin.influences, &a.skin.joints, &a.skin.weights),
            (b.skin.influences, &b.skin.joints, &b.skin.weights)
        );
    }
    let mut pose = Pose::rest(NJ);
    pose.rotations[18] = [0.0, 0.0, 0.7];
    let beta = [0.5, -1.0];
    assert_eq!(
        m.pose(1, &beta, &pose).unwrap().vertices,
        back.pose(1, &beta, &pose).unwrap().vertices
    );
}

/// A tensor as (dtype, shape, bytes).
type Tensor = (Dtype, Vec<usize>, Vec<u8>);
type Edit = dyn Fn(&str, Tensor) -> Option<Tensor>;

/// Rebuilds asset bytes with `edit` applied to every tensor (None drops it) and
/// `meta` applied to the metadata JSON.
fn rewrite(bytes: &[u8], edit: &Edit, meta: &dyn Fn(&mut serde_json::Value)) -> Vec<u8> {
    let st = SafeTensors::deserialize(bytes).unwrap();
    let (_, md) = SafeTensors::read_metadata(bytes).unwrap();
    let mut json: serde_json::Value =
        serde_json::from_str(&md.metadata().as_ref().unwrap()["densebody"]).unwrap();
    meta(&mut json);
    let owned: Vec<(String, Dtype, Vec<usize>, Vec<u8>)> = st
        .tensors()
        .into_iter()
        .filter_map(|(n, t)| {
            edit(&n, (t.dtype(), t.shape().to_vec(), t.data().to_vec()))
                .map(|(d, s, b)| (n, d, s, b))
        })
        .collect();
    let views: Vec<(String, TensorView)> = owned
        .iter()
        .map(|(n, d, s, b)| (n.clone(), TensorView::new(*d, s.clone(), b).unwrap()))
        .collect();
    let md: HashMap<String, String> = [("densebody".to_string(), json.to_string())].into();
    safetensors::serialize(views, Some(md)).unwrap()
}

fn keep(_: &str, t: Tensor) -> Option<Tensor> {
    Some(t)
}

fn set_f32(b: &mut [u8], i: usize, x: f32) {
    b[i * 4..i * 4 + 4].copy_from_slice(&x.to_le_bytes());
}

#[test]
fn invalid_assets_are_refused_with_the_problem_named() {
    let good = to_bytes(&model()).unwrap();
    load_bytes(&good, "x").unwrap();
    let check = |what: &str, bytes: Vec<u8>, want: &str| {
        let e = err_of(load_bytes(&bytes, "bad.safetensors"));
        assert!(
            e.starts_with("bad.safetensors: "),
            "{what}: error does not name the file: {e}"
        );
        assert!(e.contains(want), "{what}: expected '{want}' in: {e}");
    };
    let tensor = |name: &'static str, f: &'static dyn Fn(&mut Vec<u8>)| {
        rewrite(
            &good,
            &move |n, (d, s, mut b)| {
                if n == name {
                    f(&mut b);
                }
                Some((d, s, b))
            },
            &|_| {},
        )
    };
    let meta = |f: &dyn Fn(&mut serde_json::Value)| rewrite(&good, &keep, f);
    check("empty", vec![], "empty");
    check("truncated", good[..good.len() / 2].to_vec(), "safetensors");
    check(
        "garbage",
        b"this is not a model file at all".to_vec(),
        "safetensors",
    );
    check(
        "nan template",
        tensor("template", &|b| set_f32(b, 4, f32::NAN)),
        "template value 4 is not finite",
    );
    check(
        "inf shape dir",
        tensor("shape_dirs", &|b| set_f32(b, 0, f32::INFINITY)),
        "shape_dirs value 0 is not finite",
    );
    check(
        "face index",
        tensor("faces", &|b| {
            b[0..4].copy_from_slice(&100000u32.to_le_bytes())
        }),
        "face 0",
    );
    check(
        "face repeat",
        tensor("faces", &|b| b.copy_within(0..4, 4)),
        "repeats a vertex",
    );
    check(
        "uv range",
        tensor("uv_coords", &|b| set_f32(b, 3, 1.5)),
        "outside [0, 1]",
    );
    check(
        "face_uvs",
        tensor("face_uvs", &|b| {
            b[0..4].copy_from_slice(&99999u32.to_le_bytes())
        }),
        "face_uvs of face 0",
    );
    check(
        "part label",
        tensor("vertex_part", &|b| b[3] = 200),
        "part label 200",
    );
    check(
        "mirror range",
        tensor("mirror", &|b| {
            b[0..4].copy_from_slice(&99999u32.to_le_bytes())
        }),
        "mirror of vertex 0",
    );
    check(
        "mirror involution",
        tensor("mirror", &|b| b[0..4].copy_from_slice(&2u32.to_le_bytes())),
        "involution",
    );
    check(
        "negative weight",
        tensor("rig.smpl.skin_weights", &|b| {
            set_f32(b, 12, 1.3);
            set_f32(b, 13, -0.3)
        }),
        "weights must be finite and >= 0",
    );
    check(
        "weight sum",
        tensor("rig.smpl.skin_weights", &|b| set_f32(b, 12, 0.5)),
        "sum to",
    );
    check(
        "unsorted",
        tensor("rig.smpl.skin_weights", &|b| {
            set_f32(b, 12, 0.3);
            set_f32(b, 13, 0.7)
        }),
        "sorted descending",
    );
    check(
        "skin joint",
        tensor("rig.smpl.skin_joints", &|b| {
            b[0..2].copy_from_slice(&500u16.to_le_bytes())
        }),
        "joint 500",
    );
    check(
        "nan joint",
        tensor("rig.smpl.joint_template", &|b| set_f32(b, 0, f32::NAN)),
        "joint_template value 0",
    );
    check(
        "wrong dtype",
        rewrite(
            &good,
            &|n, (d, s, b)| {
                if n == "template" {
                    Some((Dtype::I32, s, b))
                } else {
                    Some((d, s, b))
                }
            },
            &|_| {},
        ),
        "tensor 'template' is I32, expected F32",
    );
    check(
        "wrong shape",
        rewrite(
            &good,
            &|n, (d, s, b)| {
                if n == "shape_dirs" {
                    Some((d, vec![s[0] * 3, s[1], 1], b))
                } else {
                    Some((d, s, b))
                }
            },
            &|_| {},
        ),
        "tensor 'shape_dirs' has shape",
    );
    check(
        "missing tensor",
        rewrite(
            &good,
            &|n, (d, s, b)| (n != "rig.rigid.skin_weights").then_some((d, s, b)),
            &|_| {},
        ),
        "'rig.rigid.skin_weights' is missing",
    );
    check(
        "format",
        meta(&|j| j["format"] = "densebody-body/0".into()),
        "format is",
    );
    check("frame", meta(&|j| j["frame"] = "z-up".into()), "frame is");
    check(
        "fit rig",
        meta(&|j| j["fit_rig"] = "nope".into()),
        "fit_rig names rig 'nope'",
    );
    check(
        "two roots",
        meta(&|j| j["rigs"][0]["parents"][5] = (-1).into()),
        "second root",
    );
    check(
        "child before parent",
        meta(&|j| j["rigs"][0]["parents"][4] = 7.into()),
        "parents must come before children",
    );
    check(
        "parent range",
        meta(&|j| j["rigs"][0]["parents"][4] = 99.into()),
        "out of range",
    );
    check(
        "parents length",
        meta(&|j| j["rigs"][0]["parents"].as_array_mut().unwrap().truncate(3)),
        "parents",
    );
    check(
        "duplicate joint",
        meta(&|j| j["rigs"][0]["joints"][2] = "pelvis".into()),
        "appears twice",
    );
    check(
        "smpl24 terms",
        meta(&|j| j["smpl24"]["terms"][3] = serde_json::json!([[3, 0.5]])),
        "sum to 0.5",
    );
    check(
        "smpl24 index",
        meta(&|j| j["smpl24"]["terms"][3] = serde_json::json!([[300, 1.0]])),
        "joint 300",
    );
    check(
        "smpl24 count",
        meta(&|j| j["smpl24"]["terms"].as_array_mut().unwrap().truncate(20)),
        "smpl24 terms",
    );
    check(
        "num_shapes",
        meta(&|j| j["num_shapes"] = 7.into()),
        "shape_dirs",
    );
    check(
        "bad json",
        meta(&|j| *j = serde_json::json!({"format": 3})),
        "metadata JSON",
    );
}

#[test]
fn oversized_files_are_refused_before_reading() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("huge.safetensors");
    let f = std::fs::File::create(&p).unwrap();
    f.set_len(densebody_body::asset::MAX_FILE_BYTES + 1)
        .unwrap();
    let e = err_of(load_file(&p));
    assert!(e.contains("huge.safetensors") && e.contains("limit"), "{e}");
    let e = err_of(load_file(&dir.path().join("missing.safetensors")));
    assert!(e.contains("missing.safetensors"), "{e}");
}

#[test]
fn validate_rejects_hand_built_mistakes() {
    let m = model();
    let bad = |f: &dyn Fn(&mut BodyModel), want: &str| {
        let mut b = m.clone();
        f(&mut b);
        let e = b.validate("model").unwrap_err().to_string();
        assert!(e.contains(want), "expected '{want}' in: {e}");
        // An invalid model is never written.
        assert!(to_bytes(&b).is_err());
    };
    bad(&|b| b.rigs.clear(), "no rigs");
    bad(&|b| b.fit_rig = 9, "fit_rig");
    bad(&|b| b.rigs[1].name = "smpl".into(), "appears twice");
    bad(
        &|b| b.smpl24.names[0] = "hips".into(),
        "24 SMPL joint names",
    );
    bad(
        &|b| b.shape_dirs.pop().map(drop).unwrap_or(()),
        "shape_dirs has",
    );
    bad(
        &|b| b.uv.as_mut().unwrap().face_island[0] = 999,
        "UV island 999",
    );
    bad(&|b| b.part_names.clear(), "no part names");
    bad(&|b| b.rigs[0].skin.influences = 0, "0 skin influences");
    // Vertex 6 has weights 0.7 (joint 1) and 0.3 (joint 0): make both slots joint 1.
    bad(
        &|b| b.rigs[0].skin.joints[6 * 2 + 1] = 1,
        "lists joint 1 twice",
    );
}
