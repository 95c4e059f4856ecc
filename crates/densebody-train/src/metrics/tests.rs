use super::*;

fn rot_z(a: f32) -> [[f32; 3]; 3] {
    let (s, c) = a.sin_cos();
    [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
}

fn apply(m: [[f32; 3]; 3], s: f32, t: [f32; 3], p: [f32; 3]) -> [f32; 3] {
    [0, 1, 2].map(|i| s * (0..3).map(|k| m[i][k] * p[k]).sum::<f32>() + t[i])
}

fn cloud() -> Vec<[f32; 3]> {
    vec![
        [0.0, 0.0, 0.0],
        [0.3, 0.1, -0.2],
        [-0.2, 0.5, 0.1],
        [0.1, -0.4, 0.3],
        [0.25, 0.2, 0.4],
        [-0.3, -0.1, -0.3],
    ]
}

#[test]
fn mean_distance_hand_values() {
    assert_eq!(mean_distance(&[], &[]), 0.0);
    let a = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]];
    let b = [[3.0, 4.0, 0.0], [1.0, 0.0, 2.0]];
    // distances 5 and 2
    assert!((mean_distance(&a, &b) - 3.5).abs() < 1e-9);
}

#[test]
fn procrustes_recovers_a_known_similarity() {
    let a = cloud();
    let b: Vec<[f32; 3]> = a
        .iter()
        .map(|&p| apply(rot_z(0.7), 1.8, [0.5, -1.0, 2.0], p))
        .collect();
    let aligned = procrustes_align(&a, &b);
    assert!(
        mean_distance(&aligned, &b) < 1e-5,
        "{}",
        mean_distance(&aligned, &b)
    );
    // A reflection is not a rotation: the best proper alignment leaves an error.
    let mirrored: Vec<[f32; 3]> = b.iter().map(|p| [-p[0], p[1], p[2]]).collect();
    assert!(mean_distance(&procrustes_align(&a, &mirrored), &mirrored) > 1e-2);
}

#[test]
fn metrics_are_root_aligned_and_pa_removes_similarity() {
    let gt = cloud();
    // A pure translation of everything: zero surface error and MPJPE after root alignment.
    let shifted = translate(&gt, [0.0; 3], [0.1, 0.2, 0.3]);
    let m = metrics(&shifted, &shifted, &gt, &gt);
    assert!(
        m.surface_error_mm < 1e-3 && m.mpjpe_mm < 1e-3 && m.pa_mpjpe_mm < 1e-3,
        "{m:?}"
    );
    // Scaled about the root by 1.1: MPJPE is the mean of 0.1 |p|; PA-MPJPE is ~0.
    let scaled: Vec<[f32; 3]> = gt.iter().map(|p| p.map(|x| 1.1 * x)).collect();
    let m = metrics(&scaled, &scaled, &gt, &gt);
    let want = gt
        .iter()
        .map(|p| 0.1 * (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() as f64)
        .sum::<f64>()
        / gt.len() as f64
        * 1000.0;
    assert!((m.mpjpe_mm - want).abs() < 1e-3, "{m:?} vs {want}");
    assert!(m.pa_mpjpe_mm < 1e-3, "{m:?}");
    // One joint off by 6 cm: MPJPE = 60 mm / 6 joints.
    let mut off = gt.clone();
    off[3][1] += 0.06;
    let m = metrics(&gt, &off, &gt, &gt);
    assert!((m.mpjpe_mm - 10.0).abs() < 1e-3, "{m:?}");
    assert!(m.surface_error_mm < 1e-9);
    let mut mean = MeanMetrics::default();
    mean.add(m);
    mean.add(Metrics::default());
    assert_eq!(mean.n, 2);
    assert!((mean.mean().mpjpe_mm - 5.0).abs() < 1e-3);
}

#[test]
fn regressor_rows_sum_to_one_and_recover_joints() {
    let model = densebody_body::default_model().expect("embedded model");
    let reg = JointRegressor::fit(&model, 60, 96, 3).expect("regressor");
    assert_eq!(reg.rows.len(), 24);
    for row in &reg.rows {
        let s: f32 = row.iter().map(|r| r.1).sum();
        assert!((s - 1.0).abs() < 1e-3, "row sum {s}");
    }
    // Unseen bodies (another seed): the regressed joints are close to the rig's.
    let rig = model.smpl24.rig;
    let nj = model.rigs[rig].joint_names.len();
    let mut pose = Pose::rest(nj);
    pose.rotations[1] = [0.3, 0.0, 0.2];
    pose.rotations[5] = [0.0, 0.0, -0.4];
    let beta = vec![0.5; model.num_shapes.min(4)];
    let p = model.pose(rig, &beta, &pose).expect("pose");
    let truth = model.smpl24_joints(&p.joints);
    let got = reg.apply(&p.vertices);
    let err = mean_distance(&got, &truth) * 1000.0;
    assert!(err < 15.0, "regressor error {err:.1} mm");
    // Translation equivariance (rows sum to 1).
    let moved = translate(&p.vertices, [0.0; 3], [1.0, 2.0, 3.0]);
    let got2 = translate(&reg.apply(&moved), [1.0, 2.0, 3.0], [0.0; 3]);
    assert!(mean_distance(&got, &got2) < 1e-4);
}

#[test]
fn facing_error_detects_front_back_confusion() {
    // A standing body facing the camera (-z), left at +x: hips and shoulders.
    let mut j = vec![[0.0f32, 0.0, 0.0]; 24];
    j[1] = [0.1, 0.0, 0.0];
    j[2] = [-0.1, 0.0, 0.0];
    j[16] = [0.18, -0.5, 0.0];
    j[17] = [-0.18, -0.5, 0.0];
    assert!(facing_error_deg(&j, &j).unwrap() < 1e-6);
    // Half a turn about the vertical (y): left becomes -x, the body faces away.
    let turned: Vec<[f32; 3]> = j.iter().map(|p| [-p[0], p[1], -p[2]]).collect();
    assert!((facing_error_deg(&turned, &j).unwrap() - 180.0).abs() < 1e-6);
    // A quarter turn: 90 degrees.
    let quarter: Vec<[f32; 3]> = j.iter().map(|p| [p[2], p[1], -p[0]]).collect();
    assert!((facing_error_deg(&quarter, &j).unwrap() - 90.0).abs() < 1e-4);
    // Degenerate (all joints at one point) or too few joints: no answer.
    assert!(facing_error_deg(&vec![[0.0; 3]; 24], &j).is_none());
    assert!(facing_error_deg(&j[..10], &j).is_none());
}

#[test]
fn axis_errors_are_pelvis_relative_per_axis() {
    let gt = [[1.0f32, 1.0, 1.0], [1.1, 1.0, 1.0], [1.0, 1.5, 1.0]];
    // Shifted as a whole: no pelvis-relative error.
    let shifted: Vec<[f32; 3]> = gt
        .iter()
        .map(|p| [p[0] + 3.0, p[1] - 2.0, p[2] + 1.0])
        .collect();
    assert!(axis_errors_mm(&shifted, &gt).iter().all(|e| e.abs() < 1e-3));
    // Joint 2 is 30 mm too deep, joint 1 10 mm too far right: means over 3 joints.
    let mut p = gt;
    p[2][2] += 0.03;
    p[1][0] += 0.01;
    let e = axis_errors_mm(&p, &gt);
    assert!(
        (e[0] - 10.0 / 3.0).abs() < 1e-3 && e[1].abs() < 1e-3 && (e[2] - 10.0).abs() < 1e-3,
        "{e:?}"
    );
    assert_eq!(axis_errors_mm(&[], &[]), [0.0; 3]);
}
