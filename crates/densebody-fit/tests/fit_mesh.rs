//! fit_mesh: models fitted to meshes they produced, re-meshed so that the fit cannot
//! lean on shared topology or vertex order.

use densebody_body::{BodyModel, Pose};
use densebody_fit::synthetic::{synthetic_humanoid, SyntheticSpec};
use densebody_fit::testing::{make_case, CaseSpec};
use densebody_fit::{fit_mesh, validate_mesh, FitResult, MeshFitOptions};
use std::collections::HashMap;

/// Vertices and triangles.
type Mesh = (Vec<[f32; 3]>, Vec<[u32; 3]>);

/// Flat midpoint subdivision (each triangle into four; the surface is unchanged,
/// the vertices and faces are not the model's), then a deterministic shuffle of
/// the vertex order.
fn remesh(v: &[[f32; 3]], f: &[[u32; 3]]) -> Mesh {
    let mut verts = v.to_vec();
    let mut mid: HashMap<(u32, u32), u32> = HashMap::new();
    let mut faces = Vec::with_capacity(f.len() * 4);
    for t in f {
        let mut m = [0u32; 3];
        for e in 0..3 {
            let (a, b) = (t[e], t[(e + 1) % 3]);
            let key = (a.min(b), a.max(b));
            m[e] = *mid.entry(key).or_insert_with(|| {
                let (p, q) = (v[a as usize], v[b as usize]);
                verts.push([0, 1, 2].map(|i| 0.5 * (p[i] + q[i])));
                verts.len() as u32 - 1
            });
        }
        faces.push([t[0], m[0], m[2]]);
        faces.push([m[0], t[1], m[1]]);
        faces.push([m[2], m[1], t[2]]);
        faces.push([m[0], m[1], m[2]]);
    }
    // Permutation i -> (i * a) mod n with a coprime to n.
    let n = verts.len() as u64;
    let mut a = 7919u64 % n;
    while gcd(a, n) != 1 {
        a += 1;
    }
    let perm: Vec<u32> = (0..n).map(|i| (i * a % n) as u32).collect();
    let mut shuffled = vec![[0.0f32; 3]; verts.len()];
    for (i, p) in verts.iter().enumerate() {
        shuffled[perm[i] as usize] = *p;
    }
    let faces = faces.iter().map(|t| t.map(|i| perm[i as usize])).collect();
    (shuffled, faces)
}

fn gcd(a: u64, b: u64) -> u64 {
    if b == 0 {
        a
    } else {
        gcd(b, a % b)
    }
}

/// Mean distance between the fitted and the true model vertices, millimetres of
/// the model (input units divided by `units_per_m`).
fn mean_error_mm(fit: &FitResult, truth: &[[f32; 3]], units_per_m: f32) -> f32 {
    fit.vertices_input
        .iter()
        .zip(truth)
        .map(|(p, q)| (0..3).map(|a| (p[a] - q[a]).powi(2)).sum::<f32>().sqrt())
        .sum::<f32>()
        / truth.len() as f32
        / units_per_m
        * 1000.0
}

/// Poses `m` with the case's shape and limb pose, an upright root with `yaw`
/// (plus a little tilt), and places it at an offset in `units_per_m` units.
fn upright_mesh(
    m: &BodyModel,
    spec: &CaseSpec,
    seed: u64,
    yaw: f32,
    units_per_m: f32,
) -> (Vec<[f32; 3]>, Mesh) {
    let case = make_case(m, spec, seed).unwrap();
    let mut pose: Pose = case.pose.clone();
    let r = nalgebra::Rotation3::from_euler_angles(0.1, yaw, -0.05).scaled_axis();
    pose.rotations[0] = [r.x, r.y, r.z];
    let posed = m.pose(m.fit_rig, &case.beta, &pose).unwrap();
    let truth: Vec<[f32; 3]> = posed
        .vertices
        .iter()
        .map(|q| [q[0] + 0.1, q[1] + 0.3, q[2] - 0.2].map(|x| x * units_per_m))
        .collect();
    (truth.clone(), remesh(&truth, &m.faces))
}

#[test]
fn recovers_meshes_of_a_synthetic_smpl_model() {
    let m = synthetic_humanoid(&SyntheticSpec::default());
    let spec = CaseSpec {
        pose_sigma: 0.15,
        beta_sigma: 0.7,
        ..Default::default()
    };
    // Yaws all round the circle (the fit searches the orientation about +Y), metres
    // and millimetres.
    for seed in 0..6u64 {
        let yaw = 1.3 * seed as f32 - 0.2;
        let units = if seed % 2 == 0 { 1.0 } else { 1000.0 };
        let (truth, (v, f)) = upright_mesh(&m, &spec, seed, yaw, units);
        let fit = fit_mesh(&m, &v, &f, &MeshFitOptions::default()).unwrap();
        let err = mean_error_mm(&fit, &truth, units);
        println!(
            "seed {seed} yaw {yaw:.1} units/m {units}: mean vertex error {err:.3} mm, \
             residual {:.3} mm",
            fit.residual_mm
        );
        assert!(err <= 2.0, "seed {seed}: {err} mm");
        assert!(fit.residual_mm <= 1.0, "seed {seed}: {}", fit.residual_mm);
        assert!(
            (fit.scale / units - 1.0).abs() < 0.01,
            "scale {}",
            fit.scale
        );
    }
}

#[test]
fn recovers_a_posed_mesh_of_the_embedded_model() {
    let m = densebody_body::default_model().expect("embedded model loads");
    let spec = CaseSpec {
        pose_sigma: 0.15,
        beta_sigma: 0.7,
        ..Default::default()
    };
    // Facing away from +Z (yaw 2.5 rad): the half-turn hypothesis has to win.
    let (seed, yaw) = (3u64, 2.5f32);
    let (truth, (v, f)) = upright_mesh(&m, &spec, seed, yaw, 1.0);
    let t = std::time::Instant::now();
    let fit = fit_mesh(&m, &v, &f, &MeshFitOptions::default()).unwrap();
    let err = mean_error_mm(&fit, &truth, 1.0);
    println!(
        "embedded seed {seed} yaw {yaw}: mean vertex error {err:.3} mm, residual {:.3} mm \
         ({} target vertices, {:.1} s)",
        fit.residual_mm,
        v.len(),
        t.elapsed().as_secs_f64()
    );
    assert!(err <= 2.0, "seed {seed}: {err} mm");
    assert!(fit.residual_mm <= 1.0, "{}", fit.residual_mm);
}

#[test]
fn bad_meshes_are_rejected() {
    let v = vec![[0.0f32, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
    assert!(validate_mesh(&v, &[])
        .unwrap_err()
        .to_string()
        .contains("no faces"));
    assert!(validate_mesh(&[], &[[0, 1, 2]])
        .unwrap_err()
        .to_string()
        .contains("no vertices"));
    assert!(validate_mesh(&v, &[[0, 1, 3]])
        .unwrap_err()
        .to_string()
        .contains("outside"));
    let mut nan = v.clone();
    nan[1][2] = f32::NAN;
    assert!(validate_mesh(&nan, &[[0, 1, 2]])
        .unwrap_err()
        .to_string()
        .contains("non-finite"));
    assert!(validate_mesh(&v, &[[0, 0, 0]])
        .unwrap_err()
        .to_string()
        .contains("zero surface"));
    assert!(validate_mesh(&v, &[[0, 1, 2]]).is_ok());
}
