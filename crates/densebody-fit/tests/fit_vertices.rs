//! fit_vertices on synthetic models: exactness, robustness, options, failure paths.

use densebody_body::BodyModel;
use densebody_fit::synthetic::{synthetic_humanoid, SyntheticSpec};
use densebody_fit::testing::{case_errors, make_case, CaseSpec};
use densebody_fit::{fit_vertices, FitError, FitOptions, Robust};

fn model(pose_dirs: bool) -> BodyModel {
    synthetic_humanoid(&SyntheticSpec {
        pose_dirs,
        ..Default::default()
    })
}

#[test]
fn noise_free_fits_are_exact() {
    for pd in [false, true] {
        let m = model(pd);
        for seed in 0..6 {
            let case = make_case(&m, &CaseSpec::default(), seed).unwrap();
            let fit = fit_vertices(&m, &case.targets, None, &FitOptions::default()).unwrap();
            let e = case_errors(&case, &fit);
            assert!(e.vertex_max_mm <= 1.0, "pose_dirs={pd} seed={seed}: {e:?}");
            assert!(e.joint_max_mm <= 2.0, "pose_dirs={pd} seed={seed}: {e:?}");
            assert!(fit.residual_mm < 1.0, "{}", fit.residual_mm);
            // Shape is recovered, not just the surface.
            for (b, g) in fit.beta.iter().zip(&case.beta) {
                assert!(
                    (b - g).abs() < 0.05,
                    "beta {:?} vs {:?}",
                    fit.beta,
                    case.beta
                );
            }
            assert!((fit.scale - case.scale).abs() < 1e-3 * case.scale);
        }
    }
}

#[test]
fn noise_and_outliers_stay_within_5mm() {
    let spec = CaseSpec {
        noise_m: 0.01,
        outlier_fraction: 0.05,
        outlier_range_m: (0.1, 0.3),
        ..Default::default()
    };
    for pd in [false, true] {
        let m = model(pd);
        for seed in 0..4 {
            let case = make_case(&m, &spec, 100 + seed).unwrap();
            let fit = fit_vertices(&m, &case.targets, None, &FitOptions::default()).unwrap();
            let e = case_errors(&case, &fit);
            assert!(e.vertex_mean_mm <= 5.0, "pose_dirs={pd} seed={seed}: {e:?}");
            // The residual reflects the noise (3D norm of sigma = 10 mm noise ~ 15 mm median).
            assert!(
                fit.residual_median_mm > 10.0 && fit.residual_median_mm < 25.0,
                "{}",
                fit.residual_median_mm
            );
        }
    }
}

#[test]
fn least_squares_is_hurt_by_outliers_robust_is_not() {
    // Checks that the robust loss does work: plain least squares is visibly worse.
    let m = model(false);
    let spec = CaseSpec {
        noise_m: 0.0,
        outlier_fraction: 0.1,
        outlier_range_m: (0.2, 0.3),
        ..Default::default()
    };
    let case = make_case(&m, &spec, 7).unwrap();
    let robust = case_errors(
        &case,
        &fit_vertices(&m, &case.targets, None, &FitOptions::default()).unwrap(),
    );
    let ls_opts = FitOptions {
        robust: Robust::None,
        ..Default::default()
    };
    let ls = case_errors(
        &case,
        &fit_vertices(&m, &case.targets, None, &ls_opts).unwrap(),
    );
    assert!(robust.vertex_mean_mm < 1.0, "{robust:?}");
    assert!(
        ls.vertex_mean_mm > 3.0 * robust.vertex_mean_mm,
        "{ls:?} vs {robust:?}"
    );
}

#[test]
fn zero_weights_ignore_missing_targets() {
    let m = model(false);
    let case = make_case(&m, &CaseSpec::default(), 3).unwrap();
    let mut targets = case.targets.clone();
    let mut w = vec![1.0f32; targets.len()];
    for i in (0..targets.len()).step_by(3) {
        targets[i] = [f32::NAN; 3];
        w[i] = 0.0;
    }
    let fit = fit_vertices(&m, &targets, Some(&w), &FitOptions::default()).unwrap();
    let e = case_errors(&case, &fit);
    assert!(e.vertex_max_mm < 1.0, "{e:?}");
}

#[test]
fn known_rotation_puts_orientation_into_the_root() {
    let m = model(false);
    let case = make_case(&m, &CaseSpec::default(), 4).unwrap();
    let r = case.rotation;
    let opts = FitOptions {
        rotation: Some([0, 1, 2].map(|i| [0, 1, 2].map(|j| r[(i, j)]))),
        scale: Some(case.scale),
        ..Default::default()
    };
    let fit = fit_vertices(&m, &case.targets, None, &opts).unwrap();
    assert_eq!(fit.scale, case.scale);
    for a in 0..3 {
        assert!(
            (fit.theta[0][a] - case.pose.rotations[0][a]).abs() < 1e-3,
            "{:?} {:?}",
            fit.theta[0],
            case.pose.rotations[0]
        );
        for b in 0..3 {
            assert_eq!(fit.rotation[a][b], r[(a, b)]);
        }
    }
    // Model-frame output then equals the ground-truth pose in the model frame.
    let gt = m.pose(0, &case.beta, &case.pose).unwrap();
    let root = gt.joints[0];
    let fr = fit.joints_model[0];
    let off = [root[0] - fr[0], root[1] - fr[1], root[2] - fr[2]];
    // The pose's root translation is carried by t: compare after removing it.
    let moved: f32 = fit
        .vertices_model
        .iter()
        .zip(&gt.vertices)
        .map(|(p, q)| {
            (0..3)
                .map(|i| (p[i] + off[i] - q[i]).powi(2))
                .sum::<f32>()
                .sqrt()
        })
        .fold(0.0, f32::max);
    assert!(moved < 1e-3, "{moved}");
}

#[test]
fn fits_are_deterministic() {
    let m = model(true);
    let case = make_case(
        &m,
        &CaseSpec {
            noise_m: 0.005,
            ..Default::default()
        },
        9,
    )
    .unwrap();
    let a = fit_vertices(&m, &case.targets, None, &FitOptions::default()).unwrap();
    let b = fit_vertices(&m, &case.targets, None, &FitOptions::default()).unwrap();
    assert_eq!(a.theta, b.theta);
    assert_eq!(a.beta, b.beta);
    assert_eq!(a.vertices_input, b.vertices_input);
}

#[test]
fn outputs_are_consistent() {
    let m = model(false);
    let case = make_case(&m, &CaseSpec::default(), 11).unwrap();
    let fit = fit_vertices(&m, &case.targets, None, &FitOptions::default()).unwrap();
    assert_eq!(fit.smpl24_model.len(), 24);
    assert_eq!(fit.joints_model.len(), 24);
    assert_eq!(fit.vertices_model.len(), m.num_vertices());
    for (p, q) in fit.vertices_model.iter().zip(&fit.vertices_input) {
        let r = fit.to_input(*p);
        for a in 0..3 {
            assert!((r[a] - q[a]).abs() < 1e-5);
        }
    }
    // Orientation in the input frame matches the truth (R_gt * R_root_gt).
    let g = fit.global_orient_input();
    let gt = nalgebra::Rotation3::from_matrix_unchecked(case.rotation)
        * nalgebra::Rotation3::new(nalgebra::Vector3::from(case.pose.rotations[0]));
    let got = nalgebra::Rotation3::new(nalgebra::Vector3::from(g));
    let ang = (got.inverse() * gt)
        .matrix()
        .iter()
        .zip(nalgebra::Matrix3::<f32>::identity().iter())
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    assert!(ang < 1e-3, "{got} vs {gt}");
}

#[test]
fn bad_inputs_are_rejected() {
    let m = model(false);
    let case = make_case(&m, &CaseSpec::default(), 1).unwrap();
    let o = FitOptions::default();
    let msg = |r: Result<densebody_fit::FitResult, FitError>| {
        r.err().map(|e| e.to_string()).unwrap_or_default()
    };
    assert!(msg(fit_vertices(&m, &case.targets[1..], None, &o)).contains("targets given"));
    let mut nan = case.targets.clone();
    nan[5][1] = f32::NAN;
    assert!(msg(fit_vertices(&m, &nan, None, &o)).contains("target 5 is not finite"));
    let mut w = vec![1.0; case.targets.len()];
    w[2] = -1.0;
    assert!(msg(fit_vertices(&m, &case.targets, Some(&w), &o)).contains("weight 2"));
    let zero = vec![0.0; case.targets.len()];
    assert!(msg(fit_vertices(&m, &case.targets, Some(&zero), &o)).contains("fewer than 4"));
    assert!(msg(fit_vertices(&m, &case.targets, Some(&w[1..]), &o)).contains("weights given"));
    let mirrored: Vec<[f32; 3]> = case.targets.iter().map(|p| [-p[0], p[1], p[2]]).collect();
    // A left-handed input cannot be fitted by a proper similarity: the quality score says so.
    let mf = fit_vertices(&m, &mirrored, None, &o).unwrap();
    assert!(mf.residual_median_mm > 10.0, "{}", mf.residual_median_mm);
    let same = vec![[0.5f32, 0.5, 0.5]; case.targets.len()];
    assert!(msg(fit_vertices(&m, &same, None, &o)).contains("degenerate"));
    let bad_rot = FitOptions {
        rotation: Some([[2.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]),
        ..Default::default()
    };
    assert!(msg(fit_vertices(&m, &case.targets, None, &bad_rot)).contains("rotation"));
    let bad_lim = FitOptions {
        joint_limits: Some(vec![[[0.0, 1.0]; 3]; 3]),
        ..Default::default()
    };
    assert!(msg(fit_vertices(&m, &case.targets, None, &bad_lim)).contains("joint limits"));
    let mut broken = m.clone();
    broken.fit_rig = 7;
    assert!(msg(fit_vertices(&broken, &case.targets, None, &o)).contains("fit_rig"));
}

#[test]
fn joint_limits_pull_poses_inside() {
    // A target pose outside a tight limit box: the soft limit moves the fit toward it.
    let m = model(false);
    let case = make_case(&m, &CaseSpec::default(), 12).unwrap();
    let knee = 4; // left_knee
    let th = case.pose.rotations[knee];
    let mut limits = vec![[[-3.0f32, 3.0]; 3]; 24];
    limits[knee] = [0, 1, 2].map(|a| [th[a] - 0.5, th[a] - 0.3]);
    let free = fit_vertices(&m, &case.targets, None, &FitOptions::default()).unwrap();
    let lim = fit_vertices(
        &m,
        &case.targets,
        None,
        &FitOptions {
            joint_limits: Some(limits),
            limit_weight: 10.0,
            ..Default::default()
        },
    )
    .unwrap();
    let dist = |t: [f32; 3]| (0..3).map(|a| (t[a] - th[a]).powi(2)).sum::<f32>().sqrt();
    assert!(dist(free.theta[knee]) < 0.01);
    assert!(
        dist(lim.theta[knee]) > 0.2,
        "{:?} vs {th:?}",
        lim.theta[knee]
    );
}
