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
