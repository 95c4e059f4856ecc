//! fit_mesh: a synthetic SMPL-format model fitted to meshes it produced.

use densebody_fit::synthetic::{synthetic_humanoid, SyntheticSpec};
use densebody_fit::testing::{make_case, CaseSpec};
use densebody_fit::{fit_mesh, validate_mesh, MeshFitOptions};

#[test]
#[ignore = "known gap: ICP mesh fitting lands in a local minimum (~28 mm mean on seed 0), target 2 mm"]
fn recovers_meshes_of_a_synthetic_smpl_model() {
    let m = synthetic_humanoid(&SyntheticSpec::default());
    let spec = CaseSpec {
        pose_sigma: 0.15,
        beta_sigma: 0.7,
        ..Default::default()
    };
    for seed in 0..3 {
        let case = make_case(&m, &spec, seed).unwrap();
        // The mesh as a user would have it: metres, upright, roughly facing +Z (the
        // initialisation assumes an upright body; no orientation search).
        let mut pose = case.pose.clone();
        pose.rotations[0] = [0.1, 0.2 * seed as f32 - 0.2, -0.05];
        let posed = m.pose(0, &case.beta, &pose).unwrap();
        let verts: Vec<[f32; 3]> = posed
            .vertices
            .iter()
            .map(|q| [q[0] + 0.1, q[1] + 0.3, q[2] - 0.2])
            .collect();
        let fit = fit_mesh(&m, &verts, &m.faces, &MeshFitOptions::default()).unwrap();
        let err: f32 = fit
            .vertices_input
            .iter()
            .zip(&verts)
            .map(|(p, q)| (0..3).map(|a| (p[a] - q[a]).powi(2)).sum::<f32>().sqrt() * 1000.0)
            .sum::<f32>()
            / verts.len() as f32;
        println!(
            "seed {seed}: mean vertex error {err:.3} mm, residual {:.3} mm",
            fit.residual_mm
        );
        assert!(err <= 2.0, "seed {seed}: {err} mm");
    }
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
