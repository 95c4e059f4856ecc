//! `densebody fit`: bad meshes fail with exit code 3 and an error naming the file;
//! the .npz output holds SMPL-style parameters that re-pose to the fitted mesh.

use std::process::Command;

fn run(args: &[&str]) -> (i32, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_densebody"))
        .args(args)
        .output()
        .expect("runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn bad_meshes_fail_with_exit_code_3() {
    let dir = std::env::temp_dir().join(format!("densebody_fit_cli_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cases = [
        ("empty.obj", "", "not an OBJ"),
        ("nofaces.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\n", "no faces"),
        (
            "nan.obj",
            "v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n",
            "non-finite",
        ),
        (
            "index.obj",
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n",
            "outside",
        ),
        ("text.obj", "hello world\n", "not an OBJ"),
        ("garbage.obj", "v 1 x 2\n", "bad vertex"),
    ];
    for (name, text, msg) in cases {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        let out = dir.join("out.json");
        let (code, err) = run(&["fit", p.to_str().unwrap(), "-o", out.to_str().unwrap()]);
        assert_eq!(code, 3, "{name}: {err}");
        assert!(err.contains(name) && err.contains(msg), "{name}: {err}");
        assert!(!out.exists());
    }
    let (code, err) = run(&[
        "fit",
        dir.join("missing.obj").to_str().unwrap(),
        "-o",
        "x.json",
    ]);
    assert_eq!(code, 3, "{err}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn oversized_obj_is_refused_before_reading() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("huge.obj");
    // Sparse: no disk space used, but the size is over the limit.
    let f = std::fs::File::create(&p).unwrap();
    f.set_len(densebody_body::asset::MAX_FILE_BYTES + 1)
        .unwrap();
    drop(f);
    let out = dir.path().join("out.npz");
    let (code, err) = run(&["fit", p.to_str().unwrap(), "-o", out.to_str().unwrap()]);
    assert_eq!(code, 3, "{err}");
    assert!(
        err.contains("huge.obj") && err.contains("too large"),
        "{err}"
    );
    assert!(!out.exists());
}

fn read_f32(
    npz: &mut npyz::npz::NpzArchive<std::io::BufReader<std::fs::File>>,
    name: &str,
) -> (Vec<u64>, Vec<f32>) {
    let arr = npz
        .by_name(name)
        .unwrap()
        .unwrap_or_else(|| panic!("{name} missing"));
    assert_eq!(arr.dtype().descr(), "'<f4'", "{name}");
    let shape = arr.shape().to_vec();
    (shape, arr.into_vec::<f32>().unwrap())
}

/// `fit MESH -o OUT.npz`: the SMPL-style arrays are there with their shapes and
/// dtypes, and posing the model with them gives back the fitted (and the true) mesh.
#[test]
fn npz_output_re_poses_to_the_fitted_mesh() {
    use densebody_fit::synthetic::{synthetic_humanoid, SyntheticSpec};
    use densebody_fit::testing::{make_case, CaseSpec};
    let dir = tempfile::tempdir().unwrap();
    let model = synthetic_humanoid(&SyntheticSpec::default());
    let body = dir.path().join("synthetic.safetensors");
    densebody_body::asset::save_file(&model, &body).unwrap();
    let spec = CaseSpec {
        pose_sigma: 0.15,
        beta_sigma: 0.7,
        ..Default::default()
    };
    let case = make_case(&model, &spec, 2).unwrap();
    let mut pose = case.pose.clone();
    pose.rotations[0] = [0.05, 0.7, 0.0];
    let truth: Vec<[f32; 3]> = model
        .pose(model.fit_rig, &case.beta, &pose)
        .unwrap()
        .vertices
        .iter()
        .map(|p| [p[0] + 0.2, p[1] + 1.0, p[2] - 0.5])
        .collect();
    let mut obj = String::new();
    for p in &truth {
        obj += &format!("v {} {} {}\n", p[0], p[1], p[2]);
    }
    for f in &model.faces {
        obj += &format!("f {} {} {}\n", f[0] + 1, f[1] + 1, f[2] + 1);
    }
    let mesh = dir.path().join("posed.obj");
    std::fs::write(&mesh, obj).unwrap();
    let out = dir.path().join("fit.npz");
    let (code, err) = run(&[
        "fit",
        mesh.to_str().unwrap(),
        "--body",
        body.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    let mut npz = npyz::npz::NpzArchive::open(&out).unwrap();
    let (s, betas) = read_f32(&mut npz, "betas");
    assert_eq!(s, [model.num_shapes as u64]);
    let (s, orient) = read_f32(&mut npz, "global_orient");
    assert_eq!(s, [3]);
    let (s, body_pose) = read_f32(&mut npz, "body_pose");
    assert_eq!(s, [69], "the synthetic rig is SMPL's 24 joints");
    let (s, transl) = read_f32(&mut npz, "transl");
    assert_eq!(s, [3]);
    let (s, scale) = read_f32(&mut npz, "scale");
    assert_eq!(s, [1]);
    let (s, residual) = read_f32(&mut npz, "residual_mm");
    assert_eq!(s, [1]);
    assert!(residual[0] < 1.0, "{residual:?}");
    let (s, _) = read_f32(&mut npz, "joints");
    assert_eq!(s, [24, 3]);
    let (s, verts) = read_f32(&mut npz, "vertices");
    assert_eq!(s, [truth.len() as u64, 3]);
    let names = npz
        .by_name("joint_names")
        .unwrap()
        .unwrap()
        .into_vec::<String>()
        .unwrap();
    assert_eq!(names.len(), 24);
    assert_eq!(names[0], model.smpl24.names[0]);
    // Re-pose with the written parameters only.
    let mut rotations = vec![[orient[0], orient[1], orient[2]]];
    rotations.extend(body_pose.chunks(3).map(|c| [c[0], c[1], c[2]]));
    let posed = model
        .pose(
            model.fit_rig,
            &betas,
            &densebody_body::Pose {
                rotations,
                translation: [0.0; 3],
            },
        )
        .unwrap();
    let mut worst_fit = 0.0f32;
    let mut mean_truth = 0.0f32;
    for (i, p) in posed.vertices.iter().enumerate() {
        let q: [f32; 3] = [0, 1, 2].map(|a| scale[0] * p[a] + transl[a]);
        let d = |r: &[f32]| (0..3).map(|a| (q[a] - r[a]).powi(2)).sum::<f32>().sqrt() * 1000.0;
        worst_fit = worst_fit.max(d(&verts[3 * i..3 * i + 3]));
        mean_truth += d(&truth[i]) / truth.len() as f32;
    }
    assert!(worst_fit < 1.0, "re-posed vs fitted: {worst_fit} mm");
    assert!(mean_truth < 2.0, "re-posed vs true mesh: {mean_truth} mm");
}
