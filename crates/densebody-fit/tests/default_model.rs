//! The acceptance figures on the embedded default body model.

use densebody_fit::testing::{bench_fit, CaseSpec};
use densebody_fit::FitOptions;

#[test]
fn embedded_model_noise_free_and_noisy() {
    let model = densebody_body::default_model().expect("embedded model loads");
    let clean = bench_fit(
        &model,
        8,
        &CaseSpec::default(),
        &FitOptions::default(),
        |_| {},
    )
    .unwrap();
    println!("clean: {clean:?}");
    assert!(clean.vertex_max_mm_worst <= 1.0, "{clean:?}");
    assert!(clean.joint_max_mm_worst <= 2.0, "{clean:?}");
    let spec = CaseSpec {
        noise_m: 0.01,
        outlier_fraction: 0.05,
        ..Default::default()
    };
    let noisy = bench_fit(&model, 8, &spec, &FitOptions::default(), |_| {}).unwrap();
    println!("noisy: {noisy:?}");
    assert!(noisy.vertex_mean_mm_worst <= 5.0, "{noisy:?}");
}

#[test]
fn coarse_first_pass_reaches_the_same_fit() {
    use densebody_fit::testing::make_case;
    use densebody_fit::{fit_vertices_prepared, FitModel, DEFAULT_SUBSAMPLE};
    let model = densebody_body::default_model().expect("embedded model loads");
    let fm = FitModel::new(&model).unwrap();
    let fine_only = FitOptions {
        coarse_subsample: 0,
        ..Default::default()
    };
    for seed in 40..43 {
        let case = make_case(&model, &CaseSpec::default(), seed).unwrap();
        let with = fit_vertices_prepared(&fm, &case.targets, None, &FitOptions::default()).unwrap();
        let without = fit_vertices_prepared(&fm, &case.targets, None, &fine_only).unwrap();
        // Input frame: the model-frame split between similarity and root pose is free.
        let max_diff_mm = with
            .vertices_input
            .iter()
            .zip(&without.vertices_input)
            .map(|(a, b)| (0..3).map(|q| (a[q] - b[q]).powi(2)).sum::<f32>().sqrt() * 1e3)
            .fold(0.0f32, f32::max);
        assert!(
            max_diff_mm < 0.5,
            "seed {seed}: coarse-first and fine-only fits differ by up to {max_diff_mm} mm"
        );
        assert!(with.converged && without.converged, "seed {seed}");
    }
    // A coarse set not under half the fine set is skipped: the very same fit.
    let case = make_case(&model, &CaseSpec::default(), 43).unwrap();
    let skipped = FitOptions {
        coarse_subsample: DEFAULT_SUBSAMPLE,
        ..Default::default()
    };
    let a = fit_vertices_prepared(&fm, &case.targets, None, &skipped).unwrap();
    let b = fit_vertices_prepared(&fm, &case.targets, None, &fine_only).unwrap();
    assert_eq!(a.vertices_input, b.vertices_input);
    assert_eq!(a.iterations, b.iterations);
}

#[test]
fn vertices_below_a_joint_are_its_limb() {
    use densebody_fit::FitModel;
    let model = densebody_body::default_model().expect("embedded model loads");
    let fm = FitModel::new(&model).unwrap();
    let nv = model.num_vertices();
    let count = |m: &[bool]| m.iter().filter(|&&b| b).count();
    assert_eq!(count(&fm.vertices_below(&[]).unwrap()), 0);
    // SMPL-24: 1 left hip, 4 left knee, 2 right hip, 18 left elbow, 16 left shoulder.
    let leg = fm.vertices_below(&[1]).unwrap();
    let shin = fm.vertices_below(&[4]).unwrap();
    let right_leg = fm.vertices_below(&[2]).unwrap();
    let arm = fm.vertices_below(&[16]).unwrap();
    let forearm = fm.vertices_below(&[18]).unwrap();
    for (small, big, what) in [
        (&shin, &leg, "shin in leg"),
        (&forearm, &arm, "forearm in arm"),
    ] {
        assert!(count(small) > 0 && count(small) < count(big), "{what}");
        assert!(
            small.iter().zip(big.iter()).all(|(&s, &b)| !s || b),
            "{what}"
        );
    }
    assert!(
        leg.iter().zip(&right_leg).all(|(&l, &r)| !(l && r)),
        "legs apart"
    );
    // The model faces +Z with +Y up: the left leg is at +x, below the hips, and
    // both legs together are a sizeable part of the body but not most of it.
    let tmpl = &model.template;
    let mean = |m: &[bool], a: usize| {
        let v: Vec<f32> = (0..nv).filter(|&i| m[i]).map(|i| tmpl[i][a]).collect();
        v.iter().sum::<f32>() / v.len() as f32
    };
    let body_y = tmpl.iter().map(|p| p[1]).sum::<f32>() / nv as f32;
    assert!(mean(&leg, 0) > 0.0 && mean(&right_leg, 0) < 0.0);
    assert!(mean(&leg, 1) < body_y && mean(&shin, 1) < mean(&leg, 1));
    let legs = count(&leg) + count(&right_leg);
    assert!(legs > nv / 10 && legs < nv / 2, "{legs} of {nv}");
    // Both limbs at once are the union.
    let both = fm.vertices_below(&[1, 16]).unwrap();
    assert_eq!(count(&both), count(&leg) + count(&arm));
    let err = fm.vertices_below(&[24]).unwrap_err().to_string();
    assert!(err.contains("24"), "{err}");
}
