//! SMPL-family loaders on synthetic SMPL-format files (.npz, .pkl in four pickle
//! flavours), checked against a straightforward SMPL reference implementation.

mod common;

use common::synth::{self, reference_smpl, smpl_arrays, Rng, NF, NJ, NV};
use common::{npy_header, smpl_entries, smpl_pickle, write_npz, write_npz_raw, Flavour};
use densebody_body::pickle::NdArray;
use densebody_body::smpl::{load_smpl, SmplArrays, SmplOptions};
use densebody_body::{BodyModel, Pose, SMPL24_NAMES};
use std::path::{Path, PathBuf};

fn npz_file(dir: &Path, name: &str, a: &SmplArrays) -> PathBuf {
    let p = dir.join(name);
    write_npz(&p, &smpl_entries(a));
    p
}

/// The error text of a result that must be an error (without printing a whole model).
fn err_of(r: Result<BodyModel, densebody_body::BodyError>) -> String {
    match r {
        Ok(m) => panic!("expected an error, got model '{}'", m.name),
        Err(e) => e.to_string(),
    }
}

fn load(p: &Path) -> Result<BodyModel, String> {
    load_smpl(p, &SmplOptions::default()).map_err(|e| e.to_string())
}

fn load_err(p: &Path) -> String {
    match load(p) {
        Ok(_) => panic!("{} loaded but should have been refused", p.display()),
        Err(e) => {
            assert!(
                e.contains(&p.display().to_string()),
                "error does not name the file: {e}"
            );
            e
        }
    }
}

/// Random plausible pose parameters.
fn random_params(seed: u64, k: usize) -> (Vec<f64>, Vec<[f64; 3]>, [f64; 3]) {
    let mut r = Rng(seed);
    let beta = (0..k).map(|_| 2.0 * r.next()).collect();
    let theta = (0..NJ)
        .map(|_| [0.6 * r.next(), 0.6 * r.next(), 0.6 * r.next()])
        .collect();
    (
        beta,
        theta,
        [0.3 * r.next(), 0.2 * r.next(), -0.5 * r.next()],
    )
}

fn assert_poses_like_reference(m: &BodyModel, a: &SmplArrays, seed: u64, k: usize) {
    let (beta, theta, trans) = random_params(seed, k);
    let (rv, rj) = reference_smpl(a, &beta, &theta, trans);
    let pose = Pose {
        rotations: theta.iter().map(|t| t.map(|x| x as f32)).collect(),
        translation: trans.map(|x| x as f32),
    };
    let beta32: Vec<f32> = beta.iter().map(|&b| b as f32).collect();
    let posed = m.pose(0, &beta32, &pose).unwrap();
    let mut worst = 0f64;
    for (p, r) in posed.vertices.iter().zip(&rv) {
        for c in 0..3 {
            worst = worst.max((p[c] as f64 - r[c]).abs());
        }
    }
    for (p, r) in posed.joints.iter().zip(&rj) {
        for c in 0..3 {
            worst = worst.max((p[c] as f64 - r[c]).abs());
        }
    }
    assert!(
        worst < 1e-5,
        "posed vertices/joints differ from the SMPL reference by {worst} m"
    );
}

#[test]
fn npz_loads_with_smpl_rig_and_poses_like_reference() {
    let dir = tempfile::tempdir().unwrap();
    let a = smpl_arrays(10);
    let p = npz_file(dir.path(), "model.npz", &a);
    let m = load(&p).unwrap();
    assert_eq!(
        (m.num_vertices(), m.faces.len(), m.num_shapes),
        (NV, NF, 10)
    );
    assert_eq!(m.rigs.len(), 1);
    let r = &m.rigs[0];
    assert_eq!(r.name, "smpl");
    assert_eq!(r.joint_names, SMPL24_NAMES.to_vec());
    let want_parents: Vec<Option<usize>> = synth::PARENTS
        .iter()
        .map(|&p| usize::try_from(p).ok())
        .collect();
    assert_eq!(r.parents, want_parents);
    assert_eq!(m.smpl24.names, SMPL24_NAMES.to_vec());
    assert!(m.pose_dirs.is_some());
    // J(0) is the regressor applied to the template: here exactly the joint positions.
    for (j, want) in r.joint_template.iter().zip(synth::joints()) {
        for c in 0..3 {
            assert!((j[c] as f64 - want[c]).abs() < 1e-6);
        }
    }
    for seed in [1, 2, 3] {
        assert_poses_like_reference(&m, &a, seed, 10);
    }
    // Pose with zero rotations and zero beta gives the template.
    let rest = m.pose(0, &[], &Pose::rest(NJ)).unwrap();
    for (p, t) in rest.vertices.iter().zip(&m.template) {
        for c in 0..3 {
            assert!((p[c] - t[c]).abs() < 1e-6);
        }
    }
}

#[test]
fn tails_and_parts_follow_the_skeleton() {
    let dir = tempfile::tempdir().unwrap();
    let a = smpl_arrays(4);
    let m = load(&npz_file(dir.path(), "m.npz", &a)).unwrap();
    let r = &m.rigs[0];
    // Pelvis tail is spine1 (the child on the mid-plane); left elbow's tail is the wrist.
    assert_eq!(r.tail_template[0], r.joint_template[3]);
    assert_eq!(r.tail_template[18], r.joint_template[20]);
    // Leaf (head) tail extends the neck->head bone; it moves with shape like the joints.
    let beta = [1.0, -0.5, 0.3, 2.0];
    let j = m.rest_joints(0, &beta).unwrap();
    let t = m.rest_tails(0, &beta).unwrap();
    for c in 0..3 {
        let want = j[15][c] + 0.5 * (j[15][c] - j[12][c]);
        assert!((t[15][c] - want).abs() < 1e-6);
    }
    // Part label = argmax weight joint: vertex 6 * j belongs to joint j.
    for jj in 0..NJ {
        assert_eq!(m.vertex_part[jj * 6] as usize, jj);
    }
    // The synthetic body is mirror-symmetric, so a mirror table is found.
    let mir = m.mirror.as_ref().expect("mirror table");
    for (v, &w) in mir.iter().enumerate() {
        let (p, q) = (m.template[v], m.template[w as usize]);
        assert!(
            (p[0] + q[0]).abs() < 1e-6 && (p[1] - q[1]).abs() < 1e-6 && (p[2] - q[2]).abs() < 1e-6
        );
        assert_eq!(mir[w as usize] as usize, v);
    }
}

#[test]
fn three_hundred_betas_truncate_on_request() {
    let dir = tempfile::tempdir().unwrap();
    let a = smpl_arrays(300);
    let p = npz_file(dir.path(), "m300.npz", &a);
    assert_eq!(load(&p).unwrap().num_shapes, 300);
    let opts = SmplOptions {
        num_betas: Some(10),
        ..Default::default()
    };
    let m = load_smpl(&p, &opts).unwrap();
    assert_eq!(m.num_shapes, 10);
    assert_eq!(m.shape_dirs.len(), 10 * NV * 3);
    assert_poses_like_reference(&m, &a, 9, 10);
    let too_many = SmplOptions {
        num_betas: Some(301),
        ..Default::default()
    };
    let e = err_of(load_smpl(&p, &too_many));
    assert!(e.contains("301") && e.contains("300"), "{e}");
}

#[test]
fn pickles_of_every_flavour_load_like_the_npz() {
    let dir = tempfile::tempdir().unwrap();
    let a = smpl_arrays(10);
    let from_npz = load(&npz_file(dir.path(), "m.npz", &a)).unwrap();
    for fl in [
        Flavour::Py2,
        Flavour::Py3Proto2,
        Flavour::Py3Proto3,
        Flavour::Py3Proto4,
    ] {
        let p = dir.path().join(format!("m_{fl:?}.pkl"));
        std::fs::write(&p, smpl_pickle(&a, fl)).unwrap();
        let m = load(&p).unwrap_or_else(|e| panic!("{fl:?}: {e}"));
        assert_eq!(m.template, from_npz.template, "{fl:?}");
        assert_eq!(m.faces, from_npz.faces, "{fl:?}");
        assert_eq!(m.shape_dirs, from_npz.shape_dirs, "{fl:?}");
        assert_eq!(
            m.rigs[0].joint_template, from_npz.rigs[0].joint_template,
            "{fl:?}"
        );
        assert_eq!(m.rigs[0].parents, from_npz.rigs[0].parents, "{fl:?}");
        assert_eq!(
            m.rigs[0].skin.weights, from_npz.rigs[0].skin.weights,
            "{fl:?}"
        );
        assert_poses_like_reference(&m, &a, 5, 10);
    }
}

#[test]
fn model_without_posedirs_loads() {
    let dir = tempfile::tempdir().unwrap();
    let mut a = smpl_arrays(3);
    a.posedirs = None;
    let m = load(&npz_file(dir.path(), "m.npz", &a)).unwrap();
    assert!(m.pose_dirs.is_none());
    assert_poses_like_reference(&m, &a, 4, 3);
}

/// A pickle whose only content is a call of `module.name(arg)`.
fn call_pickle(proto: u8, module: &str, name: &str, arg: &str) -> Vec<u8> {
    let mut b = vec![0x80, proto];
    if proto >= 4 {
        for s in [module, name] {
            b.extend([0x8c, s.len() as u8]);
            b.extend(s.as_bytes());
        }
        b.push(0x93);
    } else {
        b.push(b'c');
        b.extend(format!("{module}\n{name}\n").as_bytes());
    }
    b.push(b'X');
    b.extend((arg.len() as u32).to_le_bytes());
    b.extend(arg.as_bytes());
    b.extend([0x85, b'R', b'.']);
    b
}

#[test]
fn malicious_pickles_are_refused_and_never_run() {
    let dir = tempfile::tempdir().unwrap();
    let marker = dir.path().join("pwned");
    let cmd = format!("touch {}", marker.display());
    let cases = [
        (2, "os", "system", cmd.clone()),
        (2, "posix", "system", cmd.clone()),
        (3, "subprocess", "call", cmd.clone()),
        (
            4,
            "builtins",
            "eval",
            format!("__import__('os').system('{cmd}')"),
        ),
        (
            2,
            "__builtin__",
            "exec",
            format!("import os; os.system('{cmd}')"),
        ),
    ];
    for (proto, module, name, arg) in cases {
        let p = dir.path().join(format!("evil_{module}_{name}.pkl"));
        std::fs::write(&p, call_pickle(proto, module, name, &arg)).unwrap();
        let e = load_err(&p);
        assert!(
            e.contains(&format!("{module}.{name}")),
            "error does not name the callable: {e}"
        );
        assert!(e.contains("refus"), "{e}");
    }
    // A malicious call hidden inside an otherwise valid SMPL dict.
    let a = smpl_arrays(2);
    let mut good = smpl_pickle(&a, Flavour::Py2);
    good.pop(); // STOP
    good.pop(); // SETITEMS
    let mut evil = good;
    evil.extend(b"U\x04evil");
    evil.extend(&call_pickle(2, "os", "system", &cmd)[2..]);
    evil.pop(); // its STOP
    evil.extend(b"u.");
    let p = dir.path().join("evil_inside.pkl");
    std::fs::write(&p, evil).unwrap();
    assert!(load_err(&p).contains("os.system"));
    assert!(!marker.exists(), "a pickle managed to run code");
}

#[test]
fn pickle_failure_paths_have_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let a = smpl_arrays(2);
    let full = smpl_pickle(&a, Flavour::Py2);
    // Every truncation is refused (no panic, an error naming the file).
    let p = dir.path().join("trunc.pkl");
    for cut in (0..full.len()).step_by(997).chain([full.len() - 1]) {
        std::fs::write(&p, &full[..cut]).unwrap();
        load_err(&p);
    }
    // NaN in the template.
    let mut b = a.clone();
    b.v_template.data[17] = f64::NAN;
    let p = dir.path().join("nan.pkl");
    std::fs::write(&p, smpl_pickle(&b, Flavour::Py3Proto3)).unwrap();
    let e = load_err(&p);
    assert!(e.contains("v_template") && e.contains("not finite"), "{e}");
    // Wrong shape: weights V x 23.
    let mut b = a.clone();
    b.weights = NdArray {
        shape: vec![NV, 23],
        data: vec![1.0 / 23.0; NV * 23],
    };
    let p = dir.path().join("shape.pkl");
    std::fs::write(&p, smpl_pickle(&b, Flavour::Py3Proto4)).unwrap();
    let e = load_err(&p);
    assert!(e.contains("weights") && e.contains("[144, 23]"), "{e}");
    // Not a pickle at all.
    let p = dir.path().join("text.pkl");
    std::fs::write(&p, b"hello world").unwrap();
    load_err(&p);
    // A dict missing an entry lists what it has.
    let mut pk = common::Pkl::new(Flavour::Py3Proto3);
    pk.op(b'}')
        .op(b'(')
        .text("v_template")
        .ndarray(&a.v_template, false)
        .op(b'u');
    let p = dir.path().join("missing.pkl");
    std::fs::write(&p, pk.finish()).unwrap();
    let e = load_err(&p);
    assert!(
        e.contains("'shapedirs' is missing") && e.contains("v_template"),
        "{e}"
    );
    // A sparse matrix claiming a huge dense size (a "sparse bomb") is refused.
    let mut pk = common::Pkl::new(Flavour::Py2);
    pk.op(b'}').op(b'(').text("J_regressor");
    pk.global("copy_reg", "_reconstructor")
        .op(b'(')
        .global("scipy.sparse.csc", "csc_matrix");
    pk.global("__builtin__", "object")
        .op(b'N')
        .op(b't')
        .op(b'R');
    pk.op(b'}')
        .op(b'(')
        .text("_shape")
        .int(1 << 20)
        .int(1 << 20)
        .op(0x86);
    let one = |x: f64| NdArray {
        shape: vec![1],
        data: vec![x],
    };
    pk.text("indices")
        .ndarray(&one(0.0), true)
        .text("indptr")
        .ndarray(
            &NdArray {
                shape: vec![2],
                data: vec![0.0, 1.0],
            },
            true,
        );
    pk.text("data")
        .ndarray(&one(1.0), false)
        .op(b'u')
        .op(b'b')
        .op(b'u');
    let decoded = densebody_body::pickle::parse(&pk.finish(), "bomb.pkl").unwrap();
    let e = decoded
        .array(decoded.get(&decoded.root, "J_regressor").unwrap())
        .unwrap_err();
    assert!(e.contains("too large"), "{e}");
    // An object array (dtype 'O', rawdata a list) is refused.
    let mut pk = common::Pkl::new(Flavour::Py3Proto3);
    pk.op(b'}').op(b'(').text("v_template");
    pk.global("numpy.core.multiarray", "_reconstruct")
        .global("numpy", "ndarray")
        .int(0)
        .op(0x85)
        .bytes(b"b")
        .op(0x87)
        .op(b'R');
    pk.op(b'(')
        .int(1)
        .int(2)
        .op(0x85)
        .global("numpy", "dtype")
        .text("O8")
        .op(0x89)
        .op(0x88)
        .op(0x87)
        .op(b'R');
    pk.op(b'(')
        .int(3)
        .text("|")
        .op(b'N')
        .op(b'N')
        .op(b'N')
        .int(-1)
        .int(-1)
        .int(63)
        .op(b't')
        .op(b'b');
    pk.op(0x89)
        .op(b']')
        .op(b'(')
        .op(b'N')
        .op(b'N')
        .op(b'e')
        .op(b't')
        .op(b'b')
        .op(b'u');
    let p = dir.path().join("object.pkl");
    std::fs::write(&p, pk.finish()).unwrap();
    let e = load_err(&p);
    assert!(e.contains("object"), "{e}");
}

#[test]
fn npz_failure_paths_have_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let a = smpl_arrays(2);
    let good = npz_file(dir.path(), "good.npz", &a);
    let bytes = std::fs::read(&good).unwrap();
    // Truncated archive.
    let p = dir.path().join("trunc.npz");
    for cut in [0, 10, bytes.len() / 2, bytes.len() - 10] {
        std::fs::write(&p, &bytes[..cut]).unwrap();
        load_err(&p);
    }
    let with = |name: &str, f: &dyn Fn(&mut SmplArrays)| -> String {
        let mut b = a.clone();
        f(&mut b);
        let p = dir.path().join(name);
        write_npz(&p, &smpl_entries(&b));
        load_err(&p)
    };
    let e = with("shape.npz", &|b| {
        b.v_template = NdArray {
            shape: vec![NV * 3 / 2, 2],
            data: b.v_template.data.clone(),
        }
    });
    assert!(e.contains("v_template") && e.contains("shape"), "{e}");
    let e = with("nan.npz", &|b| b.shapedirs.data[5] = f64::NAN);
    assert!(e.contains("shapedirs") && e.contains("not finite"), "{e}");
    let e = with("inf.npz", &|b| b.j_regressor.data[0] = f64::INFINITY);
    assert!(e.contains("J_regressor") && e.contains("not finite"), "{e}");
    let e = with("negw.npz", &|b| {
        b.weights.data[0] = 1.5;
        b.weights.data[1] = -0.5;
    });
    assert!(e.contains("negative"), "{e}");
    let e = with("sumw.npz", &|b| b.weights.data[0] = 0.5);
    assert!(e.contains("sum"), "{e}");
    let e = with("face.npz", &|b| b.f.data[7] = NV as f64);
    assert!(e.contains("face 2"), "{e}");
    let e = with("tree.npz", &|b| b.kintree_table.data[4] = 6.0);
    assert!(e.contains("kintree_table") && e.contains("joint 4"), "{e}");
    let e = with("joints.npz", &|b| {
        b.kintree_table = NdArray {
            shape: vec![2, 23],
            data: (0..46).map(|i| (i % 23) as f64).collect(),
        }
    });
    assert!(e.contains("24"), "{e}");
    // Missing array.
    let p = dir.path().join("missing.npz");
    let mut entries = smpl_entries(&a);
    entries.retain(|e| e.0 != "weights");
    write_npz(&p, &entries);
    assert!(load_err(&p).contains("'weights' is missing"));
    // An object array in a required key.
    let mut obj = npy_header("|O", &[NV, 3, 2]);
    obj.extend(b"\x80\x02N.");
    let mut entries = smpl_entries(&a);
    entries.retain(|e| e.0 != "shapedirs");
    let p = dir.path().join("object.npz");
    write_npz_raw(&p, &entries, &[("shapedirs", obj)]);
    let e = load_err(&p);
    assert!(e.contains("shapedirs") && e.contains("object"), "{e}");
    // An entry whose data is shorter than its header says.
    let mut short = npy_header("<f8", &[NV, 3]);
    short.extend(vec![0u8; 100]);
    let mut entries = smpl_entries(&a);
    entries.retain(|e| e.0 != "v_template");
    let p = dir.path().join("short.npz");
    write_npz_raw(&p, &entries, &[("v_template", short)]);
    let e = load_err(&p);
    assert!(e.contains("v_template"), "{e}");
    // Unsupported dtype (complex).
    let mut cplx = npy_header("<c16", &[NV, 3]);
    cplx.extend(vec![0u8; NV * 3 * 16]);
    let p = dir.path().join("complex.npz");
    write_npz_raw(&p, &entries, &[("v_template", cplx)]);
    assert!(load_err(&p).contains("dtype"));
    // Missing file.
    load_err(&dir.path().join("nope.npz"));
}

#[test]
fn smpl_uv_obj_gives_per_corner_uvs() {
    let dir = tempfile::tempdir().unwrap();
    let a = smpl_arrays(2);
    let p = npz_file(dir.path(), "m.npz", &a);
    let obj = dir.path().join("smpl_uv.obj");
    std::fs::write(&obj, synth::uv_obj_text(&a)).unwrap();
    let m = load_smpl(
        &p,
        &SmplOptions {
            uv_obj: Some(obj.clone()),
            num_betas: None,
        },
    )
    .unwrap();
    let uv = m.uv.as_ref().unwrap();
    assert_eq!(uv.face_uvs.len(), NF);
    assert_eq!(uv.coords.len(), NV);
    assert_eq!(uv.num_islands, NJ);
    assert!(uv.id.starts_with("smpl-uv-"));
    assert!(uv.coords.iter().flatten().all(|x| (0.0..=1.0).contains(x)));
    // Corner k of face f has the UV written for that face's vertex.
    let text = synth::uv_obj_text(&a);
    let vts: Vec<[f32; 2]> = text
        .lines()
        .filter_map(|l| l.strip_prefix("vt "))
        .map(|l| {
            let v: Vec<f32> = l.split(' ').map(|x| x.parse().unwrap()).collect();
            [v[0], v[1]]
        })
        .collect();
    for (f, t) in m.faces.iter().zip(&uv.face_uvs) {
        for c in 0..3 {
            assert_eq!(uv.coords[t[c] as usize], vts[f[c] as usize]);
        }
    }
    // A material library reference (not shipped with the .obj) does not matter.
    let with_mtl = dir.path().join("with_mtl.obj");
    std::fs::write(
        &with_mtl,
        format!(
            "mtllib smpl_uv.mtl\nusemtl skin\n{}",
            synth::uv_obj_text(&a)
        ),
    )
    .unwrap();
    let m2 = load_smpl(
        &p,
        &SmplOptions {
            uv_obj: Some(with_mtl),
            num_betas: None,
        },
    )
    .unwrap();
    assert_eq!(m2.uv.as_ref().unwrap().face_uvs, uv.face_uvs);
    let bad = |name: &str, text: String| -> String {
        let o = dir.path().join(name);
        std::fs::write(&o, text).unwrap();
        let e = err_of(load_smpl(
            &p,
            &SmplOptions {
                uv_obj: Some(o.clone()),
                num_betas: None,
            },
        ));
        assert!(e.contains(&o.display().to_string()), "{e}");
        e
    };
    let good = synth::uv_obj_text(&a);
    assert!(bad("range.obj", good.replacen("vt 0.", "vt 1.5", 1)).contains("outside [0, 1]"));
    let fewer: String = good
        .lines()
        .filter(|l| !l.starts_with("f ") || !l.contains(" 7/7 "))
        .map(|l| format!("{l}\n"))
        .collect();
    assert!(bad("fewer.obj", fewer).contains("faces"));
    // Faces in another order than the model's.
    let mut lines: Vec<&str> = good.lines().collect();
    let first_f = lines.iter().position(|l| l.starts_with("f ")).unwrap();
    lines.swap(first_f, first_f + 9);
    assert!(bad("order.obj", lines.join("\n")).contains("same vertices"));
    let novt: String = good
        .lines()
        .map(|l| match l.strip_prefix("f ") {
            Some(r) => format!(
                "f {}\n",
                r.split(' ')
                    .map(|c| c.split('/').next().unwrap())
                    .collect::<Vec<_>>()
                    .join(" ")
            ),
            None => format!("{l}\n"),
        })
        .collect();
    assert!(bad("novt.obj", novt).contains("without UV"));
    bad("garbage.obj", "f 1/1 2/2 999/999\n".into());
    let missing = dir.path().join("none.obj");
    let e = err_of(load_smpl(
        &p,
        &SmplOptions {
            uv_obj: Some(missing.clone()),
            num_betas: None,
        },
    ));
    assert!(e.contains(&missing.display().to_string()));
}

#[test]
fn load_dispatches_on_extension() {
    let dir = tempfile::tempdir().unwrap();
    let a = smpl_arrays(2);
    let npz = npz_file(dir.path(), "m.npz", &a);
    let m = BodyModel::load(&npz).unwrap();
    let st = dir.path().join("m.safetensors");
    densebody_body::asset::save_file(&m, &st).unwrap();
    assert_eq!(BodyModel::load(&st).unwrap().template, m.template);
    let pkl = dir.path().join("m.pkl");
    std::fs::write(&pkl, smpl_pickle(&a, Flavour::Py2)).unwrap();
    assert_eq!(BodyModel::load(&pkl).unwrap().template, m.template);
    let other = dir.path().join("m.fbx");
    std::fs::write(&other, b"x").unwrap();
    let e = err_of(BodyModel::load(&other));
    assert!(e.contains("m.fbx") && e.contains("unknown"), "{e}");
}
